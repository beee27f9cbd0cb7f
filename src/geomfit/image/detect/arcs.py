"""Stage 3, arcs: chains cut into smooth convex arcs, small closed loops kept whole, and
each arc measured (its own conic fit, noise level and samples).

In: :class:`~geomfit.image.edges.EdgePoints` and the chains of
:mod:`geomfit.image.detect.chains`.  Out: :class:`Arcs` (index arrays, turning, length)
and :class:`ArcSet` (the arcs with what the later stages read of them).

* :func:`split_arcs`: chains are cut at corners (curvature of the edge normal above
  ``1 / min_radius``) and where the normal stops turning one way (inflections, direction
  reversals: a drop of more than ``max_reversal`` below the running extreme).  Each arc is
  then a convex, smooth piece of curve.
* :func:`keep_small_loops`: a chain that runs round most of a small ellipse, whose tips
  the splitter cuts as corners, becomes one arc.
* :func:`measure_arcs`: a HyperLS conic through every arc (one batched call), trimmed
  once; its RMS residual is the arc's own noise level.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .. import _front_kernels, _kernels, _ndi
from .conics import valid_ellipse
from .fits import fit_batch, fit_rms, line_rms, loc_noise, padded, rms

if TYPE_CHECKING:  # pragma: no cover
    from ..edges import EdgePoints
    from .params import DetectorParams

__all__ = ["Arcs", "ArcSet", "split_arcs", "group_medians", "find_arcs", "keep_small_loops", "measure_arcs"]


@dataclass(frozen=True)
class Arcs:
    """Smooth convex arcs: ``index`` list of edge-point index arrays (ordered), and per arc
    ``turning`` (total turning of the normal, radians, >= 0) and ``length`` (pixels)."""

    index: list[np.ndarray]
    turning: np.ndarray
    length: np.ndarray
    #: (split_arcs: the total turning of each chain it was given, ``id(chain)`` -> radians,
    #: before any smoothing: :func:`_turning`'s value, for :func:`keep_small_loops`)
    chain_turning: dict | None = field(default=None, repr=False, compare=False)


def _split_one(phi: np.ndarray, s: np.ndarray, min_radius: float, max_reversal: float,
               window: int, min_points: int, reversal: float | None = None) -> list[tuple[int, int]]:
    """Cut one ordered chain (normal angle ``phi`` unwrapped, arclength ``s``) into
    ``[start, stop)`` pieces (``reversal``: the reversal limit, default ``max_reversal``)."""
    n = phi.size
    pieces = []
    rev = max_reversal if reversal is None else reversal
    # corners: turning over +-window steps faster than 1/min_radius
    if n > 2 * window:
        k = window
        dphi = np.abs(phi[2 * k:] - phi[:-2 * k])
        ds = np.maximum(s[2 * k:] - s[:-2 * k], 1e-9)
        fast = np.zeros(n, dtype=bool)
        fast[k:-k] = dphi / ds > 1.0 / min_radius
    else:
        fast = np.zeros(n, dtype=bool)
    # runs of non-corner points
    good = ~fast
    edges = np.flatnonzero(np.diff(np.concatenate([[0], good.astype(int), [0]])))
    stack = [(a, b) for a, b in zip(edges[::2], edges[1::2]) if b - a >= min_points]
    while stack:
        a, b = stack.pop()
        p = phi[a:b]
        sgn = 1.0 if p[-1] >= p[0] else -1.0
        q = sgn * (p - p[0])
        run = np.maximum.accumulate(q)
        bad = np.flatnonzero(run - q > rev)
        # turning one way too long (more than a full turn) also ends an arc
        over = np.flatnonzero(q - q.min() > 2 * np.pi + 0.3)
        if bad.size == 0 and over.size == 0:
            pieces.append((a, b))
            continue
        if bad.size and (over.size == 0 or bad[0] < over[0]):
            first_bad = bad[0]
            cutp = int(np.argmax(q[: first_bad + 1]))  # the extreme before the reversal
            # end of the reversal: where q is minimal after the cut, before it rises again
            seg_lo = cutp + 1
            for lo, hi in ((a, a + cutp + 1), (a + seg_lo, b)):
                if hi - lo >= min_points:
                    stack.append((lo, hi))
        else:
            c = max(int(over[0]), 1)  # (q can start more than a full turn above its minimum)
            for lo, hi in ((a, a + c), (a + c, b)):
                if hi - lo >= min_points:
                    stack.append((lo, hi))
    return sorted(pieces)


def split_arcs(
    ep: EdgePoints,
    chains: list[np.ndarray],
    min_radius: float = 6.0,
    max_reversal: float = np.deg2rad(12.0),
    window: int = 2,
    min_points: int = 8,
    *,
    reversal_nsig: float = 3.0,
    phi_smooth: float = 2.0,
    phi_factor: float = 0.7,
) -> Arcs:
    """Cut ordered chains into smooth convex arcs (see the module docstring): all chains in
    one native call where there is one (:func:`geomfit.image._front_kernels.arc_pieces`),
    else the NumPy code here (its reference).

    Parameters
    ----------
    min_radius : float
        Corners: the normal turns faster than ``1 / min_radius`` radians per pixel over
        ``2 window`` steps.
    max_reversal : float
        Inflections / reversals: the normal turns back by more than this (radians) from
        its running extreme.
    min_points : int
        Shorter arcs are dropped.
    reversal_nsig, phi_smooth, phi_factor : float
        Noise-limited edges (``ep.grad_noise`` > 0): the normal direction of an edge point
        has noise ``grad_noise / |grad|`` radians (~10 deg for contrast 0.2 at noise 0.1,
        sigma 1.5), so reversals of more than ``max_reversal`` would cut every chain into
        short pieces.  Where ``reversal_nsig`` times a chain's direction noise (median
        gradient) exceeds ``max_reversal``, the chain's normal angles are smoothed along it
        (Gaussian of ``phi_smooth`` points) for the corner / reversal tests and the
        turning, and the reversal limit becomes ``reversal_nsig * phi_factor`` times the
        direction noise (``reversal_nsig`` 0: off).
    """
    chains = [ch for ch in chains if ch.size >= min_points]
    # noise-limited image: chains whose direction noise (gradient-noise std over the
    # median gradient magnitude, radians) is too large have their normals smoothed and
    # their reversal limit raised
    rev = np.full(len(chains), np.nan)  # (nan: max_reversal)
    if ep.grad_noise > 0 and reversal_nsig > 0 and chains:
        sphi = ep.grad_noise / np.maximum(group_medians(ep.strength, chains), 1e-12)
        big = reversal_nsig * sphi > max_reversal
        rev[big] = np.maximum(max_reversal, reversal_nsig * phi_factor * sphi[big])
    smooth = ~np.isnan(rev) & (phi_smooth > 0)
    fast = _front_kernels.arc_pieces(ep, chains, min_radius, max_reversal, window, min_points, rev, smooth,
                                     phi_smooth)  # (one native call; None: the NumPy code below)
    if fast is not None:
        chain, start, stop, turning, length_ = fast
        return Arcs(index=[chains[c][a:b] for c, a, b in zip(chain.tolist(), start.tolist(), stop.tolist())],
                    turning=turning, length=length_)
    out, turn, length = [], [], []
    chain_turning: dict = {}
    profiles = _chain_profiles(ep, chains, min_radius, max_reversal, window, rev, smooth, phi_smooth,
                               turnings=chain_turning)
    cut = _kernels.split_arcs([pr for pr in profiles if not pr[3]], min_radius, max_reversal, window,
                              min_points)  # (None: _split_one per chain)
    k_cut = 0
    for ch, phi, s, simple, r in profiles:
        if simple:
            pieces = [(0, ch.size)]
        elif cut is not None:
            pieces, k_cut = cut[k_cut], k_cut + 1
        else:
            pieces = _split_one(phi, s, min_radius, max_reversal, window, min_points,
                                None if np.isnan(r) else float(r))
        for a, b in pieces:
            out.append(ch[a:b])
            turn.append(abs(phi[b - 1] - phi[a]))
            length.append(s[b - 1] - s[a])
    return Arcs(index=out, turning=np.asarray(turn, dtype=float), length=np.asarray(length, dtype=float),
                chain_turning=chain_turning)


def group_medians(values: np.ndarray, groups: list[np.ndarray]) -> np.ndarray:
    """(G,) ``np.median(values[g])`` of each index group ``g``, all at once (one sort by
    group and value; the middle value, or the mean of the two middle ones, as
    ``np.median`` takes them; NaN where a group is empty or holds a NaN)."""
    sizes = np.array([g.size for g in groups], dtype=np.int64)
    v = values[np.concatenate(groups)] if groups else np.zeros(0)
    if v.size == 0:
        return np.full(sizes.size, np.nan)
    gid = np.repeat(np.arange(sizes.size), sizes)
    srt = v[np.lexsort((v, gid))]
    start = np.cumsum(sizes) - sizes
    lo = srt[np.clip(start + (sizes - 1) // 2, 0, v.size - 1)]
    hi = srt[np.clip(start + sizes // 2, 0, v.size - 1)]
    med = np.where(sizes % 2 == 1, hi, (lo + hi) / 2.0)
    bad = (np.bincount(gid, weights=np.isnan(v), minlength=sizes.size) > 0) | (sizes == 0)
    return np.where(bad, np.nan, med)


def _chain_profiles(ep: EdgePoints, chains: list[np.ndarray], min_radius: float, max_reversal: float,
                    window: int, rev: np.ndarray, smooth: np.ndarray, phi_smooth: float,
                    turnings: dict | None = None):
    """Per chain (in order): the chain, its unwrapped normal angle ``phi`` (smoothed by a
    Gaussian of ``phi_smooth`` points where ``smooth``), arclength ``s``, whether
    :func:`_split_one` would keep it whole (no corner, no reversal beyond its limit
    ``rev``, nan: ``max_reversal``, no more than a full turn), and ``rev``.  Computed on
    padded batches of chains of similar length (each row as the 1-D computation: the same
    values; the padding repeats the last point, as the filter's ``nearest`` border does),
    so that only the chains to be cut go through the Python loop of :func:`_split_one`.
    ``turnings`` (a dict) receives each chain's :func:`_turning` by ``id(chain)``."""
    n_c = len(chains)
    sizes = np.array([c.size for c in chains], dtype=np.int64)
    res: list = [None] * n_c
    order = np.argsort(sizes, kind="stable")
    lo = 0
    while lo < n_c:  # buckets of lengths within 2x (padding at most doubles the work)
        hi = int(np.searchsorted(sizes[order], 2 * sizes[order[lo]], side="right"))
        hi = max(hi, lo + 1)
        rows = order[lo:hi]
        lo = hi
        n = sizes[rows]
        width = int(n.max())
        col = np.minimum(np.arange(width)[None, :], (n - 1)[:, None])  # padded with the last point
        flat = np.concatenate([chains[r] for r in rows])
        start = np.concatenate([[0], np.cumsum(n)[:-1]])
        idx = flat[start[:, None] + col]
        nrm = ep.normal[idx]
        phi = np.unwrap(np.arctan2(nrm[..., 1], nrm[..., 0]), axis=1)
        if turnings is not None:  # (each chain's _turning, before the smoothing)
            turn = np.abs(phi[np.arange(rows.size), n - 1] - phi[:, 0]).tolist()
            for j, r in enumerate(rows.tolist()):
                turnings[id(chains[r])] = turn[j]
        sm = smooth[rows]
        if sm.any():
            phi[sm] = _ndi.gaussian_filter1d(phi[sm], phi_smooth, axis=1)
        pts = ep.xy[idx]
        s = np.concatenate([np.zeros((rows.size, 1)),
                            np.cumsum(np.linalg.norm(np.diff(pts, axis=1), axis=-1), axis=1)], axis=1)
        simple = np.ones(rows.size, dtype=bool)
        k = window
        if width > 2 * k:  # corners (only where the 1-D test looks: n > 2 k, positions < n - 2 k)
            dphi = np.abs(phi[:, 2 * k:] - phi[:, :-2 * k])
            ds = np.maximum(s[:, 2 * k:] - s[:, :-2 * k], 1e-9)
            valid = np.arange(width - 2 * k)[None, :] < (n - 2 * k)[:, None]
            simple &= ~((dphi / ds > 1.0 / min_radius) & valid).any(1)
        rr = np.arange(rows.size)
        sgn = np.where(phi[rr, n - 1] >= phi[:, 0], 1.0, -1.0)
        q = sgn[:, None] * (phi - phi[:, :1])
        # (beyond a row's end: its last value, so that the running extreme and the minimum
        # are those of the row; a smoothed row's padding is not constant)
        q = np.where(np.arange(width)[None, :] < n[:, None], q, q[rr, n - 1][:, None])
        run = np.maximum.accumulate(q, axis=1)
        r_lim = np.where(np.isnan(rev[rows]), max_reversal, rev[rows])
        simple &= ~(run - q > r_lim[:, None]).any(1)
        simple &= ~(q - q.min(1, keepdims=True) > 2 * np.pi + 0.3).any(1)
        for j, r in enumerate(rows):
            res[r] = (chains[r], phi[j, : n[j]], s[j, : n[j]], bool(simple[j]), rev[r])
    return res


def find_arcs(ep: EdgePoints, pieces: list[np.ndarray], p: DetectorParams) -> Arcs:
    """The arcs of the chain ``pieces``: :func:`split_arcs` with the settings of ``p``,
    then :func:`keep_small_loops`."""
    arcs = split_arcs(ep, [ch for ch in pieces if ch.size >= p.min_arc_points],
                      min_radius=p.split_min_radius, max_reversal=np.deg2rad(p.max_reversal),
                      window=p.split_window, min_points=p.min_arc_points,
                      reversal_nsig=p.reversal_nsig, phi_smooth=p.phi_smooth, phi_factor=p.phi_factor)
    return keep_small_loops(ep, arcs, pieces, p)


def _turning(ep: EdgePoints, ch: np.ndarray) -> float:
    """Total turning (radians) of the normal along the chain ``ch``."""
    nrm = ep.normal[ch]
    phi = np.unwrap(np.arctan2(nrm[:, 1], nrm[:, 0]))
    return abs(float(phi[-1] - phi[0]))


def _turnings(ep: EdgePoints, chains: list[np.ndarray]) -> list[float]:
    """:func:`_turning` of every chain (padded batches of similar lengths, each row as the
    1-D computation)."""
    fast = _front_kernels.chain_turnings(ep.normal, chains)
    if fast is not None:
        return fast
    sizes = np.array([c.size for c in chains], dtype=np.int64)
    out = [0.0] * len(chains)
    order = np.argsort(sizes, kind="stable")
    lo = 0
    while lo < len(chains):
        hi = max(int(np.searchsorted(sizes[order], 2 * sizes[order[lo]], side="right")), lo + 1)
        rows = order[lo:hi]
        lo = hi
        n = sizes[rows]
        col = np.minimum(np.arange(int(n.max()))[None, :], (n - 1)[:, None])
        flat = np.concatenate([chains[r] for r in rows])
        idx = flat[np.concatenate([[0], np.cumsum(n)[:-1]])[:, None] + col]
        nrm = ep.normal[idx]
        phi = np.unwrap(np.arctan2(nrm[..., 1], nrm[..., 0]), axis=1)
        turn = np.abs(phi[np.arange(rows.size), n - 1] - phi[:, 0])
        for j, r in enumerate(rows):
            out[r] = float(turn[j])
    return out


def keep_small_loops(ep: EdgePoints, arcs: Arcs, chains: list[np.ndarray], p: DetectorParams) -> Arcs:
    """Keep whole the chains that run round most of a small ellipse.

    :func:`split_arcs` cuts a chain where its normal turns faster than
    ``1 / p.split_min_radius`` (corners); an ellipse whose tips are sharper than that
    (tip radius ``b^2 / a`` under 6 px: a 6 x 4 px dot, an 8 x 5 marker) falls apart
    into pieces shorter than an arc, and nothing seeds it.  A chain of at least
    ``p.loop_points`` points (or two chains of at least half as many whose ends meet
    pairwise within ``p.join_gap`` px: a loop cut at both tips) whose normal turns by
    ``p.loop_turning`` or more in all, and whose own HyperLS fit is such an ellipse
    (semi-minor axis >= ``p.min_axis``, RMS <= ``p.loop_residual`` px and every point
    within ``p.loop_max_dist``; in a noise-limited image at least ``p.loc_residual`` and
    twice that times the expected localization noise), becomes one arc in place of the
    pieces it was cut into (``p.loop_points`` 0: off)."""
    if p.loop_points <= 0:
        return arcs
    short = [c for c in chains if p.loop_points // 2 <= c.size <= p.loop_max_points]
    long_ = [c for c in short if c.size >= p.loop_points]
    known = arcs.chain_turning or {}  # (the turnings split_arcs measured: the same values)
    todo = [c for c in long_ if id(c) not in known]
    more = dict(zip(map(id, todo), _turnings(ep, todo))) if todo else {}
    cand = [(c, known[id(c)] if id(c) in known else more[id(c)]) for c in long_]
    # a loop cut in two (junction pixels cut out at both tips, whose normals turn too fast
    # to join the ends): two chains whose ends meet pairwise within join_gap px
    if len(short) >= 2:
        ns = len(short)
        ends = np.concatenate([ep.xy[[c[0] for c in short]], ep.xy[[c[-1] for c in short]]])  # (2S, 2)
        pp, q = _ndi.pairs_within(ends, p.join_gap)  # end pp (chain pp % S) near end q
        ci, cj, other_p, other_q = pp % ns, q % ns, (pp + ns) % (2 * ns), (q + ns) % (2 * ns)
        meet = (ci < cj) & (np.linalg.norm(ends[other_p] - ends[other_q], axis=-1) <= p.join_gap)
        meet &= pp < ns  # (each configuration once: from short[i]'s start)
        for i, j, qi in zip(ci[meet].tolist(), cj[meet].tolist(), q[meet].tolist()):
            # short[i]'s start meets short[j]'s start (qi < S) or end: the loop runs on
            # from short[i]'s end through short[j] back to short[i]'s start
            cj_ = short[j][::-1] if qi < ns else short[j]
            if short[i].size + cj_.size >= p.loop_points:
                cand.append((np.concatenate([short[i], cj_]), _turning(ep, short[i]) + _turning(ep, cj_)))
    cand = [c for c in cand if c[1] >= np.deg2rad(p.loop_turning) and c[0].size <= p.loop_max_points]
    cand.sort(key=lambda c: -c[0].size)
    if not cand:
        return arcs
    pts, w = padded([c for c, _ in cand], ep.xy)
    fit = fit_batch(pts, w, "hyper_ls")
    u = np.where(np.isfinite(fit.u), fit.u, 0.0)
    res = np.where(np.isfinite(fit.residuals), np.abs(fit.residuals), np.inf)
    ok, _, semi, _ = valid_ellipse(u, p.min_axis, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        tip = semi[:, 1] ** 2 / semi[:, 0]
    loc = loc_noise([c for c, _ in cand], ep, p)  # (0 unless noise-limited)
    ok &= np.asarray(fit.ok) & (tip < p.split_min_radius)
    ok &= rms(np.where(w > 0, res, 0.0), w) <= np.maximum(p.loop_residual, p.loc_residual * loc)
    ok &= np.all((res <= np.maximum(p.loop_max_dist, 2 * p.loc_residual * loc)[:, None]) | (w == 0), -1)
    keep = np.flatnonzero(ok)
    if keep.size == 0:
        return arcs
    taken = np.zeros(len(ep), dtype=bool)
    whole = []
    for k in keep:  # (longest first; each point in one whole chain)
        ch = cand[k][0]
        if not taken[ch].any():
            taken[ch] = True
            whole.append(k)
    kept = [i for i, g in enumerate(arcs.index) if not taken[g].any()]  # the pieces of others
    index = [arcs.index[i] for i in kept] + [cand[k][0] for k in whole]
    turn = [float(arcs.turning[i]) for i in kept] + [cand[k][1] for k in whole]
    length = [float(arcs.length[i]) for i in kept] + [
        float(np.linalg.norm(np.diff(ep.xy[cand[k][0]], axis=0), axis=-1).sum()) for k in whole
    ]
    return Arcs(index=index, turning=np.asarray(turn, dtype=float), length=np.asarray(length, dtype=float))


@dataclass
class ArcSet:
    """The arcs of one image as the hypothesis stages read them.

    Attributes
    ----------
    arcs : Arcs
    n : (A,) float, points per arc
    u : (A, 6) each arc's own HyperLS conic (NaN where the fit failed)
    cov : (A, 6, 6) its covariance (zeros unless ``band_nsig`` > 0)
    rms : (A,) RMS residual of that fit (after one trim)
    noise : (A,) the arc's noise level: ``rms``, or its line fit's RMS where the conic failed
    ss : (A,) ``n * noise^2`` (for pooled RMS values of unions)
    sx, sn : (A, K, 2) ``K`` samples of every arc and their edge normals
    arc_of : (M,) the arc of each edge point (-1: none)
    """

    arcs: Arcs
    n: np.ndarray
    u: np.ndarray
    cov: np.ndarray
    rms: np.ndarray
    noise: np.ndarray
    ss: np.ndarray
    sx: np.ndarray
    sn: np.ndarray
    arc_of: np.ndarray

    def __len__(self) -> int:
        return len(self.arcs.index)


def measure_arcs(ep: EdgePoints, arcs: Arcs, p: DetectorParams) -> ArcSet:
    """A conic through every arc (batched), trimmed once (points beyond
    ``max(p.arc_trim_nsig * rms, p.arc_trim_floor)``); its RMS residual is the arc's own
    noise level (a straight line's where the conic fit is degenerate)."""
    pts, wts = padded(arcs.index, ep.xy, max_points=p.arc_fit_points)
    fit = fit_batch(pts, wts, "hyper_ls")
    r = fit_rms(fit, wts)
    with np.errstate(invalid="ignore"):  # (a non-finite residual is an outlier)
        wts2 = wts * (np.abs(fit.residuals) <= np.maximum(p.arc_trim_nsig * r, p.arc_trim_floor)[:, None])
    fit = fit_batch(pts, wts2, "hyper_ls")
    u = np.where(np.isfinite(fit.u), fit.u, np.nan)
    r = fit_rms(fit, wts2)
    noise = np.where(np.isfinite(u).all(-1), r, line_rms(pts, wts))
    n = np.array([g.size for g in arcs.index], dtype=float)
    cov = (np.where(np.isfinite(fit.cov), fit.cov, 0.0) if p.band_nsig > 0
           else np.zeros((len(arcs.index), 6, 6)))
    sx, sn = arc_samples(arcs, ep, p.arc_samples)
    arc_of = np.full(len(ep), -1)
    for i, g in enumerate(arcs.index):
        arc_of[g] = i
    return ArcSet(arcs=arcs, n=n, u=u, cov=cov, rms=r, noise=noise, ss=n * noise**2, sx=sx, sn=sn,
                  arc_of=arc_of)


def arc_samples(arcs: Arcs, ep: EdgePoints, k: int = 12):
    """(A, k, 2) points and normals at ``round(linspace(0, n - 1, k))`` along each arc (all
    arcs at once: ``np.linspace``'s values, ``j * ((n - 1) / (k - 1))`` and the last one
    exact)."""
    n = len(arcs.index)
    if n == 0:
        return np.zeros((0, k, 2)), np.zeros((0, k, 2))
    sizes = np.array([g.size for g in arcs.index], dtype=np.int64)
    flat = np.concatenate(arcs.index)
    step = (sizes - 1) / (k - 1) if k > 1 else np.zeros(n)
    y = np.arange(k, dtype=float)[None, :] * step[:, None]
    if k > 1:
        y[:, -1] = sizes - 1
    j = flat[(np.cumsum(sizes) - sizes)[:, None] + y.round().astype(int)]
    return ep.xy[j].reshape(n, k, 2), ep.normal[j].reshape(n, k, 2)
