"""Moment-based kernels for the conic model with identity point covariances.

For the conic embedding every sum that LS, Taubin and HyperLS need is a linear
combination of the weighted power sums ``mu_pq = sum_a w_a X_a^p Y_a^q``
(``p + q <= 6``) of the normalized points: ``M`` and ``N_T`` directly, and the
three ``M^-`` terms of the HyperLS matrix (seed 003 eq. 51) through polynomial
identities (each per-point factor such as ``(xi_a, M^- xi_a)`` or
``V0[xi_a] M^- xi_a`` is a polynomial in ``(X_a, Y_a)`` whose coefficients are
linear in ``M^-``).  One pass over the points therefore gives the whole
problem, and the 6 x 6 algebra runs "batch-last" (arrays ``(6, 6, B)``), so
that every numpy call works on contiguous rows of ``B`` problems.  FNS uses the
same layout with one weighted pass (degree <= 4) per iteration.

This is an implementation detail of :func:`geomfit.fit`: the results equal those
of the generic methods in :mod:`.algebraic` and :mod:`.fns` to rounding (the test
suite checks both against slow reference loops), and any problem on which a fast
factorization breaks down is recomputed on the generic path.

Coordinates: the points are those of the façade's similarity normalization
divided by ``f0`` (RMS radius 1), with ``f0 = 1``.  Because
``xi(x) / f0^2 = xi'(x / f0)`` with ``f0' = 1``, the conic vector ``u`` is the
same, and ``M, N_T, N_H`` change by constant factors only.
"""

from __future__ import annotations

import numpy as np

from .._linalg import _INV_SHIFT, normalize, safe_solve
from ..models.conic import _COV_BASIS

__all__ = ["FAST_METHODS", "conic_moments", "algebraic_from_moments", "fast_fns", "run", "sampson_xy"]

#: methods with a moment-based kernel (identity point covariances only)
FAST_METHODS = ("ls", "taubin", "hyper_ls", "fns")

_EA = np.array([2, 1, 0, 1, 0, 0])  # xi_i = C_i X^EA_i Y^EB_i
_EB = np.array([0, 1, 2, 0, 1, 0])
_CF = np.array([1.0, 2.0, 1.0, 2.0, 2.0, 1.0])
_DEG = 6
_G = _DEG + 1  # moment grid (7 x 7)
_W = 5  # polynomial grid of degree <= 4

#: flat moment index and coefficient of M_ij = C_i C_j mu[a_i + a_j, b_i + b_j]
_M_IDX = ((_EA[:, None] + _EA[None, :]) * _G + (_EB[:, None] + _EB[None, :])).ravel()
_M_CF = (_CF[:, None] * _CF[None, :]).ravel()
#: the same entries on a 5 x 5 grid (degree <= 4)
_M_IDX5 = ((_EA[:, None] + _EA[None, :]) * _W + (_EB[:, None] + _EB[None, :])).ravel()
#: V0[xi] = sum_k phi_k B_k with phi_k = X^EA_k Y^EB_k (f0 = 1): B_k flat (6, 36)
_BFLAT = _COV_BASIS.reshape(6, 36)


def _quartic_map() -> np.ndarray:
    """``R`` (25, 36): coefficients of ``(xi, A xi)`` on the 5 x 5 grid from ``vec A``."""
    r = np.zeros((_W * _W, 36))
    for i in range(6):
        for j in range(6):
            r[(_EA[i] + _EA[j]) * _W + _EB[i] + _EB[j], i * 6 + j] += _CF[i] * _CF[j]
    return r


def _cross_map() -> np.ndarray:
    """``G`` (6 * 25, 36): coefficients of ``(V0[xi] A xi)_i`` from ``vec A``.

    ``V0 = 4 (t1 t1^T + t2 t2^T)`` with ``t1 = (X, Y, 0, 1, 0, 0)``,
    ``t2 = (0, X, Y, 0, 1, 0)``; ``h1 = (t1, A xi)``, ``h2 = (t2, A xi)``.
    """
    out = np.zeros((6, _W, _W, 36))
    for row in range(6):
        for m in range(6):
            col = row * 6 + m
            # P_l = (A xi)_l has coefficient C_m at (a_m, b_m) for A = E_lm
            pl = np.zeros((6, _W, _W))
            pl[row, _EA[m], _EB[m]] = _CF[m]
            h1 = np.zeros((_W, _W))
            h2 = np.zeros((_W, _W))
            h1[1:, :] += pl[0, :-1, :]  # X P_0
            h1[:, 1:] += pl[1, :, :-1]  # Y P_1
            h1 += pl[3]
            h2[1:, :] += pl[1, :-1, :]  # X P_1
            h2[:, 1:] += pl[2, :, :-1]  # Y P_2
            h2 += pl[4]
            g = np.zeros((6, _W, _W))
            g[0, 1:, :] = 4 * h1[:-1, :]
            g[1, :, 1:] += 4 * h1[:, :-1]
            g[1, 1:, :] += 4 * h2[:-1, :]
            g[2, :, 1:] = 4 * h2[:, :-1]
            g[3] = 4 * h1
            g[4] = 4 * h2
            out[..., col] = g
    return out.reshape(6 * _W * _W, 36)


_R_MAP = _quartic_map()
_G_MAP = _cross_map()
#: every linear map applied to vec M^- in one product: tau (6), rho (25), g (150)
_MPINV_MAPS = np.concatenate([_BFLAT, _R_MAP, _G_MAP])


class _SparseMap:
    """A constant sparse matrix ``A`` (r, c) applied to batch-last ``v`` (c, B).

    Large batches: one axpy per non-zero on contiguous rows (BLAS products with an
    inner dimension of 6-36 are slow, and erratic when the cores are shared);
    small batches: the dense product (fewer calls).
    """

    def __init__(self, a: np.ndarray) -> None:
        self.dense = np.ascontiguousarray(a)
        rows, cols = np.nonzero(a)
        self.terms = [(int(i), int(j), float(a[i, j])) for i, j in zip(rows, cols)]

    def __call__(self, v: np.ndarray) -> np.ndarray:
        nb = v.shape[-1]
        if nb <= 256:
            return self.dense @ v
        out = np.zeros((self.dense.shape[0], nb))
        for i, j, a in self.terms:
            if a == 1.0:
                out[i] += v[j]
            else:
                out[i] += a * v[j]
        return out


_MPINV_APPLY = _SparseMap(_MPINV_MAPS)
_BASIS_APPLY = _SparseMap(_BFLAT.T)  # sum_k c_k B_k from c (6, B)

try:  # numpy >= 2.0
    _rowdot = np.vecdot
except AttributeError:  # pragma: no cover - numpy 1.x

    def _rowdot(a, b):
        return np.einsum("ij,ij->i", a, b)


# --------------------------------------------------------------------------------------
# power sums
# --------------------------------------------------------------------------------------
def conic_moments(x: np.ndarray, y: np.ndarray, w: np.ndarray | None, deg: int = _DEG) -> np.ndarray:
    """``mu[p, q, b] = sum_a w_ba x_ba^p y_ba^q`` for ``p + q <= deg`` (zero above).

    ``x, y, w`` are ``(B, N)`` (``w=None``: unit weights).  Returns ``(deg+1, deg+1, B)``.
    """
    nb, npts = x.shape
    mu = np.zeros((deg + 1, deg + 1, nb))
    if nb <= 32:
        # few problems: one small matrix product per problem beats many row sums
        k = np.arange(deg + 1)
        # powers by repeated products (``x[..., None] ** k`` calls pow(): 20x slower)
        xp = np.empty((nb, npts, deg + 1))
        yp = np.empty((nb, npts, deg + 1))
        xp[..., 0] = 1.0 if w is None else w
        yp[..., 0] = 1.0
        for p in range(1, deg + 1):
            np.multiply(xp[..., p - 1], x, out=xp[..., p])
            np.multiply(yp[..., p - 1], y, out=yp[..., p])
        full = np.swapaxes(xp, -1, -2) @ yp  # (B, deg+1, deg+1)
        tri = (k[:, None] + k[None, :]) <= deg
        return np.where(tri[..., None], np.moveaxis(full, 0, -1), 0.0)
    ypow = [None, y]
    for _ in range(2, deg + 1):
        ypow.append(ypow[-1] * y)
    cur = w
    for p in range(deg + 1):
        if p == 0:
            mu[0, 0] = npts if cur is None else cur.sum(axis=-1)
        else:
            cur = x if cur is None else cur * x
            mu[p, 0] = cur.sum(axis=-1)
        for q in range(1, deg - p + 1):
            mu[p, q] = ypow[q].sum(axis=-1) if cur is None else _rowdot(cur, ypow[q])
    return mu


# --------------------------------------------------------------------------------------
# batch-last 6 x 6 linear algebra
# --------------------------------------------------------------------------------------
def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ijb,jkb->ikb", a, b)


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("ijb,jb->ib", a, v)


def _chol(a: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower Cholesky factor of symmetric ``a`` (n, n, B); ``ok`` False where a pivot
    is not above ``rtol`` times the largest diagonal entry (or not finite)."""
    n = a.shape[0]
    low = np.zeros_like(a)
    scale = np.max(np.abs(np.einsum("iib->ib", a)), axis=0)
    ok = np.isfinite(scale) & (scale > 0)
    floor = rtol * np.where(ok, scale, 1.0)
    for j in range(n):
        s = a[j, j] - np.einsum("kb,kb->b", low[j, :j], low[j, :j]) if j else a[0, 0]
        good = s > floor
        ok &= good
        d = np.sqrt(np.where(good, s, floor))
        low[j, j] = d
        if j < n - 1:
            t = a[j + 1 :, j]
            if j:
                t = t - np.einsum("ikb,kb->ib", low[j + 1 :, :j], low[j, :j])
            low[j + 1 :, j] = t / d
    return low, ok


def _tril_inv(low: np.ndarray) -> np.ndarray:
    """Inverse of lower-triangular ``low`` (n, n, B) with positive diagonal."""
    n = low.shape[0]
    z = np.zeros_like(low)
    for i in range(n):
        row = -np.einsum("kb,kjb->jb", low[i, :i], z[:i]) if i else np.zeros(low.shape[1:])
        row[i] += 1.0
        z[i] = row / low[i, i]
    return z


def _ldl_solve(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve symmetric ``a x = b`` (a (n, n, B), b (n, B)) by ``L D L^T`` without pivoting.

    Meant for FNS's nearly singular, nearly semidefinite ``X + eps I`` (inverse
    iteration: the huge component along the near-null vector is the point).  ``ok`` is
    False where a pivot vanishes or the residual is not small; the caller then uses a
    pivoted solver.
    """
    n = a.shape[0]
    low = np.zeros_like(a)
    d = np.empty(a.shape[1:])
    for j in range(n):
        lj = low[j, :j]
        dj = a[j, j] - np.einsum("kb,kb->b", lj * lj, d[:j]) if j else a[0, 0].copy()
        d[j] = dj
        if j < n - 1:
            t = a[j + 1 :, j]
            if j:
                t = t - np.einsum("ikb,kb->ib", low[j + 1 :, :j], lj * d[:j])
            with np.errstate(divide="ignore", invalid="ignore"):
                low[j + 1 :, j] = t / dj
    y = np.empty_like(b)
    for i in range(n):
        y[i] = b[i] - np.einsum("kb,kb->b", low[i, :i], y[:i]) if i else b[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = y / d
    x = np.empty_like(b)
    for i in range(n - 1, -1, -1):
        x[i] = z[i] - np.einsum("kb,kb->b", low[i + 1 :, i], x[i + 1 :]) if i < n - 1 else z[i]
    with np.errstate(all="ignore"):
        res = _mv(a, x) - b
        scale = np.max(np.abs(a.reshape(n * n, -1)), axis=0) * np.max(np.abs(x), axis=0)
        ok = np.max(np.abs(res), axis=0) <= 1e-9 * scale + 1e-300
    ok &= np.isfinite(x).all(axis=0)
    return x, ok


def _normalize_cols(v: np.ndarray) -> np.ndarray:
    return v / np.sqrt(np.einsum("ib,ib->b", v, v))


def _power(c: np.ndarray, z: np.ndarray, steps: int, more: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Power iteration on symmetric ``c`` (n, n, B) from ``z`` (n, B): the eigenvector of
    largest ``|eigenvalue|`` (the callers start close to it and the eigenvalue is well
    separated) and the relative residual ``|c z - lam z| / |lam|`` of the result.
    ``more``: up to that many further steps (in rounds of ``steps``) on the problems
    whose residual is still above ``_EIG_TOL`` (a slowly separating eigenvalue)."""
    z, res = _power_steps(c, _normalize_cols(z), steps)
    todo = np.flatnonzero(np.isfinite(res) & (res >= _EIG_TOL))
    for _ in range(more // max(steps, 1)):
        if todo.size == 0:
            break
        z[:, todo], res[todo] = _power_steps(c[..., todo], z[:, todo], steps)
        todo = todo[np.isfinite(res[todo]) & (res[todo] >= _EIG_TOL)]
    return z, res


def _power_steps(c: np.ndarray, z: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    for _ in range(steps):
        z_new = _normalize_cols(_mv(c, z))
        z = z_new * np.sign(np.einsum("ib,ib->b", z_new, z) + 0.0)
    cz = _mv(c, z)
    lam = np.einsum("ib,ib->b", z, cz)
    d = cz - lam * z
    with np.errstate(divide="ignore", invalid="ignore"):
        res = np.sqrt(np.einsum("ib,ib->b", d, d)) / np.abs(lam)
    return z, res


#: pivots of M below this fraction of its largest diagonal entry send a problem to the
#: generic (eigen-decomposition) path
_CHOL_RTOL = 1e-13
_EIG_TOL = 1e-12
#: power steps; the wanted eigenvalue is separated from the next by a factor of
#: about (data spread / noise)^2, and the start is close, so a few steps reach
#: rounding; problems whose residual stays above _EIG_TOL take the generic path
_POWER_STEPS = 6
#: further power steps, at most, for the problems not converged after _POWER_STEPS (the
#: second eigenvalue close to the first: short arcs); cheaper than the generic path
_POWER_MORE = 36


def _smallest_eig_bl(linv: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit eigenvector (n, B) of the smallest eigenvalue of ``M = L L^T`` (the dominant
    one of ``M^-1 = L^-T L^-1``)."""
    minv = np.einsum("kib,kjb->ijb", linv, linv)
    z0 = np.einsum("iib->ib", np.abs(minv))  # |diag M^-1|: weights the small directions
    with np.errstate(all="ignore"):
        v, res = _power(np.where(ok, minv, np.eye(minv.shape[0])[..., None]), z0 + 1e-3, 2 * _POWER_STEPS)
    return v, ok & (res < _EIG_TOL) & np.isfinite(v).all(axis=0)


def _gen_eig_max_bl(nmat: np.ndarray, linv: np.ndarray, ok: np.ndarray, z0: np.ndarray, more: int = 0):
    """Largest-``|mu|`` solution of ``N u = mu M u`` with ``M = L L^T``, ``linv = L^-1``
    (batch-last), by power iteration on ``L^-1 N L^-T`` from ``z0`` (the caller passes
    ``L^T v`` with ``v`` the LS solution, close to the answer).  Returns ``u``
    (n, B) unit and ``ok``."""
    c = _mm(_mm(linv, nmat), np.swapaxes(linv, 0, 1))
    c = 0.5 * (c + np.swapaxes(c, 0, 1))
    eye = np.eye(c.shape[0])[..., None]
    with np.errstate(all="ignore"):
        z, res = _power(np.where(ok, c, eye), np.where(ok, z0, 1.0), _POWER_STEPS, more)
        u = _normalize_cols(_mv(np.swapaxes(linv, 0, 1), z))
    good = ok & (res < _EIG_TOL) & np.isfinite(u).all(axis=0)
    return u, good


# --------------------------------------------------------------------------------------
# the algebraic methods
# --------------------------------------------------------------------------------------
def _gather(mu_flat: np.ndarray, idx: np.ndarray, cf: np.ndarray, n: int = 6) -> np.ndarray:
    return (mu_flat[idx] * cf[:, None]).reshape(n, n, -1)


def _hyper_ls_matrix(mu: np.ndarray, mpinv: np.ndarray) -> np.ndarray:
    """``N_H`` (6, 6, B) of seed 003 eq. 51 from the power sums (see the module doc)."""
    nb = mu.shape[-1]
    mu_flat = mu.reshape(_G * _G, nb)
    phi = mu_flat[_EA * _G + _EB]  # (6, B): sum_a w phi_k
    nt = _BASIS_APPLY(phi).reshape(6, 6, nb)
    lin = _MPINV_APPLY(mpinv.reshape(36, nb))
    tau, rho, gco = lin[:6], lin[6:31], lin[31:].reshape(6, _W * _W, nb)
    # sum_a w tr[M^- V0_a] xi_a xi_a^T
    nu = np.zeros((_W, _W, nb))
    for k in range(6):
        nu += tau[k] * mu[_EA[k] : _EA[k] + _W, _EB[k] : _EB[k] + _W]
    term1 = _gather(nu.reshape(_W * _W, nb), _M_IDX5, _M_CF)
    # sum_a w (xi_a, M^- xi_a) V0_a
    sig = np.empty((6, nb))
    for k in range(6):
        win = mu[_EA[k] : _EA[k] + _W, _EB[k] : _EB[k] + _W].reshape(_W * _W, nb)
        sig[k] = np.einsum("sb,sb->b", rho, win)
    term2 = _BASIS_APPLY(sig).reshape(6, 6, nb)
    # sum_a w V0_a M^- xi_a xi_a^T
    hwin = np.empty((_W, _W, 6, nb))
    for j in range(6):
        np.multiply(mu[_EA[j] : _EA[j] + _W, _EB[j] : _EB[j] + _W], _CF[j], out=hwin[:, :, j])
    hwin = hwin.reshape(_W * _W, 6, nb)
    cross = np.einsum("isb,sjb->ijb", gco, hwin)
    # sum_a w xi_a e^T with e = (1, 0, 1, 0, 0, 0)
    xe = np.zeros((6, 6, nb))
    xsum = _CF[:, None] * mu_flat[_EA * _G + _EB]
    xe[:, 0] = xsum
    xe[:, 2] = xsum
    nh = nt + (xe + np.swapaxes(xe, 0, 1)) - (term1 + term2 + cross + np.swapaxes(cross, 0, 1))
    return 0.5 * (nh + np.swapaxes(nh, 0, 1))


def _moment_pinv_bl(mom: np.ndarray, v: np.ndarray, ok1: np.ndarray):
    """``M^-_5`` as ``(M + c v v^T)^-1 - v v^T / (lambda + c)`` (``c = tr M``; ``v`` the
    unit eigenvector of the smallest eigenvalue ``lambda``, valid where ``ok1``)."""
    v = np.where(ok1, v, 0.0)
    lam = np.einsum("ib,ijb,jb->b", v, mom, v)
    c = np.einsum("iib->b", mom)
    vv = v[:, None, :] * v[None, :, :]
    low2, ok2 = _chol(mom + c * vv, 1e-14)
    inv2 = _tril_inv(low2)
    inv = np.einsum("kib,kjb->ijb", inv2, inv2)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = inv - vv / (lam + c)
    return 0.5 * (out + np.swapaxes(out, 0, 1)), ok1 & ok2


#: batches up to this many problems take :func:`_algebraic_eig` (one LAPACK eigen-
#: decomposition per problem, few numpy calls) instead of the Cholesky / power-iteration
#: kernel, whose dozens of small batch-last calls cost more there, and whose power
#: iteration gives up on ill-conditioned short arcs (measured, /tmp timing script over
#: 8-10000 problems of 50-300 points: HyperLS 2-5x faster up to 700 problems, 2x slower
#: at 3000 well-conditioned ones; Taubin and LS break even near 250-700)
EIG_BATCH = {"hyper_ls": 1024, "taubin": 256, "ls": 256}


def algebraic_from_moments(method: str, mu: np.ndarray, metric: np.ndarray | None = None,
                           dense: bool = True):
    """LS / Taubin / HyperLS from the power sums ``mu`` (7, 7, B) of normalized points.

    Returns ``u`` (B, 6), ``ok`` (B,) (False: recompute on the generic path) and ``M``
    (6, 6, B).  ``metric`` (B, 6, 6): LS's ``K^T K`` (see :func:`.algebraic.ls`).
    ``dense``: problems on which the Cholesky / power-iteration kernel fails are solved
    by the eigen-decomposition of the same 6 x 6 matrices (False: left ``ok`` False, as
    FNS wants: it sends them to the generic path whole).
    """
    nb = mu.shape[-1]
    mu_flat = mu.reshape(_G * _G, nb)
    mom = _gather(mu_flat, _M_IDX, _M_CF)
    if dense and nb <= EIG_BATCH.get(method, 0):
        u, ok = _algebraic_eig(method, mu, mom, metric)
        return u, ok, mom
    low, ok = _chol(mom, _CHOL_RTOL)
    linv = _tril_inv(low)
    v, okv = _smallest_eig_bl(linv, ok)  # the LS solution: start of the power iteration
    if method == "ls":
        nmat = np.eye(6)[..., None] if metric is None else np.moveaxis(metric, 0, -1)
        nmat = np.broadcast_to(nmat, mom.shape)
    elif method == "taubin":
        nmat = _BASIS_APPLY(mu_flat[_EA * _G + _EB]).reshape(6, 6, nb)
    elif method == "hyper_ls":
        mpinv, okp = _moment_pinv_bl(mom, v, okv)
        ok = ok & okp
        nmat = _hyper_ls_matrix(mu, np.where(ok, mpinv, 0.0))
    else:  # pragma: no cover - guarded by FAST_METHODS
        raise ValueError(method)
    if method == "ls" and metric is None:
        u, ok = v, okv
    else:
        z0 = np.einsum("jib,jb->ib", low, np.where(okv, v, 1.0))  # L^T v
        # (FNS, dense False, keeps the short iteration: its generic path is its fallback)
        u, ok = _gen_eig_max_bl(nmat, linv, ok, z0, _POWER_MORE if dense else 0)
    u = np.ascontiguousarray(u.T)
    redo = ~ok & np.isfinite(mom).all(axis=(0, 1)) & dense
    if redo.any():
        # ill-conditioned M (short arcs: the Cholesky pivot or the power iteration's
        # residual fails): the eigen-decomposition path of the generic methods on the
        # same 6 x 6 matrices, far cheaper than redoing the per-point sums there
        u[redo], ok[redo] = _algebraic_dense(method, mu[..., redo], mom[..., redo], nmat[..., redo])
    return u, ok, mom


def _algebraic_eig(method: str, mu: np.ndarray, mom: np.ndarray, metric: np.ndarray | None):
    """:func:`algebraic_from_moments` through one batched eigen-decomposition of ``M``
    (LAPACK, batch-first) instead of the Cholesky / power-iteration kernel: ``M = V W
    V^T`` gives the LS solution (``V e_1``), HyperLS's ``M^-_5`` (``sum_{i>1} v_i v_i^T
    / w_i``, MATH.md sec. 1) and the whitening ``S = V W^-1/2`` of the generalized
    problem ``N u = mu M u``, whose largest-``|mu|`` solution is ``S z`` with ``z`` the
    top eigenvector of ``S^T N S`` (the exact path of :func:`geomfit._linalg.gen_eig_max`;
    one null direction of ``M``, noise-free data, is the solution itself).  Fewer, larger
    numpy calls: faster than the kernel below a few thousand problems.  ``ok`` False
    (the caller's generic path) where ``M`` has more than one null direction or its
    second eigenvalue vanishes (HyperLS's ``M^-_5`` undefined).  Returns ``u`` (B, 6),
    ``ok`` (B,)."""
    from .._linalg import _gen_eig_max_exact, null_directions, safe_eigh, sym

    m = sym(np.moveaxis(mom, -1, 0))
    w, vec, ok = safe_eigh(m)
    ok &= np.sum(null_directions(w, ok), axis=-1) <= 1
    if method == "ls" and metric is None:
        return np.ascontiguousarray(vec[:, :, 0]), ok
    if method == "ls":
        nmat = metric
    elif method == "taubin":
        nmat = np.moveaxis(_BASIS_APPLY(mu.reshape(_G * _G, -1)[_EA * _G + _EB]).reshape(6, 6, -1), -1, 0)
    else:  # hyper_ls
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(ok[:, None], 1.0 / np.where(ok[:, None], w, 1.0), 0.0)
        inv[:, 0] = 0.0
        mpinv = (vec * inv[:, None, :]) @ np.swapaxes(vec, -1, -2)
        nmat = np.moveaxis(_hyper_ls_matrix(mu, np.ascontiguousarray(np.moveaxis(mpinv, 0, -1))), -1, 0)
    u, oku = _gen_eig_max_exact(nmat, m, (w, vec, ok))
    return u, ok & oku


def _algebraic_dense(method, mu, mom, nmat):
    """:func:`algebraic_from_moments` on the problems of ``mu`` / ``mom`` (batch-last)
    through :func:`geomfit._linalg.gen_eig_max` (the linear algebra of
    :mod:`.algebraic`); ``nmat`` (6, 6, k) is the kernel's N, recomputed for HyperLS
    (it depends on ``M^-``, which the kernel may have failed on).  Returns ``u`` (k, 6),
    ``ok`` (k,)."""
    from .._linalg import gen_eig_max
    from .algebraic import pinv_rank_deficient

    m = np.moveaxis(mom, -1, 0)
    okp = np.ones(m.shape[0], dtype=bool)
    if method == "hyper_ls":
        mpinv, okp = pinv_rank_deficient(m)
        mpinv = np.where(okp[:, None, None], mpinv, 0.0)
        nmat = _hyper_ls_matrix(mu, np.ascontiguousarray(np.moveaxis(mpinv, 0, -1)))
    u, ok = gen_eig_max(np.moveaxis(nmat, -1, 0), m)
    return u, ok & okp


def _pad_moments(mu: np.ndarray) -> np.ndarray:
    d = _G - mu.shape[0]
    return mu if d == 0 else np.pad(mu, ((0, d), (0, d), (0, 0)))


#: points per chunk of the per-point passes (temporaries stay in cache)
PTS_CHUNK = 65536


def _chunks(nb: int, npts: int):
    step = max(16, PTS_CHUNK // max(npts, 1))
    return [slice(i, min(i + step, nb)) for i in range(0, nb, step)]


def normalize_points(x: np.ndarray, w: np.ndarray | None):
    """Weighted centroid ``c`` (B, 2) and RMS radius ``rms`` (B,) of ``x`` (B, N, 2), and the
    normalized coordinates ``X = (x - c) / rms`` as two (B, N) arrays.  ``ok`` is False
    where ``rms`` is zero or not finite (extreme scales: the generic path handles those)."""
    nb, npts, _ = x.shape
    xo = np.empty((nb, npts))
    yo = np.empty((nb, npts))
    c = np.empty((nb, 2))
    rms = np.empty(nb)
    for sl in _chunks(nb, npts):
        xs, ys = x[sl, :, 0], x[sl, :, 1]
        if w is None:
            wsum = float(npts)
            cx, cy = xs.sum(axis=-1) / wsum, ys.sum(axis=-1) / wsum
        else:
            ws = w[sl]
            wsum = np.maximum(ws.sum(axis=-1), 1e-300)
            cx, cy = _rowdot(ws, xs) / wsum, _rowdot(ws, ys) / wsum
        dx = xs - cx[:, None]
        dy = ys - cy[:, None]
        if w is None:
            r2 = _rowdot(dx, dx) + _rowdot(dy, dy)
        else:
            r2 = _rowdot(ws * dx, dx) + _rowdot(ws * dy, dy)
        rr = np.sqrt(r2 / wsum)
        inv = 1.0 / rr
        np.multiply(dx, inv[:, None], out=xo[sl])
        np.multiply(dy, inv[:, None], out=yo[sl])
        c[sl, 0], c[sl, 1] = cx, cy
        rms[sl] = rr
    ok = np.isfinite(rms) & (rms > 1e-150) & (rms < 1e150)
    return xo, yo, c, rms, ok


def chunked_moments(x, y, w, deg: int) -> np.ndarray:
    nb, npts = x.shape
    mu = np.empty((deg + 1, deg + 1, nb))
    for sl in _chunks(nb, npts):
        mu[..., sl] = conic_moments(x[sl], y[sl], None if w is None else w[sl], deg)
    return _pad_moments(mu)


def chunked_sampson(u, x, y, w, want_s: bool = True):
    nb, npts = x.shape
    s = np.empty((nb, npts)) if want_s else None
    j = np.empty(nb)
    for sl in _chunks(nb, npts):
        si, ji = sampson_xy(u[sl], x[sl], y[sl], None if w is None else w[sl])
        if want_s:
            s[sl] = si
        j[sl] = ji
    return s, j


def degenerate_bl(mom: np.ndarray, u: np.ndarray, rtol: float) -> np.ndarray:
    """The Cholesky screen of :func:`geomfit.fit._degenerate` in batch-last form: True
    where the screen fails (the caller then decides on eigenvalues)."""
    n = mom.shape[0]
    tr = np.maximum(np.einsum("iib->b", mom), 1e-300)
    uu = np.where(np.isfinite(u), u, 0.0).T
    test = mom / tr + uu[:, None, :] * uu[None, :, :] - (rtol / n) * np.eye(n)[..., None]
    _, ok = _chol(test, 1e-300)
    return ~ok


# --------------------------------------------------------------------------------------
# Sampson distances and FNS
# --------------------------------------------------------------------------------------
def sampson_xy(u: np.ndarray, x: np.ndarray, y: np.ndarray, w: np.ndarray | None):
    """Twice the signed Sampson distances (B, N), and ``J`` (B,), in the units of
    ``x, y`` (f0 = 1).

    ``(u, xi) = X a + Y b + c`` and ``(u, V0 u) = 4 (a^2 + b^2)`` with
    ``a = u0 X + u1 Y + u3``, ``b = u1 X + u2 Y + u4``, ``c = u3 X + u4 Y + u5``;
    the factor 2 of ``sqrt(u, V0 u)`` is left to the caller (one multiplication
    per problem instead of one per point).
    """
    r, q = _resid_q(u, x, y)
    np.sqrt(q, out=q)
    if bool((q > 0).all()):
        np.divide(r, q, out=r)
        s = r
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(q > 0, r / q, np.where(r == 0, 0.0, np.inf))
    if w is None:
        j = 0.25 * _rowdot(s, s)
    else:
        s2 = s * s
        j = 0.25 * np.sum(np.where(w > 0, w * s2, 0.0), axis=-1)
    return s, j


def _resid_q(u, x, y):
    """``(u, xi)`` and ``(u, V0 u) / 4`` per point."""
    u0, u1, u2, u3, u4, u5 = (u[:, k : k + 1] for k in range(6))
    a = u0 * x
    a += u1 * y
    a += u3
    b = u1 * x
    b += u2 * y
    b += u4
    r = u3 * x
    r += u4 * y
    r += u5
    r += x * a
    r += y * b
    a *= a
    b *= b
    a += b
    return r, a


def _weighted_sums(u, x, y, w):
    """FNS sums at ``u``: ``mu_w`` (5, 5, B) of ``W = 1 / (u, V0 u)`` (degree <= 4),
    ``lam`` (6, B) = ``sum W^2 (u, xi)^2 phi_k``; monomials formed on the fly."""
    r, q = _resid_q(u, x, y)  # q = (u, V0 u) / 4
    with np.errstate(divide="ignore", invalid="ignore"):
        wt = np.reciprocal(q)
        if not bool((q > 0).all()):
            wt = np.where(q > 0, wt, 0.0)
    wt *= 0.25
    if w is not None:
        wt *= w
    nb = x.shape[0]
    muw = np.zeros((_W, _W, nb))
    ypow = [None, y, y * y]
    ypow.append(ypow[2] * y)
    ypow.append(ypow[3] * y)
    cur = wt
    for p in range(_W):
        if p:
            cur = cur * x
        muw[p, 0] = cur.sum(axis=-1)
        for qq in range(1, _W - p):
            muw[p, qq] = _rowdot(cur, ypow[qq])
    wr = wt * r
    if w is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            wl = np.where(w > 0, wr * wr / w, 0.0)
    else:
        wl = wr * wr
    wlx = wl * x
    lam = np.empty((6, nb))
    # phi = (X^2, XY, Y^2, X, Y, 1)
    lam[0] = _rowdot(wlx, x)
    lam[1] = _rowdot(wlx, y)
    lam[2] = _rowdot(wl, ypow[2])
    lam[3] = wlx.sum(axis=-1)
    lam[4] = _rowdot(wl, y)
    lam[5] = wl.sum(axis=-1)
    return muw, lam


#: compact the working set of FNS when fewer than this fraction of it is still active
_COMPACT = 0.85


def fast_fns(x, y, w, u_start, tol, max_iter, stabilized=False):
    """FNS iterations (MATH.md sec. 3) from ``u_start`` (B, 6) on normalized points.

    Each step solves ``(X + eps I) z = u`` (one inverse-iteration step, as
    :func:`geomfit._linalg.eig_nearest_zero`) with ``X = M(u) - L(u)`` built from
    weighted power sums: the per-point sums run in cache-sized chunks, the 6 x 6
    algebra once per iteration on every active problem.  Returns ``u, n_iter,
    converged, bad`` (bad: the linear solve broke down; those problems keep their last
    ``u``).
    """
    nb, npts = x.shape
    u = np.array(u_start, dtype=float, copy=True)
    n_iter = np.zeros(nb, dtype=int)
    done = np.zeros(nb, dtype=bool)
    bad = ~np.isfinite(u).all(axis=-1)
    # rows: the problems whose points are in (xa, ya, wa); act: those still iterating
    # (finished rows are carried, and computed in vain, until they exceed 1 - _COMPACT)
    rows = np.arange(nb)
    act = ~bad
    xa, ya, wa = x, y, w
    for _ in range(max_iter):
        if not act.any():
            break
        if act.sum() < _COMPACT * rows.size:
            rows, xa, ya = rows[act], xa[act], ya[act]
            wa = None if wa is None else wa[act]
            act = np.ones(rows.size, dtype=bool)
        nw = rows.size
        ua = np.where(act[:, None], u[rows], 0.0)
        ua[~act] = 1.0 / np.sqrt(6.0)  # finished or broken rows: any finite unit vector
        muw = np.empty((_W, _W, nw))
        lam = np.empty((6, nw))
        for sl in _chunks(nw, npts):
            muw[..., sl], lam[:, sl] = _weighted_sums(
                ua[sl], xa[sl], ya[sl], None if wa is None else wa[sl]
            )
        m = _gather(muw.reshape(_W * _W, nw), _M_IDX5, _M_CF)
        xm = m - _BASIS_APPLY(lam).reshape(6, 6, nw)
        xm = 0.5 * (xm + np.swapaxes(xm, 0, 1))
        shift = _INV_SHIFT * np.max(np.abs(xm.reshape(36, nw)), axis=0)
        xs_ = xm + shift * np.eye(6)[..., None]
        zz, ok = _ldl_solve(xs_, np.ascontiguousarray(ua.T))
        zz = zz.T
        redo = ~ok & act
        if redo.any():  # pivoted fallback (indefinite X far from convergence)
            sub = np.flatnonzero(redo)
            zs, oks = safe_solve(np.moveaxis(xs_[..., sub], -1, 0), ua[sub][..., None],
                                 shift_on_singular=True)
            zz[sub] = zs[..., 0]
            ok[sub] = oks
        with np.errstate(all="ignore"):
            un = normalize(zz)
            sgn = np.sign(np.sum(un * ua, axis=-1, keepdims=True))
            un = un * np.where(sgn == 0, 1.0, sgn)
            if stabilized:
                un = normalize(un + ua)
            delta = np.linalg.norm(un - ua, axis=-1)
        brk = act & (~ok | ~np.isfinite(un).all(axis=-1))
        upd = act & ~brk
        u[rows[upd]] = un[upd]
        n_iter[rows[act]] += 1
        fin = upd & (delta < tol)
        done[rows[fin]] = True
        bad[rows[brk]] = True
        act &= ~(fin | brk)
    return u, n_iter, done, bad


#: relative slack when comparing costs (as :mod:`.fns`)
_COST_RTOL = 1e-12


def run(method: str, x: np.ndarray, w: np.ndarray | None, *, tol: float, max_iter: int,
        options: dict, similarity_matrix):
    """Fit ``method`` to the problems ``x`` (B, N, 2) with weights ``w`` (None: unit).

    Returns a dict with ``u`` (B, 6) in the normalized coordinates, ``ok`` (False:
    the caller recomputes that problem on the generic path), ``status``, ``n_iter``,
    Sampson distances ``s`` (B, N) and ``J`` (B,) in normalized units, the centroid
    ``c``, the RMS radius ``rms`` (pixels per normalized unit) and ``M`` (6, 6, B).
    ``similarity_matrix(c, rms)`` is the model's ``K`` for ``x_norm = (x - c) / rms``.
    """
    from ..errors import Status

    nb = x.shape[0]
    xs, ys, c, rms, ok_n = normalize_points(x, w)
    init = options.get("init", "taubin") if method == "fns" else method
    deg = 6 if init == "hyper_ls" else 4
    mu = chunked_moments(xs, ys, w, deg)
    ok_mu = np.isfinite(mu).all(axis=(0, 1)) & ok_n
    mu = np.where(ok_mu, mu, 0.0)
    metric = None
    if init == "ls":
        kmat = similarity_matrix(c, np.where(ok_n, rms, 1.0))
        metric = np.swapaxes(kmat, -1, -2) @ kmat
    u, ok, mom = algebraic_from_moments(init, mu, metric, dense=method != "fns")
    ok &= ok_mu
    status = np.zeros(nb, dtype=int)
    n_iter = np.zeros(nb, dtype=int)
    if method == "fns":
        u0 = np.where(ok[:, None], u, np.nan)
        uf = np.array(u0, copy=True)
        done = np.zeros(nb, dtype=bool)
        bad = np.zeros(nb, dtype=bool)
        stab = bool(options.get("stabilized", False))
        uf, n_iter, done, bad = fast_fns(xs, ys, w, u0, tol, max_iter, stab)
        s, j = chunked_sampson(np.where(np.isfinite(uf), uf, 0.0), xs, ys, w)
        if options.get("safeguard", True):
            _, j0 = chunked_sampson(np.where(np.isfinite(u0), u0, 0.0), xs, ys, w, want_s=False)
            above = j > j0 * (1 + _COST_RTOL) + 1e-300
            ok &= done & ~bad & np.isfinite(j) & ~above
        else:
            status[~done] = int(Status.MAX_ITER)
            status[bad] = int(Status.NUMERICAL)
        u = uf
    else:
        s, j = chunked_sampson(np.where(np.isfinite(u), u, 0.0), xs, ys, w)
    return {"u": u, "ok": ok, "status": status, "n_iter": n_iter, "s": s, "s_scale": 0.5, "J": j,
            "c": c, "rms": rms, "M": mom, "x": xs, "y": ys}
