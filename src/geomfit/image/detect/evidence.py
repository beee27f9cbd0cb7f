"""Stage 5, evidence: what the edge points and the image say for or against an ellipse.

In: an ellipse (centre, semi-axes, angle, or a conic) and the edge points / smoothed
image of one scale.  Out: numbers and point sets that the acceptance rules compare with
their limits:

* :func:`gather`: the edge points on a conic (distance and edge direction), by arcs;
* :func:`support`: the fraction of the perimeter those points cover;
* :func:`bridge`: how much of a gap between a pair's two arcs edge points cover, or
  occlusion explains (:func:`occluded_bins`);
* :func:`interfered`: points with a foreign edge near enough to have pulled them;
* :func:`polarity` and :func:`explained`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import _kernels, _ndi
from .conics import (
    F0,
    BoxQuery,
    RingQuery,
    conic_eval,
    ellipses_of,
    on_conic,
    on_conic_at,
    outward,
    perimeter,
)

if TYPE_CHECKING:  # pragma: no cover
    from ..edges import EdgePoints

__all__ = ["support", "bridge", "bridge_numpy", "bridge_args", "occluded_bins", "gather", "interfered", "interfered_numpy", "explained",
           "polarity"]


def _bins(a: float, b: float) -> int:
    """Number of angular bins of an ellipse: one per ~3 px of perimeter, at least 36."""
    return int(max(36, np.ceil(perimeter(a, b) / 3.0)))


def support(center, semi, angle, pts: np.ndarray) -> float:
    """Fraction of the perimeter of the ellipse covered by the points ``pts``: angular
    bins (eccentric anomaly, one per ~3 px of perimeter), arc-length weighted."""
    a, b = float(semi[0]), float(semi[1])
    nb = _bins(a, b)
    ct, st = np.cos(angle), np.sin(angle)
    dx, dy = pts[:, 0] - center[0], pts[:, 1] - center[1]
    t = np.arctan2((-st * dx + ct * dy) / b, (ct * dx + st * dy) / a)
    k = np.floor((t + np.pi) / (2 * np.pi) * nb).astype(int) % nb
    tc = (np.arange(nb) + 0.5) / nb * 2 * np.pi - np.pi
    wt = np.hypot(a * np.sin(tc), b * np.cos(tc))
    hit = np.zeros(nb, dtype=bool)
    hit[k] = True
    return float(np.sum(wt[hit]) / np.sum(wt))


def bridge(center, semi, angle, pa: np.ndarray, pb: np.ndarray, pts: np.ndarray,
           shape: tuple[int, int] | None = None, smooth: np.ndarray | None = None,
           sigma: float = 1.5, p=None, need: float | None = None) -> float:
    """:func:`bridge_numpy`'s value, by the native kernel where it is on (one call per
    ellipse, the same value)."""
    if p is None:
        from .params import DetectorParams

        p = DetectorParams()
    a, b = float(semi[0]), float(semi[1])
    r = _kernels.bridge(center, (a, b), float(angle), _bins(a, b), pa, pb, pts, shape, smooth, sigma, p, need)
    if r is not None:
        return r
    return bridge_numpy(center, semi, angle, pa, pb, pts, shape, smooth, sigma, p, need)


def bridge_numpy(center, semi, angle, pa: np.ndarray, pb: np.ndarray, pts: np.ndarray,
                 shape: tuple[int, int] | None = None, smooth: np.ndarray | None = None,
                 sigma: float = 1.5, p=None, need: float | None = None) -> float:
    """Fraction of an angular gap between two arcs ``pa``, ``pb`` on an ellipse that the
    points ``pts`` cover, the better covered of the two gaps (bins as in :func:`support`,
    arc-length weighted; 1 when the arcs leave no gap on one side).  With the image
    ``shape`` (H, W), only the part of a gap inside the image counts (``bridge_margin``
    px from its border; no edge can be seen beyond it), and a gap with less than
    ``bridge_inside`` of its length inside counts as uncovered.  With the ``smooth`` image
    (smoothed by ``sigma``), a gap that edge points and occlusion together explain for at
    least ``occluded_bridge`` of it counts as that well covered (:func:`occluded_bins`).
    ``p``: the settings (default :class:`~geomfit.image.DetectorParams`).  ``need``: the
    caller only compares the result with it, so where edge points alone cover ``need``
    of a gap that coverage is returned without the occlusion test."""
    if p is None:
        from .params import DetectorParams

        p = DetectorParams()
    a, b = float(semi[0]), float(semi[1])
    nb = _bins(a, b)
    ct, st = np.cos(angle), np.sin(angle)
    tc = (np.arange(nb) + 0.5) / nb * 2 * np.pi - np.pi
    wt = np.hypot(a * np.sin(tc), b * np.cos(tc))
    seen = wt
    if shape is not None:  # the bins whose stretch of the ellipse lies inside the image
        bx = center[0] + a * np.cos(tc) * ct - b * np.sin(tc) * st
        by = center[1] + a * np.cos(tc) * st + b * np.sin(tc) * ct
        m = p.bridge_margin
        seen = wt * ((bx >= m) & (bx <= shape[1] - 1 - m) & (by >= m) & (by <= shape[0] - 1 - m))

    def hit(q):
        dx, dy = q[:, 0] - center[0], q[:, 1] - center[1]
        t = np.arctan2((-st * dx + ct * dy) / b, (ct * dx + st * dy) / a)
        h = np.zeros(nb, dtype=bool)
        h[np.floor((t + np.pi) / (2 * np.pi) * nb).astype(int) % nb] = True
        return h

    ends = hit(pa) | hit(pb)
    # the circular runs of bins between the arcs (a bin ends a run where the arcs are),
    # rotated to start at an arc bin
    perm = (np.arange(nb) + int(np.argmax(ends))) % nb
    lab = np.cumsum(ends[perm])  # run id
    free = ~ends[perm]
    if not free.any():
        return 1.0
    covered = hit(pts)[perm]
    w = wt[perm]
    ws = seen[perm]
    runs = np.unique(lab[free])
    if runs.size < 2:  # the arcs are adjacent on one side: nothing to bridge
        return 1.0
    # the better covered of the two gaps (the two longest runs): edge evidence on either
    # side links the arcs (on an occluded ellipse the smaller gap is often the hidden side)
    top = runs if runs.size == 2 else runs[np.argsort(-np.array([w[free & (lab == r)].sum() for r in runs]))[:2]]
    sels = [free & (lab == r) for r in top]
    if need is not None:  # edge points alone: enough for the caller's test?
        best = 0.0
        for sel in sels:
            seen_len = ws[sel].sum()
            if seen_len > p.bridge_inside * w[sel].sum():
                best = max(best, float(ws[sel & covered].sum() / seen_len))
        if best >= need:
            return best
    # occlusion counts only for an ellipse whose points cover occluded_support of it
    use_occ = (smooth is not None and p.occluded_bridge <= 1.0
               and float(w[covered].sum() / w.sum()) >= p.occluded_support)
    occ: list[np.ndarray] = []  # computed when first needed

    def coverage(sel):
        seen_len = ws[sel].sum()
        if seen_len <= p.bridge_inside * w[sel].sum():
            return 0.0
        cov = float(ws[sel & covered].sum() / seen_len)
        if use_occ and cov < p.occluded_bridge:
            if not occ:
                occ.append(occluded_bins(center, (a, b), (ct, st), tc, pa, pb, smooth, sigma, p)[perm])
            expl = float(ws[sel & (covered | occ[0])].sum() / seen_len)
            if expl >= p.occluded_bridge:
                return expl
        return cov

    return max(coverage(sel) for sel in sels)


def bridge_args(ep: EdgePoints, p) -> dict:
    """The image arguments of :func:`bridge`: the image shape (None where
    ``bridge_margin`` < 0: the whole ellipse counts), the smoothed intensities and their
    smoothing, and the settings."""
    return {"shape": tuple(ep.shape) if p.bridge_margin >= 0 else None,
            "smooth": getattr(ep, "smooth", None),
            "sigma": float(getattr(ep, "sigma", 0.0) or 1.5), "p": p}


def _median(x: np.ndarray) -> float:
    """``np.median(x)``; NaN without a warning when ``x`` is empty (an arc of no samples)."""
    return float(np.median(x)) if x.size else float("nan")


def occluded_bins(center, semi, rot, tc: np.ndarray, pa: np.ndarray, pb: np.ndarray,
                  smooth: np.ndarray, sigma: float, p) -> np.ndarray:
    """Which bins (eccentric anomalies ``tc``) of an ellipse look covered by another
    object: no edge across the ellipse there and an intensity unlike both sides of it.

    The smoothed image is sampled ``occluded_dist * sigma`` px inside and outside the
    points of the ellipse's two arcs ``pa``, ``pb`` (the median inside is the ellipse's own
    intensity, the medians outside each arc its surroundings there, and their difference
    the contrast ``C``) and ``occluded_gap_dist * sigma`` px inside and outside the
    ellipse at each bin (nearer: bins close to an occluder's edge still read it).  A bin
    is occluded when its two samples differ by less than ``occluded_edge * C`` (no
    boundary of the ellipse runs there) and their mean differs from the ellipse's and from
    each surrounding's by more than ``occluded_diff * C`` (neither the ellipse nor what
    lies around it: an occluder, which hides the boundary).  A false pair's missing
    stretch usually runs through the background or the arcs' own objects, where this
    fails.
    """
    a, b = semi
    ct, st = rot
    na, nb = pa.shape[0], pb.shape[0]
    bx = center[0] + a * np.cos(tc) * ct - b * np.sin(tc) * st
    by = center[1] + a * np.cos(tc) * st + b * np.sin(tc) * ct
    px = np.concatenate([pa[:, 0], pb[:, 0], bx])
    py = np.concatenate([pa[:, 1], pb[:, 1], by])
    d = np.full(px.size, min(p.occluded_dist * sigma, 0.5 * b))
    d[na + nb:] = min(p.occluded_gap_dist * sigma, 0.5 * b)
    dx, dy = px - center[0], py - center[1]
    gx, gy = (ct * dx + st * dy) / (a * a), (-st * dx + ct * dy) / (b * b)  # outward, ellipse frame
    nn = np.hypot(gx, gy)
    nn = np.where(nn > 0, nn, 1.0) / d
    nx, ny = (ct * gx - st * gy) / nn, (st * gx + ct * gy) / nn  # d times the outward normal
    val = _ndi.bilinear_nearest(smooth, np.concatenate([py - ny, py + ny]), np.concatenate([px - nx, px + nx]))
    vin, vout = val[:px.size], val[px.size:]
    own = _median(vin[:na + nb])
    around = np.array([_median(vout[:na]), _median(vout[na:na + nb])])
    contrast = abs(own - float(np.mean(around)))
    if not contrast > 0:
        return np.zeros(tc.size, dtype=bool)
    vi, vo = vin[na + nb:], vout[na + nb:]
    mid = 0.5 * (vi + vo)
    return ((np.abs(vi - vo) < p.occluded_edge * contrast) & (np.abs(mid - own) > p.occluded_diff * contrast)
            & (np.abs(mid[:, None] - around).min(-1) > p.occluded_diff * contrast))


def gather(u: np.ndarray, ep: EdgePoints, tol: np.ndarray, cosmin: float,
           arc_of: np.ndarray, arc_size: np.ndarray, min_arc_fraction: float = 0.6,
           queries: tuple | None = None) -> list[np.ndarray]:
    """Indices (ascending) of the edge points within ``tol`` of each conic,
    direction-consistent; the points of an arc count only if at least
    ``min_arc_fraction`` of that arc qualifies (a straight edge touching the ellipse
    contributes nothing).  ``queries``: the ``(BoxQuery, RingQuery)`` of ``ep.xy`` (built
    here if not given).  All conics are tested in one batch: the ring query of every
    ellipse with the :func:`~.conics.on_conic` test of its points
    (:meth:`~.conics.RingQuery.many_on_conic`), the arc fractions counted per (conic,
    arc)."""
    from ...models.conic import ConicType

    n_u = u.shape[0]
    if n_u == 0:
        return []
    c, s, ang, kind = ellipses_of(u)
    box, ring = queries if queries is not None else (BoxQuery(ep.xy), RingQuery(ep.xy))
    finite = np.isfinite(s).all(-1)
    with np.errstate(invalid="ignore"):
        ell = finite & (kind == int(ConicType.ELLIPSE)) & np.isfinite(ang) & (np.min(s, -1) > 0)
    tol = np.asarray(tol, dtype=float)
    ke = np.flatnonzero(ell)
    # (the ring query's points on their conics, tested as they are found)
    we, ie = ring.many_on_conic(c[ke], s[ke], ang[ke], tol[ke], u[ke], ep.xy, ep.normal, cosmin)
    which, idx = [ke[we]], [ie]
    for k in np.flatnonzero(finite & ~ell):  # (conics that are not ellipses: rare)
        near = box(c[k, 0], c[k, 1], s[k, 0] + tol[k] + 1)
        near = near[on_conic_at(u, tol, np.full(near.size, k, dtype=np.int64), near, ep.xy, ep.normal, cosmin)]
        which.append(np.full(near.size, k, dtype=np.int64))
        idx.append(near)
    which, idx = np.concatenate(which), np.concatenate(idx)
    if which.size > 1 and (which[1:] < which[:-1]).any():  # (the ring query's are in order)
        srt = np.argsort(which, kind="stable")  # (by conic, points ascending within each)
        which, idx = which[srt], idx[srt]
    a = arc_of[idx]
    on_arc = a >= 0
    if on_arc.any():
        key = which[on_arc] * np.int64(arc_size.size) + a[on_arc]
        uk, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
        frac = cnt / np.maximum(arc_size, 1)[uk % arc_size.size]
        keep = ~on_arc
        keep[on_arc] = frac[inv] >= min_arc_fraction
        which, idx = which[keep], idx[keep]
    bounds = np.searchsorted(which, np.arange(n_u + 1))
    return [idx[bounds[k]:bounds[k + 1]] for k in range(n_u)]


def interfered(u: np.ndarray, pts: np.ndarray, ep: EdgePoints, radius: float, foreign_dist: float) -> np.ndarray:
    """(K,) bool: which points ``pts`` (K, 2) of the ellipse ``u`` (6,) have a foreign edge
    pixel (one more than ``foreign_dist`` px off the ellipse) within ``radius``: the
    smoothing of the edge detector mixes the two edges' gradients, which pulls the point
    off the ellipse (by up to ~0.5 px where another edge runs 2-3 px away).  The native
    kernel (:func:`geomfit.image._kernels.interfered`: the same booleans) when there is
    one, else :func:`interfered_numpy`."""
    fast = _kernels.interfered(u, pts, ep.xy, radius, foreign_dist, F0) if len(pts) else None
    return fast if fast is not None else interfered_numpy(u, pts, ep, radius, foreign_dist)


def interfered_numpy(u: np.ndarray, pts: np.ndarray, ep: EdgePoints, radius: float, foreign_dist: float) -> np.ndarray:
    """:func:`interfered` in NumPy (the reference of the native kernel)."""
    if len(pts) == 0:
        return np.zeros(0, dtype=bool)
    # only the edge points within reach of the points' bounding box can be near one
    lo, hi = pts.min(0) - radius, pts.max(0) + radius
    xy = ep.xy
    near = np.flatnonzero((xy[:, 0] >= lo[0]) & (xy[:, 0] <= hi[0]) & (xy[:, 1] >= lo[1]) & (xy[:, 1] <= hi[1]))
    owner, idx = _ndi.pairs_within(xy[near], radius, pts)
    if idx.size == 0:
        return np.zeros(len(pts), dtype=bool)
    uniq, inv = np.unique(idx, return_inverse=True)
    d, _ = conic_eval(u[None], xy[near[uniq]])
    with np.errstate(invalid="ignore"):
        foreign = ~(np.abs(d[0]) <= foreign_dist)
    return np.bincount(owner, weights=foreign[inv], minlength=len(pts)) > 0


def explained(found, xy: np.ndarray, normal: np.ndarray | None, tol: float, cosmin: float) -> np.ndarray:
    """Bool (M,): the points ``xy`` within Sampson distance ``tol`` of one of the ellipses
    ``found`` (with edge normals ``normal`` within ``arccos(cosmin)`` of its normal; None:
    any direction); for a thin line (``stroke`` > 0), within ``tol`` of either of its two
    edges."""
    hit = np.zeros(xy.shape[0], dtype=bool)
    if not found or not xy.shape[0]:
        return hit
    u = np.stack([e.u for e in found], -1)  # (6, P)
    reach = tol + 0.5 * np.array([e.stroke for e in found])  # (P,)
    px, py = xy[:, :1], xy[:, 1:]
    if normal is None:
        nx, ny, cosmin = np.zeros_like(px), np.zeros_like(py), 0.0
    else:
        nx, ny = normal[:, :1], normal[:, 1:]
    return on_conic(u, px, py, nx, ny, reach, cosmin).any(-1)


def polarity(u: np.ndarray, pts: np.ndarray, normals: np.ndarray) -> int:
    """+1 if the edge points' gradients (``normals``, towards the brighter side) mostly
    point out of the ellipse ``u``, -1 if mostly in, 0 if undecided."""
    c = np.sum(normals * outward(u, pts), -1)
    return int(np.sign(np.median(c))) if np.isfinite(c).all() and c.size else 0
