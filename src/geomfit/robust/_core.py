"""The generic, batched sample-consensus loop (:func:`ransac`).

One loop for every model written in Python: it calls only the hooks that
:class:`~geomfit.robust.RobustModel` declares, with the settings of one
:class:`~geomfit.robust.RobustOptions`; every refit goes through the method registry (the
registered methods for the local optimization, :func:`geomfit.fit` for the final fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .. import _native
from ..errors import ShapeError, Status
from . import _notes
from .estimators import MinimalSolverEstimator, estimator_for
from .options import SCORINGS, RobustOptions, resolve_cached
from .result import STOP_REASONS, RobustFit

__all__ = ["RobustFit", "ransac", "SCORINGS", "STOP_REASONS"]


# --- helpers ---------------------------------------------------------------------------------


def _loss(r: np.ndarray, t: float, scoring: str) -> np.ndarray:
    """Loss (lower is better) of candidates with distances ``r`` (C, N)."""
    t2 = t * t
    r2 = np.minimum(r * r, t2)  # inf -> t^2
    msac = np.sum(r2, axis=-1)
    if scoring == "msac":
        return msac
    if scoring == "ransac":
        cnt = np.sum(r <= t, axis=-1)
        # ties broken by the MSAC loss (a fraction in [0, 1))
        return -cnt + msac / (r.shape[-1] * t2 * (1.0 + 1e-9) + 1e-300)
    with np.errstate(invalid="ignore"):
        return np.median(r * r, axis=-1)


def _score_out(r: np.ndarray, t: float, scoring: str) -> float:
    if scoring == "ransac":
        return float(np.sum(r <= t))
    return float(_loss(r[None], t, scoring)[0])


def _trials_needed(n_in: int, n: int, s: int, confidence: float, eta: float = 1.0) -> float:
    """``log(1 - p) / log(1 - eta w^s)`` with ``w = n_in / n`` (Fischler & Bolles 1981),
    ``eta`` the estimator's ``sample_efficiency`` (the fraction of all-inlier samples
    whose model leads, after LO, to the right consensus)."""
    if n <= 0:
        return math.inf
    w = n_in / n
    if w >= 1.0:
        return 0.0
    ps = eta * w**s
    if ps <= 0.0:
        return math.inf
    denom = math.log1p(-ps)
    if denom == 0.0:
        return math.inf
    return math.ceil(math.log1p(-confidence) / denom)


def _draw(rng: np.random.Generator, n: int, s: int, b: int) -> np.ndarray:
    """``b`` samples of ``s`` distinct indices in ``range(n)`` (b, s)."""
    if n < 4 * s:
        return np.argsort(rng.random((b, n)), axis=1)[:, :s]
    idx = rng.integers(0, n, size=(b, s))
    for _ in range(64):
        srt = np.sort(idx, axis=1)
        dup = np.any(srt[:, 1:] == srt[:, :-1], axis=1)
        if not np.any(dup):
            break
        idx[dup] = rng.integers(0, n, size=(int(dup.sum()), s))
    return idx


def _log10_nfa(r: np.ndarray, t: float, s: int, n_tests: int, band: float) -> float:
    """Chance-consensus test of one model (a-contrario, Moisan & Stival 2004 in spirit).

    Under the null hypothesis (no structure: clutter of locally uniform density around
    the curve) the points within ``t`` of the model are a Binomial(n_band, 1/band)
    draw from the ``n_band`` points within ``band * t``.  NFA = number of candidates
    tested times the tail probability of the observed count, with ``2 s`` points
    discounted from both counts: ``s`` for the sample points (on the model by
    construction) and ``s`` more for the freedom local optimization used to pull points
    into the band (without it, LO fitted to 27 of 300 random correspondences looked
    significant).
    """
    from scipy.stats import binom

    k = int(np.sum(r <= t)) - 2 * s
    nb = int(np.sum(r <= band * t)) - 2 * s
    if k <= 0 or nb <= 0:
        return math.log10(max(n_tests, 1))
    with np.errstate(all="ignore"):
        lsf = float(binom.logsf(k - 1, nb, 1.0 / band))
    return math.log10(max(n_tests, 1)) + lsf / math.log(10.0)


@dataclass
class _Consensus:
    u: np.ndarray | None
    mask: np.ndarray
    n_trials: int
    n_candidates: int
    reason: str
    log10_nfa: float
    weights: np.ndarray | None = None
    #: start of the final refit when not ``u`` (the core fit of _bounded_influence)
    start: np.ndarray | None = None
    #: why it failed, in words (RobustFit.message)
    note: str | None = None


def _lo_refit(est, prep, mask, method, u0, o: RobustOptions, n: int):
    """One local-optimization refit of the points ``mask`` by ``method`` (the estimator's
    ``refit_u``: the registered method): on problems of fewer than ``o.small_lo_max``
    points ``o.lo_method`` is replaced by ``o.small_lo_method``."""
    if method == o.lo_method and o.small_lo_method is not None and n < int(o.small_lo_max):
        return est.refit_u(prep, mask.astype(float), o.small_lo_method, u0, tol=1e-8,
                           max_iter=int(o.small_lo_max_iter))
    return est.refit_u(prep, mask.astype(float), method, u0, tol=1e-8, max_iter=int(o.lo_max_iter))


def _local_opt(est, prep, u, loss, r, t, ts, o: RobustOptions, n: int, known=None):
    """Local optimization (LO-RANSAC; Chum, Matas & Kittler 2003, Locally optimized RANSAC;
    Lebeda, Matas & Chum 2012, Fixing the locally optimized RANSAC).

    (a) "Iterative" LO: refit with ``o.lo_method`` on the points with ``d <= k t`` for
    thresholds ``k`` shrinking from ``o.lo_multiplier`` to 1 in ``o.lo_steps`` steps, each
    on the previous refit's distances; this lets a model fitted to part of a structure (a
    minimal sample bunched on a short arc) extend to all of it.  (b) Then refit on the
    inliers ``d <= t`` of the best model so far while that lowers the loss (at most
    ``o.lo_iterations`` refits), stopping early when the inlier set is the one of the
    previous refit (the next refit would only polish the same fit) or ``known``, the
    inliers of the best model of the whole search (the refits would lead back to that
    model; at N = 1000, 30% clutter, these two rules save about a fifth of the refits
    with identical results).  Every refit is scored at ``ts`` (the scoring threshold),
    its inliers taken at ``t``; the best model is kept.
    """
    method, scoring = o.lo_method, o.scoring
    mult, steps = float(o.lo_multiplier), int(o.lo_steps)
    ks = np.linspace(mult, 1.0, steps) if steps > 1 and mult > 1 else np.array([])
    ui, ri = u, r
    for k in ks:
        un = _lo_refit(est, prep, ri <= k * t, method, ui, o, n)
        if un is None:
            break
        ui = un
        ri = est.residuals(ui[None], prep)[0]
        li = float(_loss(ri[None], ts, scoring)[0])
        if li < loss:
            u, loss, r = ui, li, ri
    prev = None
    for _ in range(int(o.lo_iterations)):
        m = r <= t
        if prev is not None and np.array_equal(m, prev):
            break
        if known is not None and np.array_equal(m, known):
            break
        prev = m
        un = _lo_refit(est, prep, m, method, u, o, n)
        if un is None:
            break
        rn = est.residuals(un[None], prep)[0]
        ln = float(_loss(rn[None], ts, scoring)[0])
        if not ln < loss:
            break
        u, loss, r = un, ln, rn
    return u, loss, r


def _consensus(est, x: np.ndarray, o: RobustOptions, rng) -> _Consensus:
    """The consensus search of one problem on its finite points ``x`` (N, d), in the
    estimator's normalized coordinates (``est.normalize``: thresholds divided by the
    scale, models mapped back to the caller's coordinates at the end)."""
    n = x.shape[0]
    s = est.sample_size
    if n < s:
        return _Consensus(None, np.zeros(n, bool), 0, 0, "too_few_points", math.nan,
                          note=_notes.too_few(n, s))
    why = est.check_data(x)
    if why:
        return _Consensus(None, np.zeros(n, bool), 0, 0, "degenerate_data", math.nan, note=why)
    xn, kmat, scale = est.normalize(x)
    t = float(o.threshold) / scale
    ts_user = float(o.score_threshold) if o.score_threshold is not None else float(o.threshold) * float(o.score_scale)
    ts = ts_user / scale
    scoring = o.scoring
    prep = est.prepare(xn)
    pre = None
    if n >= int(o.preempt_min_points):
        k = min(int(o.preempt_points), n)
        pre = est.prepare(xn[np.sort(np.random.default_rng(n).choice(n, k, replace=False))])
    eta = float(o.sample_efficiency)
    eta_closed = eta if o.closed_efficiency is None else float(o.closed_efficiency)
    best_u = None
    best_loss = math.inf
    best_r = None
    trials = 0
    n_cand = 0
    needed = math.inf
    min_trials, max_trials = int(o.min_trials), int(o.max_trials)
    b = int(o.first_batch) if o.batch_size is None else int(o.batch_size)
    lo = bool(o.local_optimization)
    while True:
        limit = min(max(needed, min_trials), max_trials)
        if trials >= limit:
            break
        if o.batch_size is None and trials:
            b = int(min(max(limit - trials, 16), 2 * b, int(o.max_batch)))
        bb = int(min(b, max_trials - trials))
        idx = _draw(rng, n, s, bb)
        trials += bb
        samples = xn[idx]
        keep = ~est.degenerate(samples)
        if not np.any(keep):
            continue
        u, valid = est.solve(samples[keep])
        cand = u[valid]
        if cand.shape[0] == 0:
            continue
        n_cand += cand.shape[0]
        if pre is not None and cand.shape[0] > int(o.preempt_keep):
            # preemptive scoring: all candidates on the point subset, the best few on all
            ls = _loss(est.residuals(cand, pre), ts, scoring)
            cand = cand[np.argsort(ls, kind="stable")[: int(o.preempt_keep)]]
        r = est.residuals(cand, prep)
        loss = _loss(r, ts, scoring)
        j = int(np.argmin(loss))
        better = loss[j] < best_loss
        # LO also for the batch's best when it is not the best so far but has at least
        # lo_support times the best's inliers: an all-inlier sample whose minimal model
        # is poor (points bunched on a short arc) still leads LO to the right structure
        cand_lo = lo and best_r is not None and not better and (
            np.sum(r[j] <= t) >= float(o.lo_support) * np.sum(best_r <= t)
        )
        if better or cand_lo:
            uj, lj, rj = cand[j], float(loss[j]), r[j]
            if lo:
                uj, lj, rj = _local_opt(est, prep, uj, lj, rj, t, ts, o, n,
                                        known=None if best_r is None else best_r <= t)
            if lj < best_loss:
                best_u, best_loss, best_r = uj, lj, rj
                e = eta if not eta_closed > eta else est.efficiency(best_u, xn[best_r <= t], eta, eta_closed)
                needed = _trials_needed(int(np.sum(best_r <= t)), n, s, float(o.confidence), e)
    if best_u is None:
        return _Consensus(None, np.zeros(n, bool), trials, n_cand, "no_valid_model", math.nan,
                          note=_notes.no_valid_model(trials))
    mask = best_r <= t
    lnfa = _log10_nfa(best_r, t, s, n_cand, float(o.significance_band))
    to_user = _user_map(est, kmat)
    if bool(o.significance) and not lnfa < 0:
        return _Consensus(to_user(best_u), np.zeros(n, bool), trials, n_cand, "no_consensus", lnfa,
                          note=_notes.no_consensus(int(mask.sum()), float(o.threshold), lnfa))
    reason = "converged" if max(needed, min_trials) <= trials else "max_trials"
    weights = start = None
    if math.isfinite(float(o.influence)):
        mask, weights, start = _bounded_influence(est, xn, prep, mask, t, o, best_u)
    return _Consensus(to_user(best_u), mask, trials, n_cand, reason, lnfa, weights,
                      None if start is None else to_user(start))


def _user_map(est, kmat: np.ndarray):
    """``u_n -> u``: a model found on the normalized points in the caller's coordinates
    (``u ∝ K u_n``, unit, the model's canonical sign; NaN where it cannot be represented)."""
    from .._linalg import normalize

    def f(un):
        with np.errstate(all="ignore"):
            u = est.model.canonical_sign(normalize(kmat @ np.asarray(un, dtype=float)))
        return u if np.isfinite(u).all() else np.full(u.shape, np.nan)

    return f



def _influence_weights(mask: np.ndarray, h: np.ndarray, c: float, dof: int) -> np.ndarray:
    """Schweppe weights of the bounded-influence step: min(1, c dof / (n h_a)) on the set
    ``mask`` of n points (h its leverages), 1 where that is not positive and finite, 0 off
    the set."""
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.minimum(1.0, c * dof / (mask.sum() * h))
    w = np.where(mask & np.isfinite(w), w, 0.0)
    return np.where(mask & ~(w > 0), 1.0, w)

def _bounded_influence(est, x, prep, mask, t, o: RobustOptions, u0):
    """Final inliers, weights and start of the final refit with the influence of every
    point bounded (step 6 of :func:`ransac`; normalized coordinates).

    1. Leverages ``h_a`` of the points of the consensus set ``S`` under the consensus
       model ``u0`` (:func:`~geomfit.robust.estimators.leverages`; ``sum h = dof``).
    2. The *core*: the points of ``S`` with ``h_a <= c dof / |S|`` (``c = o.influence``).
       Fit it with ``o.core_method`` (``direct`` for F, constrained; an FNS + rank-2 fit
       here classified worse, 1.23 vs 1.10 x KCR at 50%) to ``o.core_tol``; the inliers
       are the core plus every point within ``t`` of the core's fit.  A high-leverage
       point (far from the others, where the model is extrapolated) is thus judged by
       a model it did not pull; once inside ``S`` such a clutter point makes the fit
       pass through it (h = 0.5: half the way) and stays in its band, and two of them
       keep each other in (masking), which the one-point deletion residual misses.
       One pass, not iterated: fit -> reclassify -> refit drifts back to the
       self-consistent set (two-planes scene, N = 300, 50% clutter, classifying with
       the fit to the true inliers: RMS 1.11 x KCR in one pass, 1.17 iterated).
    3. Weights ``min(1, c dof / (|S'| h_a))`` from the leverages on the new set ``S'``
       under the core's fit: a Schweppe-type bounded-influence fit (Hampel et al. 1986,
       Robust statistics: the approach based on influence functions, sec. 6.3); no point
       carries more than ``c`` times the average leverage.  On clean data it costs little
       (same scene, fit to the true inliers: 1.02 -> 1.03 x KCR at 30% clutter), and it
       limits the damage of the clutter points that remain indistinguishable (in the band
       of every fit the inliers allow).
    4. The weighted points are fitted once more by ``o.core_method`` to ``o.core_tol``:
       the start of the final refit, which then converges at once.
    5. ``o.influence_rounds`` times: the set re-judged under that weighted fit (the points
       within ``t`` whose deletion residual ``|d_a| / (1 - h_a)``, leverages under the
       weighted fit, is within ``t`` too), the weights of 3. recomputed on it, the weighted
       fit of 4. repeated.  Why: 1.-3. judge the set under the core's fit; judged again
       under the weighted fit, the high-leverage clutter in the epipolar band that the core
       let in drops out (two-planes scene, N = 1000, 50% clutter: docs/robust.md).

    Returns ``(mask, weights, start)``: (N,) with ``weights > 0`` exactly on ``mask``,
    and the start (n,) of the final refit (None: the consensus model).
    """
    from .estimators import leverages

    model = est.model
    c = float(o.influence)
    dof = int(model.dof)
    if int(mask.sum()) < int(o.influence_min_dof) * dof:
        return mask, mask.astype(float), None
    method, tol = o.core_method, float(o.core_tol)
    h = leverages(model, x, u0, mask)
    core = mask & (h <= c * dof / mask.sum())
    u_c = None
    if int(core.sum()) > 2 * est.sample_size and not np.array_equal(core, mask):
        u_c = est.refit_u(prep, core.astype(float), method, u0, tol=tol, max_iter=50)
        if u_c is not None:
            rc = est.residuals(u_c[None], prep)[0]
            new = core | (rc <= t)
            if not np.array_equal(new, mask):
                mask = new
                h = leverages(model, x, u_c, mask)
    w = _influence_weights(mask, h, c, dof)
    u_f = est.refit_u(prep, w, method, u0 if u_c is None else u_c, tol=tol, max_iter=50)
    if u_f is not None:
        u_c = u_f
    for _ in range(int(o.influence_rounds)):  # (5.)
        if u_f is None:
            break
        r = est.residuals(u_c[None], prep)[0]
        m2 = r <= t
        if int(m2.sum()) < int(o.influence_min_dof) * dof:
            break
        h = leverages(model, x, u_c, m2)
        with np.errstate(divide="ignore", invalid="ignore"):
            m2 = m2 & (r <= t * np.maximum(1.0 - h, 1e-12))
        if int(m2.sum()) < int(o.influence_min_dof) * dof:
            break
        mask = m2
        h = leverages(model, x, u_c, mask)
        w = _influence_weights(mask, h, c, dof)
        u_f = est.refit_u(prep, w, method, u_c, tol=tol, max_iter=50)
        if u_f is not None:
            u_c = u_f
    return mask, w, u_c


#: rounds of :func:`_sigma_trim` at most
TRIM_ROUNDS = 8


def _sigma_trim(est, xf, masks, wts, final, found, refit_fn, method, start_of, t: float, k: float, gate: float):
    """Step 7 of :func:`ransac`: where the threshold ``t`` is loose for the data's noise
    (``t >= gate * sigma_hat``, ``sigma_hat`` that of the final fit), the inliers whose
    studentized residual ``|d_a| / sqrt(1 - w_a h_a)`` (leverages under the current fit,
    ``w_a`` the weights of the bounded-influence step, else 1) exceeds ``k * sigma_hat``
    are dropped and the problem refitted with ``method`` (weights kept on the points
    that stay), until none is, at most :data:`TRIM_ROUNDS` times; never below
    ``2 * sample_size`` inliers.

    Why: a match within ``t`` of the fit may be a gross error the fit passed close to
    (a high-leverage point pulls the fit toward itself, so its own residual understates
    its error by ``1 - h_a``; Cook & Weisberg 1982, Residuals and influence in
    regression, for the studentized residual; Baarda's data snooping judges each
    observation by it at a fixed number of standard deviations).  At a threshold near
    3 sigma_hat the hard threshold already does this, and the gate leaves such fits
    alone (docs/robust.md, "The 3-sigma trim": at 1 px unchanged, at 2-4 px the
    validation error of the pairs where a few such matches steer F is halved).

    Returns ``(masks, wts, final)``: the masks and weights of the trimmed problems
    changed; ``final`` refitted as a batch when any problem was trimmed (the others from
    their own fit: the same inliers, the fit to the last digits).
    """
    min_points = 2 * int(est.sample_size)
    # (sigma_hat of the fit before the trim, kept: re-estimated on the trimmed set it
    # shrinks with each round, by 1.3% for Gaussian residuals cut at 3 sigma, and the
    # rounds would eat into the inliers)
    sig = np.asarray(final.sigma, dtype=float).reshape(-1)
    with np.errstate(invalid="ignore"):
        act = np.asarray(final.ok).reshape(-1) & found & (sig > 0) & (t >= gate * sig)
    for _ in range(TRIM_ROUNDS):
        act = act & np.asarray(final.ok).reshape(-1)
        if not act.any():
            break
        h = _leverages(est.model, xf, final)
        if wts is not None:
            h = h * wts
        with np.errstate(all="ignore"):
            g = np.abs(final.residuals) / np.sqrt(np.clip(1.0 - h, 1e-12, None))
            drop = masks & act[:, None] & (g > k * sig[:, None])  # (NaN: not dropped)
        drop &= ((masks & ~drop).sum(axis=-1) >= min_points)[:, None]
        if not drop.any():
            break
        masks = masks & ~drop
        if wts is not None:
            wts = np.where(masks, wts, 0.0)
        final = refit_fn(est, xf, masks, method, start_of(final), weights=wts)
    return masks, wts, final


# --- the public loop ---------------------------------------------------------------------------


def ransac(model, data, options: RobustOptions | None = None, *, backend: str = "auto",
           n_threads: int | None = None, **kwargs) -> RobustFit:
    """Robust fit of any model by batched sample consensus, finished by an optimal fit.

    0. **Normalization**: each problem's finite points are similarity-normalized once
       (``model.normalize``: centroid, RMS distance ``f0``); the loop runs there with the
       thresholds divided by the scale, so data at any finite scale or offset behave like
       data near the origin.  Results are given in the caller's coordinates.
    1. **Hypotheses in batches**: draw a batch of minimal samples (``model.sample_size``
       distinct points), drop degenerate ones (``model.degenerate``), solve all the
       others in one vectorized call (``model.solve``, several candidates each with a
       validity mask) and compute the residuals of all points to all candidates at once
       (``model.residuals``: Sampson distances).  On problems of at least
       ``preempt_min_points`` points the candidates are first scored on
       ``preempt_points`` fixed random points and only the ``preempt_keep`` best of each
       batch on all (preemptive scoring).
    2. **Scoring** of every candidate, ``d_a`` the distances, ``t_s`` the scoring
       threshold (``score_threshold``; by default ``threshold`` times ``score_scale``:
       1 for conics, 1.5 for the fundamental matrix): ``"msac"`` (default) minimizes
       ``sum_a min(d_a^2, t_s^2)``; ``"ransac"`` maximizes ``#{d_a <= t_s}`` (ties broken
       by MSAC); ``"lmeds"`` minimizes ``median_a d_a^2``.  Inliers are always
       ``d_a <= threshold``.
    3. **Local optimization**: whenever a batch improves the best model (or its best
       candidate has at least ``lo_support`` times the best model's inliers), refit on its
       inliers with ``lo_method`` (``model.refit_u``: the registered method) and re-score;
       keep the refit while it improves and its inlier set changes (at most
       ``lo_iterations`` refits; see :func:`_local_opt`).
    4. **Adaptive stopping**: after each improvement the number of trials needed is
       ``log(1 - confidence) / log(1 - eta w^s)``, ``w`` the best model's inlier ratio,
       ``eta = sample_efficiency`` (Fischler & Bolles 1981, Random sample consensus);
       the loop stops when that many (at least ``min_trials`` and ``min_work / N``, at
       most ``max_trials``) samples have been drawn.
    5. **Chance-consensus test** (``significance``): the best model is accepted only
       if the number of its points within ``t`` is improbable for unstructured clutter
       (among the points within ``significance_band * t``, a fraction
       ``1 / significance_band`` would fall within ``t``; binomial tail times the number
       of candidates tested < 1).  Pure clutter (100% outliers) thus gives
       ``stop_reason = "no_consensus"``, status DEGENERATE, NaN outputs: a documented
       failure, never a random model.
    6. **Final refit** (``refit``): the registered method ``final_method`` (default: the
       model's, ``ml`` for a conic, ``efns`` for a fundamental matrix) through
       :func:`geomfit.fit` (``model.refit``) on the inliers, in the caller's coordinates
       (so it is self-checked there: data too far from the origin for their spread give
       status NUMERICAL and a message, never OK with NaN), started from the consensus
       model; the inliers are recomputed with the refit (from deletion residuals when
       ``leverage``: a point of the fit is an inlier when ``|d_a| / (1 - h_a) <= t``,
       ``h_a`` its leverage) and, if they changed, the fit is repeated once on the new
       set (``final_rounds``; more rounds first settle the set with ``lo_method``).
       With an ``influence`` bound (finite; the fundamental matrix's default 3) and a
       consensus set of at least ``influence_min_dof`` times ``dof`` points, step 6 is
       instead :func:`_bounded_influence` followed by one weighted final fit
       (:attr:`RobustFit.weights`).  Why: on the two-planes scene (all inliers on two
       planes) a clutter correspondence that falls in the epipolar band far from both
       planes has leverage 0.4-0.7 and drags F; measured (N = 300, sigma 1, threshold 3,
       200 trials) RMS error 1.21 / 1.45 x KCR at 30 / 50% clutter without this step,
       1.08 / 1.07 with it (EFNS on the true inliers: 1.02 / 0.96).
    7. **Trim** (``trim_sigmas``, finite: the fundamental matrix's default 3; generic
       off): where the threshold is loose for the noise the final fit shows (``t >=
       trim_gate * sigma_hat``), the inliers whose studentized residual exceeds
       ``trim_sigmas * sigma_hat`` are dropped and the fit repeated
       (:func:`_sigma_trim`).  Why: kusvod2 at 2 px, median validation error 0.663 ->
       0.551 px (USAC_MAGSAC 0.566), at 1 px 0.552 -> 0.550; two-planes scene at 5 sigma
       and 50% clutter 1.29 -> 1.12 x KCR, at 3 sigma unchanged (docs/robust.md, "The
       3-sigma trim").

    Parameters
    ----------
    model : RobustModel or Model
        A :class:`~geomfit.robust.RobustModel` or a plain model with a known minimal
        solver (:class:`~geomfit.ConicModel`: 5 points; :class:`~geomfit.FundamentalModel`:
        7 points).
    data : array_like, (..., N, d)
        Points (pixels).  Leading axes are independent problems, processed one after the
        other by the consensus loop (a Python loop over problems), then refitted
        together in one batched call.  Non-finite points are never sampled and are
        outliers.
    options : RobustOptions, optional
        The settings (every field documented there, with its unit); unset fields take
        the model's defaults (``model.options``), then the generic ones.
    backend : {"auto", "native", "numpy"}
        Where steps 0-5 and the bounded-influence step run (the final refit and the trim
        are the same for both).  ``"auto"``: the compiled
        consensus loop (``_core.robust_consensus``: the same algorithm, every refit on the
        methods' native kernels, ~10-40x faster) for the built-in conic and
        fundamental-matrix estimators when every method the options name has a native
        kernel, else this Python loop; ``"native"``: the compiled loop or
        InvalidParameterError; ``"numpy"``: the Python loop.  The two loops draw different
        minimal samples from the same ``rng`` (the compiled one from a counter-based
        generator keyed by seed, problem and trial), so their results agree in
        distribution, not bit for bit.  The final refit is the same for both.
    n_threads : int, optional
        Threads of the compiled loop (over the problems of a batch) and of the final
        refit; None: all cores.  The results do not depend on it.
    **kwargs
        Any field of :class:`RobustOptions` (``threshold``, ``scoring``, ``confidence``,
        ``min_trials``, ``max_trials``, ``lo_method``, ``final_method``, ``influence``,
        ``rng``, ...), overriding ``options``.  ``threshold`` (pixels, Sampson distance)
        is required.  ``influence="auto"`` is the model's default and ``influence=None``
        turns the bound off.

    Returns
    -------
    RobustFit

    Raises
    ------
    InvalidParameterError
        For invalid parameters (threshold <= 0, unknown scoring, option or method, ...);
        data problems never raise (see :data:`STOP_REASONS` and :attr:`RobustFit.message`).
    """
    est = estimator_for(model)
    o = resolve_cached(est, options, kwargs)
    t = float(o.threshold)
    gmodel = est.model
    d = gmodel.point_dim
    x = np.asarray(data, dtype=float)
    if x.ndim < 2 or x.shape[-1] != d:
        raise ShapeError(f"Expected data of shape (..., N, {d}), got {x.shape}")
    bshape = x.shape[:-2]
    npts = x.shape[-2]
    p = math.prod(bshape)
    xf = x.reshape(p, npts, d)
    work = int(o.min_work) // max(npts, 1)
    if work > int(o.min_trials):  # (small problems: at least min_work point evaluations)
        o = o.replace(min_trials=min(work, int(o.max_trials)))
    n = gmodel.n
    influence = math.isfinite(float(o.influence))
    backend = _native.check_backend(backend)
    nthr = _native.check_threads(n_threads)
    from . import _native_loop

    kind, why = _native_loop.native_plan(est, o, backend)
    use_native = _native_loop.check_backend(backend, kind, why)
    # the finite points of each problem (P, N), or True where all are (the common case:
    # one test, no mask)
    allfin = bool(np.isfinite(xf).all())
    fin_all = True if allfin else np.isfinite(xf).all(axis=-1)
    wts = None
    if use_native:
        masks, w_n, model_u, start_u, n_trials, n_cand, lnfa, reasons, notes = (
            _native_loop.native_consensus(kind, est, xf, None if allfin else fin_all, o, nthr))
        if influence:
            wts = w_n
        if not allfin:
            fin_count = fin_all.sum(axis=-1)
            for i in np.flatnonzero(_among(reasons, ("too_few_points",)) & (fin_count < npts)):
                notes[i] += f" ({npts - fin_count[i]} of the {npts} are NaN or infinite)"
    else:
        masks = np.zeros((p, npts), dtype=bool)
        wts = np.zeros((p, npts)) if influence else None
        model_u = np.full((p, n), np.nan)
        start_u = np.full((p, n), np.nan)
        n_trials = np.zeros(p, dtype=int)
        n_cand = np.zeros(p, dtype=int)
        lnfa = np.full(p, np.nan)
        reasons = np.empty(p, dtype=object)
        notes = np.full(p, None, dtype=object)
    gen = None if use_native else np.random.default_rng(o.rng)
    for i in range(0 if use_native else p):
        fin = np.isfinite(xf[i]).all(axis=-1)
        fidx = np.flatnonzero(fin)
        c = _consensus(est, xf[i][fidx], o, gen)
        masks[i, fidx] = c.mask
        if c.weights is not None:
            wts[i, fidx] = c.weights
        if c.u is not None:
            model_u[i] = c.u
        if c.start is not None:
            start_u[i] = c.start
        n_trials[i], n_cand[i], lnfa[i], reasons[i] = c.n_trials, c.n_candidates, c.log10_nfa, c.reason
        notes[i] = c.note
        if c.reason == "too_few_points" and fidx.size < npts:
            notes[i] += f" ({npts - fidx.size} of the {npts} are NaN or infinite)"

    found = _among(reasons, ("converged", "max_trials"))
    u0 = np.where(np.isfinite(model_u), model_u, 1.0 / math.sqrt(n))
    leverage, final_rounds, refit = bool(o.leverage), int(o.final_rounds), bool(o.refit)
    fin_m, lo_m = o.final_method, o.lo_method

    def update(f, masks):
        """Inliers recomputed from the fit ``f`` (deletion residuals with ``leverage``)."""
        fok = np.asarray(f.ok)
        dist = np.abs(f.residuals)
        if leverage:
            h = _leverages(est.model, xf, f)
            with np.errstate(invalid="ignore", divide="ignore"):
                dist = np.where(masks, dist / np.clip(1.0 - h, 1e-12, None), dist)
        with np.errstate(invalid="ignore"):
            new = (dist <= t) & fin_all & (found & fok)[:, None]
        changed = np.any(new != masks, axis=-1) & found & fok
        if not changed.any():
            return masks, changed
        return np.where(changed[:, None], new, masks), changed

    def start_of(f):
        """The start of a repeated fit: ``f``'s models, else the consensus start."""
        return np.where(np.isfinite(f.u), f.u, u0)

    # the final fits: on the packed inliers (_compact_refit), or for the fundamental matrix
    # after the native loop on all points with weight 0 outside (the kernel's residuals are
    # those of every point: the same fit, without the NumPy residual pass)
    refit_fn = _weighted_refit if use_native and kind == 0 else _compact_refit
    if influence:
        # inliers and weights settled by _bounded_influence: one final fit, no update
        method = fin_m if refit else lo_m
        wts = np.where(masks, np.where(wts > 0, wts, 1.0), 0.0)
        u0f = np.where(np.isfinite(start_u).all(axis=-1)[:, None], start_u, u0)
        final = refit_fn(est, xf, masks, method, u0f, weights=wts)
    # (a) settle the inlier set with the cheap LO method (rounds of refit + update)
    elif refit and final_rounds > 2:
        for _ in range(final_rounds - 2):
            f = refit_fn(est, xf, masks, lo_m, u0)
            masks, changed = update(f, masks)
            if not np.any(changed):
                break
    # (b) the final method; inliers recomputed and the fit repeated once if they changed
    if not influence:
        method = fin_m if refit else lo_m
        final = refit_fn(est, xf, masks, method, u0)
    if not influence and refit and final_rounds >= 2:
        masks, changed = update(final, masks)
        if np.any(changed):
            final = refit_fn(est, xf, masks, method, start_of(final))
    if math.isfinite(float(o.trim_sigmas)):  # (7.)
        masks, wts, final = _sigma_trim(est, xf, masks, wts, final, found, refit_fn, method, start_of, t,
                                        float(o.trim_sigmas), float(o.trim_gate))
    ok = np.asarray(final.ok)
    fst = np.asarray(final.status).reshape(p)
    refit_bad = found & ~ok
    if refit_bad.any():
        degenerate_fit = refit_bad & (fst == int(Status.DEGENERATE))
        reasons = np.where(degenerate_fit, "degenerate_data", np.where(refit_bad, "refit_failed", reasons))
        for i in np.flatnonzero(refit_bad):
            notes[i] = (f"the final {method} fit on the {int(masks[i].sum())} inliers failed: "
                        f"{Status(int(fst[i])).describe()} (see the final fit's message)")
    if not found.all():  # (the status of the problems the consensus failed)
        status = np.array(final.status).copy()
        status[_among(reasons, ("no_valid_model", "no_consensus", "degenerate_data"))] = int(Status.DEGENERATE)
        status[reasons == "too_few_points"] = int(Status.TOO_FEW_POINTS)
        final = _mark_failed(final, status)

    score = np.full(p, np.nan)
    ts = float(o.score_threshold) if o.score_threshold is not None else t * float(o.score_scale)
    for i in np.flatnonzero(ok & found):
        r = np.abs(final.residuals[i])
        r = np.where(np.isfinite(r), r, np.inf)
        score[i] = _score_out(r, ts, o.scoring)

    final = _reshape_fit(final, bshape)
    reason_out = reasons.reshape(bshape) if bshape else str(reasons[0])
    # what est.describe needs, run lazily (RobustFit.plane_inliers / message): the points,
    # copied only when they are the caller's array and the estimator describes anything
    # (the generic no-op keeps no copy: a large conic batch is not held twice)
    keep = xf
    if x is data and type(est).describe is not MinimalSolverEstimator.describe:
        keep = xf.copy()
    extra = {"notes": notes.reshape(bshape) if bshape else notes[0], "options": o,
             "describe": (est.describe, keep, t, ok & found)}
    if wts is not None:
        extra["weights"] = wts.reshape(bshape + (npts,))
    return RobustFit(
        fit=final,
        inliers=masks.reshape(bshape + (npts,)),
        n_trials=n_trials.reshape(bshape),
        score=score.reshape(bshape),
        stop_reason=reason_out,
        scoring=o.scoring,
        threshold=t,
        model_u=model_u.reshape(bshape + (n,)),
        n_candidates=n_cand.reshape(bshape),
        log10_nfa=lnfa.reshape(bshape),
        _extra=extra,
    )


def _among(reasons: np.ndarray, names: tuple) -> np.ndarray:
    """(P,) bool: the stop reasons (object array) that are among ``names`` (np.isin on
    object arrays costs tens of microseconds)."""
    return np.fromiter((r in names for r in reasons), dtype=bool, count=reasons.size)


def _mark_failed(f, status: np.ndarray):
    """``f`` (flat batch) with ``status``; the outputs of the problems it marks failed
    (that the fit itself did not) set to NaN."""
    if np.array_equal(status, f.status):
        return f
    newly = (status >= int(Status.TOO_FEW_POINTS)) & ~(np.asarray(f.status) >= int(Status.TOO_FEW_POINTS))
    if not newly.any():
        return replace(f, status=status)
    base = f._cov_fn

    def cov_fn():
        c = np.array(base()) if base is not None else np.full(f.u.shape + (f.u.shape[-1],), np.nan)
        c[newly] = np.nan
        return c

    return replace(
        f, status=status, u=np.where(newly[:, None], np.nan, f.u),
        cost=np.where(newly, np.nan, f.cost), sigma=np.where(newly, np.nan, f.sigma),
        residuals=np.where(newly[:, None], np.nan, f.residuals), _cov_fn=cov_fn,
    )


def _leverages(model, x: np.ndarray, f) -> np.ndarray:
    """Leverages ``h_a = W_a (P xi_a)^T V (P xi_a)`` (P, N) of all points under the fit ``f``
    (flat batch), ``V = f.normalized_cov`` (the first-order covariance of ``u`` over
    ``sigma^2``, docs/math.md §9), ``P`` the tangent projector, ``W_a = 1/(u, V0_a u)``.

    For the points of the fit ``sum_a h_a = dof`` and a point's own residual is
    ``(1 - h_a)`` times its residual under the fit without it (to first order), so
    ``|d_a| / (1 - h_a)`` is its deletion residual (Cook & Weisberg 1982, for the
    linearized problem).  NaN for failed fits.
    """
    from .estimators import leverage_terms

    u = np.asarray(f.u, dtype=float)
    ok = np.isfinite(u).all(axis=-1)
    uz = np.where(ok[:, None], u, 1.0 / np.sqrt(u.shape[-1]))
    with np.errstate(all="ignore"):
        pxi, q, fin = leverage_terms(model, x, uz)
        v = np.asarray(f.normalized_cov, dtype=float)
        v = np.where(np.isfinite(v), v, 0.0)
        num = np.einsum("pni,pij,pnj->pn", pxi, v, pxi)
        h = np.where(q > 0, num / q, 0.0)
    return np.where(ok[:, None] & fin, h, np.nan)


#: extras of a fit that are per problem even when their second axis happens to equal the
#: number of packed points (``_compact_refit``)
_PER_PROBLEM = ("u_norm", "norm")


def _compact_refit(est, x: np.ndarray, masks: np.ndarray, method: str, u0: np.ndarray, weights=None):
    """Refit every problem of the flat batch ``x`` (P, N, d) on its inliers ``masks``
    (P, N), then express the result on all ``N`` points.

    The fit runs on the inliers only, packed to ``M = max #inliers`` points (problems
    with fewer are padded with copies of one of their inliers at weight 0, which changes
    nothing), so that methods iterating over the points (``ml``'s foot points) spend no
    time on the outliers.  The returned FitResult's ``residuals`` are the signed Sampson
    distances (pixels) of all ``N`` points to the fitted model (NaN for non-finite points
    and failed problems); per-point extras (``x_hat``) are scattered back (NaN outside the
    inliers).  ``u``, ``cost``, ``sigma``, ``cov`` are those of the fit on the inliers.
    """
    p, npts, d = x.shape
    counts = masks.sum(axis=-1)
    m = max(int(counts.max()) if p else 0, 1)
    if p == 1 and counts[0] > 0:  # one problem: its inliers (finite points), no padding
        idx = np.flatnonzero(masks[0])[None]
        slot = np.ones((1, m), dtype=bool)
        xc = x[:, idx[0]]
        wc = None if weights is None else weights[:, idx[0]]
    else:
        order = np.argsort(~masks, axis=-1, kind="stable")[:, :m]  # inliers first
        slot = np.arange(m)[None, :] < counts[:, None]
        first = order[:, :1]
        idx = np.where(slot, order, first)
        xc = np.take_along_axis(x, idx[..., None], axis=1)
        xc = np.where(np.isfinite(xc), xc, 0.0)
        wc = slot.astype(float)
        if weights is not None:
            wc = wc * np.take_along_axis(weights, idx, axis=1)
    f = est.refit(xc, wc, method, u0=u0)
    u = np.asarray(f.u, dtype=float).reshape(p, -1)
    okp = np.isfinite(u).all(axis=-1)
    res = _signed_sampson(est.model, x, u, okp)
    extra = {}
    for key, val in f._extra.items():
        if key not in _PER_PROBLEM and isinstance(val, np.ndarray) and val.ndim >= 2 and val.shape[:2] == (p, m):
            if val.dtype == bool:
                full = np.zeros((p, npts) + val.shape[2:], dtype=bool)
            elif np.issubdtype(val.dtype, np.integer):
                full = np.zeros((p, npts) + val.shape[2:], dtype=val.dtype)
            else:
                full = np.full((p, npts) + val.shape[2:], np.nan)
            if p == 1:  # (all slots are inliers)
                full[0, idx[0]] = val[0]
            else:
                rows = np.repeat(np.arange(p), m)
                sel = slot.reshape(-1)
                full[rows[sel], idx.reshape(-1)[sel]] = val.reshape((p * m,) + val.shape[2:])[sel]
            extra[key] = full
        else:
            extra[key] = val
    return replace(f, residuals=res, _extra=extra)


def _signed_sampson(model, x: np.ndarray, u: np.ndarray, okp: np.ndarray) -> np.ndarray:
    """Signed Sampson distances (P, N) (pixels) of all points ``x`` (P, N, d) to the models
    ``u`` (P, n); NaN for non-finite points and where ``okp`` (P,) is False.  A conic in
    closed form (``xi = (x^2, 2xy, y^2, 2 f0 x, 2 f0 y, f0^2)``, gradient ``2 (g0, g1)``),
    any other model through its embedding and Jacobian rows."""
    from ..models import ConicModel

    with np.errstate(all="ignore"):  # (data at extreme scales: judged by the fit's status)
        if type(model) is ConicModel and u.shape[0] == 1 and okp[0]:
            return _conic_sampson_one(float(model.f0), x, u[0].tolist())
        uz = np.where(okp[:, None], u, 0.0)
        if type(model) is ConicModel:
            fin = np.isfinite(x).all(axis=-1)
            px, py = x[..., 0], x[..., 1]
            f0 = float(model.f0)
            a, b, c, d4, e, f = (uz[:, k:k + 1] for k in range(6))
            g0 = a * px + b * py + f0 * d4
            g1 = b * px + c * py + f0 * e
            r = px * (g0 + f0 * d4) + py * (g1 + f0 * e) + (f0 * f0) * f
            q = 4.0 * (g0 * g0 + g1 * g1)
        else:
            from .estimators import embedded_rows

            fin, xi, tr = embedded_rows(model, x)
            r = np.einsum("pni,pi->pn", xi, uz)
            gu = np.einsum("pndi,pi->pnd", tr, uz)
            q = np.sum(gu * gu, axis=-1)
        res = np.where(q > 0, r / np.sqrt(q), np.where(r == 0, 0.0, np.inf))
    return np.where(fin & okp[:, None], res, np.nan)


def _conic_sampson_one(f0: float, x: np.ndarray, u: list) -> np.ndarray:
    """:func:`_signed_sampson` of one conic ``u`` (6 floats, finite) and one problem
    ``x`` (1, N, 2): the same operations on the points' rows with the coefficients as
    scalars (bitwise the same distances, without the (P, 1) broadcasting)."""
    a, b, c, d4, e, f = u
    px, py = x[0, :, 0], x[0, :, 1]
    g0 = a * px + b * py + f0 * d4
    g1 = b * px + c * py + f0 * e
    r = px * (g0 + f0 * d4) + py * (g1 + f0 * e) + (f0 * f0) * f
    q = 4.0 * (g0 * g0 + g1 * g1)
    res = np.where(q > 0, r / np.sqrt(q), np.where(r == 0, 0.0, np.inf))
    if not np.isfinite(res).all():  # (non-finite points, or q = 0: NaN where a point is not finite)
        res = np.where(np.isfinite(px) & np.isfinite(py), res, np.nan)
    return res[None]


def _weighted_refit(est, x: np.ndarray, masks: np.ndarray, method: str, u0: np.ndarray, weights=None):
    """:func:`_compact_refit` as one weighted fit of all ``N`` points (weight 0 outside
    ``masks``; non-finite points then do not count): for a model whose fit has no per-point
    extras and a native kernel that returns the residuals of every point (the fundamental
    matrix)."""
    w = masks.astype(float) if weights is None else np.where(masks, weights, 0.0)
    return est.refit(x, w, method, u0=u0)


def _reshape_fit(f, bshape: tuple[int, ...]):
    """A flat-batch (P,) FitResult reshaped to ``bshape``."""
    p = f.status.shape[0]

    def rs(a):
        if isinstance(a, np.ndarray) and a.ndim >= 1 and a.shape[0] == p:
            return a.reshape(bshape + a.shape[1:])
        return a

    base_cov = f._cov_fn

    def cov_fn():
        c = np.asarray(base_cov()) if base_cov is not None else np.full(f.u.shape + (f.u.shape[-1],), np.nan)
        return c.reshape(bshape + c.shape[1:])

    return replace(
        f,
        u=rs(f.u), status=rs(f.status), n_iter=rs(f.n_iter), cost=rs(f.cost),
        residuals=rs(f.residuals), sigma=rs(f.sigma), _cov_fn=cov_fn,
        _extra={k: rs(v) for k, v in f._extra.items()},
    )
