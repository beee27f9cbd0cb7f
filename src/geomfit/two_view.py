"""Public entry point for two-view geometry: :func:`fit_fundamental`."""

from __future__ import annotations

from typing import cast

import numpy as np

from . import _native
from ._linalg import normalize, safe_solve
from ._validation import as_correspondences, ragged_sets, sigma_hat
from .errors import InvalidParameterError, ShapeError, Status
from .methods._registry import get_method
from .models.fundamental import FundamentalModel
from .result import FundamentalFit

__all__ = ["fit_fundamental", "fit_correspondences", "RANK_MODES", "homography_sampson_cost"]

RANK_MODES = (None, "svd", "optimal", "keep")

#: see :func:`_planar_check`
PLANAR_RATIO = 2.0


def fit_fundamental(
    x1,
    x2,
    method: str = "efns",
    *,
    f0: float = 600.0,
    weights=None,
    cov=None,
    errors: str = "raise",
    rank: str | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
    u0=None,
    normalize_data: bool | None = None,
    backend: str = "auto",
    n_threads: int | None = None,
    **options,
) -> FundamentalFit:
    """Fit fundamental matrices to point correspondences.

    Parameters
    ----------
    x1, x2 : array_like, (..., N, 2), or lists of (N_i, 2) arrays
        Pixel coordinates of the correspondences in image 1 and image 2 (any origin; the
        OpenCV output :attr:`FundamentalFit.F` refers to the same coordinates).  Leading
        axes are independent problems (they broadcast).  Lists of correspondence sets
        of different sizes are fitted as one padded batch (zero-weight padding, NaN
        residuals there; see :func:`geomfit.pad_ragged`).
    method : str, default "efns"
        ``efns`` (Kanatani & Sugaya (2007) sec. 4.4, with safeguards), ``direct`` (LM on the rank-2 form),
        or an unconstrained method (``ls``, ``taubin``, ``fns``, ...) followed by the
        rank enforcement ``rank``.
    f0 : float, default 600
        Scale constant of Kanatani's convention.
    weights : array_like, (..., N), optional
        Point weights (0 removes a correspondence); they count correspondences, as
        in :func:`geomfit.fit`.
    cov : array_like, (4, 4) or (..., N, 4, 4), optional
        Normalized covariance of ``(x, y, x', y')`` (default identity).
    errors : {"raise", "warn", "nan"}
    rank : {None, "svd", "optimal", "keep"}
        Rank-2 post-step for methods that do not enforce ``det F = 0`` themselves:
        ``"svd"`` (zero the smallest singular value, Kanatani & Sugaya (2007) footnote 9),
        ``"optimal"`` (Kanatani's optimal correction, docs/math.md §8.4) or ``"keep"``
        (no correction; ``F`` then has rank 3).  None: ``"svd"`` for unconstrained
        methods, nothing for constrained ones.  The correction is done in the frame the
        method ran in (normalized for invariant methods such as ``fns``, pixels with
        ``f0`` for ``ls``).
    tol, max_iter, u0, normalize_data, **options
        As in :func:`geomfit.fit`.
    backend : {"auto", "native", "numpy"}, default "auto"
        ``"auto"``: the compiled kernel where one exists (the methods of
        :data:`geomfit._native.FUNDAMENTAL_NATIVE_METHODS` with their options, the default
        ``normalize_data``), else the NumPy path; ``"native"`` insists on the kernel,
        ``"numpy"`` forces the NumPy path (the definition; both give u to 1e-9 and the same
        status).
    n_threads : int, optional
        Threads of the native kernel (default: all cores; small batches run on the calling
        thread).  Results are bit-identical for any thread count.

    Returns
    -------
    FundamentalFit
        ``u`` (..., 9) Kanatani's vector; ``F`` (..., 3, 3) OpenCV convention
        (``x2_h^T F x1_h = 0``, unit Frobenius norm); ``epipoles``; ``cost`` (J,
        pixels^2); ``residuals`` (Sampson distances, pixels); ``sigma`` (from J and
        ``N - 7``); ``cov``; ``status`` (DEGENERATE when the data do not determine F,
        e.g. a planar scene, see :func:`_planar_check`); ``_extra["recovered"]`` for
        ``efns``.

    Examples
    --------
    >>> import numpy as np, geomfit
    >>> from geomfit.synth.scenes import two_planes_scene
    >>> sc = two_planes_scene()
    >>> fit = geomfit.fit_fundamental(sc.x1, sc.x2)
    >>> bool(np.allclose(fit.F, sc.F, atol=1e-9))
    True
    >>> geomfit.fit_fundamental(sc.x1[:7], sc.x2[:7])
    Traceback (most recent call last):
        ...
    geomfit.errors.DegenerateInputError: efns: too few points (with non-zero weight) for the model
    """
    from .fit import _handle_errors, _pad_if_ragged

    if (type(x1) is np.ndarray and type(x2) is np.ndarray and weights is None and cov is None
            and u0 is None and not options and normalize_data is None
            and (backend == "auto" or backend == "native")):
        res = _native.quick_fundamental(x1, x2, method, _fundamental_model(f0), rank, tol,
                                        max_iter, errors, n_threads)
        if res is not None:
            if res._n_not_ok:
                _handle_errors(res, errors)
            return res
    s1, s2 = ragged_sets(x1, 2), ragged_sets(x2, 2)
    if s1 is not None or s2 is not None:  # correspondence sets of different sizes
        if s1 is None or s2 is None or len(s1) != len(s2):
            raise ShapeError("x1 and x2 must be lists of the same number of point sets")
        pairs = [as_correspondences(a, b) for a, b in zip(s1, s2)]
        data, weights = _pad_if_ragged(pairs, weights, cov, 4)
    else:
        data = as_correspondences(x1, x2)
    res = fit_correspondences(
        data, method, model=_fundamental_model(f0), weights=weights, cov=cov, errors="nan",
        rank=rank, tol=tol, max_iter=max_iter, u0=u0, normalize_data=normalize_data,
        backend=backend, n_threads=n_threads, **options,
    )
    if s1 is not None:  # padding of a ragged batch: no residuals there
        pad = ~np.isfinite(np.asarray(data)).all(axis=-1)
        if pad.any():
            res.residuals[pad] = np.nan
    _handle_errors(res, errors)
    return res


def fit_correspondences(
    data,
    method: str = "efns",
    *,
    model: FundamentalModel | None = None,
    weights=None,
    cov=None,
    errors: str = "raise",
    rank: str | None = None,
    tol: float = 1e-10,
    max_iter: int = 100,
    u0=None,
    normalize_data: bool | None = None,
    planar_check: bool = True,
    backend: str = "auto",
    n_threads: int | None = None,
    **options,
) -> FundamentalFit:
    """:func:`fit_fundamental` on stacked correspondences ``data`` (..., N, 4) =
    ``(x, y, x', y')`` (the robust final refit's entry point).

    :func:`geomfit.fit` of ``method``, the rank-2 post-step ``rank``, the zero-disparity
    test (every used correspondence with ``x = x'``: the two images are the same and F is
    undetermined; status DEGENERATE, ``_extra["zero_disparity"]``) and, with
    ``planar_check``, the homography test :func:`_planar_check`.  Other parameters as in
    :func:`fit_fundamental` (the native kernel does all of it where it covers the call).
    """
    from .fit import _handle_errors, fit

    if rank not in RANK_MODES:
        raise InvalidParameterError(f"rank must be one of {RANK_MODES}, got {rank!r}")
    spec = get_method(method)
    model = FundamentalModel() if model is None else model
    backend = _native.check_backend(backend)
    if backend != "numpy":
        kargs = _native.fundamental_kernel_args(spec.name, options, normalize_data)
        if kargs is not None:
            from ._validation import check_errors_mode, check_tol

            check_errors_mode(errors)
            tol, max_iter = check_tol(tol, max_iter)
            nthr = _native.check_threads(n_threads)
            mode = rank if rank is not None else (None if spec.constrained else "svd")
            res = _native.fit_fundamental_native(
                model, data, spec.name, kargs, weights=weights, cov=cov, tol=tol,
                max_iter=max_iter, u0=u0, rank=None if mode == "keep" else mode,
                n_threads=nthr, planar_check=planar_check,
            )
            _handle_errors(res, errors)
            return res
        if backend == "native":
            raise InvalidParameterError(
                f"no native kernel for fit_fundamental(method={spec.name!r}) with these options "
                f"(kernels: {', '.join(_native.FUNDAMENTAL_NATIVE_METHODS)}, their options, the "
                "default normalize_data); use backend='auto' or 'numpy'"
            )
    data = np.asarray(data, dtype=float)
    # (fit of a FundamentalModel makes a FundamentalFit: its result class follows the model)
    res = cast(FundamentalFit, fit(
        model, data, method, weights=weights, cov=cov, tol=tol, max_iter=max_iter, u0=u0,
        errors="nan", normalize_data=normalize_data, **options,
    ))
    constrained = spec.constrained or (
        method == "ml" and options.get("inner") in (None, "efns", "direct")
    )  # ``ml`` runs EFNS inside for a constrained model (methods/geometric.py)
    mode = rank if rank is not None else (None if constrained else "svd")
    if mode == "keep":
        mode = None
    if mode is not None:
        do_norm = spec.invariant if normalize_data is None else bool(normalize_data)
        with np.errstate(all="ignore"):
            res = _enforce_rank(res, model, data, weights, cov, mode, do_norm)
    with np.errstate(all="ignore"):
        res = _zero_disparity(res, data, weights)
        if planar_check:
            res = _planar_check(res, data, weights, cov)
    _handle_errors(res, errors)
    return res


_MODELS: dict = {}


def _fundamental_model(f0) -> FundamentalModel:
    """``FundamentalModel(f0)``, cached for the common scale constants (per-call overhead)."""
    m = _MODELS.get(f0) if type(f0) is float else None
    if m is None:
        m = FundamentalModel(f0=f0)
        if type(f0) is float and len(_MODELS) < 16:
            _MODELS[f0] = m
    return m


#: correspondences whose largest disparity ``|x - x'|`` is at most this times the extent
#: of the points have zero disparity (the robust loop's test, FundamentalEstimator)
ZERO_DISPARITY_RTOL = 1e-9


def _zero_disparity(res: FundamentalFit, data, weights) -> FundamentalFit:
    """Mark DEGENERATE (outputs NaN, ``_extra["zero_disparity"]``) the problems whose every
    used correspondence has zero disparity: ``x^T F x = 0`` for every skew-symmetric F,
    so F is undetermined (the generic degeneracy test usually says DEGENERATE already;
    this says why)."""
    x = np.asarray(data, dtype=float)
    bshape = np.asarray(res.status).shape
    xb = np.broadcast_to(x, bshape + x.shape[-2:])
    w = np.ones(xb.shape[:-1]) if weights is None else np.broadcast_to(np.asarray(weights, dtype=float), xb.shape[:-1])
    used = (w > 0) & np.isfinite(xb).all(axis=-1)
    z = np.where(used[..., None], xb, np.nan)
    disp = np.nanmax(np.where(used, np.max(np.abs(z[..., :2] - z[..., 2:]), axis=-1), -np.inf), axis=-1)
    ext = np.nanmax(np.where(used[..., None], z, -np.inf), axis=-2) - np.nanmin(
        np.where(used[..., None], z, np.inf), axis=-2)
    ext = np.max(np.where(np.isfinite(ext), ext, 0.0), axis=-1)
    st = np.array(res.status)
    zero = (np.sum(used, axis=-1) > 0) & (disp <= ZERO_DISPARITY_RTOL * ext) & (
        (st == int(Status.OK)) | (st == int(Status.MAX_ITER)) | (st == int(Status.DEGENERATE)))
    if not np.any(zero):
        return res
    st = np.where(zero, int(Status.DEGENERATE), st)
    base = res._cov_fn

    def cov_fn():
        out = np.array(base())
        out[zero] = np.nan
        return out

    nanv = zero[..., None]
    return FundamentalFit(
        u=np.where(nanv, np.nan, res.u), method=res.method, status=st, n_iter=res.n_iter,
        cost=np.where(zero, np.nan, res.cost), residuals=np.where(nanv, np.nan, res.residuals),
        sigma=np.where(zero, np.nan, res.sigma), model=res.model, _cov_fn=cov_fn,
        _extra=dict(res._extra, zero_disparity=zero),
    )


def _flat_inputs(model, data, weights, cov):
    """Flat points (P, N, 4), weights (P, N) (finite; rescaled as in :func:`geomfit.fit`,
    ``w_user = wfac w``), covariances and ``wfac`` (P,) or None."""
    from ._validation import as_point_cov, as_weights, rescale_weights

    bshape = data.shape[:-2]
    npts = data.shape[-2]
    pts = int(np.prod(bshape, dtype=int))
    xf = np.array(data.reshape(pts, npts, 4))
    w = np.ones(data.shape[:-1]) if weights is None else as_weights(weights, data.shape[:-1])
    wf = np.array(w.reshape(pts, npts))
    wf, wfac = rescale_weights(np.where(np.isfinite(wf), wf, 0.0))
    covf = None
    if cov is not None:
        pc = as_point_cov(cov, data.shape[:-1], 4)
        covf = np.array(pc.reshape(pts, npts, 4, 4))
    return xf, wf, covf, wfac


def _enforce_rank(res: FundamentalFit, model, data, weights, cov, mode: str, do_norm: bool):
    """Apply the rank-2 post-step to every usable problem and recompute J, the residuals,
    sigma and the covariance at the corrected ``u``."""
    from .fit import _reproduces, _user_vector
    from .methods._problem import build_problem
    from .methods._problem import normalized_cov as _normalized_cov
    from .methods.corrections_fundamental import optimal_correction, svd_correction

    bshape = res.status.shape
    n = 9
    xf, wf, covf, wfac = _flat_inputs(model, data, weights, cov)
    pts, npts = wf.shape
    status = np.array(res.status.reshape(pts))
    u_all = np.array(res.u.reshape(pts, n))
    good = np.flatnonzero((status == int(Status.OK)) | (status == int(Status.MAX_ITER)))
    cost = np.array(res.cost.reshape(pts))
    resid = np.array(res.residuals.reshape(pts, npts))
    base_cov = res._cov_fn
    if good.size == 0:
        return res
    xg = np.where(np.isfinite(xf[good]), xf[good], 0.0)
    wg = wf[good]  # (finite: _flat_inputs)
    cg = None if covf is None else np.where(np.isfinite(covf[good]), covf[good], np.eye(4))
    if do_norm:
        xn, kmat, scale = model.similarity_normalize(xg, wg)
    else:
        xn, kmat, scale = xg, np.broadcast_to(np.eye(n), (good.size, n, n)), np.ones(good.size)
    prob = build_problem(model, xn, wg, cg)
    un_fit = res._extra.get("u_norm")
    if do_norm and isinstance(un_fit, np.ndarray) and un_fit.shape == res.u.shape:
        # the fit's own normalized estimate (same normalization: the same data and
        # weights); mapping the user's u back through K^-1 loses every digit at extreme
        # scales (K's entries then span more than 1e16)
        un = np.array(un_fit.reshape(pts, n)[good])
    else:
        un = normalize(safe_solve(kmat, u_all[good][..., None])[0][..., 0])
    if mode == "svd":
        un = svd_correction(un)
    else:
        un, _ = optimal_correction(prob, un)
        un = svd_correction(un)  # round-off clean-up (a change of order 1e-16)
    s_dist, jcost = prob.sampson(un)
    ug, flip = _user_vector(model, kmat, un)
    rg = s_dist * (scale * flip)[:, None]
    rg = np.where(np.isfinite(xf[good]).all(axis=-1), rg, np.nan)
    # the corrected F is checked in the user's coordinates as the fit was (geomfit.fit)
    bad = ~np.isfinite(ug).all(axis=-1) | ~_reproduces(model, xg, wg, cg, ug, rg, scale * model.f0)
    unrep_fit = res._extra.get("unrepresentable")
    unrep = np.zeros(pts, dtype=bool) if unrep_fit is None else np.array(np.reshape(unrep_fit, pts))
    if bad.any():
        status[good[bad]] = int(Status.NUMERICAL)
        unrep[good[bad]] = True
        ug = np.where(bad[:, None], np.nan, ug)
        rg = np.where(bad[:, None], np.nan, rg)
        jcost = np.where(bad, np.nan, jcost)
    u_all[good] = ug
    cost[good] = jcost * scale**2
    resid[good] = rg
    # (cost and sum w in units of wfac; see geomfit.fit)
    sigma = sigma_hat(cost, np.sum(wf, axis=-1), model.dof, wfac)
    if wfac is not None:
        with np.errstate(over="ignore"):
            cost = cost * wfac

    def cov_fn():
        out = np.array(base_cov()).reshape(pts, n, n) if base_cov is not None else np.full((pts, n, n), np.nan)
        c = _normalized_cov(prob, un, model.dof)
        ku = np.einsum("pij,pj->pi", kmat, un)
        nku = np.linalg.norm(ku, axis=-1)
        uo = ku / nku[:, None]
        jac = (np.eye(n) - uo[:, :, None] * uo[:, None, :]) @ kmat / nku[:, None, None]
        # the sign of u was canonicalized: the covariance is sign invariant
        out[good] = jac @ c @ np.swapaxes(jac, -1, -2) / scale[:, None, None] ** 2
        if wfac is not None:
            out[good] /= wfac[good, None, None]
        out[status >= int(Status.TOO_FEW_POINTS)] = np.nan
        return out.reshape(bshape + (n, n))

    extra = dict(res._extra)
    extra["rank"] = mode
    if do_norm and isinstance(un_fit, np.ndarray) and un_fit.shape == res.u.shape:
        unf = np.array(un_fit.reshape(pts, n))
        unf[good] = np.where(bad[:, None], np.nan, un * flip[:, None])
        extra["u_norm"] = unf.reshape(res.u.shape)
    else:  # (corrected in the user's frame: the fit's normalized estimate is stale)
        extra.pop("u_norm", None)
    if unrep.any():
        extra["unrepresentable"] = unrep.reshape(bshape)
    return FundamentalFit(
        u=u_all.reshape(bshape + (n,)),
        method=res.method,
        status=status.reshape(bshape),
        n_iter=res.n_iter,
        cost=cost.reshape(bshape),
        residuals=resid.reshape(bshape + (npts,)),
        sigma=sigma.reshape(bshape),
        model=model,
        _cov_fn=cov_fn,
        _extra=extra,
    )


def homography_sampson_cost(
    data: np.ndarray, w: np.ndarray, cov: np.ndarray | None, f0: float, reweight: int = 0
) -> np.ndarray:
    """Sampson error ``J_H`` (pixels^2) of the best-fitting homography ``x' ~ H x``.

    ``J_H = sum_a w_a e_a^T (T_a V0_a T_a^T)^-1 e_a`` with ``e_a`` the two DLT
    residuals of ``H`` and ``T_a`` their Jacobian in ``(x, y, x', y')``; ``H`` from the
    DLT (similarity-normalized coordinates) followed by ``reweight`` steps of iterative
    reweighting with the weights ``(T_a V0_a T_a^T)^-1`` (they change ``J_H`` by less
    than 0.1% on the planar test scene, so the default is none).  Used by :func:`_planar_check`; ``data`` (P, N, 4).
    """
    model = FundamentalModel(f0=f0)
    xn, _, scale = model.similarity_normalize(data, w)
    if cov is None and reweight == 0:
        return _homography_cost_fast(xn, w, f0) * scale**2
    return _homography_cost_general(xn, w, cov, f0, reweight) * scale**2


def _homography_cost_fast(xn: np.ndarray, w: np.ndarray, f0: float) -> np.ndarray:
    """:func:`homography_sampson_cost` (normalized coordinates, no scale) for identity
    covariances and no reweighting, without per-point 2x9 / 2x4 matrices.

    The DLT matrix ``sum_a w_a (r1 r1^T + r2 r2^T)`` (rows ``r1 = (0, -f0 p, y' p)``,
    ``r2 = (f0 p, 0, -x' p)``, ``p = (x, y, f0)``) has the 3x3 blocks
    ``f0^2 S_1`` (diagonal blocks 0, 1), ``-f0 S_x'`` (0, 2), ``-f0 S_y'`` (1, 2) and
    ``S_{x'^2 + y'^2}`` (2, 2), with ``S_c = sum_a w_a c_a p_a p_a^T``; the residuals
    ``e = (-f0 (h_2, p) + y' (h_3, p), f0 (h_1, p) - x' (h_3, p))`` and their 2x2
    covariance ``T T^T`` are formed entry by entry.  Same values as the general path
    (to rounding).
    """
    from ._linalg import safe_eigh, sym

    x, y, xp, yp = np.moveaxis(xn, -1, 0)
    # unique products of p = (x, y, f0): p p^T entries
    pp = np.stack([x * x, x * y, f0 * x, y * y, f0 * y, np.full_like(x, f0 * f0)], -1)
    coef = np.stack([w, w * xp, w * yp, w * (xp * xp + yp * yp)], -2)  # (P, 4, N)
    s = coef @ pp  # (P, 4, 6)
    idx = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])
    sm3 = s[..., idx]  # (P, 4, 3, 3)
    pn = s.shape[0]
    m = np.zeros((pn, 3, 3, 3, 3))
    m[:, 0, :, 0, :] = f0 * f0 * sm3[:, 0]
    m[:, 1, :, 1, :] = f0 * f0 * sm3[:, 0]
    m[:, 0, :, 2, :] = -f0 * sm3[:, 1]
    m[:, 2, :, 0, :] = -f0 * sm3[:, 1]
    m[:, 1, :, 2, :] = -f0 * sm3[:, 2]
    m[:, 2, :, 1, :] = -f0 * sm3[:, 2]
    m[:, 2, :, 2, :] = sm3[:, 3]
    _, v, _ = safe_eigh(sym(m.reshape(pn, 9, 9)))
    h = v[..., :, 0].reshape(-1, 3, 3)
    q, _, okw = homography_sampson_terms(h[:, None], x, y, xp, yp, f0)  # (h: (P, 1, 3, 3))
    q = np.where(okw & (w > 0), q, 0.0)
    return np.sum(w * q, axis=-1)


def homography_sampson_terms(hc: np.ndarray, x, y, xp, yp, f0: float):
    """The squared Sampson distances ``q = e^T (T T^T)^-1 e`` of the matches ``(x, y) <->
    (x', y')`` to the homographies ``hc`` (..., 3, 3, broadcast against the points' shape:
    ``h[:, None]`` for (P, N) points), in coordinates scaled by ``f0`` (``p = (x, y, f0)``),
    ``e = (-f0 (h_2, p) + y' (h_3, p), f0 (h_1, p) - x' (h_3, p))`` the two transfer
    residuals and ``T`` their derivatives in ``(x, y, x', y')``.  Returns ``q``, the
    determinant of ``T T^T`` and where its inverse is finite (``q`` is meaningless
    elsewhere).  Used by :func:`homography_sampson_cost` and
    :func:`geomfit.robust.planes.homography_distances`."""
    hp0 = hc[..., 0, 0] * x + hc[..., 0, 1] * y + f0 * hc[..., 0, 2]
    hp1 = hc[..., 1, 0] * x + hc[..., 1, 1] * y + f0 * hc[..., 1, 2]
    hp2 = hc[..., 2, 0] * x + hc[..., 2, 1] * y + f0 * hc[..., 2, 2]
    e1 = -f0 * hp1 + yp * hp2
    e2 = f0 * hp0 - xp * hp2
    t00 = -f0 * hc[..., 1, 0] + yp * hc[..., 2, 0]
    t01 = -f0 * hc[..., 1, 1] + yp * hc[..., 2, 1]
    t10 = f0 * hc[..., 0, 0] - xp * hc[..., 2, 0]
    t11 = f0 * hc[..., 0, 1] - xp * hc[..., 2, 1]
    h22 = hp2 * hp2
    s00 = t00 * t00 + t01 * t01 + h22
    s11 = t10 * t10 + t11 * t11 + h22
    s01 = t00 * t10 + t01 * t11
    det = s00 * s11 - s01 * s01
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (s11 * e1 * e1 - 2.0 * s01 * e1 * e2 + s00 * e2 * e2) / det
        ok = np.isfinite(s11 / det) & np.isfinite(s01 / det) & np.isfinite(s00 / det)
    return q, det, ok


def _homography_cost_general(xn, w, cov, f0: float, reweight: int) -> np.ndarray:
    """General path of :func:`homography_sampson_cost` (any covariance, reweighting)."""
    x, y, xp, yp = np.moveaxis(xn, -1, 0)
    one = np.full_like(x, f0)
    z = np.zeros_like(x)
    pv = np.stack([x, y, one], -1)  # (P, N, 3)
    r1 = np.concatenate([np.stack([z, z, z], -1), -one[..., None] * pv, yp[..., None] * pv], -1)
    r2 = np.concatenate([one[..., None] * pv, np.stack([z, z, z], -1), -xp[..., None] * pv], -1)
    a = np.stack([r1, r2], -2)  # (P, N, 2, 9)
    from ._linalg import safe_eigh, sym

    v0 = np.eye(4) if cov is None else cov
    wmat = np.broadcast_to(np.eye(2), x.shape + (2, 2))
    for _ in range(reweight + 1):  # DLT, then iterative reweighting, W_a = (T_a V0_a T_a^T)^-1
        wa = (w[..., None, None] * wmat) @ a  # (P, N, 2, 9)
        pp, nn = a.shape[:2]
        m = np.swapaxes(a.reshape(pp, 2 * nn, 9), -1, -2) @ wa.reshape(pp, 2 * nn, 9)
        _, v, _ = safe_eigh(sym(m))
        h = v[..., :, 0].reshape(-1, 3, 3)
        hp = np.einsum("pij,pnj->pni", h, pv)  # (P, N, 3): H p
        t = np.zeros(x.shape + (2, 4))
        t[..., 0, 0] = -f0 * h[:, None, 1, 0] + yp * h[:, None, 2, 0]
        t[..., 0, 1] = -f0 * h[:, None, 1, 1] + yp * h[:, None, 2, 1]
        t[..., 0, 3] = hp[..., 2]
        t[..., 1, 0] = f0 * h[:, None, 0, 0] - xp * h[:, None, 2, 0]
        t[..., 1, 1] = f0 * h[:, None, 0, 1] - xp * h[:, None, 2, 1]
        t[..., 1, 2] = -hp[..., 2]
        sm = t @ v0 @ np.swapaxes(t, -1, -2)
        det = sm[..., 0, 0] * sm[..., 1, 1] - sm[..., 0, 1] * sm[..., 1, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.stack(
                [np.stack([sm[..., 1, 1], -sm[..., 0, 1]], -1), np.stack([-sm[..., 1, 0], sm[..., 0, 0]], -1)], -2
            ) / det[..., None, None]
        okw = np.isfinite(inv).all(axis=(-1, -2))
        wmat = np.where(okw[..., None, None], inv, 0.0)
    e = a @ h.reshape(-1, 1, 9, 1)  # (P, N, 2, 1)
    q = np.sum(e * (wmat @ e), axis=(-1, -2))
    q = np.where(w > 0, q, 0.0)
    return np.sum(w * q, axis=-1)


def _planar_check(res: FundamentalFit, data, weights, cov) -> FundamentalFit:
    """Mark DEGENERATE the problems whose F is not determined: the correspondences are
    explained by a homography (all scene points on one plane, or a pure rotation).

    With noise a planar scene does not make the moment matrix singular (the generic
    test of :func:`geomfit.fit` only catches the noise-free case).  If the points obey
    a homography, its Sampson error has ``E[J_H] = (2N - 8) sigma^2`` (2 constraints per
    point, 8 parameters) while ``J_F <= (N - 7) sigma^2``; for a non-planar scene ``J_H``
    grows with the depth relief while ``J_F`` does not.  A problem is DEGENERATE when
    ``J_H < PLANAR_RATIO (2N - 8) / (N - 7) J_F`` (``PLANAR_RATIO = 2``), a heuristic in
    the spirit of Kanatani's geometric AIC (IJCV 26(3), 1998).  Measured (200 trials
    each): a planar 64-point scene gives ``J_H / J_F`` of at most 4.04 at sigma = 0.1,
    0.5 and 3 (threshold 4.2: all 600 flagged); the two-plane and sphere scenes of Kanatani & Sugaya (2007)
    give at least 35 and 12.9 at sigma = 3 px (none flagged).  Near-planar scenes at
    large noise are flagged too (their F is not determined either).  ``J_H`` is :func:`homography_sampson_cost`;
    ``_extra["homography_cost"]`` keeps it, ``_extra["planar"]`` which problems it flagged.
    """
    st = np.array(res.status)
    usable = (st == int(Status.OK)) | (st == int(Status.MAX_ITER))
    if not np.any(usable):
        return res
    xf, wf, covf, wfac = _flat_inputs(res.model, data, weights, cov)
    fl = np.flatnonzero(usable.reshape(-1))
    xg = np.where(np.isfinite(xf[fl]), xf[fl], 0.0)
    wg = wf[fl]  # (finite: _flat_inputs)
    cg = None if covf is None else np.where(np.isfinite(covf[fl]), covf[fl], np.eye(4))
    jh_flat = np.full(usable.size, np.nan)
    jh_flat[fl] = homography_sampson_cost(xg, wg, cg, res.model.f0)
    # (all in units of wfac for rescaled weights: J_H, J_F and the counted points)
    c8, c7 = (8.0, 7.0) if wfac is None else (8 / wfac, 7 / wfac)
    nw = np.sum(wf, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        thr = (PLANAR_RATIO * (2 * nw - c8) / (nw - c7)).reshape(st.shape)
    jf = np.asarray(res.cost) if wfac is None else np.asarray(res.cost) / wfac.reshape(st.shape)
    jh = jh_flat.reshape(st.shape)
    with np.errstate(over="ignore"):
        jh_user = jh if wfac is None else jh * wfac.reshape(st.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        bad = usable & (jh < thr * jf)
    if np.any(bad):
        # The test is about the data, not the method: a method far from the minimum of
        # J (LS + SVD at large noise) inflates J_F.  Re-test the candidates against the
        # smallest Sampson error any F attains, bounded below by the unconstrained FNS
        # minimum (no rank constraint), so that only truly homography-like data fail.
        cand = np.flatnonzero(bad.reshape(-1))
        xc = np.where(np.isfinite(xf[cand]), xf[cand], 0.0)
        wc = wf[cand]
        cc = None if covf is None else np.where(np.isfinite(covf[cand]), covf[cand], np.eye(4))
        from .fit import fit

        ref = fit(res.model, xc, "fns", weights=wc, cov=cc, errors="nan")
        jmin = np.fmin(np.asarray(ref.cost), jf.reshape(-1)[cand])  # (wc: rescaled)
        keep_bad = jh.reshape(-1)[cand] < thr.reshape(-1)[cand] * jmin
        flat_bad = np.zeros(bad.size, dtype=bool)
        flat_bad[cand[keep_bad]] = True
        bad = flat_bad.reshape(bad.shape)
    if not np.any(bad):
        return FundamentalFit(**{**_fields(res), "_extra": dict(res._extra, homography_cost=jh_user,
                                                               planar=np.zeros(st.shape, dtype=bool))})
    st = np.where(bad, int(Status.DEGENERATE), st)
    nanv = bad[..., None]
    base = res._cov_fn

    def cov_fn():
        out = np.array(base())
        out[bad] = np.nan
        return out

    return FundamentalFit(
        u=np.where(nanv, np.nan, res.u),
        method=res.method,
        status=st,
        n_iter=res.n_iter,
        cost=np.where(bad, np.nan, res.cost),
        residuals=np.where(nanv, np.nan, res.residuals),
        sigma=np.where(bad, np.nan, res.sigma),
        model=res.model,
        _cov_fn=cov_fn,
        _extra=dict(res._extra, homography_cost=jh_user, planar=bad),
    )


def _fields(res: FundamentalFit) -> dict:
    return {
        "u": res.u, "method": res.method, "status": res.status, "n_iter": res.n_iter,
        "cost": res.cost, "residuals": res.residuals, "sigma": res.sigma, "model": res.model,
        "_cov_fn": res._cov_fn,
    }
