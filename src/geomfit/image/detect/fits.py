"""Batched conic fits of groups of edge points, and the merge test.

Every fit of the detector goes through :func:`fit_groups` / :func:`fit_batch`: the
groups (index arrays into the edge points) are padded into one ``(G, L, 2)`` batch with
zero weights and fitted by one :func:`geomfit.fit_conic` call (the native kernel fits
the whole batch in one call).  In: index groups and the edge points; out: the batch's
:class:`~geomfit.result.ConicFit` and RMS residuals.
"""

from __future__ import annotations

import numpy as np

from .. import _kernels
from .conics import F0, ellipses_of, valid_conic

__all__ = ["padded", "padded_numpy", "fit_batch", "rms", "line_rms", "unbiased", "final_fit", "correlation_length",
           "loc_noise", "merge_limit", "max_residual", "check_groups", "check_groups_numpy"]


def padded(groups: list[np.ndarray], xy: np.ndarray, max_points: int | None = None):
    """(G, L, 2) points and (G, L) weights of index groups (strided down to
    ``max_points``: the points at ``round(linspace(0, n - 1, max_points))``).

    The native kernel (:func:`geomfit.image._kernels.padded`) when there is one, else
    :func:`padded_numpy` (the same arrays)."""
    fast = _kernels.padded(groups, xy, max_points)
    return fast if fast is not None else padded_numpy(groups, xy, max_points)


def padded_numpy(groups: list[np.ndarray], xy: np.ndarray, max_points: int | None = None):
    """:func:`padded` in NumPy (the reference of the native kernel)."""
    sizes = np.array([g.size for g in groups], dtype=np.int64)
    n_sel = sizes if max_points is None else np.minimum(sizes, max_points)
    lmax = max(int(n_sel.max(initial=0)), 5)
    pts = np.zeros((len(groups), lmax, 2))
    w = np.zeros((len(groups), lmax))
    total = int(n_sel.sum())
    if total == 0:
        return pts, w
    flat = np.concatenate(groups)
    row = np.repeat(np.arange(len(groups)), n_sel)
    col = np.arange(total) - np.repeat(np.cumsum(n_sel) - n_sel, n_sel)
    local = col
    big = sizes > n_sel
    if big.any():  # np.linspace's values: i * ((n - 1) / (m - 1)), the last one exact
        step = np.where(big, (sizes - 1) / np.maximum(n_sel - 1, 1), 1.0)
        strided = np.round(col * step[row]).astype(np.int64)
        strided = np.where((col == n_sel[row] - 1) & (n_sel[row] > 1), sizes[row] - 1, strided)
        local = np.where(big[row], strided, col)
    at = row * lmax + col  # (one flat scatter: 3-4x faster than pts[row, col] = ...)
    pts.reshape(-1, 2)[at] = xy[flat[np.repeat(np.cumsum(sizes) - sizes, n_sel) + local]]
    w.reshape(-1)[at] = 1.0
    return pts, w


def fit_batch(pts: np.ndarray, w: np.ndarray, method: str):
    """One :func:`geomfit.fit_conic` call on a padded batch (failures as NaN + status);
    for the float64 arrays the detector makes, straight on the kernel
    (:func:`geomfit._native.fit_conic_prepared`: the same call without the façade's
    checks and copies, ~40 us a batch)."""
    from ... import _native, fit_conic
    from ...fit import _conic_model

    model = _conic_model(F0)
    if (_native.has_kernel(model, method, {}, None) and pts.dtype == np.float64 and w.dtype == np.float64
            and pts.ndim == 3 and pts.shape[-1] == 2 and w.shape == pts.shape[:-1] and pts.flags.c_contiguous
            and w.flags.c_contiguous and bool((w >= 0).all())):
        try:
            return _native.fit_conic_prepared(model, pts, w, method)
        except ImportError:  # (no compiled core: the façade's NumPy path)
            pass
    return fit_conic(pts, method=method, weights=w, errors="nan", f0=F0)


def rms(res: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(G,) weighted RMS of padded residuals (G, L)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return _rms_of(np.where(w > 0, res, 0.0), w)


def _rms_of(r: np.ndarray, w: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(np.sum(w * r * r, -1) / np.maximum(np.sum(w, -1), 1))


def fit_rms(fit, w: np.ndarray) -> np.ndarray:
    """RMS residual of a batch fit (non-finite residuals count as 0): :func:`rms` of them,
    both masks in one pass."""
    res = fit.residuals
    with np.errstate(invalid="ignore"):
        return _rms_of(np.where((w > 0) & np.isfinite(res), res, 0.0), w)


def line_rms(pts: np.ndarray, w: np.ndarray) -> np.ndarray:
    """RMS distance of padded point sets to their total-least-squares lines."""
    sw = np.maximum(w.sum(-1), 1.0)
    c = np.sum(w[..., None] * pts, -2) / sw[:, None]
    d = (pts - c[:, None, :]) * np.sqrt(w)[..., None]
    cov = np.swapaxes(d, -1, -2) @ d / sw[:, None, None]
    return np.sqrt(np.clip(np.linalg.eigvalsh(cov)[:, 0], 0.0, None))


def unbiased(pts: np.ndarray, u: np.ndarray, sigma: float) -> np.ndarray:
    """(G, N, 2) padded points moved outward along the normal of the ellipse ``u`` (G, 6)
    by the curvature bias ``sigma^2 kappa / 2`` of smoothed edges (``kappa`` the ellipse's
    curvature there; groups whose conic is not an ellipse are left as they are)."""
    c, sa, ang, _ = ellipses_of(u)
    ok = np.isfinite(sa).all(-1) & np.isfinite(c).all(-1)
    a = np.where(ok, sa[:, 0], 1.0)[:, None]
    b = np.where(ok, sa[:, 1], 1.0)[:, None]
    cx, cy = np.where(ok, c[:, 0], 0.0)[:, None], np.where(ok, c[:, 1], 0.0)[:, None]
    ct, st = np.cos(np.where(ok, ang, 0.0))[:, None], np.sin(np.where(ok, ang, 0.0))[:, None]
    dx, dy = pts[..., 0] - cx, pts[..., 1] - cy
    t = np.arctan2((-st * dx + ct * dy) / b, (ct * dx + st * dy) / a)
    sn, cs = np.sin(t), np.cos(t)
    kappa = a * b / (a * a * sn * sn + b * b * cs * cs) ** 1.5
    nx, ny = cs / a, sn / b
    nn = np.hypot(nx, ny)
    nx, ny = (ct * nx - st * ny) / nn, (st * nx + ct * ny) / nn
    shift = np.where(ok[:, None], 0.5 * sigma * sigma * kappa, 0.0)
    return pts + shift[..., None] * np.stack([nx, ny], -1)


def final_fit(groups, xy: np.ndarray, blur: float, method: str, sigma: float):
    """Batched final fit of index groups into ``xy`` and the RMS residual of each group
    (non-ellipses are rejected by the caller).

    The fit is done twice: the second time on the edge points moved outward along the
    normal by ``sigma^2 kappa / 2`` (``kappa`` the curvature of the first fit there):
    Gaussian smoothing moves the gradient maximum of a curved edge towards its centre of
    curvature by that amount (first order in ``sigma kappa``), which otherwise shrinks
    elongated ellipses along their major axis (~0.1 px at a/b = 2, a = 60, sigma = 1.5).
    In a blurred image the blur adds to the smoothing: ``sigma^2 + blur^2``
    (:func:`geomfit.image.edges.edge_blur`).
    """
    pts, wts = padded(groups, xy)
    fit1 = fit_batch(pts, wts, "hyper_ls")
    pts = unbiased(pts, fit1.u, np.hypot(sigma, blur))  # the image's own blur too
    fit = fit_batch(pts, wts, method)
    return fit, fit_rms(fit, wts)


def correlation_length(sigma: float) -> float:
    """Number of consecutive edge points (1 px apart) whose position errors are correlated
    by the Gaussian smoothing: ``2 sqrt(pi) sigma`` (the equivalent width of the squared
    Gaussian kernel), at least 1.  The fit's covariance treats points as independent; the
    reported standard errors are multiplied by the square root of this factor (effective
    number of independent points ``N / factor``)."""
    return max(1.0, 2.0 * np.sqrt(np.pi) * float(sigma))


def loc_noise(groups, ep, p) -> np.ndarray:
    """(G,) expected RMS localization error (pixels) of the edge points of each index group
    due to the image noise: ``p.loc_factor sigma g_n / |grad|`` per point (``g_n`` the
    gradient-noise std ``ep.grad_noise``; for a smoothed step edge the position error is
    ``sqrt(3/8) noise / contrast`` = ``sqrt(3/2) sigma g_n / |grad|``).  Zeros where
    ``ep.grad_noise`` is 0 (not noise-limited)."""
    gn = float(getattr(ep, "grad_noise", 0.0))
    if gn <= 0 or not len(groups):
        return np.zeros(len(groups))
    inv2 = 1.0 / np.maximum(ep.strength, 1e-12) ** 2
    return np.array([p.loc_factor * ep.sigma * gn * np.sqrt(inv2[g].mean()) if g.size else 0.0
                     for g in groups])


def merge_limit(pooled, loc, p):
    """Merge-test limit: ``p.merge_ratio`` times the pooled RMS of the arcs (at least
    ``p.loc_pool`` times the expected localization noise ``loc``, see :func:`loc_noise`:
    short arcs fitted alone absorb most of the correlated noise), ``p.merge_floor`` in
    quadrature, capped at the residual limit :func:`max_residual`."""
    pooled = np.maximum(pooled, p.loc_pool * loc)
    return np.minimum(np.sqrt((p.merge_ratio * pooled) ** 2 + p.merge_floor**2), max_residual(loc, p))


def max_residual(loc, p):
    """The residual limit: ``p.max_residual``, at least ``p.loc_residual`` times the
    expected localization noise."""
    return np.maximum(p.max_residual, p.loc_residual * np.asarray(loc))


def check_groups(groups, pooled, ep, p, min_axis, max_axis, want_ratio=False):
    """The merge test: fit each index group (HyperLS, at most ``p.group_fit_points``
    points); ok where the fit is a valid conic with RMS within :func:`merge_limit` of the
    ``pooled`` RMS of its arcs and ``p.group_within`` of the points within ``p.tol``.
    Returns ``ok, u, cov`` (``cov`` zeros unless ``p.band_nsig`` > 0) or, with
    ``want_ratio``, ``ok, u, rms / limit``."""
    loc = loc_noise(groups, ep, p)
    if p.band_nsig <= 0:  # the kernel: the same test in one call (no covariances)
        fast = _kernels.merge_test(groups, ep.xy, p.group_fit_points, np.broadcast_to(pooled, (len(groups),)), loc,
                                   (p.tol, p.group_within, min_axis, max_axis, p.merge_ratio, p.merge_floor,
                                    p.loc_pool, p.loc_residual, p.max_residual), F0)
        if fast is not None:
            okv, u, ratio = fast
            return (okv, u, ratio) if want_ratio else (okv, u, np.zeros(u.shape + (u.shape[-1],)))
    return check_groups_numpy(groups, pooled, loc, ep, p, min_axis, max_axis, want_ratio)


def check_groups_numpy(groups, pooled, loc, ep, p, min_axis, max_axis, want_ratio=False):
    """:func:`check_groups` in NumPy (the reference of the native kernel
    :func:`geomfit.image._kernels.merge_test`), ``loc`` the groups' :func:`loc_noise`."""
    pts, wts = padded(groups, ep.xy, max_points=p.group_fit_points)
    fit = fit_batch(pts, wts, "hyper_ls")
    u = fit.u
    okv = valid_conic(u, min_axis, max_axis)
    r = fit_rms(fit, wts)
    with np.errstate(invalid="ignore"):  # (a non-finite residual is not within tol)
        within = np.sum((np.abs(fit.residuals) <= p.tol) * wts, -1) / np.maximum(wts.sum(-1), 1)
    limit = merge_limit(pooled, loc, p)
    okv &= (r <= limit) & (within >= p.group_within)
    if want_ratio:
        return okv, u, r / limit
    if p.band_nsig > 0:
        cov = np.where(np.isfinite(fit.cov), fit.cov, 0.0)
    else:  # the band is off: skip the covariances
        cov = np.zeros(u.shape + (u.shape[-1],))
    return okv, u, cov
