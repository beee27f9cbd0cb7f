"""The settings of a robust fit in one place: :class:`RobustOptions`.

Three layers, later ones win: the generic defaults (:data:`GENERIC`), the model's tuned
defaults (``RobustModel.options``: :class:`~geomfit.robust.ConicEstimator`,
:class:`~geomfit.robust.FundamentalEstimator`) and what the caller sets (an
``options=RobustOptions(...)`` argument and/or keyword arguments of
:func:`geomfit.robust.ransac`, :func:`geomfit.ransac_conic`,
:func:`geomfit.ransac_fundamental`).  A field left at ``None`` is taken from the layer
below; :func:`resolve` merges the layers and checks every value.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any

from ..errors import InvalidParameterError

__all__ = ["RobustOptions", "GENERIC", "SCORINGS", "resolve", "from_keywords"]

#: scoring rules (:attr:`RobustOptions.scoring`)
SCORINGS = ("msac", "ransac", "lmeds")


@dataclass(frozen=True)
class RobustOptions:
    """Settings of the sample-consensus loop (:func:`geomfit.robust.ransac`).

    ``None`` means "the model's default, else the generic one" (:data:`GENERIC`).
    Distances are Sampson distances in pixels of the data as given (the loop itself runs
    on similarity-normalized data and scales them).

    Attributes
    ----------
    threshold : float (px)
        Inlier threshold ``t``: a point is an inlier when ``|d_a| <= t``.  For Gaussian
        noise of standard deviation sigma per coordinate an inlier's Sampson distance is
        about N(0, sigma^2): ``2.5 sigma`` keeps 98.8% of the inliers, ``3 sigma`` 99.7%.
    score_threshold : float (px)
        Threshold ``t_s`` of the scoring loss (default ``score_scale * threshold``).
    score_scale : float (ratio)
        ``t_s / t`` when ``score_threshold`` is not given (conic 1, fundamental matrix 1.5).
    scoring : {"msac", "ransac", "lmeds"}
        MSAC ``sum_a min(d_a^2, t_s^2)`` (Torr & Zisserman 2000, MLESAC: a new robust
        estimator with application to estimating image geometry), RANSAC
        ``#{d_a <= t_s}`` (Fischler & Bolles 1981, Random sample consensus), LMedS
        ``median_a d_a^2`` (Rousseeuw 1984, Least median of squares regression).
    confidence : float in (0, 1) (probability)
        Probability of drawing at least one all-inlier sample (adaptive stopping).
    min_trials, max_trials : int (samples)
        Bounds on the number of minimal samples drawn (fundamental matrix: at least 100).
    min_work : int (point evaluations)
        The loop runs at least ``min_work / N`` trials on a problem of ``N`` points
        (more than ``min_trials`` only for small problems, whose trials are cheap):
        near a dominant plane the adaptive count stops before the rare samples off the
        plane come (fundamental matrix 60000; generic 0).
    batch_size : int (samples), optional
        Samples per batch; default ``first_batch`` first, then the trials still needed,
        at most doubling, at most ``max_batch``.
    first_batch, max_batch : int (samples)
    sample_efficiency : float in (0, 1] (ratio)
        Fraction of all-inlier samples whose minimal model leads, after local
        optimization, to the right consensus; the adaptive count is computed for
        ``sample_efficiency * w^s`` (conic 0.3, fundamental matrix 0.5).
    closed_efficiency : float in (0, 1] (ratio) or None
        The same where the best model is a closed curve covered all round by its inliers
        (conic: an ellipse whose inliers occupy all 12 sectors of its parametric angle,
        :meth:`~geomfit.robust.ConicEstimator.efficiency`; any 5 of them are then spread
        around it).  None: ``sample_efficiency`` (conic default 1.0).
    local_optimization : bool
        LO-RANSAC (Chum, Matas & Kittler 2003, Locally optimized RANSAC).
    lo_method : str
        Registered method of the LO refits (conic ``taubin``, fundamental matrix ``fns``
        followed by the SVD rank-2 correction).
    lo_iterations : int (refits)
        At most this many LO refits on the inliers per improvement.
    lo_max_iter : int (iterations)
        Iterations of one LO refit by an iterative ``lo_method`` (fundamental matrix: 2
        FNS iterations from the previous model; the loop refits again anyway).
    lo_multiplier, lo_steps : float (ratio), int (refits)
        Iterative LO: refits on the points within ``k t``, ``k`` from ``lo_multiplier``
        down to 1 in ``lo_steps`` steps (Lebeda, Matas & Chum 2012, Fixing the locally
        optimized RANSAC).
    lo_support : float (ratio)
        A batch's best candidate is locally optimized when it has at least this fraction
        of the best model's inliers, even if its score is not better.
    small_lo_method : str or None
        LO method on problems of fewer than ``small_lo_max`` (finite) points (fundamental
        matrix: the constrained ``direct``; None: off).  Setting ``lo_method`` alone turns
        it off.
    small_lo_max : int (points)
    small_lo_max_iter : int (iterations)
    preempt_min_points, preempt_points, preempt_keep : int (points, points, candidates)
        Preemptive scoring: on problems of at least ``preempt_min_points`` points every
        candidate of a batch is first scored on ``preempt_points`` fixed random points and
        only its ``preempt_keep`` best on all.
    significance : bool
        Chance-consensus test of the best model (else every model is accepted).
    significance_band : float (ratio)
        Width of the band, in thresholds, of that test.
    final_method : str
        Registered method of the final refit (conic ``ml``, fundamental matrix ``efns``).
    refit : bool
        Run the final refit (False: a fit by ``lo_method`` on the consensus inliers).
    final_rounds : int (refits)
        Final refits at most (see :func:`geomfit.robust.ransac`).
    leverage : bool
        Recompute the final inliers from deletion residuals (fundamental matrix: True).
    influence : float (ratio) or None
        Bound ``c`` on the influence of one point in the final fit, in multiples of the
        average leverage (fundamental matrix 3; ``math.inf``: off).
    influence_min_dof : int (multiples of ``dof``)
        The bound acts only on consensus sets of at least this many times ``dof`` points.
    influence_rounds : int (refits)
        Rounds of the bounded-influence step after its weighted fit: the inliers re-chosen
        by deletion residuals under that fit, the weights recomputed, the fit repeated
        (fundamental matrix 1; generic 0).
    trim_sigmas : float (sigmas) or None
        After the final fit, the inliers whose studentized residual ``|d_a| / sqrt(1 -
        h_a)`` (leverages ``h_a`` under that fit) exceeds this many times the fit's
        ``sigma_hat`` are dropped and the fit repeated, until none is (fundamental
        matrix 3; ``math.inf``: off); only where ``threshold >= trim_gate * sigma_hat``.
    trim_gate : float (ratio)
        The trim acts only where the threshold is at least this many times the final
        fit's ``sigma_hat`` (fundamental matrix 3.2): a threshold loose for the data's
        noise.
    core_method : str
        Registered method of the influence bound's core fit (fundamental matrix
        ``direct``; default ``lo_method``).
    core_tol : float (unit-vector step)
        Stopping tolerance of the core fit and of the fit that starts the final refit.
    rng : numpy.random.Generator, int or None
        Random source; the same seed gives identical results.
    """

    threshold: float | None = None
    score_threshold: float | None = None
    score_scale: float | None = None
    scoring: str | None = None
    confidence: float | None = None
    min_trials: int | None = None
    min_work: int | None = None
    max_trials: int | None = None
    batch_size: int | None = None
    first_batch: int | None = None
    max_batch: int | None = None
    sample_efficiency: float | None = None
    closed_efficiency: float | None = None
    local_optimization: bool | None = None
    lo_method: str | None = None
    lo_iterations: int | None = None
    lo_max_iter: int | None = None
    lo_multiplier: float | None = None
    lo_steps: int | None = None
    lo_support: float | None = None
    small_lo_method: str | None = None
    small_lo_max: int | None = None
    small_lo_max_iter: int | None = None
    preempt_min_points: int | None = None
    preempt_points: int | None = None
    preempt_keep: int | None = None
    significance: bool | None = None
    significance_band: float | None = None
    final_method: str | None = None
    refit: bool | None = None
    final_rounds: int | None = None
    leverage: bool | None = None
    influence: float | None = None
    influence_min_dof: int | None = None
    influence_rounds: int | None = None
    trim_sigmas: float | None = None
    trim_gate: float | None = None
    core_method: str | None = None
    core_tol: float | None = None
    rng: Any = None

    def replace(self, **changes) -> RobustOptions:
        """A copy with ``changes`` (unknown names raise :class:`InvalidParameterError`)."""
        _check_names(changes)
        return dataclasses.replace(self, **changes)

    def set_fields(self) -> dict:
        """The fields that are not None."""
        d = self.__dict__
        return {k: v for k in _FIELD_NAMES if (v := d[k]) is not None}


_FIELD_NAMES = tuple(f.name for f in fields(RobustOptions))
#: (model options object -> GENERIC merged with its set fields; the options are frozen)
_BASE: dict[int, tuple[RobustOptions, dict]] = {}


def _base_fields(model_options: RobustOptions) -> dict:
    """:data:`GENERIC`'s set fields updated with ``model_options``' (cached per object)."""
    hit = _BASE.get(id(model_options))
    if hit is not None and hit[0] is model_options:
        return hit[1]
    merged = {**GENERIC.set_fields(), **model_options.set_fields()}
    if len(_BASE) > 64:
        _BASE.clear()
    _BASE[id(model_options)] = (model_options, merged)
    return merged


#: the generic defaults (a model's ``options`` and the caller override them).  Notes:
#: ``influence_min_dof = 20``: on small sets genuine inliers have high leverage too
#: (kusvod2, threshold 1 px: ``leafs`` (56 inliers) 1.03 -> 3.5 px, ``kampa`` (73)
#: 0.83 -> 1.9 px validation error with the bound applied to them).  ``core_tol = 1e-6``:
#: the core fit only classifies (1e-6 instead of 1e-8 saves 2-3 LM steps), and from the
#: fit on the final inliers and weights at that tolerance EFNS stops after one iteration
#: and one LM step.  Preemptive scoring: the point subset is drawn from
#: ``default_rng(N)``, not from the caller's generator, so the minimal samples stay the
#: ones drawn without it (measured: the same RMS error, recall and precision as scoring
#: every candidate on all points, two-planes scene N = 300 / 1000, 30 / 50% outliers)
GENERIC = RobustOptions(
    score_scale=1.0, scoring="msac", confidence=0.99, min_trials=10, max_trials=10000,
    first_batch=32, max_batch=512, sample_efficiency=1.0, local_optimization=True,
    lo_method="fns", lo_iterations=10, lo_max_iter=50, lo_multiplier=3.0, lo_steps=3,
    lo_support=0.5, small_lo_max=0, small_lo_max_iter=50, preempt_min_points=300,
    preempt_points=100, preempt_keep=8, significance=True, significance_band=5.0,
    refit=True, final_rounds=2, leverage=False, influence=math.inf, influence_min_dof=20,
    influence_rounds=0, core_tol=1e-6, trim_sigmas=math.inf, trim_gate=3.2, min_work=0,
)

_NAMES = frozenset(f.name for f in fields(RobustOptions))


def _check_names(kw: dict) -> None:
    bad = sorted(set(kw) - _NAMES)
    if bad:
        raise InvalidParameterError(
            f"unknown robust option(s) {bad}; RobustOptions has {sorted(_NAMES)}"
        )


def from_keywords(options: RobustOptions | None, kwargs: dict) -> RobustOptions:
    """The caller's layer: ``options`` updated with the keyword arguments of
    :func:`geomfit.robust.ransac`.

    A keyword set to None leaves the field as ``options`` has it.  The keyword
    ``influence`` keeps its meaning of before the options existed:
    ``"auto"`` is the model's default (None here) and ``None`` turns the bound off
    (``math.inf`` here).
    """
    if options is not None and not isinstance(options, RobustOptions):
        raise InvalidParameterError(
            f"options must be a geomfit.RobustOptions, got {type(options).__name__}"
        )
    base = options or RobustOptions()
    kw = dict(kwargs)
    if "influence" in kw:
        v = kw["influence"]
        if isinstance(v, str) and v == "auto":
            kw["influence"] = None
            if base.influence is not None:
                base = dataclasses.replace(base, influence=None)
        elif v is None:
            kw["influence"] = math.inf
    kw = {k: v for k, v in kw.items() if v is not None}
    _check_names(kw)
    if options is None and base.influence is None:  # (one construction instead of two)
        return RobustOptions(**kw)
    return dataclasses.replace(base, **kw)


def resolve(model_options: RobustOptions, user: RobustOptions, model) -> RobustOptions:
    """Merge :data:`GENERIC`, ``model_options`` and ``user`` (later layers win) and check
    every value; ``model`` gives the defaults that depend on it (``final_method``:
    :func:`~geomfit.robust.estimators.default_final_method`)."""
    from .estimators import default_final_method

    merged = {**_base_fields(model_options), **user.set_fields()}
    merged["rng"] = user.rng  # (never a model default)
    # an explicit lo_method is used on problems of every size unless small_lo_method is
    # also given
    if user.lo_method is not None and user.small_lo_method is None:
        merged["small_lo_max"] = 0
    merged.setdefault("final_method", default_final_method(model))
    merged.setdefault("core_method", merged["lo_method"])
    out = RobustOptions(**merged)
    _validate(out)
    return out


def _positive(value, message: str, allow_inf: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(message.format(value=value)) from None
    if not (v > 0 and (math.isfinite(v) or (allow_inf and v == math.inf))):
        raise InvalidParameterError(message.format(value=value))
    return v


def _integer(o: RobustOptions, name: str, low: int) -> None:
    v = getattr(o, name)
    try:
        ok = not isinstance(v, bool) and float(v) == int(v)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or int(v) < low:
        raise InvalidParameterError(f"{name} must be an integer >= {low}, got {v!r}")


def _validate(o: RobustOptions) -> None:
    """Check the merged options (programmer errors raise before any work)."""
    from ..methods import get_method

    if o.threshold is None:
        raise InvalidParameterError("threshold is required (pixels, Sampson distance)")
    _positive(o.threshold, "threshold must be a positive finite number of pixels, got {value!r}")
    if o.score_threshold is not None:
        _positive(o.score_threshold, "score_threshold must be a number > 0, got {value!r}")
    _positive(o.score_scale, "score_scale must be a number > 0, got {value!r}")
    if o.scoring not in SCORINGS:
        raise InvalidParameterError(f"scoring must be one of {SCORINGS}, got {o.scoring!r}")
    try:
        conf = float(o.confidence)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        conf = math.nan
    if not (0.0 < conf < 1.0):
        raise InvalidParameterError(f"confidence must be in (0, 1), got {o.confidence!r}")
    for name, low in (("max_trials", 1), ("min_trials", 0), ("min_work", 0), ("first_batch", 1), ("max_batch", 1),
                      ("lo_iterations", 0), ("lo_max_iter", 1), ("lo_steps", 0),
                      ("small_lo_max", 0), ("small_lo_max_iter", 1), ("preempt_min_points", 0),
                      ("preempt_points", 1), ("preempt_keep", 1), ("final_rounds", 0),
                      ("influence_min_dof", 0), ("influence_rounds", 0)):
        _integer(o, name, low)
    if int(o.min_trials) > int(o.max_trials):  # type: ignore[arg-type]
        raise InvalidParameterError(
            f"min_trials must be in [0, max_trials = {o.max_trials}], got {o.min_trials!r}"
        )
    if o.batch_size is not None:
        _integer(o, "batch_size", 1)
    eff = _positive(o.sample_efficiency, "sample_efficiency must be in (0, 1], got {value!r}")
    if eff > 1:
        raise InvalidParameterError(f"sample_efficiency must be in (0, 1], got {o.sample_efficiency!r}")
    if o.closed_efficiency is not None:
        ce = _positive(o.closed_efficiency, "closed_efficiency must be in (0, 1] or None, got {value!r}")
        if ce > 1:
            raise InvalidParameterError(f"closed_efficiency must be in (0, 1] or None, got {o.closed_efficiency!r}")
    _positive(o.lo_multiplier, "lo_multiplier must be a number > 0, got {value!r}")
    _positive(o.lo_support, "lo_support must be a number > 0, got {value!r}")
    _positive(o.significance_band, "significance_band must be a number > 0, got {value!r}")
    _positive(o.core_tol, "core_tol must be a number > 0, got {value!r}")
    _positive(o.influence, "influence must be a number > 0 or None, got {value!r}", allow_inf=True)
    _positive(o.trim_sigmas, "trim_sigmas must be a number > 0, got {value!r}", allow_inf=True)
    _positive(o.trim_gate, "trim_gate must be a number > 0, got {value!r}")
    for name in ("lo_method", "final_method", "core_method", "small_lo_method"):
        v = getattr(o, name)
        if v is not None:
            get_method(v)  # unknown names raise InvalidParameterError


#: (estimator type, model options, model type and its ``n_constraints`` (what
#: ``default_final_method`` reads), caller's options, keywords but ``rng``, number of
#: registered methods) -> the resolved options with the caller's ``rng`` unset;
#: everything in the key is frozen or hashed by identity, and the method registry only
#: grows, so an entry stays valid (bounded: cleared when full)
_RESOLVED: dict = {}
_RESOLVED_MAX = 256


def resolve_cached(est, options: RobustOptions | None, kwargs: dict) -> RobustOptions:
    """``resolve(est.options, from_keywords(options, kwargs), est.model)``, memoized per
    hashable arguments (the keyword ``rng`` is applied after the lookup: it changes every
    call).  Unhashable values (an array as a threshold) resolve without the cache."""
    from ..methods import METHODS

    rng = kwargs.get("rng")
    try:
        rest = tuple(sorted((k, type(v), v) for k, v in kwargs.items() if k != "rng"))
        key = (type(est), est.options, type(est.model), getattr(est.model, "n_constraints", 0),
               options, rest, len(METHODS))
        o = _RESOLVED.get(key)
    except TypeError:
        return resolve(est.options, from_keywords(options, kwargs), est.model)
    if o is None:
        kw = dict(kwargs)
        kw.pop("rng", None)
        o = resolve(est.options, from_keywords(options, kw), est.model)
        if len(_RESOLVED) >= _RESOLVED_MAX:
            _RESOLVED.clear()
        _RESOLVED[key] = o
    if rng is None:
        return o
    out = object.__new__(RobustOptions)  # (a copy of the frozen options with this rng)
    out.__dict__.update(o.__dict__)
    out.__dict__["rng"] = rng
    return out
