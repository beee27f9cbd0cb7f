"""Error bars of fitted ellipses: centre, semi-axes, angle, a confidence region for the
centre and a confidence band for the curve.

Everything starts from the first-order covariance of the unit conic vector of one
data set, ``V[u] = sigma_hat^2 (sum_a W_a (P_u xi_a)(P_u xi_a)^T)^-_5`` (docs/math.md §9;
:attr:`geomfit.FitResult.cov`), with ``sigma_hat^2 = J / (N - 5)``.  It is propagated
linearly (delta method) through analytic Jacobians:

* the geometric parameters ``g = (cx, cy, a, b, theta)`` (centre, semi-major and
  semi-minor axes, major-axis angle): :func:`ellipse_jacobian`, :func:`ellipse_cov`;
* the Sampson (first-order geometric) distance of a point ``x`` to the conic,
  ``d(x; u) = (u, xi(x)) / sqrt((u, V0[xi(x)] u))``: :class:`CurveBand`.

Because ``sigma`` is estimated from the residuals with ``N - 5`` degrees of freedom,
the regions use Student's t and Fisher's F instead of the normal and chi-square laws:

* centre (:class:`CenterRegion`): ``{c : (c - c_hat)^T V[c]^{-1} (c - c_hat) <= 2 F_{2, N-5}(level)}``;
* curve (:class:`CurveBand`): the points ``x`` with ``|d(x; u_hat)| <= t_{N-5}((1 + level)/2) sd[d(x)]``
  (pointwise), or with the Scheffe multiplier ``sqrt(5 F_{5, N-5}(level))``
  (``simultaneous=True``: it covers the whole true curve at once with probability at
  least ``level``, to first order).

These are first-order (Wald-type) regions.  They are calibrated when the noise is
small compared with the arc's curvature; on short arcs the centre is a strongly
nonlinear function of ``u`` and the Wald ellipse undercovers as noise grows.  The
**profile-likelihood** region :class:`ProfileCenterRegion` (``fit.center_region(points=x)``)
tests "the centre is c" by the F test of two linear restrictions on ``u`` (the
conics with centre ``c`` are a linear subspace), which linearizes nothing but ``J``
itself, and stays calibrated.  Measured coverage of the true centre by the nominal
95% regions, seed-003 setup (31 points on a quarter of the 100 x 50 ellipse), 2,000
trials, FNS (in brackets HyperLS):

=====  ===============  ===============  ======================
sigma  Wald             profile          curve band (pointwise)
=====  ===============  ===============  ======================
0.1    0.946 (0.935)    0.952 (0.952)    0.950 (0.947)
0.2    0.936 (0.925)    0.951 (0.951)    0.949 (0.947)
0.3    0.919 (0.900)    0.950 (0.950)    0.949 (0.946)
0.5    0.881 (0.847)    0.947 (0.947)    0.947 (0.944)
=====  ===============  ===============  ======================

(``fit.cov`` is the KCR-type covariance of an optimal estimator; for HyperLS it is a
lower bound, hence its lower Wald coverage.  The profile region is that of the
Sampson minimizer whatever the method.  It assumes identity point covariances.)  Szpak, Chojnacki and van den Hengel (J. Math. Imaging Vis. 52, 2015)
propagate the covariance of their guaranteed ellipse fit to the geometric parameters
in the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._linalg import safe_eigh, safe_solve, sym

__all__ = [
    "ellipse_jacobian",
    "ellipse_cov",
    "residual_dof",
    "CenterRegion",
    "CurveBand",
    "center_region",
    "curve_band",
    "ProfileCenterRegion",
    "profile_center_region",
    "sampson_distance",
]


def _parts(u: np.ndarray, f0: float):
    """``Q`` (..., 2, 2), ``b = f0 (D, E)`` (..., 2), ``F~ = f0^2 F`` (...)."""
    a, b, c, d, e, f = np.moveaxis(u, -1, 0)
    q = np.stack([np.stack([a, b], -1), np.stack([b, c], -1)], -2)
    return q, f0 * np.stack([d, e], -1), f0 * f0 * f


_UNIT_PARTS: dict = {}


def _unit_parts(f0: float):
    """``_parts(np.eye(6), f0)`` (read-only, cached per ``f0``: the same arrays)."""
    key = float(f0)
    got = _UNIT_PARTS.get(key)
    if got is None:
        got = _parts(np.eye(6), key)
        for a in got:
            a.flags.writeable = False
        if len(_UNIT_PARTS) > 16:
            _UNIT_PARTS.clear()
        _UNIT_PARTS[key] = got
    return got


def ellipse_jacobian(u: np.ndarray, f0: float = 600.0) -> np.ndarray:
    """Jacobian ``d(cx, cy, a, b, theta) / du`` (..., 5, 6) of the geometric parameters.

    Analytic (first-order perturbation of the centre ``c = -Q^{-1} f0 (D, E)``, of
    ``k = c^T Q c - f0^2 F`` and of the eigen-decomposition of ``S = Q / k``, whose
    eigenvalues are ``1/a^2 <= 1/b^2``, ``theta`` the direction of the first
    eigenvector).  The parameters are homogeneous of degree 0 in ``u``, so the
    Jacobian annihilates ``u``.  NaN unless ``u`` is a real ellipse; the ``theta`` row
    is infinite for a circle (undefined angle).
    """
    from .models.conic import conic_to_ellipse

    u = np.asarray(u, dtype=float)
    cen, semi, ang, _ = conic_to_ellipse(u, f0)
    q, bvec, _ = _parts(u, f0)
    with np.errstate(all="ignore"):
        kk = np.einsum("...i,...ij,...j->...", cen, q, cen) - f0 * f0 * u[..., 5]
        qf = np.where(np.isfinite(q), q, np.eye(2))
        qdet = qf[..., 0, 0] * qf[..., 1, 1] - qf[..., 0, 1] * qf[..., 1, 0]
        qadj = np.stack(
            [np.stack([qf[..., 1, 1], -qf[..., 0, 1]], -1), np.stack([-qf[..., 1, 0], qf[..., 0, 0]], -1)], -2
        )
        qinv = qadj / qdet[..., None, None]  # NaN/inf for a singular Q (not an ellipse)
    del bvec
    ct, st = np.cos(ang), np.sin(ang)
    v1 = np.stack([ct, st], -1)
    v2 = np.stack([-st, ct], -1)
    lam1 = 1.0 / semi[..., 0] ** 2
    lam2 = 1.0 / semi[..., 1] ** 2
    # derivatives of (Q, b, F~) with respect to each u_i, as (6, ...) stacks
    dq, db, dfv = _unit_parts(f0)  # (6, 2, 2), (6, 2), (6,)
    with np.errstate(all="ignore"):
        # dc = -Q^{-1} (dQ c + db)
        dqc = np.einsum("kij,...j->...ki", dq, cen)  # (..., 6, 2)
        dc = -np.einsum("...ij,...kj->...ki", qinv, dqc + db)  # (..., 6, 2)
        # dk = -c^T dQ c - 2 c^T db - dF~
        dk = -np.einsum("...i,...ki->...k", cen, dqc) - 2 * np.einsum("...i,ki->...k", cen, db) - dfv
        # dS = dQ / k - Q dk / k^2
        ds = dq / kk[..., None, None, None] - q[..., None, :, :] * (dk / kk[..., None] ** 2)[..., None, None]
        s11 = np.einsum("...i,...kij,...j->...k", v1, ds, v1)
        s22 = np.einsum("...i,...kij,...j->...k", v2, ds, v2)
        s21 = np.einsum("...i,...kij,...j->...k", v2, ds, v1)
        da = -0.5 * lam1[..., None] ** -1.5 * s11
        dbb = -0.5 * lam2[..., None] ** -1.5 * s22
        dth = s21 / (lam1 - lam2)[..., None]
    jac = np.stack([dc[..., 0], dc[..., 1], da, dbb, dth], -2)  # (..., 5, 6)
    ok = np.isfinite(semi).all(axis=-1)
    return np.where(ok[..., None, None], jac, np.nan)


def ellipse_cov(u: np.ndarray, cov_u: np.ndarray, f0: float = 600.0) -> np.ndarray:
    """Covariance (..., 5, 5) of ``(cx, cy, a, b, theta)`` from that of ``u`` (..., 6, 6)."""
    jac = ellipse_jacobian(u, f0)
    with np.errstate(all="ignore"):
        return sym(jac @ cov_u @ np.swapaxes(jac, -1, -2))


def residual_dof(fit) -> np.ndarray:
    """Residual degrees of freedom ``N - 5`` of each problem (``N`` the sum of weights).

    Recovered as ``J / sigma_hat^2``; where ``sigma_hat`` is 0 or NaN, the number of
    finite residuals minus the model's degrees of freedom.
    """
    dof_model = fit.model.dof
    with np.errstate(divide="ignore", invalid="ignore"):
        dof = fit.cost / fit.sigma**2
    count = np.sum(np.isfinite(fit.residuals), axis=-1) - dof_model
    return np.where(np.isfinite(dof) & (fit.sigma > 0), np.round(dof, 9), count).astype(float)


def sampson_distance(u: np.ndarray, points: np.ndarray, f0: float = 600.0, grad: bool = False):
    """Signed Sampson distance ``d = (u, xi(x)) / sqrt((u, V0[xi(x)] u))`` (pixels) of
    points ``(..., K, 2)`` to conics ``u`` (..., 6) (identity point covariance), and with
    ``grad=True`` its gradient ``dd/du`` (..., K, 6)."""
    u = np.asarray(u, dtype=float)
    x = np.asarray(points, dtype=float)
    q, bvec, fv = _parts(u, f0)
    nrm = np.einsum("...ij,...kj->...ki", q, x) + bvec[..., None, :]  # Q x + b
    poly = np.einsum("...ki,...ki->...k", x, nrm - bvec[..., None, :]) + 2 * np.einsum(
        "...ki,...i->...k", x, bvec
    ) + fv[..., None]
    s = 2 * np.linalg.norm(nrm, axis=-1)  # sqrt((u, V0[xi] u)) = 2 ||Q x + b||
    with np.errstate(divide="ignore", invalid="ignore"):
        d = poly / s
    if not grad:
        return d
    px, py = x[..., 0], x[..., 1]
    xi = np.stack(
        [px * px, 2 * px * py, py * py, 2 * f0 * px, 2 * f0 * py, np.full_like(px * py, f0 * f0)], -1
    )
    # (u, V0 u) = 4 ||Q x + b||^2; its gradient: 8 (Q x + b)^T d(Q x + b)/du
    nx, ny = nrm[..., 0], nrm[..., 1]
    z = np.zeros_like(nx)
    dvu = 8 * np.stack([nx * px, nx * py + ny * px, ny * py, nx * f0 + z, ny * f0 + z, z], -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = xi / s[..., None] - (poly / s**3)[..., None] * 0.5 * dvu
    return d, g


@dataclass(frozen=True)
class CenterRegion:
    """Confidence region for the centre: ``(c - center)^T cov^{-1} (c - center) <= threshold``.

    Attributes
    ----------
    center : (B, 2) estimated centre
    cov : (B, 2, 2) its covariance (``sigma_hat^2`` included)
    threshold : (B,) ``2 F_{2, dof}(level)``
    level : float
    dof : (B,) residual degrees of freedom ``N - 5``
    """

    center: np.ndarray
    cov: np.ndarray
    threshold: np.ndarray
    level: float
    dof: np.ndarray

    def mahalanobis2(self, points) -> np.ndarray:
        """Squared Mahalanobis distance of ``points`` (..., 2) (broadcast against (B, 2))."""
        p = np.asarray(points, dtype=float)
        d = p - self.center
        with np.errstate(all="ignore"):
            a, b, c = self.cov[..., 0, 0], self.cov[..., 0, 1], self.cov[..., 1, 1]
            det = a * c - b * b
            return (c * d[..., 0] ** 2 - 2 * b * d[..., 0] * d[..., 1] + a * d[..., 1] ** 2) / det

    def contains(self, points) -> np.ndarray:
        """(B...) bool: whether ``points`` (..., 2), broadcast against (B, 2), lie inside."""
        with np.errstate(invalid="ignore"):
            return self.mahalanobis2(points) <= self.threshold

    def semi_axes(self) -> np.ndarray:
        """(B, 2) semi-axes of the region's ellipse (major first)."""
        w, _, _ = safe_eigh(self.cov)
        return np.sqrt(np.clip(w[..., ::-1], 0, None) * self.threshold[..., None])

    def boundary(self, n: int = 100) -> np.ndarray:
        """(B, n, 2) points on the boundary of the region (for plotting)."""
        t = np.linspace(0, 2 * np.pi, n)
        w, v, _ = safe_eigh(self.cov)
        r = v * np.sqrt(np.clip(w, 0, None) * self.threshold[..., None])[..., None, :]
        circ = np.stack([np.cos(t), np.sin(t)], -1)
        return self.center[..., None, :] + np.einsum("...ij,kj->...ki", r, circ)


@dataclass(frozen=True)
class CurveBand:
    """Confidence band of the fitted curve.

    The band is the set of points ``x`` whose signed Sampson distance to the fitted
    conic is within the interval, ``|d(x; u_hat)| <= multiplier * sd[d(x; u_hat)]``,
    ``sd`` from the first-order covariance of ``u``: for every point ``x`` of the
    true curve, ``d(x; u_hat) = -(dd/du) Du`` to first order, so the band covers it
    with probability ``level`` (pointwise; with ``simultaneous=True`` the Scheffe
    multiplier makes the coverage of the whole curve at least ``level``).

    Attributes
    ----------
    u : (B, 6), cov_u : (B, 6, 6), f0 : float
    multiplier : (B,) ``t_{dof}((1 + level) / 2)`` or ``sqrt(5 F_{5, dof}(level))``
    level : float
    simultaneous : bool
    """

    u: np.ndarray
    cov_u: np.ndarray
    f0: float
    multiplier: np.ndarray
    level: float
    simultaneous: bool = False

    def _batch_points(self, points) -> np.ndarray:
        p = np.asarray(points, dtype=float)
        if p.ndim < 2 or p.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., K, 2), got {p.shape}")
        return p

    def distance(self, points) -> np.ndarray:
        """Signed Sampson distance (B, K) of ``points`` ((K, 2) or (B, K, 2)) to the fit."""
        return sampson_distance(self.u, self._batch_points(points), self.f0)

    def halfwidth(self, points) -> np.ndarray:
        """``multiplier * sd[d(x)]`` (B, K) at ``points`` ((K, 2) or (B, K, 2))."""
        _, g = sampson_distance(self.u, self._batch_points(points), self.f0, grad=True)
        var = np.einsum("...ki,...ij,...kj->...k", g, self.cov_u, g)
        return self.multiplier[..., None] * np.sqrt(np.clip(var, 0, None))

    def contains(self, points) -> np.ndarray:
        """(B, K) bool: ``points`` lie in the band."""
        with np.errstate(invalid="ignore"):
            return np.abs(self.distance(points)) <= self.halfwidth(points)

    def boundary(self, n: int = 200) -> tuple[np.ndarray, np.ndarray]:
        """Inner and outer boundary curves, each (B, n, 2), for plotting.

        The fitted ellipse is sampled at ``n`` equally spaced parameter values and
        each point moved by ``-/+ halfwidth`` along the unit normal (the gradient of
        the conic, pointing outwards).
        """
        from .models.conic import conic_to_ellipse

        c, s, a, _ = conic_to_ellipse(self.u, self.f0)
        t = np.linspace(0, 2 * np.pi, n)
        ca, sa = np.cos(a)[..., None], np.sin(a)[..., None]
        ex = s[..., 0:1] * np.cos(t)
        ey = s[..., 1:2] * np.sin(t)
        pts = np.stack([c[..., 0:1] + ca * ex - sa * ey, c[..., 1:2] + sa * ex + ca * ey], -1)
        q, bvec, _ = _parts(self.u, self.f0)
        nrm = np.einsum("...ij,...kj->...ki", q, pts) + bvec[..., None, :]
        sign = np.sign(self.u[..., 0] + self.u[..., 2])[..., None, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            nrm = sign * nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
        h = self.halfwidth(pts)[..., None]
        return pts - h * nrm, pts + h * nrm


def center_region(fit, level: float = 0.95, dof=None) -> CenterRegion:
    """Confidence region of level ``level`` for the centre of fitted ellipses.

    ``{c : (c - c_hat)^T V[c]^{-1} (c - c_hat) <= 2 F_{2, N-5}(level)}``, ``V[c]`` the
    propagated covariance (:func:`ellipse_cov`, ``sigma_hat^2`` included): since
    ``sigma`` is estimated with ``N - 5`` degrees of freedom, the quadratic form over 2
    is F(2, N - 5)-distributed to first order.
    """
    from scipy import stats

    _check_level(level)
    dof = residual_dof(fit) if dof is None else np.broadcast_to(np.asarray(dof, float), fit.status.shape)
    ecov = fit.ellipse_cov
    with np.errstate(invalid="ignore"):
        thr = 2.0 * stats.f.ppf(level, 2, np.where(dof > 0, dof, np.nan))
    return CenterRegion(
        center=fit.ellipse.center, cov=ecov[..., :2, :2], threshold=np.asarray(thr), level=level,
        dof=np.asarray(dof),
    )


def curve_band(fit, level: float = 0.95, simultaneous: bool = False, dof=None) -> CurveBand:
    """Confidence band of level ``level`` for the fitted curve (see :class:`CurveBand`)."""
    from scipy import stats

    _check_level(level)
    dof = residual_dof(fit) if dof is None else np.broadcast_to(np.asarray(dof, float), fit.status.shape)
    dd = np.where(dof > 0, dof, np.nan)
    with np.errstate(invalid="ignore"):
        if simultaneous:
            mult = np.sqrt(fit.model.dof * stats.f.ppf(level, fit.model.dof, dd))
        else:
            mult = stats.t.ppf(0.5 * (1.0 + level), dd)
    return CurveBand(
        u=fit.u, cov_u=fit.cov, f0=fit.model.f0, multiplier=np.asarray(mult), level=level,
        simultaneous=simultaneous,
    )


def _check_level(level) -> None:
    from .errors import InvalidParameterError

    if not (isinstance(level, (float, int)) and 0 < level < 1):
        raise InvalidParameterError(f"level must be in (0, 1), got {level!r}")


# --------------------------------------------------------------------------------------
# profile-likelihood (F test) region for the centre
# --------------------------------------------------------------------------------------
def _lm_unit(xi: np.ndarray, g: np.ndarray, w: np.ndarray, v0: np.ndarray, max_iter: int = 60):
    """Minimize ``J(v) = sum_a w_a (v, xi_a)^2 / |g_a v|^2`` over unit ``v`` (P, m) by
    batched Levenberg-Marquardt from ``v0``; returns ``(v, J)``.  Only descent steps."""
    sw_all = np.sqrt(w)
    used_all = w > 0

    def terms(v, jac, idx=None):
        if idx is None:
            xi_, g_, sw, used = xi, g, sw_all, used_all
        else:
            xi_, g_, sw, used = xi[idx], g[idx], sw_all[idx], used_all[idx]
        alg = np.einsum("pni,pi->pn", xi_, v)
        gv = np.einsum("pndi,pi->pnd", g_, v)
        q = np.sum(gv * gv, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.sqrt(q)
            r = np.where(used, sw * alg / s, 0.0)
            r = np.where(np.isfinite(r), r, np.where(used, np.inf, 0.0))
            cost = np.sum(r * r, axis=-1)
            if not jac:
                return r, None, cost
            vv = np.einsum("pndi,pnd->pni", g_, gv)
            jm = sw[..., None] * (xi_ / s[..., None] - (alg / (q * s))[..., None] * vv)
        jm = np.where(used[..., None] & np.isfinite(jm), jm, 0.0)
        return r, jm, cost

    v = v0 / np.linalg.norm(v0, axis=-1, keepdims=True)
    _, _, cost = terms(v, False)
    lam = np.full(v.shape[0], 1e-4)
    eye = np.eye(v.shape[-1])
    active = np.flatnonzero(np.isfinite(cost))
    for _ in range(max_iter):
        if active.size == 0:
            break
        va = v[active]
        full = active.size == v.shape[0]
        idx = None if full else active
        r, jm, ca = terms(va, True, idx)
        grad = np.einsum("pnk,pn->pk", jm, r)
        h = np.einsum("pnk,pnl->pkl", jm, jm)
        dg = np.diagonal(h, axis1=-2, axis2=-1)
        damp = dg + 1e-12 * np.max(dg, axis=-1, keepdims=True) + 1e-300
        la = lam[active]
        with np.errstate(all="ignore"):
            step = safe_solve(h + la[:, None, None] * damp[..., None] * eye, -grad[..., None])[0][..., 0]
        step = np.where(np.isfinite(step), step, 0.0)
        vn = va + step
        vn = vn / np.linalg.norm(vn, axis=-1, keepdims=True)
        _, _, cn = terms(vn, False, idx)
        acc = np.isfinite(cn) & (cn < ca)
        v[active] = np.where(acc[:, None], vn, va)
        cost[active] = np.where(acc, cn, ca)
        lam[active] = np.where(acc, np.maximum(la / 10, 1e-12), la * 10)
        done = (acc & ((ca - cn) <= 1e-13 * ca)) | (la > 1e10) | (ca == 0)
        active = active[~done]
    return v, cost


def _centered_cost(points: np.ndarray, w: np.ndarray, c: np.ndarray, f0: float, v0=None):
    """Minimum Sampson error ``J(c)`` over the conics with centre ``c``.

    ``points`` (P, N, 2), ``w`` (P, N), ``c`` (P, 2).  In coordinates centred at ``c``
    such conics are ``A x^2 + 2B xy + C y^2 + f0^2 F = 0`` (``D = E = 0``): a linear
    4-parameter model, fitted by Taubin's method and Levenberg-Marquardt on ``J``.
    """
    from ._linalg import gen_eig_max

    x = points - c[:, None, :]
    px, py = x[..., 0], x[..., 1]
    xi = np.stack([px * px, 2 * px * py, py * py, np.full_like(px, f0 * f0)], -1)
    z = np.zeros_like(px)
    g = np.stack(
        [np.stack([2 * px, 2 * py, z, z], -1), np.stack([z, 2 * px, 2 * py, z], -1)], -2
    )  # (P, N, 2, 4)
    m = np.einsum("pn,pni,pnj->pij", w, xi, xi)
    nt = np.einsum("pn,pndi,pndj->pij", w, g, g)
    vt, ok = gen_eig_max(nt, m)
    vt = np.where(ok[:, None], vt, np.array([1.0, 0.0, 1.0, -1.0]))
    cands = [vt] if v0 is None else [vt, v0]
    best_v, best_j = None, None
    for vc in cands:
        v, jv = _lm_unit(xi, g, w, np.array(vc, dtype=float))
        if best_j is None:
            best_v, best_j = v, jv
        else:
            better = jv < best_j
            best_v = np.where(better[:, None], v, best_v)
            best_j = np.where(better, jv, best_j)
    return best_j, best_v


@dataclass(frozen=True)
class ProfileCenterRegion:
    """Profile-likelihood (F-test) confidence region for the centre.

    ``{c : (J(c) - J_min) / 2 <= F_{2, N-5}(level) J_min / (N - 5)}``, ``J(c)`` the
    minimum Sampson error over the conics with centre ``c`` and ``J_min`` the
    unrestricted minimum: the F test of the two linear restrictions "the centre is
    c" (the restricted model is linear in ``u``, so the test does not linearize the
    nonlinear map from ``u`` to the centre, which is what makes the Wald region
    :class:`CenterRegion` undercover on short arcs).  Needs the data.
    """

    points: np.ndarray
    weights: np.ndarray
    center: np.ndarray
    j_min: np.ndarray
    dof: np.ndarray
    level: float
    f0: float
    wald: CenterRegion

    @property
    def threshold(self) -> np.ndarray:
        """(B,) ``F_{2, dof}(level)``."""
        from scipy import stats

        with np.errstate(invalid="ignore"):
            return stats.f.ppf(self.level, 2, np.where(self.dof > 0, self.dof, np.nan))

    def statistic(self, c) -> np.ndarray:
        """(B,) F statistic ``((J(c) - J_min) / 2) / (J_min / dof)`` at centres ``c`` (B, 2)."""
        bshape = self.center.shape[:-1]
        c = np.broadcast_to(np.asarray(c, dtype=float), bshape + (2,))
        npts = self.points.shape[-2]
        pf = self.points.reshape(-1, npts, 2)
        wf = self.weights.reshape(-1, npts)
        jc, _ = _centered_cost(pf, wf, c.reshape(-1, 2), self.f0)
        jc = jc.reshape(bshape)
        with np.errstate(divide="ignore", invalid="ignore"):
            return (np.maximum(jc - self.j_min, 0.0) / 2) / (self.j_min / self.dof)

    def contains(self, c) -> np.ndarray:
        """(B,) bool: whether the centres ``c`` ((2,) or (B, 2)) lie in the region."""
        with np.errstate(invalid="ignore"):
            return self.statistic(c) <= self.threshold

    def boundary(self, n: int = 64, iters: int = 8) -> np.ndarray:
        """(B, n, 2) boundary points along ``n`` rays from the centre estimate.

        Starts on the Wald ellipse and rescales the radius by ``sqrt(F / stat)`` (exact
        for a quadratic statistic) ``iters`` times; not for regions that are unbounded.
        """
        bshape = self.center.shape[:-1]
        wb = self.wald.boundary(n + 1)[..., :n, :]  # (B, n, 2)
        d0 = wb - self.center[..., None, :]
        r = np.ones(bshape + (n,))
        npts = self.points.shape[-2]
        pf = np.broadcast_to(self.points[..., None, :, :], bshape + (n, npts, 2)).reshape(-1, npts, 2)
        wf = np.broadcast_to(self.weights[..., None, :], bshape + (n, npts)).reshape(-1, npts)
        thr = self.threshold[..., None]
        for _ in range(iters):
            c = self.center[..., None, :] + r[..., None] * d0
            jc, _ = _centered_cost(pf, wf, c.reshape(-1, 2), self.f0)
            jc = jc.reshape(bshape + (n,))
            with np.errstate(divide="ignore", invalid="ignore"):
                stat = (np.maximum(jc - self.j_min[..., None], 0.0) / 2) / (self.j_min / self.dof)[..., None]
                fac = np.sqrt(thr / stat)
            fac = np.where(np.isfinite(fac), np.clip(fac, 0.25, 4.0), 1.0)
            r = r * fac
        return self.center[..., None, :] + r[..., None] * d0


def profile_center_region(fit, points, weights=None, level: float = 0.95) -> ProfileCenterRegion:
    """Profile-likelihood (F-test) region for the centre of ``fit`` (identity point
    covariance), from the data ``points`` (B, N, 2) it was fitted to.

    ``J_min`` is the smaller of ``fit.cost`` and a Levenberg-Marquardt refinement of
    ``J`` from ``fit.u`` (so that the region is that of the Sampson-error minimizer
    whatever the method).  See :class:`ProfileCenterRegion`.
    """
    _check_level(level)
    x = np.asarray(points, dtype=float)
    bshape = fit.status.shape
    npts = x.shape[-2]
    x = np.broadcast_to(x, bshape + (npts, 2))
    w = np.ones(bshape + (npts,)) if weights is None else np.broadcast_to(np.asarray(weights, float), bshape + (npts,))
    f0 = fit.model.f0
    # unrestricted minimum of J from fit.u
    xf, wf = x.reshape(-1, npts, 2), w.reshape(-1, npts)
    uf = np.where(np.isfinite(fit.u), fit.u, 0.0).reshape(-1, 6)
    model = fit.model
    xi = model.embed(xf)
    g = model.jacobian_rows(xf)
    _, j_ref = _lm_unit(xi, g, wf, np.where(np.linalg.norm(uf, axis=-1, keepdims=True) > 0, uf, 1.0))
    j_min = np.minimum(np.where(np.isfinite(fit.cost), fit.cost, np.inf).reshape(-1), j_ref)
    j_min = np.where(np.isfinite(fit.cost.reshape(-1)), j_min, np.nan).reshape(bshape)
    return ProfileCenterRegion(
        points=x, weights=w, center=fit.ellipse.center, j_min=j_min, dof=residual_dof(fit),
        level=level, f0=f0, wald=center_region(fit, level),
    )
