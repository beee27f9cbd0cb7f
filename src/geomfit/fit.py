"""Public façade: ``fit(model, data, method=...)`` and the per-model shortcuts."""

from __future__ import annotations

import functools
import math
import warnings
from typing import cast

import numpy as np

from . import _native
from . import methods as _methods  # noqa: F401  (registers the methods)
from ._linalg import normalize, safe_eigh, safe_solve, sym
from ._validation import (
    as_point_cov,
    as_points,
    as_start,
    as_weights,
    check_errors_mode,
    check_tol,
    pad_ragged,
    ragged_sets,
    rescale_weights,
    sigma_hat,
)
from .errors import (
    ConvergenceWarning,
    DegenerateInputError,
    GeomfitWarning,
    InvalidParameterError,
    ShapeError,
    Status,
)
from .methods._problem import Problem, build_problem, normalized_cov, tangent_projector  # noqa: F401
from .methods._registry import MethodContext, get_method
from .models import ConicModel
from .models.fundamental import FundamentalModel
from .result import ConicFit, FitResult, FundamentalFit

__all__ = ["fit", "fit_conic", "fit_ellipse", "build_problem"]

#: relative size of the second-smallest eigenvalue of the (normalized) moment matrix
#: below which the data do not determine ``u`` up to scale
DEGENERACY_RTOL = 1e-11


def _rows_finite(x: np.ndarray) -> np.ndarray:
    """``np.isfinite(x).all(axis=-1)`` without numpy's slow reduction over a short last axis."""
    out = np.isfinite(x[..., 0])
    for k in range(1, x.shape[-1]):
        out &= np.isfinite(x[..., k])
    return out


def _handle_errors(res: FitResult, errors: str) -> None:
    if res.__dict__.get("_n_not_ok") == 0:  # a native result that says all OK
        return
    st = res.status
    if not (st.item() if st.ndim == 0 else st.any()):  # all OK (status 0): nothing to do
        return
    failed = res.failed_indices()
    if failed and errors == "raise":
        raise DegenerateInputError(res.message, indices=failed, status=res.status)
    if failed and errors == "warn":
        warnings.warn(res.message, GeomfitWarning, stacklevel=3)
    if errors != "nan" and np.any(res.status == int(Status.MAX_ITER)):
        idx = np.argwhere(np.atleast_1d(res.status == int(Status.MAX_ITER)))
        warnings.warn(
            f"{res.method}: stopped at max_iter for {len(idx)} problem(s) "
            f"(first batch index {tuple(int(i) for i in idx[0])})",
            ConvergenceWarning,
            stacklevel=3,
        )


# Extreme but finite data (|x| ~ 1e300 or 1e-300) overflow or underflow the squared
# quantities of the embedding, the cost in pixels^2 and the covariance; such problems
# end with a status (NUMERICAL / DEGENERATE) or an infinite cost, never with numpy
# floating-point warnings (DESIGN.md: data failures never warn or raise in the core).
def _QUIET_FP(func):
    """Run ``func`` with numpy floating-point warnings off (a fresh errstate per call,
    so that nested and concurrent calls are safe with numpy 1.x as well)."""

    @functools.wraps(func)
    def inner(*args, **kwargs):
        with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
            return func(*args, **kwargs)

    return inner


def fit(
    model,
    data,
    method: str = "fns",
    *,
    weights=None,
    cov=None,
    tol: float = 1e-10,
    max_iter: int = 100,
    u0=None,
    errors: str = "raise",
    normalize_data: bool | None = None,
    hyperaccurate: bool = False,
    backend: str = "auto",
    n_threads: int | None = None,
    **options,
) -> FitResult:
    """Fit ``model`` to batched data with a registered method.

    Parameters
    ----------
    model : Model
        For instance :class:`~geomfit.ConicModel`.
    data : array_like, (..., N, d), or a list of (N_i, d) arrays
        Points; leading axes are independent problems.  Integer, float32 and
        nested lists are accepted (computed in float64).  A list of point sets of
        different sizes is padded into one batch (:func:`geomfit.pad_ragged`; the
        padding has zero weight and NaN residuals), so it runs vectorized too.
    method : str
        A key of :data:`geomfit.METHODS`.
    weights : array_like, (..., N), optional
        Non-negative point weights; 0 removes a point (padding; the point may then
        be NaN).  Weights count points: an integer weight ``k`` is the point repeated
        ``k`` times, ``sum w`` is the number of points in ``sigma``'s degrees of freedom
        and in the O(1/N) terms of HyperLS, hyper-renormalization and the hyperaccurate
        correction; scaling all weights by ``c`` scales ``cost`` by ``c`` and the
        covariance by ``1/c``.  Any finite scale works (1e300, 1e-300: fitted at a
        power-of-two scale, :func:`geomfit._validation.rescale_weights`).
    cov : array_like, (d, d) or (..., N, d, d), optional
        Normalized point covariances ``V0[x_a]`` (default identity).
    tol, max_iter : float, int
        Stopping rule of iterative methods (``||u - u_old|| < tol``).
    u0 : array_like, (..., n), optional
        Starting value of iterative methods.
    errors : {"raise", "warn", "nan"}
        What to do with data-dependent failures: raise
        :class:`~geomfit.DegenerateInputError` naming the batch indices, warn, or
        only set the status (outputs NaN).
    normalize_data : bool, optional
        Run on data translated to the centroid and scaled (default: for the methods
        that are invariant to it).
    hyperaccurate : bool, default False
        Apply the hyperaccurate correction of Yamada & Kanatani (2005) to the estimate
        (:func:`geomfit.hyperaccurate_correction`; ML methods only: ``fns``,
        ``ml``, ``heiv``, ``pgn``).
    backend : {"auto", "native", "numpy"}, default "auto"
        ``"auto"``: the compiled kernel where one exists (:data:`geomfit.NATIVE_METHODS`
        for the built-in :class:`~geomfit.ConicModel`, with the default
        ``normalize_data``), else the NumPy generic path; ``"native"``: insist on the
        kernel (:class:`~geomfit.InvalidParameterError` if there is none);
        ``"numpy"``: the generic path, the definition of every method and the path of
        models written in Python.  Both give the same results (u to 1e-9, the same
        status).
    n_threads : int, optional
        Threads of the native kernels (default: all cores; small batches run on the
        calling thread).  Results are bit-identical for any thread count.
    **options
        Method-specific options (see ``METHODS[name].options``).

    Returns
    -------
    FitResult (ConicFit for a conic model)
    """
    return _fit(model, data, method, weights, cov, tol, max_iter, u0, errors, normalize_data,
                hyperaccurate, backend, n_threads, options)


def _fit(model, data, method, weights, cov, tol, max_iter, u0, errors, normalize_data,
         hyperaccurate, backend, n_threads, options) -> FitResult:
    """:func:`fit` with its keyword arguments as positions (the per-call overhead of a
    single fit matters)."""
    spec = get_method(method)
    if hyperaccurate:
        from .corrections import HYPERACCURATE_METHODS

        if spec.name not in HYPERACCURATE_METHODS:
            raise InvalidParameterError(
                f"hyperaccurate=True applies to ML estimates ({', '.join(HYPERACCURATE_METHODS)}), "
                f"not to {method!r}"
            )
    check_errors_mode(errors)
    tol, max_iter = check_tol(tol, max_iter)
    unknown = set(options) - set(spec.options)
    if unknown:
        raise InvalidParameterError(
            f"method {method!r} does not take option(s) {sorted(unknown)}; "
            f"it takes {sorted(spec.options) or 'none'}"
        )
    if spec.requires_constraints and model.n_constraints == 0:
        raise InvalidParameterError(
            f"method {method!r} enforces internal constraints and the {model.name} model has none"
        )
    backend = _native.check_backend(backend)
    nthr = _native.check_threads(n_threads)
    if backend != "numpy":
        if _native.has_kernel(model, spec.name, options, normalize_data):
            sets = None if type(data) is np.ndarray or u0 is not None else ragged_sets(data, 2)
            if sets is not None:
                res = _native.fit_conic_ragged(
                    model, sets, spec.name, weights=weights, cov=cov, tol=tol,
                    max_iter=max_iter, options=options, n_threads=nthr,
                    hyperaccurate=hyperaccurate,
                )
                _handle_errors(res, errors)
                return res
            if type(data) is not np.ndarray:
                data, weights = _pad_if_ragged(data, weights, cov, model.point_dim)
            res = _native.fit_conic_native(
                model, data, spec.name, weights=weights, cov=cov, tol=tol, max_iter=max_iter,
                u0=u0, options=options, n_threads=nthr, hyperaccurate=hyperaccurate,
            )
            _handle_errors(res, errors)
            return res
        if backend == "native":
            raise InvalidParameterError(
                f"no native kernel for method {spec.name!r} on the {model.name} model with "
                f"these options (kernels: {', '.join(_native.NATIVE_METHODS)} on ConicModel, "
                "default normalize_data); use backend='auto' or 'numpy'"
            )
    return _fit_numpy(model, data, spec, weights, cov, tol, max_iter, u0, errors,
                      normalize_data, hyperaccurate, options)


@_QUIET_FP
def _fit_numpy(model, data, spec, weights, cov, tol, max_iter, u0, errors, normalize_data,
               hyperaccurate, options) -> FitResult:
    """The generic path of :func:`fit` (arguments checked)."""
    d, n = model.point_dim, model.n
    data, weights = _pad_if_ragged(data, weights, cov, d)
    x = as_points(data, d)
    npts = x.shape[-2]
    w = None if weights is None else as_weights(weights, x.shape[:-1])
    pcov = None if cov is None else as_point_cov(cov, x.shape[:-1], d)
    u0a, bshape = as_start(u0, n, x.shape[:-2])
    pts = math.prod(bshape)
    # as_points / as_weights returned fresh copies: reshape (a view where possible); a
    # broadcast batch (u0 with more problems than data) is materialized
    if x.shape[:-2] != bshape:
        x = np.array(np.broadcast_to(x, bshape + x.shape[-2:]))
    xf = np.ascontiguousarray(x.reshape(pts, npts, d))
    if not xf.flags.writeable or np.shares_memory(xf, data if isinstance(data, np.ndarray) else xf[:0]):
        xf = xf.copy()
    unit_weights = weights is None
    if w is None:
        wf = np.ones((pts, npts))
    else:
        wf = np.array(np.broadcast_to(w, bshape + (npts,)).reshape(pts, npts))
    covf = None if pcov is None else np.array(np.broadcast_to(pcov, bshape + pcov.shape[-3:])).reshape(pts, npts, d, d)

    status = np.zeros(pts, dtype=int)
    finite = _rows_finite(xf)
    all_finite = bool(finite.all())
    if unit_weights:  # every point used, weights finite: only the points need checking
        nonfin = np.zeros(pts, dtype=bool) if all_finite else ~finite.all(axis=-1)
        used_count = np.full(pts, npts)
    else:
        used = wf > 0
        nonfin = (~finite & used).any(axis=-1) | ~np.isfinite(wf).all(axis=-1)
        used_count = np.sum(used, axis=-1)
    if covf is not None:
        used_c = True if unit_weights else used
        nonfin |= (~np.isfinite(covf).all(axis=(-1, -2)) & used_c).any(axis=-1)
    status[nonfin] = int(Status.NON_FINITE)
    # the schema's n_points: points with non-zero weight and finite coordinates (differs
    # from used_count only where a used point is not finite: NON_FINITE problems)
    n_points = used_count if all_finite else np.sum(finite if unit_weights else finite & used, axis=-1)
    few = (used_count < model.min_points) & (status == 0)
    status[few] = int(Status.TOO_FEW_POINTS)
    # padding may hold anything: make it finite
    if not all_finite:
        xf[~finite] = 0.0
    wfac = None
    if not unit_weights:
        wf = np.where(np.isfinite(wf), wf, 0.0)
        # (weights like 1e300: fitted at a power-of-two scale, cost and covariance scaled
        # back below)
        wf, wfac = rescale_weights(wf)
    if covf is not None:
        covf = np.where(np.isfinite(covf), covf, np.eye(d))

    good = np.flatnonzero(status == 0)
    u = np.full((pts, n), np.nan)
    n_iter = np.zeros(pts, dtype=int)
    cost = np.full(pts, np.nan)
    resid = np.full((pts, npts), np.nan)
    cov_parts: list = []
    extra_parts: list = []
    # the batch is processed in chunks of about CHUNK_POINTS points, so that memory stays
    # bounded for huge batches and one chunk's temporaries stay in cache (5,000 problems
    # of 100 points: 24-30% faster for HyperLS and FNS with the other core busy, about
    # the same on an idle machine)
    chunk = max(_MIN_CHUNK, CHUNK_POINTS // max(npts, 1))
    for c0 in range(0, good.size, chunk):
        gi = good[c0 : c0 + chunk]
        xg, wg = xf[gi], wf[gi]
        cg = None if covf is None else covf[gi]
        do_norm = (spec.invariant or spec.metric_aware) if normalize_data is None else bool(normalize_data)
        if do_norm:
            xn, kmat, scale = model.similarity_normalize(xg, wg)
        else:
            xn, kmat, scale = xg, np.broadcast_to(np.eye(n), (gi.size, n, n)), np.ones(gi.size)
        prob = build_problem(model, xn, wg, cg)
        if wfac is not None:
            prob.wscale = wfac[gi]
        if do_norm and spec.metric_aware:
            prob.metric = np.swapaxes(kmat, -1, -2) @ kmat
        u0g = None
        if u0a is not None:
            u0f = np.broadcast_to(u0a, bshape + (n,)).reshape(pts, n)[gi]
            # bring u0 into the normalized coordinates: u_n ∝ K^{-1} u0
            # (safe_solve: at extreme data scales K is singular in floating point; those
            # problems get a NaN start and end as NUMERICAL instead of a LinAlgError)
            u0g = normalize(safe_solve(kmat, u0f[..., None])[0][..., 0])
        ctx = MethodContext(tol=tol, max_iter=max_iter, u0=u0g, options=options)
        out = spec.func(prob, ctx)
        extra_parts.append(_denormalize_extra(out.extra, xg, xn, wg, cg, scale))
        un = out.u
        st = np.asarray(out.status).copy()
        st[~np.isfinite(un).all(axis=-1) & (st < int(Status.TOO_FEW_POINTS))] = int(Status.NUMERICAL)
        # generic degeneracy test: the data must fix u up to scale
        # (a property of the data: always judged on normalized coordinates)
        if do_norm:
            m_deg, u_deg = prob.moment(), un
        else:
            xd, kd, sd = model.similarity_normalize(xg, wg)
            xid = model.embed(xd)
            m_deg = np.swapaxes(xid, -1, -2) @ (wg[..., None] * xid)
            u_deg = normalize(safe_solve(kd, un[..., None])[0][..., 0])
        st[_degenerate(m_deg, u_deg)] = int(Status.DEGENERATE)
        failed = st >= int(Status.TOO_FEW_POINTS)
        un = np.where(failed[:, None], np.nan, un)
        s_dist, jcost = prob.sampson(np.where(failed[:, None], 0.0, un))
        ug, flip = _user_vector(model, kmat, un)
        if isinstance(model, ConicModel):
            if do_norm:
                ex = _conic_norm_extra(model, xg, xn, wg, scale, un, kmat, ug)
            else:
                ex = _conic_norm_extra(model, xg, xd, wg, sd, u_deg, kd, ug)
            extra_parts[-1] = {**extra_parts[-1], **ex}
        rg = s_dist * (scale * flip)[:, None]
        rg = np.where(finite[gi], rg, np.nan)
        # a finite point so far from the curve that its distance overflows (inf / inf in the
        # Sampson quotient): +inf, not NaN (the kernels do the same)
        rg = np.where(finite[gi] & ~failed[:, None] & np.isnan(rg), np.inf, rg)
        if isinstance(model, FundamentalModel):
            if do_norm:
                ex = _fundamental_norm_extra(model, xg, xn, wg, scale, un, kmat, ug)
            else:
                ex = _fundamental_norm_extra(model, xg, xd, wg, sd, u_deg, kd, ug)
            extra_parts[-1] = {**extra_parts[-1], **ex}
        if isinstance(model, (ConicModel, FundamentalModel)):
            # self-check: the returned u must reproduce the residuals in the user's
            # coordinates (docs/native.md, "Self-check"); else NUMERICAL, flagged
            unrep = ~failed & ~_reproduces(model, xg, wg, cg, ug, rg, ex["norm"][:, -1])
            if unrep.any():
                st = np.where(unrep, int(Status.NUMERICAL), st)
                failed = failed | unrep
                ug = np.where(unrep[:, None], np.nan, ug)
                extra_parts[-1]["unrepresentable"] = unrep
                for key in ("u_norm",):
                    extra_parts[-1][key] = np.where(unrep[:, None], np.nan, extra_parts[-1][key])
        u[gi] = ug
        status[gi] = st
        n_iter[gi] = out.n_iter
        cost[gi] = np.where(failed, np.nan, jcost * scale**2)
        resid[gi] = np.where(failed[:, None], np.nan, rg)
        cov_parts.append((lambda prob=prob: prob, un, kmat, scale, gi, failed))

    method_extra = _scatter_extra(_concat_extra(extra_parts), good, pts, bshape) if extra_parts else {}
    # (the n_points of to_dict and geomfit.schema)
    method_extra["n_points"] = np.asarray(n_points).reshape(bshape)

    # (wf was made finite above; cost and sum w in units of wfac, scaled back below)
    wsum = np.full(pts, float(npts)) if unit_weights else np.sum(wf, axis=-1)
    sigma = sigma_hat(cost, wsum, model.dof, wfac)
    if wfac is not None:
        with np.errstate(over="ignore"):
            cost = cost * wfac

    @_QUIET_FP
    def cov_fn():
        out_cov = np.full((pts, n, n), np.nan)
        for get_prob, un, kmat, scale, good_idx, failed in cov_parts:
            c = normalized_cov(get_prob(), np.where(failed[:, None], 0.0, un), model.dof)
            ku = np.einsum("pij,pj->pi", kmat, un)
            nku = np.linalg.norm(ku, axis=-1)
            uo = ku / nku[:, None]
            jac = (np.eye(n) - uo[:, :, None] * uo[:, None, :]) @ kmat / nku[:, None, None]
            co = jac @ c @ np.swapaxes(jac, -1, -2) / scale[:, None, None] ** 2
            co[failed] = np.nan
            out_cov[good_idx] = co
        if wfac is not None:
            out_cov /= wfac[:, None, None]
        return out_cov.reshape(bshape + (n, n))

    cls = ConicFit if isinstance(model, ConicModel) else FitResult
    if isinstance(model, FundamentalModel):
        cls = FundamentalFit
    res = cls(
        u=u.reshape(bshape + (n,)),
        method=spec.name,
        status=status.reshape(bshape),
        n_iter=n_iter.reshape(bshape),
        cost=cost.reshape(bshape),
        residuals=resid.reshape(bshape + (npts,)),
        sigma=sigma.reshape(bshape),
        model=model,
        _cov_fn=cov_fn,
        _extra=method_extra,
    )
    if hyperaccurate:
        from .corrections import hyperaccurate_correction

        res = hyperaccurate_correction(res, data, weights=weights, cov=cov)
    _handle_errors(res, errors)
    return res


#: the returned u must reproduce the Sampson residuals in the user's coordinates to this
#: fraction of (RMS radius + |residual|), median over the points (the kernels' rule)
SELF_CHECK_RTOL = 1e-6
#: the same for a fundamental matrix (RMS distance of the points to their centroids):
#: the error of ``x2_h^T F x1_h`` evaluated in the user's coordinates grows as the square
#: of the offset.  Measured (two-planes scene, 98 correspondences, RMS distance 194 px,
#: both images shifted alike): median |r_user - r| 2.7e-8 / 2e-6 / 3e-4 / 0.03 / 1.7 px at
#: 1e6 / 1e7 / 1e8 / 1e9 / 1e10 px; 1e-5 (2e-3 px here) passes 1e8 and flags 1e9 on
SELF_CHECK_RTOL_F = 1e-5


def _reproduces(model, x, w, cov, ug, r, rms) -> np.ndarray:
    """(P,) bool: the user-coordinate ``ug`` reproduces the residuals ``r`` (pixels) of the
    normalized fit: median over the used points of |r_user - r| / (rms + |r|) at most
    :data:`SELF_CHECK_RTOL` (:data:`SELF_CHECK_RTOL_F` for a fundamental matrix; True
    for problems with non-finite ``ug``: judged elsewhere)."""
    rtol = SELF_CHECK_RTOL_F if isinstance(model, FundamentalModel) else SELF_CHECK_RTOL
    good = np.isfinite(ug).all(axis=-1)
    if not good.any():
        return np.ones(ug.shape[0], dtype=bool)
    with np.errstate(all="ignore"):
        prob = build_problem(model, np.where(np.isfinite(x), x, 0.0), w, cov)
        s_user, _ = prob.sampson(np.where(good[:, None], ug, 0.0))
        e = np.abs(s_user - r) / (rms[:, None] + np.abs(r))
    e = np.where(np.isnan(e), np.inf, e)
    e = np.where((w > 0) & np.isfinite(r), e, np.nan)
    med = np.full(ug.shape[0], 0.0)
    have = np.isfinite(e).any(axis=-1) | np.isinf(e).any(axis=-1)
    if have.any():
        med[have] = np.nanmedian(e[have], axis=-1)
    return ~good | (med <= rtol)


def _conic_norm_extra(model, x, xn, w, scale, un, kmat, ug) -> dict:
    """``u_norm`` (P, 6) and ``norm`` (P, 3) = (centroid, RMS radius in pixels): the fit in
    the coordinates ``(x - c) / rms`` (with f0 = 1), signed like the user's ``u``, from
    which :attr:`ConicFit.ellipse` computes the geometric parameters accurately far from
    the origin."""
    s = np.asarray(scale, dtype=float)
    wsum = np.maximum(np.sum(w, axis=-1), 1e-300)
    c = np.sum(w[..., None] * (x - xn * s[:, None, None]), axis=-2) / wsum[:, None]
    uk = normalize(np.einsum("pij,pj->pi", kmat, un))
    sgn = np.where(np.sum(uk * ug, axis=-1) < 0, -1.0, 1.0)
    return {"u_norm": un * sgn[:, None], "norm": np.concatenate([c, (s * model.f0)[:, None]], -1)}


def _fundamental_norm_extra(model, x, xn, w, scale, un, kmat, ug) -> dict:
    """``u_norm`` (P, 9) and ``norm`` (P, 5) = (centroid of image 1, of image 2, RMS
    distance to them in pixels): the fit in the coordinates ``(x - c_i) / s`` (``f0`` kept),
    signed like the user's ``u``.  :func:`geomfit.fit_fundamental`'s rank correction
    starts from ``u_norm`` (mapping the user's ``u`` back through ``K^-1`` loses every
    digit at extreme scales)."""
    s = np.asarray(scale, dtype=float)
    wsum = np.maximum(np.sum(w, axis=-1), 1e-300)
    c = np.sum(w[..., None] * (x - xn * s[:, None, None]), axis=-2) / wsum[:, None]
    uk = normalize(np.einsum("pij,pj->pi", kmat, un))
    sgn = np.where(np.sum(uk * ug, axis=-1) < 0, -1.0, 1.0)
    return {"u_norm": un * sgn[:, None], "norm": np.concatenate([c, (s * model.f0)[:, None]], -1)}


def _user_vector(model, kmat: np.ndarray, un: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``u`` in the user's coordinates (``u ∝ K u_norm``, unit, the model's canonical sign)
    and the sign ``flip`` (P,) that the signed residuals take from that choice."""
    ug_raw = normalize(np.einsum("pij,pj->pi", kmat, un))
    ug = model.canonical_sign(ug_raw)
    return ug, np.where(np.sum(ug * ug_raw, axis=-1) < 0, -1.0, 1.0)


def _pad_if_ragged(data, weights, cov, d: int):
    """A list of point sets of different sizes becomes one padded batch
    (:func:`~geomfit.pad_ragged`); anything else is returned as it is."""
    sets = ragged_sets(data, d)
    if sets is None:
        return data, weights
    if weights is not None and not isinstance(weights, (list, tuple)):
        raise ShapeError("with point sets of different sizes, weights must be a list too")
    if cov is not None and np.ndim(cov) > 2:
        raise ShapeError("with point sets of different sizes, cov must be one (d, d) matrix")
    return pad_ragged(sets, weights, d)


#: points per chunk of the batch in :func:`fit` (and the smallest chunk, in problems)
CHUNK_POINTS = 65536
_MIN_CHUNK = 16


def _concat_extra(parts: list[dict]) -> dict:
    """Join the ``extra`` dicts of consecutive chunks (per-problem arrays concatenated
    along the problem axis; anything else taken from the first chunk)."""
    if len(parts) == 1:
        return parts[0]
    out: dict = {}
    for key, val in parts[0].items():
        vals = [p.get(key) for p in parts]
        arrs = [v for v in vals if isinstance(v, np.ndarray) and v.ndim >= 1]
        if len(arrs) == len(vals):
            try:
                out[key] = np.concatenate(arrs, axis=0)
                continue
            except ValueError:
                pass
        out[key] = val
    return out


def _scatter_extra(extra: dict, good: np.ndarray, pts: int, bshape: tuple) -> dict:
    """Per-problem arrays of a method's ``extra`` (leading axis = the problems it ran on)
    scattered back to the batch shape (NaN / False / 0 where it did not run); other
    entries are kept as they are."""
    outd: dict = {}
    for key, val in (extra or {}).items():
        if isinstance(val, np.ndarray) and val.ndim >= 1 and val.shape[0] == good.size:
            if val.dtype == bool:
                full = np.zeros((pts,) + val.shape[1:], dtype=bool)
            elif np.issubdtype(val.dtype, np.integer):
                full = np.zeros((pts,) + val.shape[1:], dtype=val.dtype)
            else:
                full = np.full((pts,) + val.shape[1:], np.nan)
            full[good] = val
            outd[key] = full.reshape(bshape + val.shape[1:])
        else:
            outd[key] = val
    return outd


#: ``extra`` entries of methods that are points (P, N, d) in the problem's coordinates
POINT_EXTRAS = ("x_hat",)


def _denormalize_extra(extra: dict, x, xn, w, cov, scale) -> dict:
    """Map point-valued extras (:data:`POINT_EXTRAS`) from normalized to data
    coordinates (``x = x_n * s + c``, the centroid ``c`` derived from ``x - x_n s``)
    and add ``reprojection_error`` = ``sum_a w_a (x_a - x_hat_a)^T V0[x_a]^-1
    (x_a - x_hat_a)`` (pixels^2) when ``x_hat`` is present."""
    if not extra or not any(k in extra for k in POINT_EXTRAS):
        return extra
    out = dict(extra)
    s = np.asarray(scale, dtype=float)
    s = s.reshape(s.shape + (1,) * (3 - s.ndim)) if s.ndim < 2 else s[:, None, :]
    wsum = np.maximum(np.sum(w, axis=-1), 1e-300)
    c = np.sum(w[..., None] * (x - xn * s), axis=-2) / wsum[:, None]
    for key in POINT_EXTRAS:
        if key in out and isinstance(out[key], np.ndarray) and out[key].shape == x.shape:
            out[key] = out[key] * s + c[:, None, :]
    if "x_hat" in out and isinstance(out["x_hat"], np.ndarray) and out["x_hat"].shape == x.shape:
        dx = x - out["x_hat"]
        if cov is None:
            q = np.sum(dx * dx, axis=-1)
        else:
            y, _ = safe_solve(cov, dx[..., None])
            q = np.sum(dx * y[..., 0], axis=-1)
        out["reprojection_error"] = np.sum(np.where(w > 0, w * q, 0.0), axis=-1)
    return out


def _degenerate(m: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Problems whose moment matrix ``M`` (P, n, n) has a null space of dimension >= 2.

    Criterion: the second-smallest eigenvalue of ``M`` is at most
    ``DEGENERACY_RTOL`` times the largest.  A Cholesky test of
    ``M / tr M + u u^T - tau I`` screens the batch cheaply (by interlacing its
    smallest eigenvalue is at most the second-smallest of ``M / tr M``); the
    eigenvalues are computed only when the screen fails.
    """
    n = m.shape[-1]
    a = sym(m) / np.maximum(np.trace(m, axis1=-2, axis2=-1), 1e-300)[:, None, None]
    uu = np.where(np.isfinite(u), u, 0.0)
    test = a + uu[:, :, None] * uu[:, None, :] - (DEGENERACY_RTOL / n) * np.eye(n)
    out = np.zeros(m.shape[0], dtype=bool)
    fin = np.isfinite(test).all(axis=(-1, -2))
    try:
        np.linalg.cholesky(np.where(fin[:, None, None], test, np.eye(n)))
        return out
    except np.linalg.LinAlgError:
        pass
    wm, _, okm = safe_eigh(a)
    lam_max = np.max(np.abs(wm), axis=-1)
    return okm & (wm[:, 1] <= DEGENERACY_RTOL * lam_max)


def fit_conic(
    points,
    method: str = "fns",
    *,
    f0: float = 600.0,
    weights=None,
    cov=None,
    tol: float = 1e-10,
    max_iter: int = 100,
    errors: str = "raise",
    ellipse: bool = False,
    backend: str = "auto",
    n_threads: int | None = None,
    **options,
) -> ConicFit:
    """Fit conics to points.

    Parameters
    ----------
    points : array_like, (..., N, 2), or a list of (N_i, 2) arrays
        Pixel coordinates; leading axes are independent problems.  Point sets of
        different sizes (a list) are fitted as one padded batch (see :func:`fit`).
    method : str, default "fns"
        ``ls``, ``taubin``, ``hyper_ls``, ``fns``, ... (see :data:`geomfit.METHODS`).
    f0 : float, default 600
        Scale constant of the embedding (docs/math.md §2).
    weights, cov, tol, max_iter, errors, backend, n_threads, **options
        As in :func:`geomfit.fit`.
    ellipse : bool, default False
        Insist on an ellipse: where the fitted conic is not one, refit with the
        guaranteed-ellipse Sampson fit and flag it (``fit.ellipse_fallback``); see
        :func:`geomfit.fit_ellipse`.

    Returns
    -------
    ConicFit
        ``u`` (..., 6), ``ellipse`` (centre, semi-axes, angle, type), ``cost``,
        ``residuals``, ``sigma``, ``status``, ``cov``, ...

    Examples
    --------
    >>> import numpy as np, geomfit
    >>> t = np.linspace(0, np.pi, 20)
    >>> pts = np.stack([300 + 100 * np.cos(t), 200 + 50 * np.sin(t)], -1)
    >>> f = geomfit.fit_conic(pts, method="hyper_ls")
    >>> np.round(f.ellipse.center, 6), np.round(f.ellipse.semi_axes, 6)
    (array([300., 200.]), array([100.,  50.]))
    >>> geomfit.fit_conic(pts[:4])
    Traceback (most recent call last):
        ...
    geomfit.errors.DegenerateInputError: fns: too few points (with non-zero weight) for the model
    """
    if (not options and not ellipse and weights is None and cov is None
            and (backend == "auto" or backend == "native")
            and type(points) is np.ndarray and type(f0) is float):
        res = _native.quick_conic(points, method, _MODELS.get(f0) or _conic_model(f0), tol,
                                  max_iter, errors, n_threads)
        if res is not None:
            if res._n_not_ok:
                _handle_errors(res, errors)
            return res
    if ellipse:
        return fit_ellipse(
            points, method, f0=f0, weights=weights, cov=cov, tol=tol, max_iter=max_iter,
            errors=errors, backend=backend, n_threads=n_threads, **options,
        )
    u0, norm, hyper = _own_keywords(options)
    # (_fit of a ConicModel makes a ConicFit: its result class follows the model)
    return cast(ConicFit, _fit(_conic_model(f0), points, method, weights, cov, tol, max_iter,
                               u0, errors, norm, hyper, backend, n_threads, options))


def _own_keywords(options: dict) -> tuple:
    """``u0``, ``normalize_data`` and ``hyperaccurate`` of :func:`fit`, passed through the
    ``**options`` of :func:`fit_conic` / :func:`fit_ellipse` (removed from ``options``)."""
    if not options:
        return None, None, False
    return (options.pop("u0", None), options.pop("normalize_data", None),
            options.pop("hyperaccurate", False))


_MODELS: dict = {}


def _conic_model(f0) -> ConicModel:
    """``ConicModel(f0)``, cached for the common scale constants (per-call overhead)."""
    m = _MODELS.get(f0) if type(f0) is float else None
    if m is None:
        m = ConicModel(f0=f0)
        if type(f0) is float and len(_MODELS) < 16:
            _MODELS[f0] = m
    return m


#: methods that only return ellipses (no fallback needed)
ELLIPSE_METHODS = ("direct_ellipse", "guaranteed_ellipse")
#: iteration limit given to the fallback fit of :func:`fit_ellipse` (at least)
FALLBACK_MAX_ITER = 500


def fit_ellipse(
    points,
    method: str = "fns",
    *,
    f0: float = 600.0,
    weights=None,
    cov=None,
    tol: float = 1e-10,
    max_iter: int = 100,
    errors: str = "raise",
    fallback: str | None = "guaranteed_ellipse",
    backend: str = "auto",
    n_threads: int | None = None,
    **options,
) -> ConicFit:
    """Fit ellipses to points: a conic fit that is never a silent hyperbola.

    Runs ``method`` (any conic method; Kanatani's methods fit conics) and checks the
    type of each fitted conic.  Where it is not a real ellipse (a hyperbola, a
    parabola, an imaginary or degenerate conic), the problem is refitted with the
    ellipse-specific method ``fallback`` and the result says so:
    ``fit.ellipse_fallback`` (B,) is True there, ``fit.message`` names the batch
    indices, and the unrestricted estimate is kept in ``fit._extra["unrestricted_u"]``.

    Parameters
    ----------
    points : array_like, (..., N, 2)
    method : str, default "fns"
        The conic method tried first (``"direct_ellipse"`` and
        ``"guaranteed_ellipse"`` always give ellipses).
    fallback : {"guaranteed_ellipse", "direct_ellipse", None}
        ``"guaranteed_ellipse"`` (default): minimize the same Sampson error ``J`` as
        FNS over the ellipses only (started from the direct fit; its ``J`` is never
        above the direct fit's; when the best conic is a hyperbola the ellipse is
        the near-parabolic one at the edge of the ellipse set).  ``"direct_ellipse"``:
        Fitzgibbon-Pilu-Fisher.  ``None``: no refit; such problems get the status
        ``NOT_ELLIPSE`` (outputs NaN, handled by ``errors``).  The fallback runs with
        ``max_iter = max(max_iter, 500)``.
    f0, weights, cov, tol, max_iter, errors, backend, n_threads, **options
        As in :func:`fit_conic` (``options`` go to ``method`` only).

    Returns
    -------
    ConicFit
        As :func:`fit_conic`; ``cost``, ``sigma``, ``residuals``, ``cov`` and
        ``n_iter`` (both fits' iterations, summed) are those of the returned ellipse.

    Examples
    --------
    >>> import numpy as np, geomfit
    >>> x = np.linspace(20, 80, 10)
    >>> pts = np.stack([x, 2000 / x], -1)  # a hyperbola branch
    >>> int(geomfit.fit_conic(pts).ellipse.conic_type)  # ConicType.HYPERBOLA
    1
    >>> f = geomfit.fit_ellipse(pts, method="fns")
    >>> bool(f.ellipse.is_ellipse), bool(f.ellipse_fallback)
    (True, True)
    """
    if fallback is not None and fallback not in ELLIPSE_METHODS:
        raise InvalidParameterError(
            f"fallback must be one of {ELLIPSE_METHODS} or None, got {fallback!r}"
        )
    check_errors_mode(errors)
    model = _conic_model(f0)
    if type(points) is not np.ndarray:
        points, weights = _pad_if_ragged(points, weights, cov, 2)
    u0, norm, hyper = _own_keywords(options)
    res = None
    if (not options and weights is None and cov is None
            and (backend == "auto" or backend == "native")
            and type(points) is np.ndarray):
        res = _native.quick_conic(points, method, model, tol, max_iter, "nan", n_threads)
    if res is None:  # (a ConicFit: the model is a ConicModel)
        res = cast(ConicFit, _fit(model, points, method, weights, cov, tol, max_iter, u0, "nan",
                                  norm, hyper, backend, n_threads, options))
    fast = _native.ellipse_check(res)
    if fast is not None:  # a native result of ellipses only (the common case): no copies
        d = res.__dict__  # (res was made for this call: annotate it in place)
        d["_extra_more"] = {"ellipse_fallback": fast, "fallback_method": fallback}
        d.pop("_extra", None)
        if d.get("_n_not_ok"):
            _handle_errors(res, errors)
        return res
    return _fit_ellipse_fallback(res, model, points, weights, cov, tol, max_iter, errors,
                                 fallback, backend, n_threads)


def _fit_ellipse_fallback(res, model, points, weights, cov, tol, max_iter, errors, fallback,
                          backend, n_threads) -> ConicFit:
    """The rest of :func:`fit_ellipse`: refit the problems whose conic is not an ellipse."""
    from dataclasses import replace

    from .models.conic import ConicType

    bshape = res.status.shape
    # (the type judged in the fit's normalized coordinates: ConicFit.ellipse)
    kind = res.ellipse.conic_type
    ok = res.ok
    need = np.asarray(ok & (kind != int(ConicType.ELLIPSE)))
    extra = dict(res._extra)
    extra.update(
        ellipse_fallback=need.copy(),
        fallback_method=fallback,
        unrestricted_u=res.u,
        unrestricted_type=np.where(ok, kind, int(ConicType.INVALID)),
    )
    if not need.any():  # the common case: nothing to replace, the covariance stays lazy
        out = object.__new__(type(res))
        out.__dict__.update(res.__dict__)
        out.__dict__["_extra"] = extra
        _handle_errors(out, errors)
        return out
    u, status = res.u.copy(), res.status.copy()
    n_iter, cost = res.n_iter.copy(), res.cost.copy()
    resid, sigma = res.residuals.copy(), res.sigma.copy()
    ncov = res.normalized_cov.copy()
    for key in ("u_norm", "norm"):
        if key in extra:
            extra[key] = np.array(extra[key], dtype=float, copy=True)
    if fallback is None:
        status[need] = int(Status.NOT_ELLIPSE)
        u[need] = np.nan
        cost[need] = np.nan
        resid[need] = np.nan
        sigma[need] = np.nan
        ncov[need] = np.nan
        if "u_norm" in extra:
            extra["u_norm"][need] = np.nan
    else:
        x = as_points(points, 2)
        npts = x.shape[-2]
        xb = np.broadcast_to(x, bshape + (npts, 2))[need]
        wb = None if weights is None else np.broadcast_to(as_weights(weights, x.shape[:-1]), bshape + (npts,))[need]
        cb = None
        if cov is not None:
            cb = np.broadcast_to(as_point_cov(cov, x.shape[:-1], 2), bshape + (npts, 2, 2))[need]
        fb = fit(
            model, xb, fallback, weights=wb, cov=cb, tol=tol,
            max_iter=max(max_iter, FALLBACK_MAX_ITER), errors="nan", backend=backend,
            n_threads=n_threads,
        )
        u[need] = fb.u
        status[need] = fb.status
        n_iter[need] = n_iter[need] + fb.n_iter
        cost[need] = fb.cost
        resid[need] = fb.residuals
        sigma[need] = fb.sigma
        ncov[need] = fb.normalized_cov
        for key in ("u_norm", "norm"):
            if key in extra and key in fb._extra:
                extra[key][need] = fb._extra[key]
            elif key in extra:
                extra.pop(key)
    for key, val in res._extra.items():  # per-problem outputs of `method` are stale there
        if key in ("u_norm", "norm", "unrepresentable"):
            continue
        if isinstance(val, np.ndarray) and val.shape[: len(bshape)] == bshape and val.ndim:
            if np.issubdtype(val.dtype, np.floating):
                val = val.copy()
                val[need] = np.nan
                extra[key] = val
    out = replace(
        res, u=u, status=status, n_iter=n_iter, cost=cost, residuals=resid, sigma=sigma,
        _cov_fn=lambda: ncov, _extra=extra,
    )
    _handle_errors(out, errors)
    return out
