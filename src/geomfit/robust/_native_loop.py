"""The consensus search of :func:`geomfit.robust.ransac` on the native loop
(``_core.robust_consensus``, native/include/geomfit/robust/) for the built-in models.

The same algorithm as the Python loop (:func:`geomfit.robust._core._consensus`: batches of
minimal samples, the degeneracy test, the 7-point (8-point) or 5-point solver, preemptive
scoring, MSAC / RANSAC / LMedS, local optimization, the adaptive number of trials, the
chance-consensus test, the bounded-influence step), with every refit on the registered
methods' native kernels.  Its minimal samples come from a counter-based generator keyed by
(seed, problem, trial), so the result does not depend on the number of threads; they are
not the samples the Python loop draws from the same ``rng``.  The final refit is the
caller's (the same for both loops).
"""

from __future__ import annotations

import math

import numpy as np

from .. import _native
from ..errors import InvalidParameterError
from . import _notes
from .options import RobustOptions

__all__ = ["native_plan", "native_consensus"]

_SCORING_IDS = {"msac": 0, "ransac": 1, "lmeds": 2}
#: _core.robust_consensus's reason codes, in its order
_REASONS = ("converged", "max_trials", "too_few_points", "degenerate_data", "no_valid_model",
            "no_consensus")
#: lengths of the option arrays and of the per-problem integer record
_COLUMNS = (10, 21, 4)


def _kind(est):
    """0 (fundamental matrix), 1 (conic) or None (a model the native loop does not cover)."""
    from ..models import ConicModel
    from ..models.fundamental import FundamentalModel
    from .estimators import ConicEstimator, FundamentalEstimator

    if type(est) is FundamentalEstimator and type(est.model) is FundamentalModel:
        return 0
    if type(est) is ConicEstimator and type(est.model) is ConicModel:
        return 1
    return None


def _method_ids(kind: int) -> dict:
    return _native._FUND_METHOD_IDS if kind == 0 else _native._METHOD_IDS


def native_plan(est, o: RobustOptions, backend: str):
    """``(kind, why_not)``: the native loop's model code when it covers ``est`` with the
    options ``o``, else None and the reason in words."""
    kind = _kind(est)
    if kind is None:
        return None, (f"the native loop covers the built-in conic and fundamental-matrix "
                      f"estimators, not {type(est).__name__}")
    ids = _method_ids(kind)
    names = [("lo_method", o.lo_method)]
    if o.small_lo_method is not None and int(o.small_lo_max) > 0:
        names.append(("small_lo_method", o.small_lo_method))
    if math.isfinite(float(o.influence)):
        names.append(("core_method", o.core_method))
    for field, name in names:
        if name not in ids:
            return None, (f"{field}={name!r} has no native kernel (kernels: {', '.join(ids)})")
    if backend != "numpy":
        try:
            c = _native.core()
        except ImportError as exc:  # pragma: no cover - a build without the extension
            return None, f"the compiled core is not available ({exc})"
        if tuple(getattr(c, "ROBUST_COLUMNS", ())) != _COLUMNS:
            return None, "the compiled core has no native consensus loop (rebuild it)"
    return kind, None


def _pack(kind: int, o: RobustOptions) -> tuple[np.ndarray, np.ndarray]:
    ids = _method_ids(kind)
    t = float(o.threshold)
    ts = float(o.score_threshold) if o.score_threshold is not None else t * float(o.score_scale)
    small = o.small_lo_method is not None and int(o.small_lo_max) > 0
    core = ids[o.core_method] if math.isfinite(float(o.influence)) else ids[o.lo_method]
    pf = np.array([t, ts, float(o.confidence), float(o.sample_efficiency), float(o.lo_multiplier),
                   float(o.lo_support), float(o.significance_band), float(o.influence),
                   float(o.core_tol), _closed(o)], dtype=float)
    big = 2**62
    pi = np.array([
        _SCORING_IDS[o.scoring], min(int(o.min_trials), big), min(int(o.max_trials), big),
        min(int(o.first_batch), big), min(int(o.max_batch), big),
        -1 if o.batch_size is None else min(int(o.batch_size), big), int(bool(o.local_optimization)),
        ids[o.lo_method], min(int(o.lo_max_iter), 2**31 - 1), min(int(o.lo_iterations), 2**31 - 1),
        min(int(o.lo_steps), 2**31 - 1), ids[o.small_lo_method] if small else -1,
        min(int(o.small_lo_max), 2**31 - 1) if small else 0, min(int(o.small_lo_max_iter), 2**31 - 1),
        min(int(o.preempt_min_points), big), min(int(o.preempt_points), big),
        min(int(o.preempt_keep), big), int(bool(o.significance)),
        min(int(o.influence_min_dof), 2**31 - 1), core, min(int(o.influence_rounds), 2**31 - 1),
    ], dtype=np.int64)
    return pf, pi


def _closed(o: RobustOptions) -> float:
    """``closed_efficiency``, else ``sample_efficiency``."""
    return float(o.sample_efficiency if o.closed_efficiency is None else o.closed_efficiency)


def _seed(rng) -> int:
    """The loop's 64-bit seed: a non-negative integer ``rng`` itself, else one draw from
    ``numpy.random.default_rng(rng)`` (a Generator passed in is advanced by that draw)."""
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and 0 <= int(rng) < 2**64:
        return int(rng)
    return int(np.random.default_rng(rng).integers(0, 2**63))


def native_consensus(kind: int, est, xf: np.ndarray, fin: np.ndarray, o: RobustOptions, n_threads: int):
    """The consensus of every problem of the flat batch ``xf`` (P, N, d) (``fin`` (P, N):
    its finite points; None: all are) on the native loop.

    Returns the per-problem arrays of :func:`geomfit.robust.ransac`'s Python loop: masks
    (P, N), weights (P, N) or None, model_u (P, n), start_u (P, n), n_trials, n_cand,
    lnfa, reasons, notes.
    """
    p, npts, d = xf.shape
    n = est.model.n
    allfin = fin is None
    if allfin:
        counts = np.full(p, npts, dtype=np.int64)
        offsets = np.arange(p + 1, dtype=np.int64) * npts
    else:
        counts = fin.sum(axis=-1)
        offsets = np.zeros(p + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
    xs = np.ascontiguousarray(xf.reshape(-1, d) if allfin else xf[fin])
    pf, pi = _pack(kind, o)
    seed = _seed(o.rng)
    solver = int(est.sample_size) if kind == 0 else 5
    ints, dbl, mask, wts = _native.core().robust_consensus(
        kind, xs, offsets, pf, pi, seed, float(est.model.f0), solver, int(n_threads))
    influence = math.isfinite(float(o.influence))
    if allfin:  # (the kernel's fresh outputs, as (P, N))
        masks = mask.astype(bool, copy=False).reshape(p, npts)
        weights = wts.astype(float, copy=False).reshape(p, npts) if influence else None
    else:
        masks = np.zeros((p, npts), dtype=bool)
        weights = np.zeros((p, npts)) if influence else None
        masks[fin] = mask
        if influence:
            weights[fin] = wts
    lnfa = dbl[:, 0].copy()
    model_u = dbl[:, 1:1 + n].copy()
    start_u = dbl[:, 1 + n:].copy()
    reasons = np.array([_REASONS[int(k)] for k in ints[:, 0]], dtype=object)
    notes = np.full(p, None, dtype=object)
    s = int(est.sample_size)
    for i in range(p):
        why = reasons[i]
        if why == "too_few_points":
            notes[i] = _notes.too_few(int(counts[i]), s)
        elif why == "degenerate_data":
            notes[i] = est.check_data(xf[i] if allfin else xf[i][fin[i]])
        elif why == "no_valid_model":
            notes[i] = _notes.no_valid_model(int(ints[i, 1]))
        elif why == "no_consensus":
            notes[i] = _notes.no_consensus(int(ints[i, 3]), float(o.threshold), float(lnfa[i]))
    return masks, weights, model_u, start_u, ints[:, 1].copy(), ints[:, 2].copy(), lnfa, reasons, notes


def check_backend(backend, kind, why) -> bool:
    """Whether to use the native loop: ``backend="native"`` without it raises."""
    if backend == "numpy":
        return False
    if kind is None:
        if backend == "native":
            raise InvalidParameterError(f"backend='native': {why}; use backend='auto' or 'numpy'")
        return False
    return True
