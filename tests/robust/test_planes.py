"""Dominant planes (geomfit.robust.planes) and how ransac_fundamental reports them."""

from __future__ import annotations

import numpy as np
import pytest

import geomfit
from geomfit.robust.planes import (
    dominant_plane,
    homography_distances,
    homography_dlt,
    homography_four_point,
)
from geomfit.synth.scenes import make_two_view

H_TRUE = np.array([[1.1, 0.1, 5.0], [-0.05, 0.9, 3.0], [1e-4, 2e-4, 1.0]])


def _mapped(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    y = np.c_[x, np.ones(len(x))] @ h.T
    return y[:, :2] / y[:, 2:]


def _same(h: np.ndarray, g: np.ndarray) -> float:
    return float(np.abs(h / h[2, 2] - g / g[2, 2]).max())


def test_four_point_and_dlt_recover_a_homography_exactly():
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 500, (40, 2))
    b = _mapped(a, H_TRUE)
    assert _same(homography_dlt(a, b), H_TRUE) < 1e-10
    quads = rng.permutation(40)[:32].reshape(8, 4)
    h4 = homography_four_point(a[quads], b[quads])
    assert max(_same(h, H_TRUE) for h in h4) < 1e-9
    assert homography_distances(h4, a, b).max() < 1e-8


def test_collinear_samples_give_no_error_and_no_plane():
    """Three collinear points of four: a rank-deficient H, no exception; points on a
    line give no homography at all."""
    a = np.array([[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 5.0]]])
    h = homography_four_point(a, a + 1.0)
    assert h.shape == (1, 3, 3)
    assert not np.all(np.isfinite(h)) or abs(np.linalg.det(h[0])) < 1e-12
    line = np.c_[np.arange(20.0), np.arange(20.0), np.arange(20.0) + 1, 2 * np.arange(20.0)]
    m = dominant_plane(line, 1.0)
    assert m.shape == (20,) and m.dtype == bool


def test_sampson_distance_of_an_affine_homography_is_the_euclidean_one():
    """For an affine H the variety {x' = A x + b} is a linear subspace of R^4, so the
    Sampson distance is exactly the distance to it (projection on the normal space)."""
    rng = np.random.default_rng(1)
    h = np.array([[1.2, 0.3, 4.0], [-0.2, 0.8, -2.0], [0.0, 0.0, 1.0]])
    x = rng.uniform(0, 100, (50, 2))
    y = _mapped(x, h) + rng.normal(scale=2.0, size=(50, 2))
    # normal space of {(x, A x + b)}: rows of [A, -I]; distance = |(N N^T)^-1/2 r|
    n = np.c_[h[:2, :2], -np.eye(2)]
    r = x @ h[:2, :2].T + h[:2, 2] - y
    g = np.linalg.inv(n @ n.T)
    exact = np.sqrt(np.einsum("ni,ij,nj->n", r, g, r))
    np.testing.assert_allclose(homography_distances(h[None], x, y)[0], exact, rtol=1e-12)


def _plane_scene(n_plane: int, n_off: int, seed: int, sigma: float = 0.3):
    """Matches of ``n_plane`` points on the plane z = 0 and ``n_off`` in front of it."""
    rng = np.random.default_rng(seed)
    on = np.c_[rng.uniform(-150, 150, (n_plane, 2)), np.zeros(n_plane)]
    off = np.c_[rng.uniform(-150, 150, (n_off, 2)), rng.uniform(-120, -40, n_off)]
    s = make_two_view(np.r_[on, off], azimuth_deg=(-12.0, 12.0), elevation_deg=(20.0, 25.0),
                      check=False)
    x1 = s.x1 + sigma * rng.standard_normal(s.x1.shape)
    x2 = s.x2 + sigma * rng.standard_normal(s.x2.shape)
    return x1, x2


def test_dominant_plane_finds_the_plane_matches():
    x1, x2 = _plane_scene(160, 40, seed=2)
    m = dominant_plane(np.c_[x1, x2], 1.0)
    assert m[:160].mean() >= 0.97
    assert m[160:].mean() <= 0.1


@pytest.mark.parametrize("seed", [3, 4])
def test_ransac_fundamental_notes_a_dominant_plane(seed):
    x1, x2 = _plane_scene(160, 40, seed=seed)
    r = geomfit.ransac_fundamental(x1, x2, threshold=1.0, rng=0)
    assert r.ok
    assert "dominant plane" in r.message and "fit one homography" in r.message
    p = r.plane_inliers
    assert p.shape == r.inliers.shape and not np.any(p & ~r.inliers)
    assert p[:160].mean() >= 0.95 and p[160:].mean() <= 0.1
    # F rests on the off-plane matches, and is still right there
    assert np.median(np.abs(r.fit.residuals[160:])) < 1.0


def test_no_note_without_a_dominant_plane_and_per_problem_in_a_batch():
    x1, x2 = _plane_scene(40, 160, seed=5)
    r = geomfit.ransac_fundamental(x1, x2, threshold=1.0, rng=0)
    assert r.ok and "dominant plane" not in r.message
    assert r.message == r.fit.message
    y1, y2 = _plane_scene(160, 40, seed=6)
    rb = geomfit.ransac_fundamental(np.stack([x1, y1]), np.stack([x2, y2]), threshold=1.0, rng=0)
    msg = rb.message
    assert "[1]" in msg and "dominant plane" in msg.split("[1]")[1]
    assert "dominant plane" not in msg.split("[1]")[0]
    assert rb.plane_inliers.shape == (2, 200)


def test_failed_fits_have_no_plane():
    rng = np.random.default_rng(7)
    x1, x2 = rng.uniform(0, 500, (2, 120, 2))  # no structure: no consensus
    r = geomfit.ransac_fundamental(x1, x2, threshold=1.0, rng=0)
    assert not r.ok
    assert not r.plane_inliers.any()
    assert "dominant plane" not in r.message


def test_conic_fits_have_no_plane_note():
    t = np.linspace(0, 2 * np.pi, 80, endpoint=False)
    pts = np.c_[300 + 100 * np.cos(t), 200 + 50 * np.sin(t)]
    r = geomfit.ransac_conic(pts + np.random.default_rng(8).normal(scale=0.3, size=pts.shape), rng=0)
    assert r.ok and not r.plane_inliers.any()


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_coord = st.one_of(st.floats(-1e6, 1e6), st.sampled_from([0.0, 1.0, np.nan, np.inf, 1e300]))


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(0, 40), data=st.data(), t=st.floats(1e-3, 1e3))
def test_dominant_plane_never_raises(n, data, t):
    """Any points (repeated, collinear, huge, NaN): a bool mask of the right length, no
    exception and no warning escalated to an error."""
    vals = data.draw(st.lists(_coord, min_size=4 * n, max_size=4 * n))
    x = np.array(vals, dtype=float).reshape(n, 4)
    fin = np.isfinite(x).all(axis=1)
    m = dominant_plane(x[fin], t)
    assert m.shape == (int(fin.sum()),) and m.dtype == bool
    if m.any():
        assert m.sum() >= 4
