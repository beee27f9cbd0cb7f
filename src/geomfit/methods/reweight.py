"""Reweighting schemes: iterative reweight, renormalization, hyper-renormalization.

All three update the weights ``W_a = 1 / (u, V0[xi_a] u)`` from the current ``u`` and
solve a (generalized) eigenproblem with the weights fixed, until
``||u - u_old|| < tol`` (sign aligned).  None of them minimizes a cost function:
they are defined by their fixed points.  With ``W = 1`` the first pass is LS,
Taubin and HyperLS respectively.

References
----------
* Kanatani, "Renormalization for unbiased estimation", Proc. 4th ICCV, 1993, and
  "Statistical Optimization for Geometric Computation", Elsevier 1996, ch. 9;
  modern form in Kanatani, Sugaya, Kanazawa, "Ellipse Fitting for Computer Vision",
  Morgan & Claypool 2016, ch. 2 (iterative reweight, renormalization,
  hyper-renormalization).
* Kanatani, Al-Sharadqah, Chernov, Sugaya, "Renormalization returns:
  hyper-renormalization and its applications", ECCV 2012; IPSJ Trans. CVA 6, 2014
  (hyper-renormalization: the matrix ``N`` below).
"""

from __future__ import annotations

import numpy as np

from .._linalg import gen_eig_max, pinv_rank, safe_solve, sym
from ..errors import Status
from ._problem import Problem
from ._registry import MethodContext, MethodOutput, register
from .algebraic import count_scaled

__all__ = ["iterative_reweight", "renormalization", "hyper_renormalization", "reweight_loop"]


def _weights(problem: Problem, u: np.ndarray | None) -> np.ndarray:
    """``W_a = 1 / (u, V0_a u)`` (1 when ``u`` is None)."""
    if u is None:
        return np.ones(problem.w.shape)
    q = problem.vu(u)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(q > 0, 1.0 / np.where(q > 0, q, 1.0), 0.0)


def reweight_loop(problem: Problem, ctx: MethodContext, step) -> MethodOutput:
    """Generic loop: ``u = step(sub_problem, W)`` with ``W`` from the previous ``u``.

    ``step(problem, W) -> (u, ok)``.  The first pass uses ``W = 1``; a start value
    ``ctx.u0`` gives the first weights instead.  Stops when the update
    ``d = G(u) - u`` (sign aligned) is shorter than ``tol``.

    Safeguard: from pass :data:`ACCEL_START` on, a problem that has not settled is
    advanced by Anderson acceleration of depth :data:`ANDERSON_DEPTH` (Walker & Ni,
    SIAM J. Numer. Anal. 49(4), 2011) on the fixed-point map ``G(u)``, with
    ``d = G(u) - u``.  This removes the period-2 (and longer) cycles of the plain
    schemes at large noise and speeds up slow monotone convergence; the fixed points
    are unchanged.
    """
    p = problem.w.shape[0]
    u0 = None if ctx.u0 is None else np.array(ctx.u0, dtype=float)
    wt = _weights(problem, u0)
    with np.errstate(over="ignore", invalid="ignore"):
        u, ok = step(problem, wt)
    u = np.array(u, copy=True)
    n_iter = np.ones(p, dtype=int)
    status = np.full(p, int(Status.MAX_ITER))
    status[~ok] = int(Status.NUMERICAL)
    if u0 is not None:
        s = np.sign(np.sum(u * u0, axis=-1, keepdims=True))
        u = u * np.where(s == 0, 1.0, s)
    active = np.flatnonzero(ok)
    n = u.shape[-1]
    g_hist = np.zeros((p, ANDERSON_DEPTH + 1, n))
    d_hist = np.zeros((p, ANDERSON_DEPTH + 1, n))
    n_hist = np.zeros(p, dtype=int)
    for it in range(1, ctx.max_iter):
        if active.size == 0:
            break
        sub = problem if active.size == p else problem.take(active)
        ua = u[active]
        with np.errstate(over="ignore", invalid="ignore"):
            un, oka = step(sub, _weights(sub, ua))
        s = np.sign(np.sum(un * ua, axis=-1, keepdims=True))
        un = un * np.where(s == 0, 1.0, s)
        bad = ~oka | ~np.isfinite(un).all(axis=-1)
        d = np.where(bad[:, None], 0.0, un - ua)
        delta = np.linalg.norm(d, axis=-1)
        # history of (G(u), d) for Anderson acceleration (newest last)
        g_hist[active] = np.roll(g_hist[active], -1, axis=1)
        d_hist[active] = np.roll(d_hist[active], -1, axis=1)
        g_hist[active, -1] = un
        d_hist[active, -1] = d
        n_hist[active] = np.minimum(n_hist[active] + 1, ANDERSON_DEPTH + 1)
        if it >= ACCEL_START:
            un = _anderson(g_hist[active], d_hist[active], n_hist[active], un)
        u[active] = np.where(bad[:, None], ua, un)
        n_iter[active] += 1
        done = (delta < ctx.tol) & ~bad
        status[active[done]] = int(Status.OK)
        status[active[bad]] = int(Status.NUMERICAL)
        active = active[~(done | bad)]
    return MethodOutput(u=u, n_iter=n_iter, status=status)


#: pass from which the Anderson acceleration of :func:`reweight_loop` is used
ACCEL_START = 10
#: number of past differences it combines
ANDERSON_DEPTH = 4


def _anderson(g_hist, d_hist, n_hist, g_new):
    """Anderson mixing (type II): ``u = N[g_k - sum_j gamma_j (g_{j+1} - g_j)]`` with
    ``gamma = argmin ||d_k - sum_j gamma_j (d_{j+1} - d_j)||`` over the available
    history (Walker & Ni 2011, eq. 1.2 with a small ridge)."""
    dd = np.diff(d_hist, axis=1)  # (P, m, n)
    dg = np.diff(g_hist, axis=1)
    m = dd.shape[1]
    avail = np.arange(m)[None, :] >= (m - (n_hist[:, None] - 1))  # newest differences
    dd = np.where(avail[..., None], dd, 0.0)
    dg = np.where(avail[..., None], dg, 0.0)
    a = dd @ np.swapaxes(dd, -1, -2)  # (P, m, m)
    tr = np.trace(a, axis1=-2, axis2=-1)
    ridge = 1e-10 * np.where(tr > 0, tr, 1.0)
    a = a + ridge[:, None, None] * np.eye(m) + np.where(avail, 0.0, 1.0)[:, :, None] * np.eye(m)
    rhs = np.einsum("pmn,pn->pm", dd, d_hist[:, -1])
    gam, ok = safe_solve(a, rhs[..., None])
    gam = np.where(ok[:, None], gam[..., 0], 0.0)
    x = g_new - np.einsum("pm,pmn->pn", gam, dg)
    nrm = np.linalg.norm(x, axis=-1, keepdims=True)
    good = np.isfinite(x).all(axis=-1) & (nrm[:, 0] > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(good[:, None], x / nrm, g_new)


@register(
    name="iterative_reweight",
    iterative=True,
    invariant=False,
    metric_aware=True,
    minimizes="fixed point of u = argmin_{||u||=1} sum_a W_a (u, xi_a)^2 with W_a = 1/(u, V0_a u)",
    reference=(
        "Kanatani, Sugaya, Kanazawa, Ellipse Fitting for Computer Vision (2016), "
        "ch. 2 (iterative reweight); Sampson 1982; docs/math.md §5.6"
    ),
)
def iterative_reweight(problem: Problem, ctx: MethodContext) -> MethodOutput:
    """Iterative reweight: ``u`` = unit eigenvector of ``M = sum W_a xi_a xi_a^T`` for
    its smallest eigenvalue, ``W_a = 1 / (u, V0[xi_a] u)`` from the previous ``u``.

    Starts from ``W = 1`` (LS).  Its fixed point is *not* the minimizer of the
    Sampson error (the normalization ``||u|| = 1`` biases it), and it depends on the
    coordinate system: like LS it runs on normalized data with the user's constraint
    ``||K u'|| = 1`` (``problem.metric = K^T K``: the same fixed point, solvable far from
    the origin, where the user-coordinate moment matrix has lost every digit).
    """
    n = problem.n

    def step(prob: Problem, wt: np.ndarray):
        m = prob.moment(wt)
        metric = prob.metric if prob.metric is not None else np.broadcast_to(np.eye(n), m.shape)
        return gen_eig_max(metric, sym(m))

    return reweight_loop(problem, ctx, step)


@register(
    name="renormalization",
    iterative=True,
    invariant=True,
    minimizes="fixed point of M u = lambda N u (smallest lambda), M = sum W xi xi^T, N = sum W V0",
    reference=(
        "Kanatani, Proc. ICCV 1993 / Statistical Optimization for Geometric Computation "
        "(1996) ch. 9; Kanatani, Sugaya, Kanazawa (2016) ch. 2; docs/math.md §5.6"
    ),
)
def renormalization(problem: Problem, ctx: MethodContext) -> MethodOutput:
    """Renormalization (Kanatani 1993/1994), in its modern generalized-eigenvalue form.

    With ``W_a = 1 / (u, V0[xi_a] u)`` from the previous ``u`` (``W = 1`` first, i.e.
    Taubin), ``M = sum W_a xi_a xi_a^T``, ``N = sum W_a V0[xi_a]``: ``u`` solves
    ``M u = lambda N u`` for the smallest ``lambda`` (``N u = mu M u``, largest
    ``mu``; ``N`` is only semidefinite).  It agrees with ML (FNS) to first order in
    the noise; its second-order bias is that of Taubin's method.
    """

    def step(prob: Problem, wt: np.ndarray):
        return gen_eig_max(sym(prob.vsum(wt)), sym(prob.moment(wt)))

    return reweight_loop(problem, ctx, step)


def hyper_renormalization_matrix(problem: Problem, wt: np.ndarray) -> np.ndarray:
    """``N`` of hyper-renormalization with weights ``W`` (sum form).

    ``N = sum W_a (V0_a + 2 S[xi_a e_a^T])
    - sum W_a^2 ((xi_a, M^-_{n-1} xi_a) V0_a + 2 S[V0_a M^-_{n-1} xi_a xi_a^T])``,
    ``M = sum W_a xi_a xi_a^T`` (Kanatani et al. 2014; with sums instead of
    the means ``(1/N)``, ``(1/N^2)`` and ``M/N`` of the paper, the same matrix up to the
    factor ``N``).
    """
    m = sym(problem.moment(wt))
    mm = pinv_rank(m, problem.n - 1)
    mm = np.where(np.isfinite(mm), mm, 0.0)
    xi = problem.xi
    w = problem.w
    nt = problem.vsum(wt)
    xe = np.swapaxes((w * wt)[..., None] * xi, -1, -2) @ problem.e  # sum W xi e^T
    y = np.einsum("pij,pnj->pni", mm, xi)  # M^- xi_a
    q = np.sum(xi * y, axis=-1)  # (xi_a, M^- xi_a)
    h = problem.vapply(y)  # V0_a M^- xi_a
    cross = np.swapaxes((w * wt * wt)[..., None] * h, -1, -2) @ xi
    n2 = problem.vsum(wt * wt * q) + 2 * sym(cross)
    return sym(count_scaled(problem, nt + 2 * sym(xe), n2))


@register(
    name="hyper_renormalization",
    iterative=True,
    invariant=True,
    minimizes=(
        "fixed point of N u = mu M u (largest |mu|), N the hyper-renormalization matrix: "
        "zero second-order bias"
    ),
    reference=(
        "Kanatani, Al-Sharadqah, Chernov, Sugaya, ECCV 2012 / IPSJ Trans. CVA 6 (2014) "
        "(the matrix N); Kanatani, Sugaya, Kanazawa (2016) ch. 2; docs/math.md §5.6"
    ),
)
def hyper_renormalization(problem: Problem, ctx: MethodContext) -> MethodOutput:
    """Hyper-renormalization: the iterated, weighted form of HyperLS.

    With ``W_a = 1 / (u, V0[xi_a] u)`` from the previous ``u`` (``W = 1`` first),
    ``M = sum W_a xi_a xi_a^T`` and

    ``N = sum W_a (V0_a + 2 S[xi_a e_a^T])
    - sum W_a^2 ((xi_a, M^-_{n-1} xi_a) V0_a + 2 S[V0_a M^-_{n-1} xi_a xi_a^T])``

    (Kanatani et al. 2014), ``u`` solves ``N u = mu M u`` for the largest
    ``|mu|`` (``N`` is indefinite).  The solution has no second-order bias and the
    covariance of ML to first order, so its RMS error is below HyperLS's.
    """

    def step(prob: Problem, wt: np.ndarray):
        return gen_eig_max(hyper_renormalization_matrix(prob, wt), sym(prob.moment(wt)))

    return reweight_loop(problem, ctx, step)
