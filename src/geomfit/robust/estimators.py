"""The robust-estimation protocol and its conic / fundamental-matrix implementations.

A :class:`RobustModel` tells the generic sample-consensus loop (:func:`geomfit.robust.ransac`)
everything model specific; the loop calls these hooks and nothing else:

* ``sample_size`` ``s`` and ``max_solutions`` ``K`` of its minimal solver;
* ``options``: the model's tuned :class:`~geomfit.robust.RobustOptions` (the caller's win);
* ``normalize(x)``: the similarity normalization the loop runs in;
* ``check_data(x)``: None, or why the whole data set cannot determine the model;
* ``degenerate(samples)``: a cheap test rejecting samples before solving;
* ``solve(samples)``: batched minimal solver (:mod:`geomfit.solvers`),
  ``(B, s, d) -> u (B, K, n), valid (B, K)``;
* ``prepare(x)`` / ``residuals(u, prepared)``: distances in pixels of all points to a batch of
  candidates, ``(C, n) x (N, d) -> (C, N)``;
* ``refit_u(prepared, weights, method, u0)``: a refit of some points by a registered method
  (local optimization, the influence bound);
* ``refit(x, weights, method, u0)``: the final fit through :func:`geomfit.fit`;
* ``describe(x, threshold)``: a note on the final consensus set for
  :attr:`RobustFit.message` and the inliers it concerns (the fundamental matrix: a
  dominant plane), run lazily when the message is read.

:class:`MinimalSolverEstimator` implements all but ``solve`` for any
:class:`~geomfit.Model`, generically: the residual is the Sampson distance

    d_a(u) = |(u, xi_a)| / sqrt((u, V0[xi_a] u)),   V0[xi_a] = T_a T_a^T   (docs/math.md §1)

(the first-order distance of ``x_a`` to the curve ``(u, xi(x)) = 0``, in pixels, for
identity point covariance), computed from the model's ``embed`` and ``jacobian_rows``
(or ``jacobian``) for all candidates at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .. import solvers
from ..errors import Status
from .options import RobustOptions

__all__ = [
    "RobustModel",
    "MinimalSolverEstimator",
    "ConicEstimator",
    "FundamentalEstimator",
    "SampsonData",
    "sampson_distances",
    "estimator_for",
    "default_final_method",
    "leverages",
    "MIN_TRIALS_F",
]


@runtime_checkable
class RobustModel(Protocol):
    """Every hook :func:`geomfit.robust.ransac` uses (see the module docstring); the loop
    probes nothing else.  :class:`MinimalSolverEstimator` implements all of them but
    ``solve`` for any :class:`~geomfit.Model`."""

    model: Any
    sample_size: int
    max_solutions: int
    #: the model's tuned defaults; fields left None take the generic ones
    options: RobustOptions

    def normalize(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(N, d) finite points -> ``(x_n, K, s)``: normalized points, ``u ∝ K u_n``
        (n, n), and the scale (distances in ``x`` = ``s`` x distances in ``x_n``)."""
        ...

    def check_data(self, x: np.ndarray) -> str | None:
        """(N, d) finite points -> None, or why they cannot determine the model at all."""
        ...

    def degenerate(self, samples: np.ndarray) -> np.ndarray:
        """(B, s, d) -> (B,) bool: reject these samples without solving."""
        ...

    def solve(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, s, d) -> ``u`` (B, K, n), ``valid`` (B, K)."""
        ...

    def prepare(self, x: np.ndarray) -> Any:
        """Precompute what :meth:`residuals` and :meth:`refit_u` need from the points
        ``x`` (N, d)."""
        ...

    def residuals(self, u: np.ndarray, prepared: Any) -> np.ndarray:
        """(C, n) candidates -> (C, N) non-negative distances in pixels (inf if undefined)."""
        ...

    def refit_u(self, prepared: Any, weights: np.ndarray, method: str, u0: np.ndarray | None = None, *,
                tol: float = 1e-8, max_iter: int = 50) -> np.ndarray | None:
        """Unit ``u`` (n,) fitted by the registered ``method`` to the prepared points with
        ``weights`` (N,) > 0 (satisfying the model's constraints), or None if it failed."""
        ...

    def refit(self, x: np.ndarray, weights: np.ndarray, method: str, u0: np.ndarray | None = None):
        """The final fit with a registered method; ``x`` (..., N, d), ``weights`` (..., N)
        -> FitResult."""
        ...

    def describe(self, x: np.ndarray, threshold: float) -> tuple[str | None, np.ndarray | None]:
        """What :attr:`RobustFit.message` should note about a final consensus set ``x``
        (M, d) at ``threshold``: a sentence (None: nothing) and an (M,) bool mask of the
        inliers it concerns (None: none), e.g. the matches on a dominant plane.  Called
        lazily, when the message or :attr:`RobustFit.plane_inliers` is read."""
        ...


@dataclass(frozen=True)
class SampsonData:
    """Embedded points for :func:`sampson_distances`: ``xi`` (N, n), ``trows`` (N*d, n)
    (the rows of ``T_a^T``, i.e. ``d xi / d x_k``, stacked), ``d`` the point dimension."""

    xi: np.ndarray
    trows: np.ndarray
    d: int
    x: np.ndarray | None = None  # (N, d) the points (for refits)


def embedded_rows(model, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(fin, xi, trows)`` of points ``x`` (..., N, d): the finite-point mask (..., N),
    ``xi`` (..., N, n) and the rows of ``T^T`` (..., N, d, n), both evaluated at 0 for
    non-finite points (the model's ``jacobian_rows`` when it has one)."""
    fin = np.isfinite(x).all(axis=-1)
    xs = np.where(fin[..., None], x, 0.0)
    xi = model.embed(xs)
    if hasattr(model, "jacobian_rows"):
        tr = model.jacobian_rows(xs)
    else:
        tr = np.swapaxes(model.jacobian(xs), -1, -2)
    return fin, xi, tr


def prepare_sampson(model, x: np.ndarray) -> SampsonData:
    """Embed ``x`` (N, d) once for repeated :func:`sampson_distances` calls (and keep
    the points, for :meth:`MinimalSolverEstimator.refit_u`).

    Non-finite points get ``xi = 0`` rows and are given infinite distances later (their
    ``T`` rows are zeroed too, see :func:`sampson_distances`).
    """
    fin, xi, tr = embedded_rows(model, np.asarray(x, dtype=float))  # tr (N, d, n)
    xi = np.where(fin[:, None], xi, np.nan)
    n = xi.shape[-1]
    return SampsonData(xi=np.ascontiguousarray(xi), trows=np.ascontiguousarray(tr.reshape(-1, n)),
                       d=x.shape[-1], x=np.asarray(x, dtype=float))


def sampson_distances(u: np.ndarray, data: SampsonData) -> np.ndarray:
    """Sampson distances ``|(u, xi_a)| / ||T_a^T u||`` (pixels) of all points to all
    candidates: ``u`` (C, n) -> (C, N).

    Two matrix products (``xi u`` and ``T^T u`` for all points and candidates); a point
    where ``T_a^T u = 0`` gets distance 0 if it satisfies the equation exactly, else inf;
    non-finite points get inf.
    """
    u = np.asarray(u, dtype=float)
    c = u.shape[0]
    npts = data.xi.shape[0]
    r = u @ data.xi.T  # (C, N)
    gu = (u @ data.trows.T).reshape(c, npts, data.d)
    q = np.einsum("cnd,cnd->cn", gu, gu)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.abs(r) / np.sqrt(q)
    out = np.where(q > 0, out, np.where(r == 0, 0.0, np.inf))
    return np.where(np.isnan(out), np.inf, out)


def leverage_terms(model, x: np.ndarray, u: np.ndarray):
    """The per-point parts of a leverage, batched: ``P xi_a`` (..., N, n) with ``P`` the
    tangent projector at ``u`` (..., n), ``q_a = (u, V0_a u)`` (..., N) (identity point
    covariance) and the finite-point mask (..., N); non-finite points are evaluated at 0."""
    from ..methods._problem import tangent_projector

    u = np.asarray(u, dtype=float)
    fin, xi, tr = embedded_rows(model, np.asarray(x, dtype=float))
    q = np.sum(np.einsum("...ndi,...i->...nd", tr, u) ** 2, axis=-1)
    proj = tangent_projector(model, u)
    pxi = np.einsum("...ij,...nj->...ni", proj, xi)
    return pxi, q, fin


def leverages(model, x: np.ndarray, u: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Leverages ``h_a = W_a (P xi_a)^T V (P xi_a)`` (N,) of all points ``x`` (N, d) under
    a fit ``u`` (n,) to the points ``mask``: ``V = (sum_{b in mask} W_b (P xi_b)(P xi_b)^T)^-``
    of rank ``model.dof`` (the first-order covariance of ``u`` over ``sigma^2``,
    docs/math.md §9.3, at the estimate), ``P`` the tangent projector at ``u``, ``W_a = 1/(u, V0_a u)``.

    For the points of the fit ``sum h_a = dof``, and ``|d_a| / (1 - h_a)`` is a point's
    deletion residual (to first order); for the other points ``h_a`` is the variance,
    over ``sigma^2``, that the fit's error adds to their Sampson residual (out-of-sample
    leverage).  Non-finite points get NaN.
    """
    n = model.n
    pxi, q, fin = leverage_terms(model, x, u)
    with np.errstate(divide="ignore", invalid="ignore"):
        wgt = np.where(q > 0, 1.0 / q, 0.0)
    sel = mask & fin
    a = (pxi[sel] * wgt[sel, None]).T @ pxi[sel]
    # scale for the eigen-decomposition: pixel-unit moments span many decades
    sc = np.sqrt(np.clip(np.diag(a), 1e-300, None))
    ev, vec = np.linalg.eigh(a / np.outer(sc, sc))
    k = int(getattr(model, "dof", n - 1))
    top = vec[:, -k:] / ev[-k:]
    v = (top @ vec[:, -k:].T) / np.outer(sc, sc)
    h = wgt * np.einsum("ni,ij,nj->n", pxi, v, pxi)
    return np.where(fin, h, np.nan)


def default_final_method(model) -> str:
    """The registered method of the final refit: ``efns`` (then ``ml``) for a model with
    internal constraints, else ``ml`` (then ``fns``): the statistically optimal fits."""
    from ..methods import METHODS

    order = ("efns", "ml", "fns") if getattr(model, "n_constraints", 0) else ("ml", "fns")
    for name in order:
        if name in METHODS:
            return name
    return "fns"


class MinimalSolverEstimator:
    """Generic part of a :class:`RobustModel`: normalization, Sampson residuals and refits
    (through the method registry) for any :class:`~geomfit.Model`.

    Subclasses set ``sample_size``, ``max_solutions``, ``options`` (their tuned defaults)
    and implement ``solve`` (and may extend ``degenerate``, which by default rejects
    samples with repeated or non-finite points, and ``check_data``).

    Parameters
    ----------
    model : Model
    lo_method : str, optional
        Registered method of the local optimization refits (default: ``options``'s, else
        ``"fns"``: the Sampson-error minimizer).
    final_method : str, optional
        Registered method of the final refit (default :func:`default_final_method`).
    """

    sample_size: int = 0
    max_solutions: int = 1
    #: the model's tuned defaults (unset fields: :data:`~geomfit.robust.options.GENERIC`)
    options: RobustOptions = RobustOptions()

    def __init__(self, model, lo_method: str | None = None, final_method: str | None = None):
        from ..methods import get_method

        self.model = model
        changes: dict[str, Any] = {}
        if lo_method is not None:
            get_method(lo_method)  # validate names early
            # an explicit LO method is used on problems of every size
            changes.update(lo_method=lo_method, small_lo_max=0)
        if final_method is not None:
            get_method(final_method)
            changes["final_method"] = final_method
        if changes:
            self.options = self.options.replace(**changes)

    @property
    def lo_method(self) -> str:
        """The LO method of :attr:`options` (``fns`` when unset)."""
        return self.options.lo_method or "fns"

    @property
    def final_method(self) -> str:
        """The final method of :attr:`options` (:func:`default_final_method` when unset)."""
        return self.options.final_method or default_final_method(self.model)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(model={self.model!r}, lo_method={self.lo_method!r}, "
            f"final_method={self.final_method!r})"
        )

    def normalize(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(x_n, K, s)``: the points ``x`` (N, d) similarity-normalized
        (:meth:`Model.similarity_normalize`: centroid, RMS distance ``f0``), ``K`` (n, n)
        with ``u ∝ K u_n`` and the scale ``s`` (distances in ``x`` are ``s`` times those
        in ``x_n``)."""
        x = np.asarray(x, dtype=float)
        w = np.isfinite(x).all(axis=-1).astype(float)
        with np.errstate(all="ignore"):
            xn, kmat, s = self.model.similarity_normalize(np.where(w[:, None] > 0, x, 0.0)[None], w[None])
        return xn[0], kmat[0], float(s[0])

    def check_data(self, x: np.ndarray) -> str | None:
        """None, or why the points ``x`` (N, d) (finite) cannot determine the model at
        all (then no sample is drawn; ``stop_reason = "degenerate_data"``)."""
        return None

    def degenerate(self, samples: np.ndarray) -> np.ndarray:
        return solvers.repeated_points(samples)

    def solve(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def prepare(self, x: np.ndarray) -> Any:
        """:func:`prepare_sampson` (a :class:`SampsonData`, the points kept)."""
        return prepare_sampson(self.model, x)

    def residuals(self, u: np.ndarray, prepared: Any) -> np.ndarray:
        """:func:`sampson_distances` of all points to all candidates ``u`` (C, n)."""
        return sampson_distances(u, prepared)

    def describe(self, x: np.ndarray, threshold: float) -> tuple[str | None, np.ndarray | None]:
        """Nothing to note (the generic model)."""
        return None, None

    def constrain(self, u: np.ndarray) -> np.ndarray:
        """An unconstrained estimate (normalized coordinates of a refit) brought onto the
        model's constraints before it is scored: identity without constraints, else the
        Newton projection :func:`~geomfit.methods._constrained.project_constraints`."""
        if not self.model.n_constraints:
            return u
        from ..methods._constrained import project_constraints

        return project_constraints(self.model, u)

    def refit_u(self, prepared, weights: np.ndarray, method: str, u0: np.ndarray | None = None, *,
                tol: float = 1e-8, max_iter: int = 50) -> np.ndarray | None:
        """Unit ``u`` (n,) fitted by the registered ``method`` to the points of ``prepared``
        with ``weights > 0`` (with those weights), or None if it failed: the refits of the
        local optimization and of the influence bound.

        The computation of :func:`geomfit.fit` (similarity normalization of those points
        for invariant methods, the registered method on the :class:`Problem`, back to the
        coordinates of ``prepared``) without its validation, degeneracy test, self-check
        and error bars, which the many refits of a consensus search do not need (they are
        only scored; the final fit is :meth:`refit`).  An iterative method starts from
        ``u0``; its last-resort safeguard (``safeguard`` option, LM after a method that
        stopped at ``max_iter``) is off.  An unconstrained method on a constrained model
        is followed by :meth:`constrain` in the normalized coordinates.
        """
        from .._linalg import normalize, safe_solve
        from ..methods import get_method
        from ..methods._problem import build_problem
        from ..methods._registry import MethodContext

        spec = get_method(method)
        model = self.model
        x = prepared.x
        sel = np.flatnonzero((np.asarray(weights) > 0) & np.isfinite(x).all(axis=-1))
        if sel.size <= self.sample_size:
            return None
        xb = x[sel][None]
        w = np.asarray(weights, dtype=float)[sel][None]
        n = model.n
        with np.errstate(all="ignore"):
            if spec.invariant or spec.metric_aware:
                xn, kmat, _ = model.similarity_normalize(xb, w)
            else:
                xn, kmat = xb, np.eye(n)[None]
            prob = build_problem(model, xn, w, None)
            if spec.metric_aware:
                prob.metric = np.swapaxes(kmat, -1, -2) @ kmat
            u0n = None
            if u0 is not None and spec.iterative and np.isfinite(u0).all():
                u0n = normalize(safe_solve(kmat, np.asarray(u0, dtype=float)[None, :, None])[0][..., 0])
            opts = {"safeguard": False} if "safeguard" in spec.options else {}
            out = spec.func(prob, MethodContext(tol=tol, max_iter=max_iter, u0=u0n, options=opts))
            un = out.u if (spec.constrained or not model.n_constraints) else self.constrain(out.u)
            u = normalize(np.einsum("pij,pj->pi", kmat, un))[0]
        st = int(np.asarray(out.status).reshape(-1)[0])
        if st >= int(Status.TOO_FEW_POINTS) or not np.isfinite(u).all():
            return None
        return u

    def refit(self, x: np.ndarray, weights: np.ndarray, method: str, u0: np.ndarray | None = None):
        """The final fit: :func:`geomfit.fit` of ``method`` on ``x`` (..., N, d) with
        ``weights`` (non-finite points are given weight 0 by the caller); ``u0`` is passed
        to iterative methods only."""
        from ..fit import fit

        kw = self._start(method, u0)
        with np.errstate(all="ignore"):
            return fit(self.model, x, method, weights=weights, errors="nan", **kw)

    @staticmethod
    def _start(method: str, u0) -> dict:
        from ..methods import get_method

        if u0 is not None and get_method(method).iterative and np.isfinite(u0).all():
            return {"u0": u0}
        return {}


class ConicEstimator(MinimalSolverEstimator):
    """Conics: 5-point minimal solver (:func:`geomfit.solvers.conic_five_point`); samples
    with repeated or 3 collinear points are rejected before solving.

    ``options``: ``sample_efficiency = 0.3``: on an arc, a conic through 5 inliers bunched
    together is often far off (measured: 100 points on a 120-degree arc of a 200 x 100
    ellipse, sigma 0.5 px, threshold 1.5 px: about 2/3 of the all-inlier samples with at
    least 20 inliers lead local optimization to the true consensus), so the adaptive number
    of trials is computed for 0.3 times the textbook success rate (0.5 still left one
    catastrophic failure in 500 trials of that scene).  ``closed_efficiency = 1.0``: once
    the best model is an ellipse whose inliers occupy all :attr:`sectors` sectors of its
    parametric angle (:meth:`efficiency`), any 5 of them are spread around it and the
    textbook rate applies (bench conic scene, 80 points on a full ellipse + 120 clutter:
    trials 1323 -> 396, no miss in 1000 seeds, the same precision; docs/robust.md).
    Local optimization uses ``taubin``
    (cheap, nearly unbiased; the final refit is ``ml``).  Deletion residuals off: for
    conics they do not help (500 trials of the arc scene: 1.050 vs 1.045 times the clean
    ``ml`` RMS).
    """

    sample_size = 5
    max_solutions = 1
    options = RobustOptions(lo_method="taubin", sample_efficiency=0.3, closed_efficiency=1.0)
    #: sectors of the parametric angle that the inliers of a closed consensus occupy
    sectors = 12

    def efficiency(self, u: np.ndarray, x_in: np.ndarray, eta: float, eta_closed: float) -> float:
        """The sample efficiency of the adaptive count for the best model ``u`` (the
        loop's normalized coordinates) with inliers ``x_in`` (M, 2): ``eta_closed`` where
        ``u`` is an ellipse whose inliers occupy all :attr:`sectors` sectors of its
        parametric angle (a closed consensus), else ``eta``
        (native/include/geomfit/robust/models.hpp ConicRobust::efficiency)."""
        a, b, c, d, e = (float(v) for v in u[:5])
        f0 = float(self.model.f0)
        det = a * c - b * b
        if not det > 0 or x_in.shape[0] < self.sectors:
            return eta
        x0, y0 = f0 * (b * e - c * d) / det, f0 * (b * d - a * e) / det
        th = 0.5 * math.atan2(2 * b, a - c)
        cs, sn = math.cos(th), math.sin(th)
        l1 = a * cs * cs + 2 * b * cs * sn + c * sn * sn
        l2 = a * sn * sn - 2 * b * cs * sn + c * cs * cs
        dx, dy = x_in[:, 0] - x0, x_in[:, 1] - y0
        phi = np.arctan2(math.sqrt(abs(l2)) * (-sn * dx + cs * dy), math.sqrt(abs(l1)) * (cs * dx + sn * dy))
        k = np.clip(((phi + math.pi) * (self.sectors / (2 * math.pi))).astype(int), 0, self.sectors - 1)
        return eta_closed if np.unique(k).size == self.sectors else eta

    def degenerate(self, samples: np.ndarray) -> np.ndarray:
        return solvers.repeated_points(samples) | solvers.collinear_triples(samples)

    def solve(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return solvers.conic_five_point(self.model, samples)


#: default ``min_trials`` of the fundamental matrix: on real pairs with a high inlier
#: ratio the adaptive count alone stops after one batch, often in a near-planar local
#: optimum (kusvod2, threshold 1 px: median validation error 0.89 -> 0.71 px)
MIN_TRIALS_F = 100
#: default ``min_work`` of the fundamental matrix (point evaluations): on small near-planar
#: pairs the count of ``MIN_TRIALS_F`` still stops before a sample with two off-plane
#: inliers comes (kusvod2, 40 seeds: ``box`` at 1 px 90 px validation error in 6 runs ->
#: 0, ``valbonne`` at 2 px 2.2-28.7 px in 4 -> 0, at 1 px 16 -> 5; docs/robust.md); at
#: N = 1000 it asks for no more trials than ``MIN_TRIALS_F``
MIN_WORK_F = 60_000


class FundamentalEstimator(MinimalSolverEstimator):
    """Fundamental matrices from 7 (default; up to 3 candidates) or 8 correspondences.

    Samples with a repeated point in either image are rejected before solving; the
    solvers reject rank-deficient systems; a data set whose every match has zero
    disparity (two identical images) is refused before sampling (:meth:`check_data`).
    The final refit goes through :func:`geomfit.fit_fundamental`'s pipeline (rank
    correction of unconstrained methods, the homography test: inliers explained by one
    plane or a pure rotation give status DEGENERATE, F being undetermined).

    ``options`` (the measurements behind each value):

    * ``lo_method = "fns"``, ``lo_max_iter = 2``: LO refits by FNS from the previous model
      followed by the SVD rank-2 correction (:meth:`constrain`); 2 rather than 3
      iterations: the same accuracy on the two-planes scene and kusvod2, the LO loop refits
      again anyway.
    * ``small_lo_method = "direct"`` below ``small_lo_max = 140`` correspondences (20 x
      the 7 degrees of freedom of F): on small sets the unconstrained fit is poorly
      determined and its SVD projection can lead the consensus search to a wrong set
      (kusvod2, threshold 2 px, 5 seeds: ``leafs`` (91 matches) 2.87 px validation error
      in 4 of 5 runs with FNS LO, 0.99 px in all with ``direct``; ``valbonne`` (42) 2.39 ->
      0.89 px); on large problems FNS + SVD is as accurate and about 3x cheaper.
    * ``core_method = "direct"``: the constrained fit of the influence bound's core, where
      FNS + rank 2 classified worse (two-planes scene, N = 300, 50% clutter: 1.22 vs
      1.10 x KCR); ``influence = 3`` (see :func:`geomfit.robust.ransac`, step 6).
    * ``leverage = True``: clutter correspondences that fall in the epipolar band of a
      first fit far from the inliers (high leverage) pull it; judging the final inliers by
      deletion residuals removes most of them (two-planes scene, N = 300, sigma = 1, 30%
      clutter, threshold 3 px: RMS error 1.8 -> 1.13-1.18 times the KCR bound).
    * ``sample_efficiency = 0.5``: 7 noisy points rarely give an F close enough for LO to
      reach the full consensus on scenes near planar degeneracy (two planes).
    * ``min_trials = 100`` (:data:`MIN_TRIALS_F`).
    * ``score_scale = 1.5``: MSAC scores at 1.5 x the inlier threshold.  Near a planar
      degeneracy, a wrong F through the dominant plane (``F = [e']x H`` with a free
      epipole) fits its inliers much more tightly than the true F fits the off-plane
      points; at a tight threshold MSAC then prefers it although it has fewer inliers
      (kusvod2 ``box`` at 1 px: the wrong F 198 inliers, MSAC 52.2 px^2; the right one
      223 inliers, 56.2).  Measured, threshold 1 px, 5 seeds: ``box`` 95 / 95 / 90 / 2.6 /
      90 px validation error -> 2.2 px in all, ``valbonne`` 28.7 px in 4 of 5 -> 0.89 px in
      4 of 5 (2.5 in one), ``graff`` 8.2 px in 1 of 5 -> <= 1.3; ``leafs`` 1.8 px in 2 of
      5 -> 2.5; median of the 16 pairs x 3 seeds 0.553 -> 0.571 px at 1 px, 0.644 ->
      0.661 at 2 px.  On the two-planes scene (N = 300, threshold 3 sigma, 200 trials)
      the RMS error moved by at most 1% (1.073 -> 1.084 and 1.099 -> 1.100 x KCR at
      30 / 50% clutter).
    * ``trim_sigmas = 3``: where the threshold is loose for the noise (``t >= 3.2
      sigma_hat``), inliers beyond 3 sigma_hat in studentized residual are dropped
      (step 7 of :func:`geomfit.robust.ransac`): kusvod2 at 2 px 0.663 -> 0.551 px
      (mean over 20 seeds; USAC_MAGSAC 0.566), 1 px unchanged (docs/robust.md).
    """

    options = RobustOptions(
        lo_method="fns", lo_max_iter=2, small_lo_method="direct", small_lo_max=140,
        core_method="direct", influence=3.0, influence_rounds=1, leverage=True, sample_efficiency=0.5,
        min_trials=MIN_TRIALS_F, score_scale=1.5, trim_sigmas=3.0, min_work=MIN_WORK_F,
    )

    def __init__(self, model, solver: str = "7pt", lo_method: str | None = None,
                 final_method: str | None = None):
        from ..errors import InvalidParameterError

        if solver not in ("7pt", "8pt"):
            raise InvalidParameterError(f"solver must be '7pt' or '8pt', got {solver!r}")
        super().__init__(model, lo_method=lo_method, final_method=final_method)
        self.solver = solver
        self.sample_size = 7 if solver == "7pt" else 8
        self.max_solutions = 3 if solver == "7pt" else 1

    def check_data(self, x: np.ndarray) -> str | None:
        """Two identical images (every match has zero disparity: ``x = x'``) satisfy
        ``x^T F x = 0`` for every skew-symmetric F: F is undetermined (the test of
        :func:`geomfit.fit_fundamental`, ``ZERO_DISPARITY_RTOL`` of the extent)."""
        from ..two_view import ZERO_DISPARITY_RTOL

        d = np.max(np.abs(x[:, :2] - x[:, 2:])) if x.shape[0] else 0.0
        ext = float(np.max(np.ptp(x, axis=0))) if x.shape[0] else 0.0
        if d <= ZERO_DISPARITY_RTOL * ext:
            return (f"every one of the {x.shape[0]} matches has zero disparity (the two images "
                    "are the same): the fundamental matrix is undetermined")
        return None

    def degenerate(self, samples: np.ndarray) -> np.ndarray:
        return solvers.repeated_points(samples[..., :2]) | solvers.repeated_points(samples[..., 2:])

    def prepare(self, x: np.ndarray) -> Any:
        """An ``_EpipolarData``: homogeneous points ``(x, y, f0)``, ``(x', y', f0)`` for :meth:`residuals` (and the
        points, for :meth:`refit_u`)."""
        x = np.asarray(x, dtype=float)
        fin = np.isfinite(x).all(axis=-1)
        xs = np.where(fin[:, None], x, 0.0)
        f0 = self.model.f0
        one = np.full(x.shape[0], f0)
        a = np.stack([xs[:, 0], xs[:, 1], one])  # (3, N)
        b = np.stack([xs[:, 2], xs[:, 3], one])
        return _EpipolarData(a=a, b=b, fin=fin, x=x)

    def residuals(self, u: np.ndarray, prepared: Any) -> np.ndarray:
        """Sampson distances (C, N) of all correspondences to all candidates ``u`` (C, 9):
        ``|a^T F b| / sqrt((F b)_1^2 + (F b)_2^2 + (F^T a)_1^2 + (F^T a)_2^2)`` with
        ``a = (x, y, f0)``, ``b = (x', y', f0)`` (the generic :func:`sampson_distances`
        for this model, from two batched 3 x 3 products instead of the 9 x 4N Jacobian
        rows)."""
        u = np.asarray(u, dtype=float)
        f = u.reshape(-1, 3, 3)
        fb = np.matmul(f, prepared.b)  # (C, 3, N): epipolar lines in image 1
        fta = np.matmul(np.swapaxes(f, -1, -2), prepared.a)  # lines in image 2
        a = prepared.a
        r = fb[:, 0] * a[0]
        r += fb[:, 1] * a[1]
        r += fb[:, 2] * a[2]
        q = np.square(fb[:, 0])
        q += np.square(fb[:, 1])
        q += np.square(fta[:, 0])
        q += np.square(fta[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.abs(r)
            out /= np.sqrt(q)
        bad = ~(q > 0)
        if bad.any():
            out[bad] = np.where(r[bad] == 0, 0.0, np.inf)
        out[:, ~prepared.fin] = np.inf
        np.nan_to_num(out, copy=False, nan=np.inf, posinf=np.inf)
        return out

    def constrain(self, u: np.ndarray) -> np.ndarray:
        """SVD rank-2 correction of an unconstrained LO fit (in its normalized
        coordinates): a rank-3 ``F`` has one more degree of freedom with which to pull
        clutter into its band (measured: LO by plain FNS chose consensus sets that EFNS
        then fitted 10 times worse than the clean data)."""
        return self.model.project_rank2(u)

    def refit(self, x: np.ndarray, weights: np.ndarray, method: str, u0: np.ndarray | None = None):
        """The final fit through :func:`geomfit.fit_fundamental`'s pipeline
        (:func:`geomfit.two_view.fit_correspondences`: rank correction of unconstrained
        methods, the homography test)."""
        from ..two_view import fit_correspondences

        kw = self._start(method, u0)
        with np.errstate(all="ignore"):
            return fit_correspondences(x, method, model=self.model, weights=weights, errors="nan", **kw)

    def describe(self, x: np.ndarray, threshold: float) -> tuple[str | None, np.ndarray | None]:
        """A dominant plane (:func:`geomfit.robust.planes.dominant_plane`): when at least
        :data:`DOMINANT_PLANE_FRACTION` of the inliers ``x`` (M, 4) fit one homography,
        the sentence says how many and on how many matches off the plane F rests; the
        mask is the plane's matches (also when they are fewer)."""
        from .planes import dominant_plane

        m = dominant_plane(x, threshold)
        k, n = int(m.sum()), int(m.size)
        if n == 0 or k < DOMINANT_PLANE_FRACTION * n:
            return None, m
        off = n - k
        tail = (" (fewer than 2 x 7: F is barely determined by them)" if off < 14
                else "")
        return (f"dominant plane: {k} of the {n} inliers ({100.0 * k / n:.0f}%) fit one homography, "
                f"F rests on the {off} matches off it{tail}"), m

    def solve(self, samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.solver == "7pt":
            return solvers.fundamental_seven_point(self.model, samples)
        return solvers.fundamental_eight_point(self.model, samples)


#: share of the inliers on one homography from which :attr:`RobustFit.message` notes a
#: dominant plane (kusvod2 at 1 px: ``box`` 83%, ``graff`` 74%, ``corr`` 66%, ``booksh``
#: 51%, ``valbonne`` 47%, the other 11 pairs 16-47%)
DOMINANT_PLANE_FRACTION = 0.5


@dataclass(frozen=True)
class _EpipolarData:
    a: np.ndarray  # (3, N) (x, y, f0)
    b: np.ndarray  # (3, N) (x', y', f0)
    fin: np.ndarray  # (N,) finite points
    x: np.ndarray  # (N, 4) the points


def estimator_for(model) -> RobustModel:
    """The :class:`RobustModel` of a plain :class:`~geomfit.Model` (or ``model`` itself
    when it already is one)."""
    from ..errors import InvalidParameterError
    from ..models import ConicModel
    from ..models.fundamental import FundamentalModel

    if isinstance(model, MinimalSolverEstimator) or isinstance(model, RobustModel):
        return model
    if isinstance(model, ConicModel):
        return ConicEstimator(model)
    if isinstance(model, FundamentalModel):
        return FundamentalEstimator(model)
    raise InvalidParameterError(
        f"no minimal solver known for {type(model).__name__}; pass a RobustModel "
        "(see geomfit.robust.MinimalSolverEstimator)"
    )
