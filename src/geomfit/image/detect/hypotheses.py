"""Stage 4, hypotheses: which arcs may belong to one ellipse.

In: the measured arcs (:class:`~geomfit.image.detect.arcs.ArcSet`) of one scale.  Out:
hypotheses as ``member`` (H, A) bool (the arcs of each) and conics ``u`` (H, 6).

* :func:`single_arc_seeds`: arcs that turn enough, are long and clean enough and whose
  own conic is a plausible ellipse start hypotheses (pass 1).
* :func:`seed_pairs`: pairs of arcs that lie on one convex curve and whose union fit is
  an ellipse they determine (pass 2: growing from one arc is greedy).
* :func:`adjacent_pairs`: pairs of arcs that follow each other along one joined chain
  (pass 3: flat sides of large ellipses cut at junction gaps).
* :func:`grow`: a hypothesis absorbs the arcs that agree with its conic, refitted after
  each round and kept only where the refit passes the merge test
  (:func:`~geomfit.image.detect.fits.check_groups`): the ellipse growing of Kanatani and
  Ohta 2004, "Automatic detection of circular objects by ellipse growing".
"""

from __future__ import annotations

import numpy as np

from ...errors import Status
from .. import _kernels
from .conics import (
    F0,
    conic_terms,
    ellipses_of,
    elliptical_radius,
    on_conic,
    ring_bounds,
    valid_conic,
    valid_ellipse,
)
from .context import Scale
from .fits import check_groups, fit_batch, fit_rms, loc_noise, merge_limit, padded
from .params import budget_warning

__all__ = ["single_arc_seeds", "pair_candidates", "seed_pairs", "convex_pairs", "convex_pairs_numpy", "joined_arcs", "row_sums", "adjacent_pairs", "grow",
           "agreement", "members"]


def members(n_hyp: int, n_arcs: int, *cols: np.ndarray) -> np.ndarray:
    """(H, A) bool with ``True`` at ``(h, cols[k][h])`` for each column array."""
    member = np.zeros((n_hyp, n_arcs), dtype=bool)
    for c in cols:
        member[np.arange(n_hyp), c] = True
    return member


def seed_shaped(S: Scale) -> np.ndarray:
    """(A,) bool: arcs turning at least ``min_seed_turning`` with ``min_seed_points``
    points and an RMS within ``max_residual`` (the shape a seed needs)."""
    A, p = S.arcs, S.p
    return ((A.arcs.turning >= np.deg2rad(p.min_seed_turning)) & (A.n >= p.min_seed_points)
            & (A.rms <= p.max_residual))


def single_arc_seeds(S: Scale, preclaimed: np.ndarray | None = None) -> np.ndarray:
    """Arcs that start hypotheses of pass 1: seed-shaped (:func:`seed_shaped`) with a conic
    that is not an ellipse out of the bounds (any conic may start: a short arc near the
    tip of an elongated ellipse is often best fitted by a hyperbola; the axes of a single
    arc's ellipse are uncertain, so seeds need only ``seed_axis * min_axis``).  Arcs with
    more than half of their points ``preclaimed`` start none; of more than
    ``max_hypotheses`` seeds the longest arcs are kept."""
    A, p = S.arcs, S.p
    ok = valid_conic(A.u, p.seed_axis * p.min_axis, p.max_axis) & seed_shaped(S)
    seeds = np.flatnonzero(ok)
    if preclaimed is not None and seeds.size:  # (the fine pass: arcs an ellipse explains)
        starts = np.concatenate([[0], np.cumsum(A.n[:-1])]).astype(np.int64)
        held = np.add.reduceat(preclaimed[np.concatenate(A.arcs.index)].astype(np.int64), starts)
        seeds = seeds[held[seeds] <= 0.5 * A.n[seeds]]
    if seeds.size > p.max_hypotheses:  # large, busy images: the longest arcs start hypotheses
        seeds = np.sort(seeds[np.argsort(-A.arcs.length[seeds], kind="stable")[: p.max_hypotheses]])
    return seeds


def agreement(u: np.ndarray, cov: np.ndarray, sx: np.ndarray, sn: np.ndarray, tol: float,
              cosmin: float, nsig: float = 0.0, max_band: float = 3.0,
              chunk: int = 64, pre: dict | None = None) -> np.ndarray:
    """(S, A) fraction of each arc's samples that lie on each conic with a consistent edge
    direction: within ``tol + nsig * band``, ``band`` (capped at ``max_band``) the
    first-order standard deviation of the distance of the conic from the point implied by
    the covariance ``cov`` of ``u`` (``sqrt(xi^T V[u] xi) / sqrt((u, V0[xi] u))``, the
    curve band of :func:`geomfit.uncertainty.curve_band`): far from the arcs a conic was
    fitted to its position is uncertain, and the tolerance grows accordingly.  ``pre``:
    :func:`arc_bounds` of the arcs (computed here if not given)."""
    if nsig <= 0:
        return agreement_near(u, sx, sn, tol, cosmin, 8192, pre)
    s_, a_, k_ = u.shape[0], sx.shape[0], sx.shape[1]
    flat_x = sx.reshape(-1, 2)
    flat_n = sn.reshape(-1, 2)
    px, py = flat_x[:, 0], flat_x[:, 1]
    xi = np.stack([px * px, 2 * px * py, py * py, 2 * F0 * px, 2 * F0 * py,
                   np.full_like(px, F0 * F0)], -1)
    out = np.zeros((s_, a_))
    for lo in range(0, s_, chunk):
        uu, cc = u[lo : lo + chunk], cov[lo : lo + chunk]
        d, gx, gy, gn = conic_terms(uu, flat_x[None])
        q = np.sum((xi[None] @ cc) * xi[None], -1)  # xi^T V[u] xi
        with np.errstate(all="ignore"):  # sqrt((u, V0[xi] u)) = 2 ||Q x + b||
            band = np.sqrt(np.clip(q, 0.0, None)) / (2 * gn)
            band = np.minimum(np.where(np.isfinite(band), band, max_band), max_band)
            cosang = np.abs(gx * flat_n[:, 0] + gy * flat_n[:, 1]) / gn
            good = (np.abs(d) <= tol + nsig * band) & (cosang >= cosmin)
        out[lo : lo + chunk] = good.reshape(uu.shape[0], a_, k_).mean(-1)
    return out


def arc_bounds(sx: np.ndarray, sn: np.ndarray) -> dict:
    """What :func:`agreement_near` needs of the arc samples ``sx``, ``sn`` (A, K, 2): their
    boxes, means, radii about the means, and the samples transposed (K, A)."""
    m = sx.mean(1)
    return {
        "lo": sx.min(1), "hi": sx.max(1), "m": m,
        "rho": np.sqrt(np.max(np.sum((sx - m[:, None]) ** 2, -1), -1)) * (1 + 1e-9) + 1e-9,
        "sxx": np.ascontiguousarray(sx[..., 0].T), "sxy": np.ascontiguousarray(sx[..., 1].T),
        "snx": np.ascontiguousarray(sn[..., 0].T), "sny": np.ascontiguousarray(sn[..., 1].T),
    }


def agreement_near(u: np.ndarray, sx: np.ndarray, sn: np.ndarray, tol: float, cosmin: float,
                   max_pairs: int, pre: dict | None = None) -> np.ndarray:
    """:func:`agreement` without the band, evaluated only on the (conic, arc) pairs that
    can agree: arcs that miss an ellipse's ring (:func:`~.conics.ring_bounds`) are
    skipped, and so are those whose samples' box misses the square of half-side
    ``a + 2 tol (1 + a / b) + 2`` around an ellipse's centre (points within Sampson
    distance ``tol`` of an ellipse lie within ``a + tol (1 + a / b)`` of its centre: the
    Sampson distance of a thin ellipse stays small along its major axis far beyond the
    tips; measured max 0.97 of that bound over 6000 random ellipses with b / a down to
    0.001, twice it is used); conics that are not ellipses meet every arc."""
    from ...models.conic import ConicType

    s_, a_ = u.shape[0], sx.shape[0]
    out = np.zeros((s_, a_))
    if s_ == 0 or a_ == 0:
        return out
    c, semi, ang, kind = ellipses_of(u)
    ell = (kind == int(ConicType.ELLIPSE)) & np.isfinite(semi).all(-1) & np.isfinite(c).all(-1)
    ell &= np.isfinite(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        a_s = np.where(ell, semi[:, 0], 0.0)
        half = np.where(ell, a_s + 2 * tol * (1 + a_s / np.where(ell, semi[:, 1], 1.0)) + 2, np.inf)
    half = np.where(np.isfinite(half), half, np.inf)
    cc = np.where(ell[:, None], c, 0.0)
    if pre is None:
        pre = arc_bounds(sx, sn)
    lo_a, hi_a = pre["lo"], pre["hi"]  # (A, 2)
    if _kernels.native() is not None:  # (the native kernel: the same fractions)
        with np.errstate(all="ignore"):
            bs = np.where(ell, np.minimum(semi[:, 0], semi[:, 1]), 1.0)
            r_lo, r_hi = ring_bounds(bs, tol)
            ea, ec = np.where(ell, semi[:, 0], 1.0), np.where(ell, semi[:, 1], 1.0)
            fast = _kernels.agreement_near(cc, half, ell, np.cos(ang), np.sin(ang), ea, ec, bs, r_lo, r_hi, u,
                                           pre, tol, cosmin, F0)
        if fast is not None:
            return fast
    with np.errstate(all="ignore"):
        near = np.less_equal.outer(cc[:, 0] - half, hi_a[:, 0])
        near &= np.greater_equal.outer(cc[:, 0] + half, lo_a[:, 0])
        near &= np.less_equal.outer(cc[:, 1] - half, hi_a[:, 1])
        near &= np.greater_equal.outer(cc[:, 1] + half, lo_a[:, 1])
    ii, aa = np.nonzero(near)
    with np.errstate(all="ignore"):
        # the ring of :func:`ring_bounds` (on the pairs the boxes leave: a few percent);
        # ``r`` is 1/b-Lipschitz, so an arc whose samples lie within ``rho`` of their mean
        # ``m`` has ``r`` within ``r(m) +- rho / b``
        bs = np.where(ell, np.minimum(semi[:, 0], semi[:, 1]), 1.0)
        r_lo, r_hi = ring_bounds(bs, tol)
        m, rho = pre["m"], pre["rho"]  # (A, 2), (A,)
        ca, sa = np.cos(ang), np.sin(ang)
        dx = m[aa, 0] - cc[ii, 0]
        dy = m[aa, 1] - cc[ii, 1]
        r = elliptical_radius(dx, dy, ca[ii], sa[ii], np.where(ell, semi[:, 0], 1.0)[ii],
                              np.where(ell, semi[:, 1], 1.0)[ii])
        slack = rho[aa] / bs[ii]
        ring = (r - slack <= r_hi[ii]) & (r + slack >= r_lo[ii])
    keep = ring | ~ell[ii]
    ii, aa = ii[keep], aa[keep]
    sxx, sxy, snx, sny = pre["sxx"], pre["sxy"], pre["snx"], pre["sny"]  # (K, A)
    ut = np.ascontiguousarray(u.T)
    step = max(1, max_pairs)
    for lo in range(0, ii.size, step):
        i, a = ii[lo : lo + step], aa[lo : lo + step]
        good = on_conic(ut[:, i], sxx[:, a], sxy[:, a], snx[:, a], sny[:, a], tol, cosmin)
        out[i, a] = good.mean(0)
    return out


def grow(member: np.ndarray, u: np.ndarray, ucov: np.ndarray, S: Scale):
    """Grow the hypotheses ``member`` (H, A) bool (their arcs), ``u`` (H, 6) conics (all at
    once): absorb the arcs that agree with the current conic (``grow_agreement`` of their
    samples on it) where the refit passes the merge test (:func:`check_groups`), up to
    ``grow_rounds`` rounds; where adding them all fails, each alone (the
    ``grow_trials`` best agreeing, longest first).  Returns the grown ``member, u``."""
    A, p, ep = S.arcs, S.p, S.ep
    arc_ss, arc_n = A.ss, A.n
    member, u, ucov = member.copy(), u.copy(), ucov.copy()
    alen = A.arcs.length
    active = np.ones(member.shape[0], dtype=bool)
    for _round in range(p.grow_rounds):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        # candidates: arcs partly on the current conic (a short arc's conic is reliable
        # only near the arc, so a neighbour agrees only at its near end); every addition
        # is validated by a refit
        agr = agreement(u[idx], ucov[idx], A.sx, A.sn, p.tol, S.cosmin, nsig=p.band_nsig, pre=S.arc_bounds)
        new = (agr >= p.grow_agreement) & ~member[idx]
        has = new.any(-1)
        active[idx[~has]] = False
        idx, new, agr = idx[has], new[has], agr[has]
        if idx.size == 0:
            break
        groups = joined_arcs(*np.nonzero(member[idx] | new), idx.size, S)
        pooled = np.sqrt(((member[idx] | new) @ arc_ss) / ((member[idx] | new) @ arc_n))
        okn, un, cn = check_groups(groups, pooled, ep, p, p.min_axis, p.max_axis)
        member[idx[okn]] |= new[okn]
        u[idx[okn]] = un[okn]
        ucov[idx[okn]] = cn[okn]
        # where adding everything failed: try each new arc alone (the best agreeing, longest
        # first; all rows at once: one stable sort by row, agreement, length)
        bad = np.flatnonzero(~okn)
        rb, ra = np.nonzero(new[bad])
        srt = np.lexsort((-alen[ra], -agr[bad[rb], ra], rb))
        rb, ra = rb[srt], ra[srt]
        first = np.searchsorted(rb, np.arange(bad.size))
        take = (np.arange(rb.size) - first[rb]) < p.grow_trials
        rb, ra = rb[take], ra[take]
        # trial t: the arcs of row bad[rb[t]], then the arc ra[t]
        nbase = member[idx[bad]].sum(-1)
        _, abase = np.nonzero(member[idx[bad]])
        bstart = np.cumsum(nbase) - nbase
        trials = []
        if rb.size:
            cnt = nbase[rb] + 1
            tid = np.repeat(np.arange(rb.size), cnt)
            pos = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            last = pos == cnt[tid] - 1
            at = np.minimum(bstart[rb][tid] + pos, abase.size - 1)
            seq = np.where(last, ra[tid], abase[at] if abase.size else ra[tid])
            trials = joined_arcs(tid, seq, rb.size, S)
        owner = list(zip(bad[rb].tolist(), ra.tolist()))
        if trials:  # the pooled RMS of each trial: the row's sums and the new arc's
            bss, bn = row_sums(arc_ss[abase], nbase), row_sums(arc_n[abase], nbase)
            tpool = np.sqrt((bss[rb] + arc_ss[ra]) / (bn[rb] + arc_n[ra]))
            okt, ut, ct = check_groups(trials, tpool, ep, p, p.min_axis, p.max_axis)
            best: dict[int, tuple[float, int, int]] = {}
            for k, (b, a) in enumerate(owner):
                if okt[k] and (b not in best or alen[a] > best[b][0]):
                    best[b] = (alen[a], a, k)
            for b, (_, a, k) in best.items():
                member[idx[b], a] = True
                u[idx[b]] = ut[k]
                ucov[idx[b]] = ct[k]
            stuck = [b for b in bad if b not in best]
            active[idx[stuck]] = False
        else:
            active[idx[bad]] = False
    return member, u


def row_sums(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Sums of consecutive runs of ``values``, ``counts`` (R,) of them, each equal to
    ``values[run].sum()`` bitwise: one ``bincount`` (a sum in order) for the runs of fewer
    than 8 values, where NumPy's pairwise sum is in order too, ``np.sum`` for the others."""
    row = np.repeat(np.arange(counts.size), counts)
    out = np.bincount(row, weights=values, minlength=counts.size).astype(values.dtype)
    ends = np.cumsum(counts)
    for r in np.flatnonzero(counts >= 8):
        out[r] = values[ends[r] - counts[r]:ends[r]].sum()
    return out


def joined_arcs(row: np.ndarray, arc: np.ndarray, n_rows: int, S: Scale) -> list[np.ndarray]:
    """Index groups of ``n_rows`` hypotheses given as (row, arc) pairs sorted by row: each
    group the edge-point indices of its arcs, one arc after the other in the order given
    (what ``np.concatenate([index[a] for a in arcs])`` gives, in a few array operations;
    every row must have an arc)."""
    flat, off = S.arc_points
    lens = off[arc + 1] - off[arc]
    start = np.repeat(off[arc] - (np.cumsum(lens) - lens), lens)
    pts = flat[start + np.arange(start.size)]
    sizes = np.bincount(row, weights=lens, minlength=n_rows).astype(np.int64)
    ends = np.cumsum(sizes).tolist()  # (slices: np.split costs ~10 us a piece)
    return [pts[a:b] for a, b in zip([0] + ends[:-1], ends)]


def pair_candidates(free: np.ndarray, S: Scale) -> np.ndarray:
    """The arcs of ``free`` that take part in the pairs of pass 2: arcs of at least
    ``min_seed_points`` turning by ``pair_turning``, then the longest of the shorter ones
    down to ``pair_points`` points, up to ``max_pair_arcs`` in all."""
    A, p = S.arcs, S.p
    arcs, arc_n = A.arcs, A.n
    pair_shaped = (arcs.turning >= np.deg2rad(p.pair_turning)) & (A.rms <= p.max_residual) & free
    cand = np.flatnonzero(pair_shaped & (arc_n >= p.min_seed_points))
    short = np.flatnonzero(pair_shaped & (arc_n < p.min_seed_points) & (arc_n >= p.pair_points))
    if p.pair_points > 0 and short.size and cand.size < p.max_pair_arcs:
        short = short[np.argsort(-arcs.length[short], kind="stable")[: p.max_pair_arcs - cand.size]]
        cand = np.sort(np.concatenate([cand, short]))
    return cand


def _strided(g: np.ndarray, m: int) -> np.ndarray:
    return g[np.linspace(0, g.size - 1, m).round().astype(int)] if g.size > m else g


def seed_pairs(seeds: np.ndarray, S: Scale, must: np.ndarray | None = None,
               max_pairs: int | None = None):
    """Pairs of the arcs ``seeds`` that lie on one ellipse.

    Growing from one arc is greedy: the conic of a single arc is reliable only near it, so
    the arcs next to it are absorbed first, and where those are rough (a jagged edge) the
    fit can drift away from the arcs on the far side of the ellipse (the coffee surface:
    from either side arc the growth reaches the crema arcs at the top and ends as a
    990 x 260 conic).  A pair of arcs far apart pins the ellipse down from the start.  A
    pair qualifies when

    1. the two arcs are compatible with one convex curve of one polarity: the samples of
       each arc lie on the inner side of the other's tangent lines (within ``tol`` plus
       10% of the distance, for the uncertainty of the tangent directions), and both
       have the brighter side outside (or both inside);
    2. their union fit (HyperLS, one batched call, at most ``pair_fit_points`` points per
       arc) is an ellipse within the axis bounds that passes the merge test of
       :func:`check_groups` (RMS within :func:`merge_limit` of the pooled RMS of the two
       arcs fitted alone, ``group_within`` of the points within ``tol``);
    3. the arcs lie apart on it (``pair_gap``) and determine it (``pair_std``).

    Parameters
    ----------
    seeds : (S,) int
        Candidate arcs.
    S : Scale
    must : (S,) bool, optional
        Only pairs with at least one arc where ``must`` is True (pass 2b).
    max_pairs : int, optional
        At most this many pairs (default ``max_pairs`` of the settings).

    Returns
    -------
    pairs : (P, 2) int
        Arc indices, best determined first.
    u : (P, 6)
        The union conics.
    """
    A, p = S.arcs, S.p
    sx, sn, tol = A.sx, A.sn, p.tol
    empty = np.zeros((0, 2), dtype=int), np.zeros((0, 6))
    ns = seeds.size
    if ns < 2 or p.max_pairs <= 0:
        return empty
    if ns * (ns - 1) // 2 > p.max_pair_tests:  # the per-image budget: the longest arcs
        m = int((1 + np.sqrt(1 + 8 * p.max_pair_tests)) // 2)
        while m * (m - 1) // 2 > p.max_pair_tests:
            m -= 1
        top = np.sort(np.argsort(-A.arcs.length[seeds], kind="stable")[:m])
        budget_warning(f"{ns} arcs take part in the pairs ({ns * (ns - 1) // 2} pair tests); the "
                       f"{m} longest were kept (max_pair_tests = {p.max_pair_tests})")
        seeds = seeds[top]
        if must is not None:
            must = must[top]
        ns = m
    x, nrm = sx[seeds], sn[seeds]  # (S, K, 2)
    cen = x.mean(1)
    sgn = np.sign(np.sum((cen[:, None, :] - x) * nrm, (-1, -2)))  # one side per arc
    nin = (nrm * sgn[:, None, None])[:, 1:-1]  # inner normals at the interior samples
    # pairs of one polarity
    ii, jj = np.nonzero(np.triu(sgn[:, None] == sgn[None, :], 1))
    if must is not None:
        keep = must[ii] | must[jj]
        ii, jj = ii[keep], jj[keep]
    ok = convex_pairs(x, nin, ii, jj, tol, p.chunk)
    ii, jj = ii[ok], jj[ok]
    if ii.size == 0:
        return empty
    if ii.size > p.max_pair_fits:  # the per-image budget: the pairs of the longest arcs
        both = A.n[seeds[ii]] + A.n[seeds[jj]]
        top = np.sort(np.argsort(-both, kind="stable")[: p.max_pair_fits])
        budget_warning(f"{ii.size} arc pairs passed the convexity test; the union fits of the "
                       f"{p.max_pair_fits} with the most points were kept (max_pair_fits)")
        ii, jj = ii[top], jj[top]
    a, b = seeds[ii], seeds[jj]
    up, okp, rel = np.zeros((a.size, 6)), np.zeros(a.size, dtype=bool), np.full(a.size, np.inf)
    for lo in range(0, a.size, p.chunk):  # (in chunks: memory bounded by chunk x points)
        sl = slice(lo, lo + p.chunk)
        up[sl], okp[sl], rel[sl] = _pair_fits(a[sl], b[sl], S)
    okp &= rel <= p.pair_std
    sel = np.flatnonzero(okp)
    if sel.size == 0:
        return empty
    sel = sel[np.argsort(rel[sel], kind="stable")]
    sel = sel[: p.max_pairs if max_pairs is None else max_pairs]
    return np.stack([a[sel], b[sel]], 1), up[sel]


def convex_pairs(x: np.ndarray, nin: np.ndarray, ii: np.ndarray, jj: np.ndarray, tol: float,
                 chunk: int = 4096) -> np.ndarray:
    """Step 1 of :func:`seed_pairs`: (P,) bool, which arc pairs ``(ii, jj)`` have the
    samples of each arc on the inner side of every tangent line of the other (within
    ``tol`` plus 10% of the distance).  ``x`` (S, K, 2): the arcs' samples; ``nin`` (S,
    K - 2, 2): the inner normals at the interior samples ``x[:, 1:-1]``.  The native kernel
    (:func:`geomfit.image._kernels.convex_pairs`) when there is one, else
    :func:`convex_pairs_numpy` (the same booleans)."""
    fast = _kernels.convex_pairs(x, nin, ii, jj, tol)
    return fast if fast is not None else convex_pairs_numpy(x, nin, ii, jj, tol, chunk)


def convex_pairs_numpy(x: np.ndarray, nin: np.ndarray, ii: np.ndarray, jj: np.ndarray, tol: float,
                       chunk: int = 4096) -> np.ndarray:
    """:func:`convex_pairs` in NumPy (the reference of the native kernel), in chunks of
    ``chunk`` pairs (memory: pairs x tangents x samples)."""
    xt = x[:, 1:-1]

    def inside(i, j, tk=slice(None), sm=slice(None)):
        # every sample ``sm`` of arc j inside every tangent ``tk`` of arc i (pairs i, j)
        diff = x[j][:, None, sm, :] - xt[i][:, tk, None, :]  # (P, k, m, 2)
        d = np.einsum("pkmc,pkc->pkm", diff, nin[i][:, tk])
        dist = np.sqrt(np.einsum("pkmc,pkmc->pkm", diff, diff))
        return (d >= -(tol + 0.1 * dist)).all(-1).all(-1)

    ok = np.zeros(ii.size, dtype=bool)
    few_t, few_s = slice(None, None, 4), slice(None, None, 5)  # a necessary condition first
    for lo in range(0, ii.size, chunk):
        i, j = ii[lo : lo + chunk], jj[lo : lo + chunk]
        pre = np.flatnonzero(inside(i, j, few_t, few_s) & inside(j, i, few_t, few_s))
        ok[lo + pre] = inside(i[pre], j[pre]) & inside(j[pre], i[pre])
    return ok


def _pair_fits(a: np.ndarray, b: np.ndarray, S: Scale):
    """Steps 2-3 of :func:`seed_pairs` for the arc pairs ``(a, b)``: the union conics (0
    where not finite), whether each passes the merge and gap tests, and its ellipse's
    determination (the largest of the centre's and semi-axes' standard errors over the
    semi-minor axis; inf where it did not pass)."""
    A, p, ep = S.arcs, S.p, S.ep
    sx, tol = A.sx, p.tol
    index, m = A.arcs.index, p.pair_fit_points
    # the pairs' groups (each arc strided to m points, the two arcs one after the other) as
    # one flat index array: no list of per-pair arrays
    uq = np.unique(np.concatenate([a, b]))
    parts = [_strided(index[q], m) for q in uq.tolist()]
    slen = np.array([g.size for g in parts], dtype=np.int64)
    soff = np.cumsum(slen) - slen
    ia, ib = np.searchsorted(uq, a), np.searchsorted(uq, b)
    p_start = np.stack([soff[ia], soff[ib]], 1).reshape(-1)
    p_len = np.stack([slen[ia], slen[ib]], 1).reshape(-1)
    at = np.repeat(p_start - (np.cumsum(p_len) - p_len), p_len) + np.arange(int(p_len.sum()))
    flat = np.concatenate(parts)[at] if parts else np.zeros(0, dtype=np.int64)
    sizes = slen[ia] + slen[ib]
    pooled = np.sqrt((A.ss[a] + A.ss[b]) / (A.n[a] + A.n[b]))
    groups = None
    if ep.grad_noise > 0:  # (the groups themselves: loc_noise)
        ends = np.cumsum(sizes).tolist()
        groups = [flat[e - n:e] for e, n in zip(ends, sizes.tolist())]
    loc = loc_noise(groups, ep, p) if groups is not None else np.zeros(a.size)
    # the fit and the merge test in one native call (the conics, the tests' booleans and
    # the fits' statuses; no padded residuals or result object), else the NumPy code
    fast = _kernels.merge_test_flat(flat, sizes, ep.xy, None, pooled, loc,
                                    (tol, p.group_within, p.min_axis, p.max_axis, p.merge_ratio, p.merge_floor,
                                     p.loc_pool, p.loc_residual, p.max_residual), F0, want_cov=True)
    fit = None
    if fast is not None:
        okm, u, _, status, sigma, ncov = fast
        up = np.where(np.isfinite(u), u, 0.0)
        oke, ce, se, ae = valid_ellipse(up, p.min_axis, p.max_axis)
        okp = oke & okm & ((status == int(Status.OK)) | (status == int(Status.MAX_ITER)))
    else:
        fit, wts = _pair_fit_numpy(flat, sizes, groups, ep)
        up = np.where(np.isfinite(fit.u), fit.u, 0.0)
        r = fit_rms(fit, wts)
        with np.errstate(invalid="ignore"):  # (a non-finite residual is not within tol)
            within = np.sum((np.abs(fit.residuals) <= tol) * wts, -1) / np.maximum(wts.sum(-1), 1)
        limit = merge_limit(pooled, loc, p)
        oke, ce, se, ae = valid_ellipse(up, p.min_axis, p.max_axis)
        okp = oke & fit.ok & (r <= limit) & (within >= p.group_within)
    # the two arcs must lie apart on the ellipse (neighbouring arcs are grown anyway)
    ct, st = np.cos(ae)[:, None], np.sin(ae)[:, None]
    mean_dir = []
    for arr in (sx[a], sx[b]):
        dx, dy = arr[..., 0] - ce[:, :1], arr[..., 1] - ce[:, 1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.arctan2((-st * dx + ct * dy) / se[:, 1:], (ct * dx + st * dy) / se[:, :1])
        mean_dir.append(np.exp(1j * t).mean(-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        gap = np.abs(np.angle(mean_dir[0] / mean_dir[1]))
    okp &= gap >= np.deg2rad(p.pair_gap)
    # ... and determine it: standard errors of the centre and semi-axes <= pair_std b
    # (the error bars only of the pairs still in)
    rel = np.full(okp.shape, np.inf)
    cand = np.flatnonzero(okp)
    if cand.size:
        if fit is None:  # (the kernel's covariances of the groups that passed, in order)
            from ...uncertainty import ellipse_cov

            with np.errstate(over="ignore", under="ignore", invalid="ignore"):
                cov = sigma[cand, None, None] ** 2 * ncov[(np.cumsum(okm) - 1)[cand]]
            es = np.sqrt(np.clip(np.diagonal(ellipse_cov(u[cand], cov, F0), axis1=-2, axis2=-1), 0, None))
        else:
            es = fit[cand].ellipse_std
        with np.errstate(invalid="ignore", divide="ignore"):
            rel[cand] = np.maximum(np.hypot(es[:, 0], es[:, 1]), es[:, 2:4].max(-1)) / se[cand, 1]
    return up, okp, rel


def _pair_fit_numpy(flat: np.ndarray, sizes: np.ndarray, groups, ep):
    """The pairs' padded batch (natively where the kernel is on) and its HyperLS fit:
    ``fit, weights`` (the NumPy path of :func:`_pair_fits`)."""
    fast = _kernels.padded_flat(flat, sizes, ep.xy, None)
    if fast is None and groups is None:
        ends = np.cumsum(sizes).tolist()
        groups = [flat[e - n:e] for e, n in zip(ends, sizes.tolist())]
    pts, wts = fast if fast is not None else padded(groups, ep.xy)
    return fit_batch(pts, wts, "hyper_ls"), wts


def adjacent_pairs(S: Scale, joined: list[np.ndarray] | None) -> np.ndarray:
    """Pairs of arcs that follow each other on one smooth curve across a junction gap.

    :func:`~geomfit.image.detect.chains.edge_chains` cuts out every pixel with three or
    more links; on a smooth edge, pixels doubled by noise or by the staircase of a digital
    line do that too (on the synthetic scenes every ~5 px along some straight-ish edges),
    so a large, flat ellipse side ends as several arcs that each turn too little to start
    a hypothesis.  The arcs met consecutively along a ``joined`` chain
    (:func:`~geomfit.image.detect.chains.join_chains`) are returned as pairs.  The arcs
    themselves are not changed (joined chains also run along edges that continue each
    other smoothly without being one curve; on the coffee photograph using them as arcs
    broke the rim).  Returns (P, 2) int arc index pairs (each once, sorted).
    """
    A = S.arcs
    if not A.arcs.index or joined is None:
        return np.zeros((0, 2), dtype=int)
    arc_of = A.arc_of
    out = set()
    for ch in joined:
        a = arc_of[ch]
        a = a[a >= 0]
        if a.size < 2:
            continue
        seq = a[np.concatenate([[True], a[1:] != a[:-1]])]
        for p, q in zip(seq[:-1], seq[1:]):
            if p != q:
                out.add((int(min(p, q)), int(max(p, q))))
    return np.array(sorted(out), dtype=int).reshape(-1, 2)
