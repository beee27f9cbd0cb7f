"""Sub-pixel edges, edge chains and smooth arcs (numpy only, see :mod:`._ndi`; per-pixel
work vectorized).

Pipeline (used by :func:`geomfit.image.detect_ellipses`):

1. :func:`edge_points`: Canny (Gaussian-derivative gradient, non-maximum suppression along
   the gradient, hysteresis) with each edge pixel moved to the sub-pixel maximum of the
   gradient magnitude along the gradient (parabola through three samples).
2. :func:`edge_chains`: 8-neighbour links between edge pixels whose gradient directions
   agree; diagonal links that short-cut an L-corner are dropped, junction pixels (three or
   more links) are cut out, loops are opened, and each chain is ordered along the curve
   (one breadth-first search of all chains at once).
3. :func:`split_arcs`: chains are cut at corners (curvature of the edge normal above
   ``1 / min_radius``) and where the normal stops turning one way (inflections, direction
   reversals: a drop of more than ``max_reversal`` below the running extreme).  Each arc is
   then a convex, smooth piece of curve.

Coordinates: ``(x, y) = (column, row)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import _ndi

__all__ = ["EdgePoints", "noise_level", "edge_points", "edge_chains", "join_chains", "split_arcs", "Arcs"]


@dataclass(frozen=True)
class EdgePoints:
    """Edge pixels of an image.

    Attributes
    ----------
    xy : (M, 2) sub-pixel positions ``(x, y)``
    normal : (M, 2) unit gradient directions (pointing to the brighter side)
    strength : (M,) gradient magnitude (gray levels per pixel, after smoothing)
    rc : (M, 2) int pixel ``(row, col)``
    shape : image shape ``(H, W)``
    grad_noise : float
        Standard deviation of one component of the smoothed gradient of the image noise
        where that noise raised the hysteresis thresholds (a noise-limited image), else 0.
    sigma : float
        Smoothing of the edge detector (pixels).
    blur : float
        Estimated blur of the image's edges (pixels, a Gaussian's standard deviation)
        before the detector's smoothing, from the width of the gradient peaks across the
        strongest edges (:func:`edge_blur`); 0 for a sharp image.
    smooth : (H, W) array or None
        The image smoothed by the Gaussian of ``sigma`` (gray levels), for tests of the
        intensities along a hypothesized boundary (None for an empty or tiny image).
    """

    xy: np.ndarray
    normal: np.ndarray
    strength: np.ndarray
    rc: np.ndarray
    shape: tuple[int, int]
    # (grad_noise = 0: the noise-adaptive rules downstream, arc splitting and residual
    # limits, are exactly inactive at low noise)
    grad_noise: float = 0.0
    sigma: float = 0.0
    blur: float = 0.0
    smooth: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.xy.shape[0])


def gradient(gray: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-derivative gradient ``(gx, gy)`` (d/dx along columns, d/dy along rows)."""
    g = np.asarray(gray, dtype=float)
    gx = _ndi.gaussian_filter(g, sigma, (0, 1))
    gy = _ndi.gaussian_filter(g, sigma, (1, 0))
    return gx, gy


#: with ``noise`` known or estimated, the hysteresis thresholds of :func:`edge_points` are
#: at least NOISE_LOW / NOISE_HIGH standard deviations of one component of the smoothed
#: gradient of that noise (a noise-only pixel exceeds them with probability exp(-k^2 / 2):
#: 1% and 4e-6).  Photographs (scikit-image's coffee, astronaut, coins, camera: noise
#: estimates 0.008-0.012) stay at the fixed defaults; the thresholds rise above them from a
#: noise of about 0.045 (sigma 1.5)
NOISE_LOW = 3.0
NOISE_HIGH = 5.0


def noise_level(gray: np.ndarray) -> float:
    """Robust estimate of the standard deviation of white noise in an image: 1.4826 times
    the median absolute deviation of the differences of neighbouring pixels (rows and
    columns), over sqrt 2.  Edges and texture occupy few pixels and barely move the median;
    on textured photographs it is an upper bound."""
    g = np.asarray(gray, dtype=float)
    d = np.concatenate([np.diff(g, axis=0).ravel(), np.diff(g, axis=1).ravel()])
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def edge_points(
    gray: np.ndarray, sigma: float = 1.5, low: float = 0.01, high: float = 0.02, border: int = 2,
    noise: float | str | None = None, limited_above: float | None = None,
) -> EdgePoints:
    """Canny edges with sub-pixel positions.

    Parameters
    ----------
    gray : (H, W) float image
    sigma : float
        Standard deviation of the Gaussian smoothing (pixels).
    low, high : float
        Hysteresis thresholds on the gradient magnitude, in gray levels per pixel (a step
        of height ``h`` smoothed with ``sigma`` has a peak gradient ``h / (2.507 sigma)``).
    border : int
        Pixels this close to the image border are not edges (the smoothing is unreliable
        there).
    noise : float, "auto" or None
        Standard deviation of the image noise (gray levels), or ``"auto"`` to estimate it
        (:func:`noise_level`).  The thresholds become at least ``NOISE_LOW`` and
        ``NOISE_HIGH`` times the standard deviation ``noise / (sqrt(8 pi) sigma^2)`` of a
        gradient component of that noise, so that noisy images do not drown in noise
        edges.  None: ``low`` and ``high`` as given.
    limited_above : float, optional
        Report the image as noise-limited (``grad_noise`` > 0, which loosens the rules
        downstream) only where ``NOISE_HIGH`` gradient-noise stds exceed this threshold
        (default ``high``); the thresholds are raised all the same.
        :func:`geomfit.image.detect_ellipses` passes its ``high`` before the contrast
        gain, so that lowering the thresholds of a low-contrast image does not make it
        noise-limited by itself.
    """
    g = np.asarray(gray, dtype=float)
    h, w = g.shape
    gstd = 0.0
    if noise is not None:
        if isinstance(noise, str):
            if noise != "auto":
                raise ValueError(f"noise must be a non-negative number, 'auto' or None, got {noise!r}")
            nz = noise_level(g)
        else:
            nz = float(noise)
            if not (np.isfinite(nz) and nz >= 0):
                raise ValueError(f"noise must be a non-negative number, 'auto' or None, got {noise!r}")
        gstd = nz / (np.sqrt(8.0 * np.pi) * sigma * sigma)
        if NOISE_HIGH * gstd <= high:
            gstd = 0.0  # not noise-limited
        low, high = max(low, NOISE_LOW * gstd), max(high, NOISE_HIGH * gstd)
        if limited_above is not None and NOISE_HIGH * gstd <= limited_above:
            gstd = 0.0  # thresholds raised, but not noise-limited by the reference
    empty = EdgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), int), (h, w), gstd, sigma)
    if h < 2 * border + 3 or w < 2 * border + 3:
        return empty
    gx, gy = gradient(g, sigma)
    smooth = _ndi.gaussian_filter(g, sigma, (0, 0))
    empty = replace(empty, smooth=smooth)
    mag = np.hypot(gx, gy)
    cand = mag >= low
    cand[:border] = cand[-border:] = False
    cand[:, :border] = cand[:, -border:] = False
    r, c = np.nonzero(cand)
    if r.size == 0:
        return empty
    m0 = mag[r, c]
    nx, ny = gx[r, c] / m0, gy[r, c] / m0
    # gradient magnitude one pixel forward / backward along the gradient (bilinear)
    mp = _ndi.bilinear_nearest(mag, r + ny, c + nx)
    mm = _ndi.bilinear_nearest(mag, r - ny, c - nx)
    keep = (m0 >= mp) & (m0 > mm)
    r, c, m0, nx, ny, mp, mm = (a[keep] for a in (r, c, m0, nx, ny, mp, mm))
    # hysteresis: 8-connected groups of surviving pixels that reach `high`
    nms = np.zeros((h, w), dtype=bool)
    nms[r, c] = True
    lab, nlab = _ndi.label8(nms)
    if nlab == 0:
        return empty
    lr = lab[r, c]
    strong = np.zeros(nlab + 1, dtype=bool)
    strong[lr[m0 >= high]] = True
    keep = strong[lr]
    r, c, m0, nx, ny, mp, mm = (a[keep] for a in (r, c, m0, nx, ny, mp, mm))
    den = mm - 2.0 * m0 + mp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < 0, 0.5 * (mm - mp) / den, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    xy = np.stack([c + delta * nx, r + delta * ny], -1)
    return EdgePoints(
        xy=xy, normal=np.stack([nx, ny], -1), strength=m0, rc=np.stack([r, c], -1), shape=(h, w),
        grad_noise=float(gstd), sigma=float(sigma), blur=edge_blur(m0, mp, mm, sigma), smooth=smooth,
    )


#: :func:`edge_blur`: the measured peak width is BLUR_K times the true one (bilinear
#: sampling at +-1 px of a sampled Gaussian-derivative response: 0.94-0.97 on rendered
#: anti-aliased scenes blurred by 0-2.5 px); fewer than BLUR_MIN_POINTS strong edge
#: points give no estimate (0)
BLUR_K = 0.96
BLUR_MIN_POINTS = 50


def edge_blur(m0: np.ndarray, mp: np.ndarray, mm: np.ndarray, sigma: float) -> float:
    """Blur of an image's edges before smoothing, from the gradient peaks across them.

    Across a step edge blurred by a Gaussian of ``s`` and smoothed by the detector's
    ``sigma``, the gradient magnitude is a Gaussian of ``S^2 = s^2 + sigma^2 + 1/12``
    (the pixel's box): the magnitudes ``mp``, ``mm`` one pixel on either side of the peak
    ``m0`` give ``S^2 = -1 / (2 ln((mp + mm) / (2 m0)))``.  The median over the stronger
    half of the edge points, corrected by ``BLUR_K``, gives ``s`` (0 when the image is as
    sharp as its pixels, or with fewer than ``BLUR_MIN_POINTS`` points).  Used to widen the
    curvature-bias correction of the final fits (``sigma^2 -> sigma^2 + s^2``).
    """
    if m0.size < BLUR_MIN_POINTS:
        return 0.0
    strong = m0 >= np.median(m0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (mp[strong] + mm[strong]) / (2.0 * m0[strong])
        s2 = -1.0 / (2.0 * np.log(q))
    s2 = s2[np.isfinite(s2) & (q > 0) & (q < 1)]
    if s2.size < BLUR_MIN_POINTS:
        return 0.0
    b2 = float(np.median(s2)) / BLUR_K**2 - sigma * sigma - 1.0 / 12.0
    return float(np.sqrt(b2)) if b2 > 0 else 0.0


def _links(ep: EdgePoints, max_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Accepted 8-neighbour links ``(i, j)`` between edge pixels (each once)."""
    h, w = ep.shape
    m = len(ep)
    idx = np.full((h + 2, w + 2), -1, dtype=np.int64)  # padded index image
    r, c = ep.rc[:, 0] + 1, ep.rc[:, 1] + 1
    idx[r, c] = np.arange(m)
    cosmax = np.cos(max_angle)
    acc = {}
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        j = idx[r + dr, c + dc]
        ok = j >= 0
        jj = np.where(ok, j, 0)
        dot = np.sum(ep.normal * ep.normal[jj], axis=-1)
        # the link must run along the edge, not across it (parallel double edges)
        off = np.array([dc, dr], dtype=float) / np.hypot(dr, dc)
        along = np.abs(ep.normal @ off) < 0.92
        ok &= (dot >= cosmax) & along
        grid = np.zeros((h + 2, w + 2), dtype=bool)
        grid[r[ok], c[ok]] = True
        acc[(dr, dc)] = grid
    hz, vt, d1, d2 = acc[(0, 1)], acc[(1, 0)], acc[(1, 1)], acc[(1, -1)]
    # drop diagonal links that short-cut an L-shaped pair of orthogonal links
    sh = np.zeros_like(hz)
    # d1 (r,c)-(r+1,c+1): corners (r,c+1) [hz(r,c) & vt(r,c+1)] and (r+1,c) [vt(r,c) & hz(r+1,c)]
    sh[:-1, :-1] = (hz[:-1, :-1] & vt[:-1, 1:]) | (vt[:-1, :-1] & hz[1:, :-1])
    d1 = d1 & ~sh
    sh = np.zeros_like(hz)
    # d2 (r,c)-(r+1,c-1): corners (r,c-1) [hz(r,c-1) & vt(r,c-1)] and (r+1,c) [vt(r,c) & hz(r+1,c-1)]
    sh[:-1, 1:] = (hz[:-1, :-1] & vt[:-1, :-1]) | (vt[:-1, 1:] & hz[1:, :-1])
    d2 = d2 & ~sh
    ii, jj = [], []
    for grid, (dr, dc) in ((hz, (0, 1)), (vt, (1, 0)), (d1, (1, 1)), (d2, (1, -1))):
        rr, cc = np.nonzero(grid)
        ii.append(idx[rr, cc])
        jj.append(idx[rr + dr, cc + dc])
    return np.concatenate(ii), np.concatenate(jj)


def edge_chains(ep: EdgePoints, max_angle: float = np.deg2rad(35.0), min_length: int = 6) -> list[np.ndarray]:
    """Ordered chains of edge-pixel indices (each a simple curve, ``>= min_length`` pixels).

    Parameters
    ----------
    ep : EdgePoints
    max_angle : float
        Largest angle (radians) between the gradient directions of linked neighbours.
    min_length : int
        Shorter chains are dropped.
    """
    m = len(ep)
    if m == 0:
        return []
    i, j = _links(ep, max_angle)
    deg = np.bincount(i, minlength=m) + np.bincount(j, minlength=m)
    junction = deg >= 3
    ok = ~junction[i] & ~junction[j]
    i, j = i[ok], j[ok]
    _, lab = np.unique(_ndi.components(m, i, j), return_inverse=True)  # numbered by first node
    ncomp = int(lab.max(initial=-1)) + 1
    deg = np.bincount(i, minlength=m) + np.bincount(j, minlength=m)
    # seed of each component: an end (degree 1) if it has one, else its first node (a loop)
    order = np.lexsort((deg != 1, lab))  # per component: degree-1 nodes first
    first = np.ones(order.size, dtype=bool)
    first[1:] = lab[order[1:]] != lab[order[:-1]]
    seeds = order[first]
    comp_size = np.bincount(lab, minlength=ncomp)
    loops = seeds[(deg[seeds] == 2)]
    if loops.size:
        # open each loop: cut the first link of its seed
        is_loop_seed = np.zeros(m, dtype=bool)
        is_loop_seed[loops] = True
        hit = is_loop_seed[i] | is_loop_seed[j]
        owner = np.where(is_loop_seed[i], i, j)
        cut = np.zeros(i.size, dtype=bool)
        hit_idx = np.flatnonzero(hit)
        _, firsts = np.unique(owner[hit_idx], return_index=True)
        cut[hit_idx[firsts]] = True
        i, j = i[~cut], j[~cut]
    big = seeds[comp_size[lab[seeds]] >= min_length]
    if big.size == 0:
        return []
    dist = _ndi.path_order(m, i, j, big)
    sel = np.isfinite(dist) & (comp_size[lab] >= min_length)
    nodes = np.flatnonzero(sel)
    key = np.lexsort((dist[nodes], lab[nodes]))
    nodes = nodes[key]
    cut = np.flatnonzero(np.diff(lab[nodes])) + 1
    return [ch for ch in np.split(nodes, cut) if ch.size >= min_length]


def _end_tangent(xy: np.ndarray, k: int) -> np.ndarray:
    """Unit direction out of the end of an ordered point run.

    Parameters
    ----------
    xy : (n, 2) float
        Ordered points.
    k : int
        The direction runs from the ``k``-th point from the end (or the first point) to
        the end point.

    Returns
    -------
    (2,) float
        Unit vector (zero for a run of coincident points).
    """
    d = xy[-1] - xy[-1 - min(k, xy.shape[0] - 1)]
    n = np.hypot(*d)
    return d / n if n > 0 else d


def join_chains(
    ep: EdgePoints,
    chains: list[np.ndarray],
    max_gap: float = 3.0,
    max_angle: float = np.deg2rad(35.0),
    max_offset: float = 1.0,
    min_length: int = 6,
    tangent_points: int = 4,
) -> list[np.ndarray]:
    """Join chains end to end across the small gaps left by cut-out junction pixels.

    :func:`edge_chains` cuts out every pixel with three or more links; on a smooth edge a
    pixel doubled by noise or by the staircase of a digital curve does that too, so one
    smooth curve can end as several chains separated by 1-3 px.  Two chain ends are
    joined when they are within ``max_gap`` pixels, their edge normals agree within
    ``max_angle`` (same polarity), each end's outward tangent points at the other end
    (the gap leaves each chain's last tangent line by at most ``max_offset`` pixels) and
    the two tangents are antiparallel within ``max_angle``.  Each end joins at most one
    other end (closest first); loops are not closed.  Joined curves may still turn
    sharply at the join: :func:`split_arcs` cuts them at corners and reversals as usual.

    Parameters
    ----------
    ep : EdgePoints
    chains : list of (n,) int arrays
        Ordered chains (:func:`edge_chains`, any ``min_length``).
    max_gap : float
        Largest distance (pixels) between the joined end points.
    max_angle : float
        Largest angle (radians) between the end normals and between the end tangents.
    max_offset : float
        Largest distance (pixels) of each end point from the other chain's end tangent
        line.
    min_length : int
        Joined chains shorter than this are dropped.
    tangent_points : int
        The end tangent is the direction from the ``tangent_points``-th point from the end
        to the end point.

    Returns
    -------
    list of (n,) int arrays
        The joined, ordered chains.
    """
    nc = len(chains)
    if nc < 2:
        return [ch for ch in chains if ch.size >= min_length]
    # ends: 2 c (start of chain c, pointing backwards) and 2 c + 1 (its end)
    pos = np.zeros((2 * nc, 2))
    tan = np.zeros((2 * nc, 2))
    nrm = np.zeros((2 * nc, 2))
    for c, ch in enumerate(chains):
        xy = ep.xy[ch]
        pos[2 * c], pos[2 * c + 1] = xy[0], xy[-1]
        tan[2 * c], tan[2 * c + 1] = _end_tangent(xy[::-1], tangent_points), _end_tangent(xy, tangent_points)
        nrm[2 * c], nrm[2 * c + 1] = ep.normal[ch[0]], ep.normal[ch[-1]]
    p, q = _ndi.pairs_within(pos, max_gap)
    if p.size == 0:
        return [ch for ch in chains if ch.size >= min_length]
    cosmax = np.cos(max_angle)
    g = pos[q] - pos[p]
    dist = np.hypot(g[:, 0], g[:, 1])
    cross_p = np.abs(tan[p, 0] * g[:, 1] - tan[p, 1] * g[:, 0])
    cross_q = np.abs(tan[q, 0] * g[:, 1] - tan[q, 1] * g[:, 0])
    ok = (p // 2 != q // 2)
    ok &= np.sum(nrm[p] * nrm[q], -1) >= cosmax
    ok &= -np.sum(tan[p] * tan[q], -1) >= cosmax
    ok &= (np.sum(tan[p] * g, -1) >= 0) & (np.sum(tan[q] * g, -1) <= 0)
    ok &= (cross_p <= max_offset) & (cross_q <= max_offset)
    p, q, dist = p[ok], q[ok], dist[ok]
    mate = np.full(2 * nc, -1)
    root = np.arange(nc)

    def find(c):
        while root[c] != c:
            root[c] = root[root[c]]
            c = root[c]
        return c

    for k in np.argsort(dist, kind="stable"):
        a, b = int(p[k]), int(q[k])
        if mate[a] >= 0 or mate[b] >= 0:
            continue
        ra, rb = find(a // 2), find(b // 2)
        if ra == rb:  # would close a loop
            continue
        root[ra] = rb
        mate[a], mate[b] = b, a
    out = []
    seen = np.zeros(nc, dtype=bool)
    for c in range(nc):
        if seen[c]:
            continue
        # walk to one free end of this group of joined chains
        end = 2 * c
        while mate[end] >= 0:
            end = mate[end] ^ 1  # leave the next chain through its other end
        # end is now a free end; walk from it to the other free end
        parts = []
        start = end
        while True:
            cc = start // 2
            seen[cc] = True
            ch = chains[cc]
            parts.append(ch if start % 2 == 0 else ch[::-1])
            nxt = mate[start ^ 1]
            if nxt < 0:
                break
            start = nxt
        joined = np.concatenate(parts) if len(parts) > 1 else parts[0]
        if joined.size >= min_length:
            out.append(joined)
    return out


#: noise-limited images (``EdgePoints.grad_noise`` > 0): the normal direction of an edge
#: point has noise ``grad_noise / |grad|`` radians (~10 deg for contrast 0.2 at noise 0.1,
#: sigma 1.5), so reversals of more than ``max_reversal`` (12 deg) cut every chain into
#: short pieces.  Where REVERSAL_NSIG times a chain's direction noise (median gradient)
#: exceeds ``max_reversal``, :func:`split_arcs` smooths the chain's normal angles along it
#: (Gaussian, PHI_SMOOTH points) for the corner / reversal tests and the turning, and the
#: reversal limit becomes REVERSAL_NSIG * PHI_FACTOR times the direction noise (0: off)
REVERSAL_NSIG = 3.0
PHI_SMOOTH = 2.0
PHI_FACTOR = 0.7


@dataclass(frozen=True)
class Arcs:
    """Smooth convex arcs: ``index`` list of edge-point index arrays (ordered), and per arc
    ``turning`` (total turning of the normal, radians, >= 0) and ``length`` (pixels)."""

    index: list[np.ndarray]
    turning: np.ndarray
    length: np.ndarray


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
            c = int(over[0])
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
) -> Arcs:
    """Cut ordered chains into smooth convex arcs (see the module docstring).

    Parameters
    ----------
    min_radius : float
        Corners: the normal turns faster than ``1 / min_radius`` radians per pixel over
        ``2 window`` steps.
    max_reversal : float
        Inflections / reversals: the normal turns back by more than this (radians) from
        its running extreme.  On noise-limited edges (``ep.grad_noise`` > 0) it is raised
        with the direction noise of each chain, whose normals are smoothed first (see
        ``REVERSAL_NSIG``).
    min_points : int
        Shorter arcs are dropped.
    """
    out, turn, length = [], [], []
    for ch in chains:
        if ch.size < min_points:
            continue
        nrm = ep.normal[ch]
        phi = np.unwrap(np.arctan2(nrm[:, 1], nrm[:, 0]))
        p = ep.xy[ch]
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=-1))])
        rev = None
        if ep.grad_noise > 0 and REVERSAL_NSIG > 0:
            # noise-limited image: direction noise of this chain's normals (radians,
            # gradient-noise std over the median gradient magnitude)
            sphi = ep.grad_noise / max(float(np.median(ep.strength[ch])), 1e-12)
            if REVERSAL_NSIG * sphi > max_reversal:
                if PHI_SMOOTH > 0:
                    phi = _ndi.gaussian_filter1d(phi, PHI_SMOOTH)
                rev = max(max_reversal, REVERSAL_NSIG * PHI_FACTOR * sphi)
        for a, b in _split_one(phi, s, min_radius, max_reversal, window, min_points, rev):
            out.append(ch[a:b])
            turn.append(abs(phi[b - 1] - phi[a]))
            length.append(s[b - 1] - s[a])
    return Arcs(index=out, turning=np.asarray(turn, dtype=float), length=np.asarray(length, dtype=float))
