"""Conic and ellipse geometry shared by the stages: Sampson distances and normals of
points to conics, which points can lie on an ellipse (grid and box queries), validity of
fitted conics, inside / outside tests.

Conics are unit 6-vectors ``u = (A, B, C, D, E, F)`` of
``A x^2 + 2 B x y + C y^2 + 2 f0 (D x + E y) + f0^2 F = 0`` with ``f0 = F0`` (the
scaling of docs/math.md §2).  Everything here is vectorized over conics and points.
"""

from __future__ import annotations

import numpy as np

from .. import _kernels

__all__ = ["F0", "perimeter", "conic_eval", "conic_terms", "on_conic", "on_conic_numpy", "on_conic_at",
           "on_conic_at_numpy", "BoxQuery", "RingQuery",
           "ring_bounds", "elliptical_radius", "valid_ellipse", "valid_conic", "inside",
           "outward", "inside_distance", "ellipses_of"]

#: the scale ``f0`` of the conic vectors (pixels)
F0 = 600.0


def perimeter(a, b):
    """Perimeter of an ellipse of semi-axes ``a, b`` (Ramanujan's second approximation)."""
    h = ((a - b) / (a + b)) ** 2
    return np.pi * (a + b) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))


def ellipses_of(u: np.ndarray):
    """``conic_to_ellipse`` of conics ``u`` (G, 6) (non-finite entries as 0): centres
    (G, 2), semi-axes (G, 2), angles (G,) and conic kinds (G,).  The native kernel
    (:func:`geomfit.image._kernels.ellipses_of`: the same values) when there is one."""
    fast = _kernels.ellipses_of(u, F0)
    if fast is not None:
        return fast
    from ...models.conic import conic_to_ellipse

    return conic_to_ellipse(np.where(np.isfinite(u), u, 0.0), F0)


def conic_eval(u: np.ndarray, x: np.ndarray):
    """Sampson distances (S, K) of points ``x`` (K, 2) or (S, K, 2) to conics ``u`` (S, 6)
    and the unit gradient directions (S, K, 2) of the conic polynomial there."""
    dist, gx, gy, gn = conic_terms(u, x)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrm = np.stack([gx / gn, gy / gn], -1)
    return dist, nrm


def conic_terms(u: np.ndarray, x: np.ndarray):
    """Sampson distances (S, K), the half gradient ``(gx, gy)`` of the conic polynomial
    and its norm at the points (see :func:`conic_eval`)."""
    a, b, c, d, e, f = (u[:, k][:, None] for k in range(6))
    px, py = x[..., 0], x[..., 1]
    fd, fe = F0 * d, F0 * e
    gx = a * px + b * py + fd
    gy = b * px + c * py + fe
    q = px * (gx + fd) + py * (gy + fe) + F0 * F0 * f  # (x, Q x) + 2 F0 (d x + e y) + F0^2 f
    gn = np.sqrt(gx * gx + gy * gy)
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = q / (2 * gn)
    return dist, gx, gy, gn


def on_conic(u: np.ndarray, px: np.ndarray, py: np.ndarray, nx: np.ndarray, ny: np.ndarray,
             tol: float | np.ndarray, cosmin: float) -> np.ndarray:
    """Bool, the shape of ``px``: points ``(px, py)`` within Sampson distance ``tol`` (a
    float, or one per conic) of their conics whose edge normals ``(nx, ny)`` make
    ``|cos| >= cosmin`` with the conic's normal (Sampson distance and angle as in
    :func:`conic_eval`; a vanishing gradient fails).  ``u`` is (6, P), one conic per
    column, and the points (K, P): the long axis last keeps numpy's inner loops long (3x
    faster than (P, K) with K = 12).

    The native kernel (:func:`geomfit.image._kernels.on_conic`: the same booleans) for
    points of shape (K, P), (P,) or (M, 1), else :func:`on_conic_numpy`."""
    fast = _kernels.on_conic(u, px, py, nx, ny, tol, cosmin, F0)
    return fast if fast is not None else on_conic_numpy(u, px, py, nx, ny, tol, cosmin)


def on_conic_numpy(u: np.ndarray, px: np.ndarray, py: np.ndarray, nx: np.ndarray, ny: np.ndarray,
                   tol: float | np.ndarray, cosmin: float) -> np.ndarray:
    """:func:`on_conic` in NumPy (the reference of the native kernel)."""
    a, b, c, d, e, f = u
    fd, fe = F0 * d, F0 * e
    gx = a * px + b * py + fd
    gy = b * px + c * py + fe
    q = px * (gx + fd) + py * (gy + fe) + F0 * F0 * f  # (x, Q x) + 2 F0 (d x + e y) + F0^2 f
    with np.errstate(invalid="ignore", over="ignore"):
        gn = np.sqrt(gx * gx + gy * gy)
        good = np.abs(q) <= (2.0 * tol) * gn
        good &= np.abs(gx * nx + gy * ny) >= cosmin * gn
        good &= gn > 0
    return good


def on_conic_at(u: np.ndarray, tol, which: np.ndarray, idx: np.ndarray, xy: np.ndarray, normal: np.ndarray,
                cosmin: float) -> np.ndarray:
    """(K,) bool: :func:`on_conic` of each (conic, point) pair given by index, the conic
    ``which[i]`` of ``u`` (G, 6) with its ``tol`` (a float or (G,)) and the point
    ``idx[i]`` of ``xy`` with its edge normal ``normal`` (M, 2): the pairs of a query,
    without gathering the points and conics into (K,) arrays first.  The native kernel
    (:func:`geomfit.image._kernels.on_conic_at`: the same booleans) when there is one,
    else :func:`on_conic_at_numpy`."""
    t = np.broadcast_to(np.asarray(tol, dtype=float), (u.shape[0],))
    fast = _kernels.on_conic_at(u, t, which, idx, xy, normal, cosmin, F0)
    return fast if fast is not None else on_conic_at_numpy(u, t, which, idx, xy, normal, cosmin)


def on_conic_at_numpy(u: np.ndarray, tol, which: np.ndarray, idx: np.ndarray, xy: np.ndarray, normal: np.ndarray,
                      cosmin: float) -> np.ndarray:
    """:func:`on_conic_at` in NumPy (the reference of the native kernel)."""
    t = np.broadcast_to(np.asarray(tol, dtype=float), (u.shape[0],))
    q, nrm = xy[idx], normal[idx]
    return on_conic_numpy(u[which].T, q[:, 0], q[:, 1], nrm[:, 0], nrm[:, 1], t[which], cosmin)


class BoxQuery:
    """Indices (ascending) of the points ``xy`` (M, 2) within the square of half-side ``r``
    around ``(cx, cy)`` (borders included), by binary search on the sorted ``x``."""

    def __init__(self, xy: np.ndarray):
        self.order = np.argsort(xy[:, 0], kind="stable")
        self.xs = xy[self.order, 0]
        self.ys = xy[self.order, 1]

    def __call__(self, cx: float, cy: float, r: float) -> np.ndarray:
        lo = int(np.searchsorted(self.xs, cx - r, side="left"))
        hi = int(np.searchsorted(self.xs, cx + r, side="right"))
        return np.sort(self.order[lo:hi][np.abs(self.ys[lo:hi] - cy) <= r])


def ring_bounds(b, tol):
    """Range ``[r_lo, r_hi]`` of the elliptical radius ``r`` (1 on the ellipse) of the
    points within Sampson distance ``tol`` of an ellipse of semi-minor axis ``b``.

    In the ellipse's frame the Sampson distance is ``|r^2 - 1| / (2 |(x'/a^2, y'/b^2)|)``
    and ``|(x'/a^2, y'/b^2)| <= r / b``, so ``|S| <= tol`` needs ``|r^2 - 1| <= 2 t r``
    (``t = tol / b``): ``r`` within ``sqrt(1 + t^2) -+ t`` (a relative 1e-6 added)."""
    t = tol * (1 + 1e-6) / b
    return np.sqrt(1 + t * t) - t, np.sqrt(1 + t * t) + t


def elliptical_radius(dx, dy, ct, st, a, c):
    """Elliptical radius (1 on the ellipse) of the offsets ``(dx, dy)`` from the centre of
    an ellipse of semi-axes ``a`` along the direction ``(ct, st)`` and ``c`` across it
    (arguments broadcast)."""
    return np.hypot((ct * dx + st * dy) / a, (ct * dy - st * dx) / c)


class RingQuery:
    """Indices (ascending) of the points ``xy`` (M, 2) that can lie within Sampson distance
    ``tol`` of an ellipse: those in the grid cells that meet the ring of
    :func:`ring_bounds` (``r`` is ``1/b``-Lipschitz, so a cell of half-diagonal ``h``
    whose centre has radius ``r_c`` holds radii within ``r_c -+ h / b``)."""

    def __init__(self, xy: np.ndarray, cell: float = 12.0):
        self.cell = float(cell)
        lo = xy.min(0) if len(xy) else np.zeros(2)
        self.lo = lo
        ij = np.floor((xy - lo) / self.cell).astype(np.int64) if len(xy) else np.zeros((0, 2), np.int64)
        self.nx = int(ij[:, 0].max(initial=0)) + 1
        self.ny = int(ij[:, 1].max(initial=0)) + 1
        key = ij[:, 1] * self.nx + ij[:, 0]
        self.order = np.argsort(key, kind="stable")
        counts = np.bincount(key, minlength=self.nx * self.ny)
        self.start = np.concatenate([[0], np.cumsum(counts)])
        cells = np.flatnonzero(counts)
        self.cells = cells
        self.cx = lo[0] + (cells % self.nx + 0.5) * self.cell
        self.cy = lo[1] + (cells // self.nx + 0.5) * self.cell
        self.half = self.cell * np.sqrt(0.5) * (1 + 1e-9)

    def __call__(self, center, semi, angle, tol: float) -> np.ndarray:
        a, c = float(semi[0]), float(semi[1])  # along ``angle``, across
        b = min(a, c)
        r_lo, r_hi = ring_bounds(b, tol)
        ct, st = np.cos(angle), np.sin(angle)
        dx, dy = self.cx - center[0], self.cy - center[1]
        r = elliptical_radius(dx, dy, ct, st, a, c)
        slack = self.half / b
        hit = self.cells[(r - slack <= r_hi) & (r + slack >= r_lo)]
        if hit.size == 0:
            return np.zeros(0, dtype=np.int64)
        lo, n = self.start[hit], self.start[hit + 1] - self.start[hit]
        pos = np.repeat(lo - np.cumsum(n) + n, n) + np.arange(int(n.sum()))
        return np.sort(self.order[pos])


    def many(self, centers: np.ndarray, semis: np.ndarray, angles: np.ndarray, tols: np.ndarray):
        """The queries of ``__call__`` for E ellipses: ``(which, idx)``, the flat pairs
        (ellipse, point index), sorted by ellipse then point.  (One call per ellipse: a
        cells x ellipses matrix and one sort of all the pairs measured 3x slower.)  The
        native kernel (:func:`geomfit.image._kernels.ring_many`) when there is one."""
        fast = _kernels.ring_many(self, centers, semis, angles, tols)
        if fast is not None:
            return fast
        got = [self(centers[k], semis[k], angles[k], float(tols[k])) for k in range(len(centers))]
        if not got:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        which = np.repeat(np.arange(len(got)), [g.size for g in got])
        return which, np.concatenate(got).astype(np.int64, copy=False)


    def many_on_conic(self, centers: np.ndarray, semis: np.ndarray, angles: np.ndarray, tols: np.ndarray,
                      u: np.ndarray, xy: np.ndarray, normal: np.ndarray, cosmin: float):
        """The pairs of :meth:`many` whose point is also :func:`on_conic` of its
        ellipse's conic ``u`` (E, 6) (within ``tols``, edge normals ``normal`` (M, 2) of the
        grid's points ``xy`` within ``arccos(cosmin)``): one native call, no (ellipse,
        candidate) arrays (:func:`geomfit.image._kernels.ring_many`), else
        :meth:`many_on_conic_numpy`."""
        t = np.broadcast_to(np.asarray(tols, dtype=float), (len(centers),))
        fast = _kernels.ring_many(self, centers, semis, angles, t, on=(u, t, xy, normal, cosmin, F0))
        if fast is not None:
            return fast
        return self.many_on_conic_numpy(centers, semis, angles, t, u, xy, normal, cosmin)

    def many_on_conic_numpy(self, centers, semis, angles, tols, u, xy, normal, cosmin: float):
        """:meth:`many_on_conic` by :meth:`many` and :func:`on_conic_at` (its reference)."""
        which, idx = self.many(centers, semis, angles, tols)
        good = on_conic_at(u, tols, which, idx, xy, normal, cosmin)
        return which[good], idx[good]


def valid_ellipse(u: np.ndarray, min_axis: float, max_axis: float):
    """Which conics ``u`` (G, 6) are finite ellipses with semi-minor axis >= ``min_axis``
    and semi-major axis <= ``max_axis``; and their centres, semi-axes and angles."""
    from ...models.conic import ConicType

    c, s, ang, kind = ellipses_of(u)
    with np.errstate(invalid="ignore"):
        ok = (kind == int(ConicType.ELLIPSE)) & np.isfinite(u).all(-1)
        ok &= (s[:, 1] >= min_axis) & (s[:, 0] <= max_axis)
    return ok, c, s, ang


def valid_conic(u: np.ndarray, min_axis: float, max_axis: float) -> np.ndarray:
    """Finite conics that are not ellipses out of the axis bounds."""
    from ...models.conic import ConicType

    c, s, ang, kind = ellipses_of(u)
    ok = np.isfinite(u).all(-1) & (kind <= int(ConicType.PARABOLA))
    ell = kind == int(ConicType.ELLIPSE)
    with np.errstate(invalid="ignore"):
        bad = ell & ((s[:, 1] < min_axis) | (s[:, 0] > max_axis))
    return ok & ~bad


def inside(u: np.ndarray, p: np.ndarray) -> bool:
    """Whether the point ``p`` (1, 2) is inside the ellipse ``u`` (the conic polynomial has
    the sign of ``-(a + c)`` there)."""
    return bool(conic_eval(u[None], p)[0][0, 0] * (u[0] + u[2]) < 0)


def outward(u: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(K, 2) outward unit normals of the ellipse ``u`` at (near) the points ``pts``."""
    _, nrm = conic_eval(u[None], pts)
    return nrm[0] * np.sign(u[0] + u[2])


def inside_distance(u: np.ndarray, pts: np.ndarray, steps: int = 10) -> np.ndarray:
    """(K,) distances of the points ``pts`` (K, 2) to the ellipse ``u`` (their orthogonal
    distances, positive inside), by the projection iteration of Nakagawa et al. (2008) eq. 43 with
    ``u`` fixed.  ``steps=1`` is the Sampson distance, which overstates the distance of a
    point inside a small ellipse: ``g (2r - g) / (2 (r - g))`` at ``g`` px inside a circle
    of radius ``r``, 6.8 for 5.7 px at r = 21."""
    x = np.asarray(pts, dtype=float)
    if steps <= 1:
        return -conic_eval(u[None], x)[0][0] * np.sign(u[0] + u[2])
    p = x.copy()
    for _ in range(steps):
        dist, gx, gy, gn = conic_terms(u[None], p)
        q = 2 * gn[0] * dist[0]  # the conic polynomial at p
        g = np.stack([gx[0], gy[0]], -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = (q + 2 * np.sum(g * (x - p), -1)) / (2 * gn[0] ** 2)
        p = x - c[:, None] * g
    ins = -np.sign(conic_eval(u[None], x)[0][0]) * np.sign(u[0] + u[2])
    return ins * np.linalg.norm(x - p, axis=-1)
