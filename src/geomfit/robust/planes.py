"""Dominant-plane detection in a consensus set of correspondences.

When most inliers of a fundamental matrix lie on one scene plane they also obey one
homography ``x' ~ H x``, and every ``F = [e']_x H`` fits them: F is then determined by
the few matches off the plane (the degeneracy DEGENSAC detects, Chum, Werner & Matas
2005, Two-view geometry estimation unaffected by a dominant plane).  :func:`dominant_plane`
finds the homography that holds the most inliers (4-point samples, DLT on Hartley-
normalized points, the largest support, one least-squares refit on it) so that
:func:`geomfit.ransac_fundamental` can say so in :attr:`RobustFit.message` and give the
plane's matches (:attr:`RobustFit.plane_inliers`).

A match is on the homography when its Sampson distance to the homography's variety
(two constraints on ``(x, y, x', y')``; :func:`homography_distances`) is at most
``t * PLANE_THRESHOLD_RATIO``: for Gaussian noise that keeps the same 99% of the plane's
matches as ``t`` keeps of the inliers of F when ``t`` is the 99% point of F's one-
constraint distance (``sqrt(chi2_2(0.99) / chi2_1(0.99)) = 1.179``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["dominant_plane", "homography_dlt", "homography_four_point", "homography_distances",
           "PLANE_THRESHOLD_RATIO"]

#: homography threshold / F threshold: sqrt(chi2.ppf(0.99, 2) / chi2.ppf(0.99, 1))
PLANE_THRESHOLD_RATIO = 1.1789
#: 4-point samples drawn (a plane holding half of the inliers is hit with probability
#: 1 - (1 - 0.5^4)^64 = 0.984), and the inliers they are scored on at most
PLANE_TRIALS = 64
PLANE_SUBSET = 128


def _hartley(p: np.ndarray) -> np.ndarray:
    """(..., m, 2) -> (..., 3, 3) similarity: centroid to 0, RMS distance sqrt(2)."""
    c = p.mean(axis=-2, keepdims=True)
    d = np.sqrt(np.mean(np.sum((p - c) ** 2, axis=-1), axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(d > 0, np.sqrt(2.0) / d, 1.0)
    t = np.zeros(p.shape[:-2] + (3, 3))
    t[..., 0, 0] = s
    t[..., 1, 1] = s
    t[..., 0, 2] = -s * c[..., 0, 0]
    t[..., 1, 2] = -s * c[..., 0, 1]
    t[..., 2, 2] = 1.0
    return t


def _apply(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Similarity ``t`` (..., 3, 3) applied to points (..., m, 2)."""
    return p * t[..., None, 0, 0][..., None] + t[..., None, :2, 2]


def homography_dlt(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Homographies ``x2 ~ H x1`` (..., 3, 3) by the DLT of the matches ``x1``, ``x2``
    (..., m, 2), m >= 4, on Hartley-normalized points; unit Frobenius norm."""
    t1, t2 = _hartley(x1), _hartley(x2)
    a, b = _apply(t1, x1), _apply(t2, x2)
    one = np.ones(a.shape[:-1])
    zero = np.zeros(a.shape[:-1] + (3,))
    p = np.concatenate([a, one[..., None]], axis=-1)  # (..., m, 3)
    r1 = np.concatenate([zero, -p, b[..., 1:2] * p], axis=-1)
    r2 = np.concatenate([p, zero, -b[..., 0:1] * p], axis=-1)
    rows = np.concatenate([r1, r2], axis=-2)  # (..., 2m, 9)
    # the least eigenvector of rows^T rows (9 x 9; the SVD of the 2m x 9 rows costs 20x
    # more at m = 1000, and the normalized rows keep its condition moderate)
    _, v = np.linalg.eigh(np.swapaxes(rows, -1, -2) @ rows)
    hn = v[..., :, 0].reshape(rows.shape[:-2] + (3, 3))
    h = _unnormalize(t2) @ hn @ t1
    with np.errstate(divide="ignore", invalid="ignore"):
        return h / np.linalg.norm(h, axis=(-2, -1), keepdims=True)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of (..., 3) vectors (np.cross costs ~50 us a call in overhead)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def homography_four_point(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Homographies ``x2 ~ H x1`` (K, 3, 3) through 4 matches each (K, 4, 2), in closed
    form: ``H ~ B adj(A)`` with ``A`` (``B``) the projective map that sends the basis
    points ``e_1, e_2, e_3, e_1 + e_2 + e_3`` to the 4 points of ``x1`` (``x2``): the
    columns of ``A`` are ``lambda_i p_i`` with ``sum_i lambda_i p_i = p_4`` (Cramer's
    rule, up to the common factor ``det``).  Adjugates instead of inverses: no division;
    a sample with 3 collinear points gives a rank-deficient ``H`` (unit Frobenius norm,
    NaN only where ``H = 0``)."""
    def basis_map(p):
        ph = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1)  # (K, 4, 3)
        c1, c2, c3, p4 = ph[:, 0], ph[:, 1], ph[:, 2], ph[:, 3]
        lam = np.stack([np.sum(_cross(c2, c3) * p4, -1), np.sum(_cross(c3, c1) * p4, -1),
                        np.sum(_cross(c1, c2) * p4, -1)], axis=-1)
        return ph[:, :3] * lam[..., None]  # rows: the columns of A

    ca = basis_map(x1)  # (K, 3, 3): row i = column i of A
    cb = basis_map(x2)
    adj = np.stack([_cross(ca[:, 1], ca[:, 2]), _cross(ca[:, 2], ca[:, 0]),
                    _cross(ca[:, 0], ca[:, 1])], axis=1)  # adj(A), row by row
    h = np.swapaxes(cb, -1, -2) @ adj
    with np.errstate(divide="ignore", invalid="ignore"):
        return h / np.linalg.norm(h, axis=(-2, -1), keepdims=True)


def homography_distances(h: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distances (K, N) of the matches ``x1``, ``x2`` (N, 2) to the homographies
    ``h`` (K, 3, 3): ``sqrt(e^T (J J^T)^-1 e)`` with ``e`` the two transfer residuals
    (rows of ``x' x h p = 0``, ``p = (x, y, 1)``) and ``J`` their derivatives in ``(x, y,
    x', y')`` (:func:`geomfit.two_view.homography_sampson_terms` with ``f0 = 1``; inf
    where undefined)."""
    from ..two_view import homography_sampson_terms

    with np.errstate(all="ignore"):
        q, det, ok = homography_sampson_terms(h[:, None], x1[:, 0], x1[:, 1], x2[:, 0], x2[:, 1], 1.0)
    q = np.where(ok & np.isfinite(q) & (det > 0), np.maximum(q, 0.0), np.inf)
    return np.sqrt(q)


def dominant_plane(x: np.ndarray, threshold: float, seed: int = 0) -> np.ndarray:
    """(N,) bool: the matches ``x`` (N, 4) (finite, pixels) on the homography that holds
    the most of them within ``threshold * PLANE_THRESHOLD_RATIO`` (Sampson distance);
    all False when fewer than 8 matches are given or none fits.

    :data:`PLANE_TRIALS` 4-point samples (from ``default_rng(seed)``: the result does
    not depend on the caller's generator) are scored on at most :data:`PLANE_SUBSET`
    of the matches; the best homography is refitted by the DLT on its support among all
    matches, whose support is returned.
    """
    with np.errstate(all="ignore"):  # (huge or repeated points: no warning escapes)
        return _dominant_plane(x, float(threshold), seed)


def _dominant_plane(x: np.ndarray, threshold: float, seed: int) -> np.ndarray:
    n = x.shape[0]
    out = np.zeros(n, dtype=bool)
    if n < 8:
        return out
    th = threshold * PLANE_THRESHOLD_RATIO
    rng = np.random.default_rng(seed)
    sub = np.sort(rng.choice(n, PLANE_SUBSET, replace=False)) if n > PLANE_SUBSET else np.arange(n)
    # 4 distinct matches per sample: the first 4 of a random permutation key
    idx = np.argsort(rng.random((PLANE_TRIALS, n)), axis=1)[:, :4]
    x1, x2 = x[:, :2], x[:, 2:]
    # the samples solved on normalized points (one similarity per image), then mapped
    # back: H = T2^-1 H_n T1
    t1, t2 = _hartley(x1), _hartley(x2)
    if not (np.isfinite(t1).all() and np.isfinite(t2).all() and t1[0, 0] > 0 and t2[0, 0] > 0):
        return out  # (coordinates beyond the float range once squared)
    hn = homography_four_point(_apply(t1, x1)[idx], _apply(t2, x2)[idx])
    ok = np.isfinite(hn).all(axis=(-2, -1))
    if not ok.any():
        return out
    h = _unnormalize(t2) @ hn[ok] @ t1
    support = np.sum(homography_distances(h, x1[sub], x2[sub]) <= th, axis=1)
    best = h[int(np.argmax(support))][None]
    mask = homography_distances(best, x1, x2)[0] <= th
    if mask.sum() >= 4:
        try:
            hr = homography_dlt(x1[mask], x2[mask])
        except np.linalg.LinAlgError:  # (eigh of a non-finite moment matrix)
            hr = np.full((3, 3), np.nan)
        if np.isfinite(hr).all():
            mr = homography_distances(hr[None], x1, x2)[0] <= th
            if mr.sum() >= mask.sum():
                mask = mr
    return mask if mask.sum() >= 4 else out


def _unnormalize(t: np.ndarray) -> np.ndarray:
    """The inverses (..., 3, 3) of the similarities ``t`` of :func:`_hartley`, in closed
    form (no solve: nothing to raise for a degenerate scale)."""
    s = t[..., 0, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / s
    out = np.zeros(t.shape)
    out[..., 0, 0] = inv
    out[..., 1, 1] = inv
    out[..., 0, 2] = -t[..., 0, 2] * inv
    out[..., 1, 2] = -t[..., 1, 2] * inv
    out[..., 2, 2] = 1.0
    return out
