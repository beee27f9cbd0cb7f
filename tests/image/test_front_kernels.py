"""The front end's single-call kernels (geomfit.image._front_kernels) against their NumPy
references: the same arrays, bitwise, on synthetic scenes (clean and noise-limited), a
photograph and random input; bad input gives a clear error, never a crash."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _helpers import numpy_and_native
from geomfit.image import _front_kernels, _kernels
from geomfit.image.detect.arcs import _turnings, split_arcs
from geomfit.image.detect.chains import edge_chains
from geomfit.image.edges import EdgePoints, edge_points
from geomfit.image.synthetic import random_scene

pytestmark = pytest.mark.skipif(_kernels.native() is None or not hasattr(_kernels.native(), "edge_front"),
                                reason="no native front-end kernels in this build")


_both = numpy_and_native  # (the NumPy reference, then the kernel)


def _same_arcs(a, b):
    assert len(a.index) == len(b.index)
    assert all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(a.index, b.index))
    assert a.turning.dtype == b.turning.dtype and np.array_equal(a.turning, b.turning, equal_nan=True)
    assert np.array_equal(a.length, b.length)


def _scenes():
    rng = np.random.default_rng(3)
    out = [random_scene(s).image for s in (0, 4, 9)]
    out.append(np.clip(out[0] + rng.normal(0.0, 0.1, out[0].shape), 0, 1))  # noise-limited
    out.append(np.kron(rng.random((20, 30)), np.ones((8, 8))))  # corners
    return out


@pytest.mark.parametrize("k", range(5))
@pytest.mark.parametrize("sigma", [1.0, 1.5, 2.5])
def test_edge_front_is_the_numpy_code(k, sigma):
    g = _scenes()[k]
    for low, high, border in ((0.008, 0.02, 2), (1e-6, 1e-6, 1), (1e9, 1e9, 3)):
        (s0, ref), (s1, fast) = _both(_front_kernels.edge_front, g, sigma, low, high, border)
        assert np.array_equal(s0, s1)
        if ref is None:
            assert fast is None
            continue
        assert len(ref) == len(fast) == 9
        assert all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(ref, fast))


@pytest.mark.parametrize("k", range(5))
def test_arcs_and_turnings_are_the_numpy_code(k):
    ep = edge_points(_scenes()[k], 1.5, 0.008, 0.02, noise="auto")
    if k == 3:
        assert ep.grad_noise > 0  # (the smoothed angles)
    chains = edge_chains(ep, np.deg2rad(35.0), 2)
    for min_points, window, min_radius in ((8, 2, 6.0), (3, 1, 2.0), (12, 3, 20.0)):
        ref, fast = _both(split_arcs, ep, chains, min_radius=min_radius, window=window, min_points=min_points)
        _same_arcs(ref, fast)
    ref, fast = _both(_turnings, ep, chains)
    assert ref == fast
    assert fast == _front_kernels.chain_turnings_numpy(ep.normal, chains)


def test_on_a_photograph():
    data = pytest.importorskip("skimage.data")
    from geomfit.image import as_gray

    gray = as_gray(data.coffee())
    ref, fast = _both(edge_points, gray, 2.0, 0.008, 0.02)
    assert len(fast) > 10000 and np.array_equal(ref.xy, fast.xy) and np.array_equal(ref.smooth, fast.smooth)
    chains = edge_chains(fast, np.deg2rad(35.0), 8)
    a, b = _both(split_arcs, fast, chains)
    assert len(b.index) > 300
    _same_arcs(a, b)


def _points(n, seed, scale):
    """n edge points on a noisy wiggly curve (angles with wraps and reversals)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.normal(0.0, scale, n))
    nrm = np.stack([np.cos(t), np.sin(t)], -1)
    xy = np.cumsum(np.stack([-nrm[:, 1], nrm[:, 0]], -1) + rng.normal(0, 0.2, (n, 2)), 0)
    rc = np.round(xy[:, ::-1]).astype(np.int64)
    return EdgePoints(xy, nrm, np.ones(n), rc, (1000, 1000), grad_noise=0.0, sigma=1.5)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 400), st.integers(0, 2**32 - 1), st.sampled_from([0.02, 0.2, 1.0, 3.0]),
       st.lists(st.integers(0, 60), min_size=0, max_size=8), st.integers(1, 3), st.integers(1, 10),
       st.booleans())
def test_arc_pieces_fuzz(n, seed, scale, cuts, window, min_points, noisy):
    ep = _points(n, seed, scale)
    if noisy:  # (noise-limited: some chains' angles smoothed, their reversal limits raised)
        ep = EdgePoints(ep.xy, ep.normal, np.random.default_rng(seed).random(n) + 0.01, ep.rc, ep.shape,
                        grad_noise=0.05, sigma=1.5)
    bounds = sorted({0, n, *[min(c * 7, n) for c in cuts]})
    chains = [np.arange(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    ref, fast = _both(split_arcs, ep, chains, window=window, min_points=min_points)
    _same_arcs(ref, fast)
    ref, fast = _both(_turnings, ep, chains)
    assert ref == fast


@settings(max_examples=40, deadline=None)
@given(st.integers(5, 40), st.integers(5, 40), st.integers(0, 2**32 - 1), st.sampled_from([0.7, 1.5, 3.0]),
       st.sampled_from(["plain", "nan", "inf", "const", "blocks"]), st.sampled_from([1e-6, 0.01, 0.05]),
       st.integers(1, 4))
def test_edge_front_fuzz(h, w, seed, sigma, kind, low, border):
    """(The gradient magnitude is computed only where NMS reads it: blocks give normals
    exactly along an axis, whose samples reach two pixels.)"""
    rng = np.random.default_rng(seed)
    g = rng.random((h, w))
    if kind == "blocks":
        g = np.kron(rng.random((h // 4 + 1, w // 4 + 1)), np.ones((4, 4)))[:h, :w]
    if kind == "nan":
        g[h // 2, w // 3] = np.nan
    elif kind == "inf":
        g[h // 3, w // 2] = np.inf
    elif kind == "const":
        g[:] = 0.5
    with np.errstate(all="ignore"):  # (the NumPy code's warnings on inf and NaN)
        (s0, ref), (s1, fast) = _both(_front_kernels.edge_front, g, sigma, low, 2 * low, border)
    assert np.array_equal(s0, s1, equal_nan=True)
    assert (ref is None) == (fast is None)
    if ref is not None:
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(ref, fast))


def test_non_finite_angles_fall_back():
    ep = _points(50, 1, 0.2)
    nrm = ep.normal.copy()
    nrm[10] = np.nan
    bad = EdgePoints(ep.xy, nrm, ep.strength, ep.rc, ep.shape)
    assert _front_kernels.arc_pieces(bad, [np.arange(50)], 6.0, 0.2, 2, 8, np.full(1, np.nan),
                                     np.zeros(1, bool), 2.0) is None
    ref, fast = _both(split_arcs, bad, [np.arange(50)])
    _same_arcs(ref, fast)


def test_bad_input_is_an_error():
    mod = _kernels.native()
    ang, xy = np.zeros(5), np.zeros((5, 2))
    one, nan1 = np.ones(1), np.full(1, np.nan)
    with pytest.raises(ValueError):  # index out of range
        mod.arc_pieces(np.array([0, 9], np.int64), np.array([0, 2], np.int64), ang, xy, nan1,
                       np.zeros(1, np.uint8), one, 0.1, 0.2, 2, 2)
    with pytest.raises(ValueError):  # offsets past the end
        mod.chain_turnings(np.array([0, 1], np.int64), np.array([0, 3], np.int64), ang)
    with pytest.raises(ValueError):  # no offsets
        mod.chain_turnings(np.zeros(0, np.int64), np.zeros(0, np.int64), ang)
    with pytest.raises(ValueError):  # window 0
        mod.arc_pieces(np.array([0, 1], np.int64), np.array([0, 2], np.int64), ang, xy, nan1,
                       np.zeros(1, np.uint8), one, 0.1, 0.2, 0, 2)

    def front(g, k0, border=1, work_shape=None, scratch=None):
        shape = g.shape if work_shape is None else work_shape
        work = [np.empty(shape) for _ in range(4)]
        scratch = np.empty(2 * g.size, np.uint8) if scratch is None else scratch
        return mod.edge_front(g, k0, np.array([1.0, 0.0, -1.0]), 0.1, 0.2, border, *work, scratch)

    with pytest.raises(ValueError):  # taps not symmetric
        front(np.zeros((8, 8)), np.array([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError):  # border 0
        front(np.zeros((8, 8)), np.ones(3), border=0)
    with pytest.raises(ValueError):  # working arrays of another shape
        front(np.zeros((8, 8)), np.ones(3), work_shape=(8, 7))
    with pytest.raises(ValueError):  # scratch too short
        front(np.zeros((8, 8)), np.ones(3), scratch=np.empty(64, np.uint8))
    r, *_ = front(np.zeros((0, 0)), np.ones(3))
    assert r.size == 0


@pytest.mark.parametrize("k", range(5))
def test_join_walk_is_the_python_loop(k):
    from geomfit.image.detect.chains import join_chains

    ep = edge_points(_scenes()[k], 1.5, 0.008, 0.02, noise="auto")
    chains = edge_chains(ep, np.deg2rad(35.0), 2)
    for gap, angle, min_length in ((5.0, 35.0, 8), (3.0, 20.0, 2), (12.0, 60.0, 30)):
        ref, fast = _both(join_chains, ep, chains, max_gap=gap, max_angle=np.deg2rad(angle), min_length=min_length)
        assert len(ref) == len(fast)
        assert all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(ref, fast))


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.integers(0, 2**32 - 1), st.integers(1, 12))
def test_join_walk_fuzz(nc, seed, min_length):
    """Random chains of random lengths with their ends scattered in a small box: many
    candidate joins, ties of distance, groups of several chains."""
    from geomfit.image.detect.chains import join_chains

    rng = np.random.default_rng(seed)
    sizes = rng.integers(1, 9, nc)
    m = int(sizes.sum())
    xy = np.round(rng.random((m, 2)) * 8.0)  # (integer positions: equal distances)
    ang = rng.random(m) * 0.5
    ep = EdgePoints(xy, np.stack([np.cos(ang), np.sin(ang)], -1), np.ones(m), xy[:, ::-1].astype(np.int64), (9, 9))
    perm = rng.permutation(m)
    chains = np.split(perm, np.cumsum(sizes)[:-1])
    ref, fast = _both(join_chains, ep, chains, max_gap=6.0, max_angle=np.deg2rad(80.0), max_offset=6.0,
                      min_length=min_length, tangent_points=2)
    assert len(ref) == len(fast)
    assert all(np.array_equal(x, y) for x, y in zip(ref, fast))


def test_join_walk_bad_input():
    mod = _kernels.native()
    idx, off = np.arange(4, dtype=np.int64), np.array([0, 2, 4], np.int64)
    with pytest.raises(ValueError):  # an end of a third chain
        mod.join_walk(idx, off, np.array([0], np.int64), np.array([5], np.int64), np.ones(1), 1)
    with pytest.raises(ValueError):  # a chain to itself
        mod.join_walk(idx, off, np.array([0], np.int64), np.array([1], np.int64), np.ones(1), 1)
    flat, b = mod.join_walk(idx, off, np.array([1], np.int64), np.array([2], np.int64), np.ones(1), 1)
    assert flat.tolist() == [0, 1, 2, 3] and b.tolist() == [0, 4]


def _chains_of_all(ep, max_angle, min_length):
    """The chains by the front end's kernel, the image kernel and the NumPy code."""
    from geomfit.image.detect.chains import edge_chains_numpy

    cos = np.cos(max_angle)
    a = _front_kernels.edge_chains(ep.rc, ep.normal, ep.shape, cos, min_length)
    b = _kernels.edge_chains(ep.rc, ep.normal, ep.shape, cos, min_length)
    return a, b, edge_chains_numpy(ep, max_angle, min_length)


@pytest.mark.parametrize("k", range(5))
def test_sparse_chains_are_the_image_kernel_and_numpy(k):
    ep = edge_points(_scenes()[k], 1.5, 0.008, 0.02)
    for angle, min_length in ((35.0, 2), (35.0, 8), (60.0, 1), (10.0, 20)):
        a, b, c = _chains_of_all(ep, np.deg2rad(angle), min_length)
        assert len(a) == len(b) == len(c)
        assert all(x.dtype == y.dtype == z.dtype and np.array_equal(x, y) and np.array_equal(y, z)
                   for x, y, z in zip(a, b, c))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 14), st.integers(1, 14), st.floats(0.05, 0.9), st.integers(0, 2**32 - 1),
       st.sampled_from([0.0, 0.5, 0.9]), st.integers(1, 6))
def test_sparse_chains_fuzz(h, w, density, seed, cosmax, min_length):
    """Random pixel sets (blobs, junctions, loops, single pixels) with random normals."""
    rng = np.random.default_rng(seed)
    mask = rng.random((h, w)) < density
    r, c = np.nonzero(mask)
    ang = rng.random(r.size) * 1.5
    ep = EdgePoints(np.stack([c, r], -1).astype(float), np.stack([np.cos(ang), np.sin(ang)], -1),
                    np.ones(r.size), np.stack([r, c], -1), (h, w))
    a, b, c = _chains_of_all(ep, float(np.arccos(cosmax)), min_length)
    assert len(a) == len(b) == len(c)
    assert all(np.array_equal(x, y) and np.array_equal(y, z) for x, y, z in zip(a, b, c))


def test_sparse_chains_need_raster_order():
    rc = np.array([[2, 3], [2, 2]], np.int64)  # (not in raster order)
    normal = np.array([[1.0, 0.0], [1.0, 0.0]])
    assert _front_kernels.edge_chains(rc, normal, (5, 5), 0.5, 1) is None
    assert _front_kernels.edge_chains(np.array([[2, 2], [7, 1]], np.int64), normal, (5, 5), 0.5, 1) is None
    assert _front_kernels.edge_chains(np.zeros((0, 2), np.int64), np.zeros((0, 2)), (5, 5), 0.5, 1) == []
    with pytest.raises(ValueError):
        _kernels.native().front_edge_chains(rc, normal[:1], 5, 5, 0.5, 1)
