"""The detector's native kernels (geomfit.image._kernels) against the NumPy code each one
replaces: the same arrays, bitwise, on synthetic scenes, a photograph and random images;
bad input (NaN, inf, constant, tiny and large images) never crashes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from _helpers import numpy_and_native
from geomfit.image import _kernels
from geomfit.image.detect.chains import edge_chains, edge_chains_numpy
from geomfit.image.detect.conics import on_conic, on_conic_at, on_conic_numpy
from geomfit.image.edges import edge_points, nms_hysteresis
from geomfit.image.synthetic import random_scene

pytestmark = pytest.mark.skipif(_kernels.native() is None, reason="no native detector kernels in this build")

FIELDS = ("xy", "normal", "strength", "rc")


def _gradients(img, sigma=1.5):
    from geomfit.image import _ndi

    g = np.asarray(img, dtype=float)
    rows = _ndi.gaussian_filter1d(g, sigma, 0, 0)
    gx = _ndi.gaussian_filter1d(rows, sigma, 1, 1)
    gy = _ndi.gaussian_filter1d(_ndi.gaussian_filter1d(g, sigma, 1, 0), sigma, 0, 1)
    return np.hypot(gx, gy), gx, gy


_both = numpy_and_native  # (the NumPy reference, then the kernel)


def _same_edges(a, b):
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in FIELDS)
    assert a.blur == b.blur and a.grad_noise == b.grad_noise


def _same_chains(ca, cb):
    assert len(ca) == len(cb)
    assert all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(ca, cb))


def _images():
    rng = np.random.default_rng(5)
    out = [random_scene(s).image for s in (0, 1, 2, 7, 11)]
    out += [rng.random((60, 80)), rng.random((200, 150)) * 0.6,
            np.kron(rng.random((20, 30)), np.ones((8, 8)))]  # (blocks: straight edges, corners)
    return out


@pytest.mark.parametrize("k", range(8))
@pytest.mark.parametrize("sigma", [1.0, 1.5, 2.5])
def test_edge_stage_native_is_the_numpy_code(k, sigma):
    img = _images()[k]
    ref, fast = _both(edge_points, img, sigma, 0.008, 0.02, noise="auto" if k < 5 else None)
    assert len(ref) > 0
    _same_edges(ref, fast)
    for min_length in (1, 6, 12):
        _same_chains(edge_chains_numpy(ref, np.deg2rad(35.0), min_length),
                     edge_chains(ref, np.deg2rad(35.0), min_length))


def test_edge_stage_on_a_photograph():
    data = pytest.importorskip("skimage.data")
    from geomfit.image import as_gray

    gray = as_gray(data.coffee())
    for sigma in (1.0, 1.5):
        ref, fast = _both(edge_points, gray, sigma, 0.008, 0.02)
        assert len(ref) > 10000
        _same_edges(ref, fast)
        a = edge_chains_numpy(ref, np.deg2rad(35.0), 6)
        _same_chains(a, edge_chains(ref, np.deg2rad(35.0), 6))
        assert len(a) > 300


def test_nms_kernel_thresholds_and_border():
    mag, gx, gy = _gradients(random_scene(3).image)
    for low, high, border in ((0.008, 0.02, 2), (0.0, 0.0, 1), (0.05, 0.2, 5), (1e9, 1e9, 2)):
        ref, fast = _both(_kernels.nms_hysteresis, mag, gx, gy, low, high, border)
        if ref is None:
            assert fast is None
            continue
        assert len(ref) == len(fast) == 7
        assert all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(ref, fast))
    # border 0: no edge pixel (the NumPy code's rule, kept)
    assert _kernels.nms_hysteresis(mag, gx, gy, 0.008, 0.02, 0) is None


def test_hysteresis_keeps_whole_groups():
    """A weak pixel 8-connected (diagonally) to a strong one survives; an isolated weak one
    does not."""
    mag = np.zeros((9, 12))
    gx = np.zeros_like(mag)
    gy = np.ones_like(mag)  # the gradient along the rows: ridges along a row are maxima
    mag[4, 2:5] = [0.5, 0.05, 0.05]
    mag[3, 5] = 0.05   # diagonal neighbour of (4, 4)
    mag[4, 8] = 0.05   # isolated
    r, c, *_ = _kernels.nms_hysteresis(mag, gx, gy, 0.01, 0.3, 1)
    assert list(zip(r.tolist(), c.tolist())) == [(3, 5), (4, 2), (4, 3), (4, 4)]
    ref = nms_hysteresis(mag, gx, gy, 0.01, 0.3, 1)
    assert np.array_equal(ref[0], r) and np.array_equal(ref[1], c)


def test_chains_of_a_loop_and_a_path():
    """A closed square ring opens at its first pixel; a straight segment runs from its first
    end; chains come in the order of their smallest pixel index."""
    from geomfit.image.edges import EdgePoints

    img = np.zeros((40, 40))
    img[8:20, 8:20] = 1.0
    img[28:31, 5:35] = 1.0
    ref, fast = _both(edge_points, img, 1.0, 0.01, 0.02)
    _same_edges(ref, fast)
    a, b = edge_chains_numpy(ref, np.deg2rad(35.0), 4), edge_chains(ref, np.deg2rad(35.0), 4)
    _same_chains(a, b)
    assert len(a) >= 2 and [int(ch.min()) for ch in a] == sorted(int(ch.min()) for ch in a)
    steps = [np.abs(np.diff(ref.rc[ch], axis=0)).max() for ch in a]
    assert max(steps) == 1  # consecutive pixels are 8-neighbours
    empty = EdgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), int), (5, 5))
    assert edge_chains(empty) == []


def test_chain_kernel_rejects_bad_pixels():
    core = _kernels.native()
    rc = np.array([[1, 1], [1, 1]], dtype=np.int64)
    nrm = np.array([[1.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="twice"):
        core.edge_chains(rc, nrm, 5, 5, 0.8, 1)
    with pytest.raises(ValueError, match="outside"):
        core.edge_chains(np.array([[7, 1]], dtype=np.int64), nrm[:1], 5, 5, 0.8, 1)
    with pytest.raises(ValueError, match=r"\(M, 2\)"):
        core.edge_chains(rc, nrm[:1], 5, 5, 0.8, 1)


def test_filters_native_is_the_numpy_code():
    from geomfit.image import _ndi

    rng = np.random.default_rng(3)
    for shape in ((1, 1), (1, 9), (9, 1), (37, 53), (240, 320)):
        g = rng.random(shape)
        if g.size > 100:  # (a few NaN, inf and huge values)
            g[g > 0.995], g[g < 0.003], g[(g > 0.5) & (g < 0.502)] = np.nan, np.inf, 1e300
        for sigma in (0.7, 1.5, 3.3):
            for order in (0, 1, 2):
                for axis in (0, 1, -1):
                    with np.errstate(all="ignore"):
                        a, b = _both(_ndi.gaussian_filter1d, g, sigma, order, axis)
                    assert a.shape == b.shape == shape
                    assert np.array_equal(a, b, equal_nan=True)
    with pytest.raises(ValueError, match="symmetric"):
        _ndi.correlate1d_nearest(g, np.array([1.0, 2.0, 3.0]), 0)
    core = _kernels.native()
    with pytest.raises(ValueError, match="symmetric"):
        core.correlate1d(g, np.array([1.0, 2.0, 3.0]), 1, 0)
    with pytest.raises(ValueError, match="odd"):
        core.correlate1d(g, np.array([1.0, 1.0]), 1, 0)


def _same_arcs(a, b):
    assert len(a.index) == len(b.index)
    assert all(np.array_equal(x, y) for x, y in zip(a.index, b.index))
    assert np.array_equal(a.turning, b.turning) and np.array_equal(a.length, b.length)


@pytest.mark.parametrize("noise", [0.0, 0.05, 0.1])
def test_arc_splitter_native_is_the_numpy_code(noise):
    from geomfit.image.detect.arcs import find_arcs
    from geomfit.image.detect.chains import find_chains
    from geomfit.image.detect.params import DetectorParams

    p = DetectorParams()
    rng = np.random.default_rng(9)
    n_arcs = 0
    for img in _images()[:5]:
        img = img + noise * rng.standard_normal(img.shape)
        ep = edge_points(img, 1.5, 0.008, 0.02, noise="auto")
        pieces = find_chains(ep, p).pieces
        ref, fast = _both(find_arcs, ep, pieces, p)
        _same_arcs(ref, fast)
        n_arcs += len(ref.index)
    assert n_arcs > 50


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 60), st.integers(0, 2**32 - 1), st.sampled_from([0.05, 0.2, 1.0]),
       st.integers(1, 3), st.integers(1, 10))
def test_split_kernel_is_split_one(n, seed, rev, window, min_points):
    """Random walks of the normal angle (corners, reversals, several full turns) cut as
    :func:`_split_one` cuts them."""
    from geomfit.image.detect.arcs import _split_one

    rng = np.random.default_rng(seed)
    phi = np.cumsum(rng.normal(0.0, rng.choice([0.05, 0.4, 2.0]), n)) + rng.choice([0.0, 30.0])
    s = np.cumsum(rng.uniform(0.0, 1.5, n))
    want = _split_one(phi, s, 6.0, rev, window, min_points)
    got = _kernels.split_arcs([(None, phi, s, False, np.nan)], 6.0, rev, window, min_points)
    assert got == [[(int(a), int(b)) for a, b in want]]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 300), min_size=1, max_size=30), st.sampled_from([None, 0, 1, 2, 5, 64, 500]),
       st.integers(0, 2**32 - 1))
def test_padded_native_is_the_numpy_code(sizes, max_points, seed):
    from geomfit.image.detect.fits import padded, padded_numpy

    rng = np.random.default_rng(seed)
    xy = rng.random((1000, 2)) * 400
    groups = [rng.integers(0, 1000, n) for n in sizes]
    (pa, wa), (pb, wb) = padded_numpy(groups, xy, max_points), padded(groups, xy, max_points)
    assert pa.shape == pb.shape and wa.shape == wb.shape
    assert np.array_equal(pa, pb) and np.array_equal(wa, wb)
    assert wb.sum() == sum(min(n, max_points) if max_points is not None else n for n in sizes)


def test_padded_kernel_checks_indices():
    core = _kernels.native()
    xy = np.zeros((4, 2))
    with pytest.raises(ValueError, match="range"):
        core.padded(np.array([0, 4], dtype=np.int64), np.array([2], dtype=np.int64), xy, -1, 5)
    with pytest.raises(ValueError, match="add up"):
        core.padded(np.array([0, 1], dtype=np.int64), np.array([3], dtype=np.int64), xy, -1, 5)
    with pytest.raises(ValueError, match="lmax"):
        core.padded(np.array([0, 1], dtype=np.int64), np.array([2], dtype=np.int64), xy, -1, 1)



def _merge_case(rng, sizes, noise, bad):
    """Points near random ellipses (one group per size; some groups spread wide, some with
    NaN / inf points), with their pooled RMS and localization noise."""
    xy, groups = [], []
    start = 0
    for n in sizes:
        c, (a, b), th = rng.uniform(0, 400, 2), np.sort(rng.uniform(1, 150, 2))[::-1], rng.uniform(0, np.pi)
        t = rng.uniform(0, rng.choice([0.5, 2 * np.pi]), n)
        pts = c + np.stack([a * np.cos(t) * np.cos(th) - b * np.sin(t) * np.sin(th),
                            a * np.cos(t) * np.sin(th) + b * np.sin(t) * np.cos(th)], -1)
        pts += rng.normal(0, rng.choice([noise, 10 * noise, 0.0]), pts.shape)
        if bad and n and rng.random() < 0.3:
            pts[rng.integers(0, n)] = rng.choice([np.nan, np.inf])
        xy.append(pts.reshape(-1, 2))
        groups.append(start + rng.permutation(n) if rng.random() < 0.2 else start + np.arange(n))
        start += n
    xy = np.concatenate(xy) if xy else np.zeros((0, 2))
    pooled = rng.choice([0.0, 0.05, 0.3, np.nan], len(sizes))
    loc = rng.choice([0.0, 0.1, 0.5], len(sizes))
    return xy, groups, pooled, loc


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(0, 400), min_size=1, max_size=25), st.sampled_from([None, 5, 40, 300]),
       st.sampled_from([0.0, 0.2, 1.0]), st.booleans(), st.integers(0, 2**32 - 1))
def test_merge_test_native_is_the_numpy_code(sizes, max_points, noise, bad, seed):
    """The merge test in one native call: the same ok, conics and RMS / limit ratios as
    :func:`check_groups_numpy` (fits of noisy, partial, degenerate and non-finite groups)."""
    from types import SimpleNamespace

    from geomfit.image.detect.conics import F0
    from geomfit.image.detect.fits import check_groups_numpy
    from geomfit.image.detect.params import DetectorParams

    rng = np.random.default_rng(seed)
    xy, groups, pooled, loc = _merge_case(rng, sizes, noise, bad)
    p = DetectorParams(group_fit_points=max_points if max_points is not None else 10**9)
    ep = SimpleNamespace(xy=xy, grad_noise=0.0)
    mn, mx = float(rng.choice([0.0, 3.0])), float(rng.choice([np.inf, 100.0]))
    want = check_groups_numpy(groups, pooled, loc, ep, p, mn, mx, want_ratio=True)
    got = _kernels.merge_test(groups, xy, p.group_fit_points, pooled, loc,
                              (p.tol, p.group_within, mn, mx, p.merge_ratio, p.merge_floor, p.loc_pool,
                               p.loc_residual, p.max_residual), F0)
    assert got is not None
    assert got[0].dtype == bool and np.array_equal(got[0], want[0])
    assert np.array_equal(got[1], want[1], equal_nan=True)
    assert np.array_equal(got[2], want[2], equal_nan=True)


def test_merge_test_on_the_detector_is_the_numpy_code():
    """check_groups as growing calls it on a scene: native and NumPy agree bitwise."""
    import geomfit.image.detect.hypotheses as H
    from geomfit.image import detect_ellipses
    from geomfit.image.detect import fits

    seen = []

    def both(groups, pooled, ep, p, mn, mx, want_ratio=False):
        a = fits.check_groups(groups, pooled, ep, p, mn, mx, want_ratio=True)
        b = fits.check_groups_numpy(groups, pooled, fits.loc_noise(groups, ep, p), ep, p, mn, mx, want_ratio=True)
        seen.append(len(groups))
        assert np.array_equal(a[0], b[0])
        assert np.array_equal(a[1], b[1], equal_nan=True) and np.array_equal(a[2], b[2], equal_nan=True)
        return fits.check_groups(groups, pooled, ep, p, mn, mx, want_ratio)

    orig = H.check_groups
    H.check_groups = both
    try:
        detect_ellipses(random_scene(3).image)
    finally:
        H.check_groups = orig
    assert seen


@pytest.mark.parametrize("seed, noise", [(3, 0.0), (5, 0.0), (7, 0.1)])
def test_pair_fits_native_is_the_numpy_code(seed, noise):
    """The arc pairs' union fits as seed_pairs calls them on a scene (the native merge
    test + the candidates' refit; a noisy image: loc_noise > 0): the same conics, tests
    and determinations bitwise as the NumPy code (merge_test_flat off)."""
    import geomfit.image.detect.hypotheses as H
    from geomfit.image import detect_ellipses

    seen = []
    orig = H._pair_fits

    def both(a, b, S):
        got = orig(a, b, S)
        fast, _kernels.merge_test_flat = _kernels.merge_test_flat, lambda *args, **kw: None
        try:
            want = orig(a, b, S)
        finally:
            _kernels.merge_test_flat = fast
        seen.append((a.size, int(got[1].sum()), float(S.ep.grad_noise)))
        assert np.array_equal(got[0], want[0]) and got[0].dtype == want[0].dtype
        assert np.array_equal(got[1], want[1])
        assert np.array_equal(got[2], want[2])
        return got

    image = random_scene(seed).image.astype(float)
    image += np.random.default_rng(seed).normal(0.0, noise, image.shape) if noise else 0.0
    H._pair_fits = both
    try:
        detect_ellipses(image)
    finally:
        H._pair_fits = orig
    assert seen and any(k for _, k, _ in seen)
    if noise:
        assert any(g > 0 for _, _, g in seen)


def test_merge_test_kernel_checks_input():
    core = _kernels.native()
    xy = np.zeros((4, 2))
    one, par = np.zeros(1), np.zeros(9)
    i64 = lambda *v: np.array(v, dtype=np.int64)  # noqa: E731
    with pytest.raises(ValueError, match="range"):
        core.merge_test(i64(0, 4), i64(2), xy, -1, 5, one, one, par, 2, 600.0, False)
    with pytest.raises(ValueError, match="sum"):
        core.merge_test(i64(0, 1), i64(3), xy, -1, 5, one, one, par, 2, 600.0, False)
    with pytest.raises(ValueError, match="lmax"):
        core.merge_test(i64(0, 1), i64(2), xy, -1, 1, one, one, par, 2, 600.0, False)
    with pytest.raises(ValueError, match="9"):
        core.merge_test(i64(0, 1), i64(2), xy, -1, 5, one, one, np.zeros(3), 2, 600.0, False)
    with pytest.raises(ValueError, match="method"):
        core.merge_test(i64(0, 1), i64(2), xy, -1, 5, one, one, par, 99, 600.0, False)
    with pytest.raises(ValueError, match="G"):
        core.merge_test(i64(0, 1), i64(2), xy, -1, 5, np.zeros(2), one, par, 2, 600.0, False)
    ok, u, ratio, status = core.merge_test(i64(), i64(0), xy, -1, 5, one, one, par, 2, 600.0, False)  # an empty group
    assert ok.tolist() == [False] and np.isnan(u).all() and status.tolist() != [0]
    ok, u, ratio, status, sigma, ncov = core.merge_test(i64(), i64(0), xy, -1, 5, one, one, par, 2, 600.0, True)
    assert ok.tolist() == [False] and sigma.shape == (1,) and ncov.shape == (0, 6, 6)

@settings(max_examples=100, deadline=None)
@given(st.integers(0, 300), st.integers(0, 200), st.booleans(), st.sampled_from([0.0, 0.5, 1.0, 3.0, 40.0, np.nan]),
       st.sampled_from([1.0, 10.0, 1000.0]), st.booleans(), st.integers(0, 2**32 - 1))
def test_pairs_within_native_is_the_numpy_code(n, m, self_pairs, r, scale, grid, seed):
    from geomfit.image import _ndi

    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2)) * scale
    qs = None if self_pairs else rng.random((m, 2)) * scale
    if grid:  # (points on the integer grid: distances exactly r)
        xy = np.round(xy)
        qs = None if qs is None else np.round(qs)
    if n > 3 and seed % 5 == 0:
        xy[1] = np.nan  # (non-finite points: the NumPy code runs)
    with np.errstate(invalid="ignore"):
        a, b = _both(_ndi.pairs_within, xy, r, qs)
    assert all(x.dtype == y.dtype and np.array_equal(x, y) for x, y in zip(a, b))
    if self_pairs and n and r > 0 and not np.isnan(xy).any():
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        assert a[0].size == int(np.triu(d <= r, 1).sum())


def test_ellipse_code_of_the_kernels_is_conictype_ellipse():
    from geomfit.models.conic import ConicType

    assert _kernels._ELLIPSE == int(ConicType.ELLIPSE)


def test_conic_geometry_native_is_conic_to_ellipse():
    """Centres, semi-axes, angles and kinds of random conics (every kind), of ellipses of
    both signs, with NaN / inf entries, zeros and overflowing norms: bitwise those of
    ``geomfit.models.conic.conic_to_ellipse``."""
    from geomfit.image.detect.conics import ellipses_of
    from geomfit.models.conic import conic_to_ellipse, ellipse_to_conic

    rng = np.random.default_rng(0)
    c = rng.uniform(0, 600, (3000, 2))
    ax = np.sort(rng.uniform(3, 300, (3000, 2)), 1)[:, ::-1]
    us = [rng.normal(size=(2000, 6)), rng.normal(size=(2000, 6)) * 10.0 ** rng.integers(-8, 8, (2000, 6)),
          ellipse_to_conic(c, ax, rng.uniform(-2, 2, 3000), 600.0) * rng.choice([-1, 1], (3000, 1)),
          np.zeros((0, 6))]
    u = rng.normal(size=(500, 6))
    u[rng.random((500, 6)) < 0.2], u[rng.random((500, 6)) < 0.1], u[:5] = np.nan, np.inf, 0.0
    u[5, 1] = 1e300  # (a norm that overflows: the NumPy code, which rescales)
    us.append(u)
    kinds = set()
    for u in us:
        with np.errstate(all="ignore"):
            ref = conic_to_ellipse(np.where(np.isfinite(u), u, 0.0), 600.0)
            got = ellipses_of(u)
        for x, y in zip(ref, got):
            assert x.shape == y.shape and x.dtype == y.dtype
            assert np.array_equal(x, y, equal_nan=True)
        kinds |= set(ref[3].tolist())
    assert kinds == {0, 1, 2, 3, 4, 5}  # every ConicType
    assert _kernels.native().conic_geometry(np.full((1, 6), 1e300), 600.0) is None


def test_agreement_native_is_the_numpy_code():
    """The agreement of every arc with every conic (the arcs' own conics, perturbed ones,
    random conics of every kind, NaN ones) as the NumPy code computes it."""
    from geomfit.image.detect.arcs import find_arcs, measure_arcs
    from geomfit.image.detect.chains import find_chains
    from geomfit.image.detect.hypotheses import agreement_near, arc_bounds
    from geomfit.image.detect.params import DetectorParams
    from geomfit.image.detect.pipeline import resolved

    rng = np.random.default_rng(4)
    n_agree = 0
    for img in _images()[:4]:
        p = resolved(DetectorParams(), img.shape)
        ep = edge_points(img, 1.5, 0.008, 0.02, noise="auto")
        arcs = measure_arcs(ep, find_arcs(ep, find_chains(ep, p).pieces, p), p)
        pre = arc_bounds(arcs.sx, arcs.sn)
        u_nan = arcs.u.copy()
        u_nan[::3, 2] = np.nan
        for u in (arcs.u, arcs.u + rng.normal(0, 1e-3, arcs.u.shape), rng.normal(size=(40, 6)), u_nan):
            for tol, cosmin in ((1.5, 0.87), (4.0, 0.0)):
                a, b = _both(agreement_near, u, arcs.sx, arcs.sn, tol, cosmin, 8192, pre)
                assert a.shape == b.shape and np.array_equal(a, b)
                n_agree += int((a > 0.5).sum())
    assert n_agree > 100


@pytest.mark.parametrize("shape", [(12, 40), (40,), (50, 1)])
def test_on_conic_native_is_the_numpy_code(shape):
    rng = np.random.default_rng(len(shape) + shape[0])
    p = 40
    # conics through the region of the points, and random ones
    u = rng.normal(size=(6, p))
    u[:, :20] = np.array([1.0, 0.0, 1.0, -200 / 600, -200 / 600, (2 * 200**2 - 150**2) / 600**2])[:, None]
    u /= np.linalg.norm(u, axis=0)
    px, py = rng.uniform(0, 400, shape), rng.uniform(0, 400, shape)
    nx, ny = rng.normal(size=shape), rng.normal(size=shape)
    for tol in (1.5, rng.uniform(0.5, 30.0, p), np.inf, 0.0):
        for cosmin in (0.0, 0.87, 1.0):
            a = on_conic_numpy(u, px, py, nx, ny, tol, cosmin)
            b = on_conic(u, px, py, nx, ny, tol, cosmin)
            assert a.shape == b.shape and a.dtype == b.dtype == bool
            assert np.array_equal(a, b)
    assert on_conic(u, px, py, nx, ny, 1e6, 0.0).mean() > 0.5  # (the test is not vacuous)
    # strided views (a transposed u, columns of (P, 2) arrays), as the detector passes them
    q, nrm = rng.uniform(0, 400, (p, 2)), rng.normal(size=(p, 2))
    ut = np.ascontiguousarray(u.T).T
    for tol in (1.5, rng.uniform(0.5, 30.0, p)):
        a = on_conic_numpy(ut, q[:, 0], q[:, 1], nrm[:, 0], nrm[:, 1], tol, 0.5)
        assert np.array_equal(a, on_conic(ut, q[:, 0], q[:, 1], nrm[:, 0], nrm[:, 1], tol, 0.5))
        a = on_conic_numpy(ut, q[:, :1], q[:, 1:], nrm[:, :1], nrm[:, 1:], tol, 0.5)
        assert np.array_equal(a, on_conic(ut, q[:, :1], q[:, 1:], nrm[:, :1], nrm[:, 1:], tol, 0.5))


def test_on_conic_at_native_is_the_numpy_code():
    rng = np.random.default_rng(17)
    g, m, k = 30, 500, 4000
    u = rng.normal(size=(g, 6))
    u[:15] = np.array([1.0, 0.0, 1.0, -200 / 600, -200 / 600, (2 * 200**2 - 150**2) / 600**2])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    ang = rng.uniform(0, 2 * np.pi, m)
    xy = np.stack([200 + 150 * np.cos(ang), 200 + 150 * np.sin(ang)], -1) + rng.normal(0, 1.0, (m, 2))
    normal = np.stack([np.cos(ang), np.sin(ang)], -1) + rng.normal(0, 0.3, (m, 2))
    which, idx = rng.integers(0, g, k), rng.integers(0, m, k)
    for tol in (1.5, rng.uniform(0.5, 3.0, g)):
        for cosmin in (0.0, 0.87):
            a, b = _both(on_conic_at, u, tol, which, idx, xy, normal, cosmin)
            assert a.dtype == b.dtype == bool and a.shape == b.shape == (k,) and np.array_equal(a, b)
            assert np.array_equal(a, on_conic_numpy(u[which].T, xy[idx, 0], xy[idx, 1], normal[idx, 0],
                                                    normal[idx, 1], np.broadcast_to(tol, (g,))[which], cosmin))
    assert on_conic_at(u, 3.0, which, idx, xy, normal, 0.5).mean() > 0.2  # (not vacuous)
    assert on_conic_at(u, 1.5, which[:0], idx[:0], xy, normal, 0.5).shape == (0,)


def test_on_conic_at_kernel_checks_its_input():
    core = _kernels.native()
    u, t, xy = np.ones((3, 6)), np.ones(3), np.zeros((4, 2))
    i = np.zeros(2, dtype=np.int64)
    with pytest.raises(ValueError, match="out of range"):
        core.on_conic_at(u, t, i + 3, i, xy, xy, 0.5, 600.0)
    with pytest.raises(ValueError, match="out of range"):
        core.on_conic_at(u, t, i, i - 1, xy, xy, 0.5, 600.0)
    with pytest.raises(ValueError, match="same length"):
        core.on_conic_at(u, t, i, i[:1], xy, xy, 0.5, 600.0)
    with pytest.raises(ValueError, match=r"\(G, 6\)"):
        core.on_conic_at(np.ones((3, 5)), t, i, i, xy, xy, 0.5, 600.0)


def test_interfered_native_is_the_numpy_code():
    from geomfit.image import detect_ellipses
    from geomfit.image.detect.evidence import interfered, interfered_numpy
    from geomfit.image.edges import EdgePoints

    n_hit = 0
    for s in (0, 3, 8):
        img = random_scene(s).image
        ep = edge_points(img, 1.5, 0.008, 0.02)
        for e in detect_ellipses(img):
            for radius, fd in ((4.5, 0.5), (2.0, 1.0), (8.0, 0.25)):
                a, b = _both(interfered, e.u, e.points, ep, radius, fd)
                assert a.dtype == b.dtype == bool and np.array_equal(a, b)
                assert np.array_equal(a, interfered_numpy(e.u, e.points, ep, radius, fd))
                n_hit += int(a.sum())
    assert n_hit > 50  # (not vacuous)
    rng = np.random.default_rng(3)  # random points, some on a circle
    xy = np.concatenate([rng.uniform(0, 100, (400, 2)), 50 + 30 * np.stack([np.cos(t := rng.uniform(0, 7, 300)),
                                                                            np.sin(t)], -1)])
    ep = EdgePoints(xy, np.zeros_like(xy), np.ones(len(xy)), np.zeros((len(xy), 2), int), (100, 100))
    u = np.array([1.0, 0.0, 1.0, -50 / 600, -50 / 600, (2 * 50**2 - 30**2) / 600**2])
    for pts in (xy[400:450], rng.uniform(-20, 120, (60, 2)), xy[:1], np.round(xy[400:420])):
        for radius in (0.5, 3.0, 1e-3, 0.0, np.inf):
            a, b = _both(interfered, u, pts, ep, radius, 0.5)
            assert np.array_equal(a, b)


def test_on_conic_kernel_checks_its_buffers():
    core = _kernels.native()
    u = np.ones((6, 3))
    x = np.zeros(3)
    with pytest.raises(ValueError, match="too short"):
        core.on_conic(u, x, x, x, x, 2, 3, 1, np.ones(3), 0.5, 600.0)
    with pytest.raises(ValueError, match=r"\(6, P\)"):
        core.on_conic(np.ones((5, 3)), x, x, x, x, 1, 0, 1, np.ones(3), 0.5, 600.0)


# --- bad input: NaN, inf, constant, tiny and large images never crash the kernels -----------

_values = st.sampled_from([0.0, 0.5, 1.0, np.nan, np.inf, -np.inf, 1e300, -1e300, 1e-300])


@st.composite
def _image(draw):
    h = draw(st.integers(1, 24))
    w = draw(st.integers(1, 24))
    kind = draw(st.sampled_from(["random", "constant", "special"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind == "constant":
        return np.full((h, w), draw(_values))
    img = rng.random((h, w))
    if kind == "special":
        mask = rng.random((h, w)) < 0.2
        img[mask] = draw(_values)
    return img


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_image(), st.sampled_from([0.7, 1.5]), st.integers(1, 4))
def test_kernels_never_crash_on_bad_images(img, sigma, border):
    with np.errstate(all="ignore"):
        mag, gx, gy = _gradients(img, sigma)
        ref, fast = _both(_kernels.nms_hysteresis, mag, gx, gy, 0.01, 0.02, border)
    assert (ref is None) == (fast is None)
    if ref is not None:
        for x, y in zip(ref, fast):
            assert np.array_equal(x, y, equal_nan=True)
        r, c = fast[0], fast[1]
        assert ((r >= border) & (r < img.shape[0] - border) & (c >= border) & (c < img.shape[1] - border)).all()
        from geomfit.image.edges import EdgePoints

        nrm = np.stack([fast[3], fast[4]], -1)
        ep = EdgePoints(np.stack([c, r], -1).astype(float), nrm, fast[2], np.stack([r, c], -1), img.shape)
        with np.errstate(all="ignore"):
            _same_chains(edge_chains_numpy(ep, 0.6, 1), edge_chains(ep, 0.6, 1))
    with np.errstate(all="ignore"):
        a, b = _both(edge_points, img, sigma, 0.01, 0.02, border=border)
    _same_edges(a, b)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 30), st.integers(1, 8), _values, _values, st.sampled_from([0.0, 0.5, 1.0, np.nan]))
def test_on_conic_never_crashes(p, k, v, t, cosmin):
    rng = np.random.default_rng(p * 31 + k)
    u = rng.normal(size=(6, p))
    u[rng.random((6, p)) < 0.2] = v
    px = rng.uniform(-10, 10, (k, p))
    px[rng.random((k, p)) < 0.3] = v
    tol = np.full(p, t)
    with np.errstate(all="ignore"):
        a = on_conic_numpy(u, px, px, px, px, tol, cosmin)
        b = on_conic(u, px, px, px, px, tol, cosmin)
    assert np.array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 20), st.integers(0, 50), _values, st.sampled_from([0.0, 0.5, 1.0, np.nan]))
def test_on_conic_at_never_crashes(g, k, v, cosmin):
    rng = np.random.default_rng(g * 53 + k)
    u = rng.normal(size=(g, 6))
    u[rng.random((g, 6)) < 0.2] = v
    xy = rng.uniform(-10, 10, (12, 2))
    xy[rng.random((12, 2)) < 0.3] = v
    which, idx = rng.integers(0, g, k), rng.integers(0, 12, k)
    tol = np.full(g, v)
    with np.errstate(all="ignore"):
        a, b = _both(on_conic_at, u, tol, which, idx, xy, xy[::-1].copy(), cosmin)
    assert np.array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 30), st.integers(0, 60), _values, st.sampled_from([0.0, 0.5, 3.0, np.nan, np.inf]))
def test_interfered_never_crashes(k, m, v, radius):
    from geomfit.image.detect.evidence import interfered
    from geomfit.image.edges import EdgePoints

    rng = np.random.default_rng(k * 61 + m)
    u = rng.normal(size=6)
    u[rng.random(6) < 0.2] = v
    xy = rng.uniform(-10, 10, (m, 2))
    xy[rng.random((m, 2)) < 0.2] = v
    pts = rng.uniform(-10, 10, (k, 2))
    pts[rng.random((k, 2)) < 0.1] = v
    ep = EdgePoints(xy, np.zeros_like(xy), np.ones(m), np.zeros((m, 2), int), (20, 20))
    with np.errstate(all="ignore"):
        a, b = _both(interfered, u, pts, ep, radius, 0.5)
    assert a.shape == b.shape == (k,) and np.array_equal(a, b)


@settings(max_examples=80, deadline=None)
@given(_image(), st.sampled_from([0.5, 1.0, 2.5, 6.0]), st.integers(0, 2), st.integers(0, 1))
def test_filters_never_crash(img, sigma, order, axis):
    from geomfit.image import _ndi

    with np.errstate(all="ignore"):
        a, b = _both(_ndi.gaussian_filter1d, img, sigma, order, axis)
    assert a.shape == b.shape == img.shape and np.array_equal(a, b, equal_nan=True)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 40), _values, st.integers(0, 2**32 - 1))
def test_conic_geometry_never_crashes(g, v, seed):
    from geomfit.image.detect.conics import ellipses_of
    from geomfit.models.conic import conic_to_ellipse

    rng = np.random.default_rng(seed)
    u = rng.normal(size=(g, 6)) * 10.0 ** rng.integers(-3, 3, (g, 6))
    u[rng.random((g, 6)) < 0.15] = v
    with np.errstate(all="ignore"):
        ref = conic_to_ellipse(np.where(np.isfinite(u), u, 0.0), 600.0)
        got = ellipses_of(u)
    assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(ref, got))


@settings(max_examples=80, deadline=None)
@given(_image())
def test_noise_level_native_is_the_numpy_code(img):
    from geomfit.image.edges import noise_level

    with np.errstate(all="ignore"):
        a, b = _both(noise_level, img)
    assert a == b or (np.isnan(a) and np.isnan(b))


def test_noise_level_on_scenes():
    from geomfit.image.edges import noise_level

    rng = np.random.default_rng(2)
    for img in _images()[:5]:
        noisy = img + 0.03 * rng.standard_normal(img.shape)
        a, b = _both(noise_level, noisy)
        assert a == b and 0.02 < a < 0.04  # (and it estimates the noise)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 400), st.integers(0, 60), st.integers(0, 2**32 - 1), st.sampled_from([3.0, 12.0, 40.0]))
def test_ring_query_native_is_the_numpy_code(n, e, seed, cell):
    """The points near each ellipse's ring (random points, ellipses of every size and
    shape, NaN axes, thin ones) as the per-ellipse NumPy queries find them."""
    from geomfit.image.detect.conics import RingQuery

    rng = np.random.default_rng(seed)
    rq = RingQuery(rng.uniform(0, 300, (n, 2)), cell=cell)
    c, s = rng.uniform(-50, 350, (e, 2)), rng.uniform(0.5, 200, (e, 2))
    s[::7, 1] = np.nan
    s[1::9, 1] = 1e-3
    ang, tol = rng.uniform(-3, 3, e), rng.uniform(0.0, 4.0, e)
    with np.errstate(all="ignore"):
        (wa, ia), (wb, ib) = _both(rq.many, c, s, ang, tol)
    assert np.array_equal(wa, wb) and np.array_equal(ia, ib) and ia.dtype == ib.dtype


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 400), st.integers(0, 40), st.integers(0, 2**32 - 1), st.sampled_from([3.0, 12.0]))
def test_ring_query_on_conic_native_is_the_numpy_code(n, e, seed, cell):
    """The ring query with the on-conic test of its points (random points and normals,
    points on a circle, ellipses of every size, NaN axes) as the NumPy query and test."""
    from geomfit.image.detect.conics import RingQuery

    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 7, n)
    xy = np.where(rng.random((n, 1)) < 0.5, rng.uniform(0, 300, (n, 2)),
                  150 + 80 * np.stack([np.cos(t), np.sin(t)], -1) + rng.normal(0, 0.5, (n, 2)))
    normal = np.stack([np.cos(t), np.sin(t)], -1) + rng.normal(0, 0.2, (n, 2))
    rq = RingQuery(xy, cell=cell)
    c, s = rng.uniform(100, 200, (e, 2)), rng.uniform(0.5, 150, (e, 2))
    c[::3], s[::3] = 150.0, 80.0 + rng.normal(0, 1, (len(s[::3]), 2))
    s[1::7, 1] = np.nan
    ang, tol = rng.uniform(-3, 3, e), rng.uniform(0.0, 4.0, e)
    u = np.array([[1.0, 0.0, 1.0, -150 / 600, -150 / 600, (2 * 150**2 - 80**2) / 600**2]]).repeat(e, 0)
    u[1::2] = rng.normal(size=(len(u[1::2]), 6))
    for cosmin in (0.0, 0.9):
        with np.errstate(all="ignore"):
            (wa, ia), (wb, ib) = _both(rq.many_on_conic, c, s, ang, tol, u, xy, normal, cosmin)
            w0, i0 = rq.many(c, s, ang, tol)
        assert np.array_equal(wa, wb) and np.array_equal(ia, ib) and ia.dtype == ib.dtype
        assert wa.size <= w0.size


def test_ring_query_on_conic_checks_its_input():
    from geomfit.image.detect.conics import RingQuery

    rq = RingQuery(np.random.default_rng(0).uniform(0, 50, (30, 2)))
    one = np.ones((1, 2))
    with pytest.raises(ValueError, match="not those of xy"):
        rq.many_on_conic(one * 25, one * 10, np.zeros(1), np.ones(1), np.ones((1, 6)), np.zeros((5, 2)),
                         np.zeros((5, 2)), 0.5)
    with pytest.raises(ValueError, match=r"\(E, 6\)"):
        rq.many_on_conic(one * 25, one * 10, np.zeros(1), np.ones(1), np.ones((2, 6)), np.zeros((30, 2)),
                         np.zeros((30, 2)), 0.5)


def test_split_arcs_turnings_are_the_chains_turnings():
    """The chains' turnings that the NumPy split_arcs hands to keep_small_loops are
    _turning's."""
    from geomfit.image.detect import DetectorParams
    from geomfit.image.detect.arcs import _turning, split_arcs
    from geomfit.image.detect.chains import find_chains
    from geomfit.image.detect.pipeline import resolved

    n = 0
    for img in _images()[:5]:
        p = resolved(DetectorParams(), img.shape)
        for noise in (None, "auto"):
            ep = edge_points(img, 1.5, 0.008, 0.02, noise=noise)
            pieces = [c for c in find_chains(ep, p).pieces if c.size >= p.min_arc_points]
            prev = _kernels.set_native(False)  # (the native arc_pieces hands none over:
            try:  # keep_small_loops then takes chain_turnings, tested in test_front_kernels)
                got = split_arcs(ep, pieces, min_points=p.min_arc_points).chain_turning
            finally:
                _kernels.set_native(prev)
            assert set(got) == {id(c) for c in pieces}
            assert all(got[id(c)] == _turning(ep, c) for c in pieces)
            n += len(pieces)
    assert n > 50


def test_large_image():
    """A 1500 x 2000 image with a large ellipse and noise: the same edge points and chains."""
    from geomfit.image.synthetic import Shape, render

    img = render((1500, 2000), [Shape("ellipse", 0.8, (1000.0, 750.0), (600.0, 400.0), 0.3)],
                 background=0.2, supersample=1)
    img = img + 0.02 * np.random.default_rng(1).standard_normal(img.shape)
    ref, fast = _both(edge_points, img, 1.5, 0.008, 0.02, noise="auto")
    _same_edges(ref, fast)
    _same_chains(edge_chains_numpy(ref, np.deg2rad(35.0), 6), edge_chains(ref, np.deg2rad(35.0), 6))
    assert len(ref) > 3000  # (the ellipse: ~3170 px of perimeter)


def _arc_samples(img):
    from geomfit.image.detect.arcs import find_arcs, measure_arcs
    from geomfit.image.detect.chains import find_chains
    from geomfit.image.detect.params import DetectorParams
    from geomfit.image.detect.pipeline import resolved

    p = resolved(DetectorParams(), img.shape)
    ep = edge_points(img, 1.5, 0.008, 0.02, noise="auto")
    arcs = measure_arcs(ep, find_arcs(ep, find_chains(ep, p).pieces, p), p)
    x, nrm = arcs.sx, arcs.sn
    sgn = np.sign(np.sum((x.mean(1)[:, None, :] - x) * nrm, (-1, -2)))
    return x, (nrm * sgn[:, None, None])[:, 1:-1]


def test_convex_pairs_native_is_the_numpy_code():
    """The convexity test of arc pairs (the arcs of scenes and of coffee, perturbed and
    NaN samples, every pair) as the chunked NumPy code with its prefilter decides it."""
    import skimage.data

    from geomfit.image import as_gray
    from geomfit.image.detect.hypotheses import convex_pairs, convex_pairs_numpy

    rng = np.random.default_rng(3)
    n_ok = 0
    for img in _images()[:3] + [as_gray(skimage.data.coffee())[100:300, 150:450]]:
        x, nin = _arc_samples(img)
        ii, jj = np.triu_indices(x.shape[0], 1)
        xn = x + rng.normal(0, 0.3, x.shape)
        xn[::5, 3] = np.nan
        for xs, tol in ((x, 1.5), (x, 0.0), (xn, 1.5)):
            a = convex_pairs_numpy(xs, nin, ii, jj, tol, chunk=977)
            b = convex_pairs(xs, nin, ii, jj, tol)
            assert a.dtype == b.dtype == bool and np.array_equal(a, b)
            n_ok += int(a.sum())
    assert n_ok > 100


def test_convex_pairs_kernel_checks_its_input():
    mod = _kernels.native()
    x, nin = np.zeros((3, 6, 2)), np.zeros((3, 4, 2))
    i1 = np.array([0, 1], dtype=np.int64)
    assert mod.convex_pairs(x, nin, i1, i1 + 1, 1.5).tolist() == [True, True]
    assert mod.convex_pairs(x, nin, i1[:0], i1[:0], 1.5).shape == (0,)
    for bad in ((x, nin, i1, i1 + 2), (x, nin, i1 - 1, i1), (x, nin, i1, i1[:1]), (x, nin[:, :3], i1, i1),
                (x[:, :1], nin[:, :0], i1, i1)):
        with pytest.raises(ValueError):
            mod.convex_pairs(*bad, 1.5)


def test_joined_arcs_is_the_concatenation_of_the_arcs():
    """The index groups of (row, arc) pairs: each row's arcs' points one arc after the
    other, as np.concatenate of the arcs' index arrays gives them (any arc order)."""
    from types import SimpleNamespace

    from geomfit.image.detect.context import Scale
    from geomfit.image.detect.hypotheses import joined_arcs

    rng = np.random.default_rng(8)
    index = [rng.integers(0, 500, rng.integers(0, 30)) for _ in range(40)]
    S = Scale(ep=None, arcs=SimpleNamespace(arcs=SimpleNamespace(index=index)), p=None, cosmin=0.9, sigma=1.5)
    rows = [rng.permutation(40)[: rng.integers(1, 8)] for _ in range(25)]
    row = np.concatenate([np.full(r.size, k) for k, r in enumerate(rows)])
    got = joined_arcs(row, np.concatenate(rows), len(rows), S)
    assert len(got) == len(rows)
    for g, r in zip(got, rows):
        ref = np.concatenate([index[a] for a in r])
        assert g.dtype == ref.dtype and np.array_equal(g, ref)


def test_group_medians_are_numpy_medians():
    """The medians of many index groups at once: np.median of each (odd and even sizes,
    ties, NaN, empty groups)."""
    import warnings

    from geomfit.image.detect.arcs import group_medians

    rng = np.random.default_rng(2)
    vals = np.round(rng.normal(size=300), 1)
    vals[7] = np.nan
    groups = [rng.integers(0, 300, rng.integers(0, 40)) for _ in range(200)] + [np.array([7, 1])]
    got = group_medians(vals, groups)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = np.array([np.median(vals[g]) for g in groups])
    assert np.array_equal(got, ref, equal_nan=True)
    assert group_medians(vals, []).shape == (0,)


def test_chain_ends_are_the_per_chain_tangents():
    """The chain ends of join_chains, all at once, as _end_tangent gives them one by one
    (chains of 1-30 points, coincident points)."""
    from types import SimpleNamespace

    from geomfit.image.detect.chains import _chain_ends, _end_tangent

    rng = np.random.default_rng(6)
    xy = np.round(rng.uniform(0, 20, (400, 2)), 0)
    ep = SimpleNamespace(xy=xy, normal=rng.normal(size=(400, 2)))
    chains = [rng.integers(0, 400, rng.integers(1, 30)) for _ in range(150)] + [np.array([5, 5, 5])]
    for k in (1, 4, 40):
        pos, tan, nrm = _chain_ends(ep, chains, k)
        for c, ch in enumerate(chains):
            p = xy[ch]
            assert np.array_equal(pos[2 * c], p[0]) and np.array_equal(pos[2 * c + 1], p[-1])
            assert np.array_equal(tan[2 * c], _end_tangent(p[::-1], k))
            assert np.array_equal(tan[2 * c + 1], _end_tangent(p, k))
            assert np.array_equal(nrm[2 * c], ep.normal[ch[0]]) and np.array_equal(nrm[2 * c + 1], ep.normal[ch[-1]])


@pytest.mark.parametrize("k", [1, 2, 5, 12, 40])
def test_arc_samples_are_the_linspace_samples(k):
    """The arcs' samples, all at once, at round(linspace(0, n - 1, k)) of each arc."""
    from types import SimpleNamespace

    from geomfit.image.detect.arcs import arc_samples

    rng = np.random.default_rng(k)
    ep = SimpleNamespace(xy=rng.normal(size=(500, 2)), normal=rng.normal(size=(500, 2)))
    index = [rng.integers(0, 500, rng.integers(1, 300)) for _ in range(120)]
    sx, sn = arc_samples(SimpleNamespace(index=index), ep, k)
    for i, g in enumerate(index):
        j = g[np.linspace(0, g.size - 1, k).round().astype(int)]
        assert np.array_equal(sx[i], ep.xy[j]) and np.array_equal(sn[i], ep.normal[j])


@pytest.mark.parametrize("shape", [(1, 2), (2, 1), (2, 2), (3, 3), (5, 7), (40, 31), (240, 320)])
@pytest.mark.parametrize("kind", ["normal", "levels", "constant", "signed zeros", "nan"])
def test_diff_medians_are_numpy_medians(shape, kind):
    """The kernel's two medians (histogram select) against np.median of the differences:
    odd and even counts, many ties (8-bit levels), all equal, -0.0 and 0.0, NaN pixels."""
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    g = {"normal": lambda: rng.normal(size=shape), "levels": lambda: rng.integers(0, 256, shape) / 255.0,
         "constant": lambda: np.full(shape, 0.3), "signed zeros": lambda: rng.choice([-0.0, 0.0, 1e-300], shape),
         "nan": lambda: np.where(rng.random(shape) < 0.2, np.nan, rng.normal(size=shape))}[kind]()
    d = np.concatenate([np.diff(g, axis=0).ravel(), np.diff(g, axis=1).ravel()])
    d = d[np.isfinite(d)]
    got = _kernels.native().diff_medians(np.ascontiguousarray(g))
    if d.size == 0:
        assert got is None
        return
    med = np.median(d)
    assert got[0] == med and got[1] == np.median(np.abs(d - med))


# --- the bridge test of arc pairs -----------------------------------------------------------

def _bridge_case(rng, a, b, gaps, noise, n_pts, shape, with_smooth):
    """An ellipse, two arcs on it, points on the rest (some gaps), and a smoothed image with
    the ellipse drawn (and an occluder)."""
    from geomfit.image import _ndi

    cen = np.array([rng.uniform(-10, shape[1] + 10), rng.uniform(-10, shape[0] + 10)])
    ang = rng.uniform(-np.pi, np.pi)
    t0 = rng.uniform(-np.pi, np.pi)

    def on(t):
        x = a * np.cos(t) + rng.normal(0, noise, t.size)
        y = b * np.sin(t) + rng.normal(0, noise, t.size)
        return np.stack([cen[0] + x * np.cos(ang) - y * np.sin(ang), cen[1] + x * np.sin(ang) + y * np.cos(ang)], -1)

    pa = on(t0 + np.linspace(0, rng.uniform(0.1, 1.5), rng.integers(0, 40)))
    pb = on(t0 + np.pi + np.linspace(0, rng.uniform(0.1, 1.5), rng.integers(0, 40)))
    t = rng.uniform(-np.pi, np.pi, n_pts)
    for _ in range(gaps):
        g0 = rng.uniform(-np.pi, np.pi)
        t = t[np.abs(np.angle(np.exp(1j * (t - g0)))) > rng.uniform(0.1, 1.0)]
    pts = np.concatenate([on(t), pa[: pa.shape[0] // 2]])
    smooth = None
    if with_smooth:
        yy, xx = np.mgrid[: shape[0], : shape[1]]
        dx, dy = xx - cen[0], yy - cen[1]
        u = (dx * np.cos(ang) + dy * np.sin(ang)) / a
        v = (-dx * np.sin(ang) + dy * np.cos(ang)) / b
        img = np.where(u * u + v * v < 1, 0.8, 0.2) + rng.normal(0, 0.02, shape)
        img[(xx > cen[0]) & (np.abs(yy - cen[1]) < b / 3)] = rng.choice([0.5, 0.8, 0.2])  # an occluder
        smooth = _ndi.gaussian_filter(img, 1.5, (0, 0))
    return cen, (a, b), ang, pa, pb, pts, smooth


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.floats(2.0, 80.0), st.floats(0.2, 1.0), st.integers(0, 4),
       st.sampled_from([0.0, 0.3, 2.0]), st.integers(0, 400), st.booleans(), st.booleans(),
       st.sampled_from([None, 0.4, 0.8, 1.0]), st.sampled_from([-1.0, 0.0, 2.0]))
@example(16905195, 2.0, 1.0, 0, 2.0, 1, False, True, None, -1.0)  # an arc of no samples: medians of nothing
def test_bridge_native_is_the_numpy_code(seed, a, ratio, gaps, noise, n_pts, use_shape, use_smooth, need,
                                          margin):
    from geomfit.image import DetectorParams
    from geomfit.image.detect.evidence import bridge, bridge_numpy

    rng = np.random.default_rng(seed)
    shape = (60, 80)
    cen, semi, ang, pa, pb, pts, smooth = _bridge_case(rng, a, a * ratio, gaps, noise, n_pts, shape, use_smooth)
    p = DetectorParams(bridge_margin=margin, occluded_support=rng.choice([0.0, 0.25]))
    kw = dict(shape=shape if use_shape else None, smooth=smooth, sigma=1.5, p=p, need=need)
    ref = bridge_numpy(cen, semi, ang, pa, pb, pts, **kw)
    got = bridge(cen, semi, ang, pa, pb, pts, **kw)
    assert _kernels.native() is None or got == ref


def test_bridge_with_an_empty_arc_warns_nothing():
    """One arc without points (hypothesis found it: seed 25414, n_pts 2): the NumPy
    reference read the median of an empty slice (a RuntimeWarning, an error here); both
    give the same coverage without a warning."""
    from geomfit.image import DetectorParams
    from geomfit.image.detect.evidence import bridge, bridge_numpy

    rng = np.random.default_rng(25414)
    cen, semi, ang, pa, pb, pts, smooth = _bridge_case(rng, 36.0, 36.0, 0, 0.0, 2, (60, 80), True)
    assert pa.shape[0] == 0
    p = DetectorParams(bridge_margin=-1.0, occluded_support=rng.choice([0.0, 0.25]))
    kw = dict(shape=None, smooth=smooth, sigma=1.5, p=p, need=None)
    assert bridge(cen, semi, ang, pa, pb, pts, **kw) == bridge_numpy(cen, semi, ang, pa, pb, pts, **kw)


def test_bridge_kernel_on_bad_input():
    from geomfit.image import DetectorParams
    from geomfit.image.detect.evidence import bridge, bridge_numpy

    rng = np.random.default_rng(3)
    cen, semi, ang, pa, pb, pts, smooth = _bridge_case(rng, 20.0, 12.0, 2, 0.3, 200, (60, 80), True)
    p = DetectorParams()
    for bad in [np.nan, np.inf, -np.inf, 1e300]:
        for which in range(3):
            arrs = [pa.copy(), pb.copy(), pts.copy()]
            arrs[which][::3] = bad
            sm = smooth.copy()
            sm[::7, ::5] = bad
            for img in (smooth, sm):
                kw = dict(shape=(60, 80), smooth=img, sigma=1.5, p=p)
                with np.errstate(all="ignore"):
                    ref = bridge_numpy(cen, semi, ang, *arrs, **kw)
                got = bridge(cen, semi, ang, *arrs, **kw)
                assert (got == ref) or (np.isnan(got) and np.isnan(ref))
    empty = np.zeros((0, 2))
    for arrs in [(empty, empty, empty), (pa, empty, pts), (empty, pb, empty)]:
        with np.errstate(all="ignore"):
            ref = bridge_numpy(cen, semi, ang, *arrs, shape=(60, 80), smooth=smooth, p=p)
        assert bridge(cen, semi, ang, *arrs, shape=(60, 80), smooth=smooth, p=p) == ref
    mod = _kernels.native()
    if mod is not None and hasattr(mod, "bridge"):
        s8 = np.zeros(8)
        with pytest.raises(ValueError):
            mod.bridge(0.0, 0.0, 1.0, 1.0, 0.0, 36, np.zeros((3, 3)), empty, empty, -1, -1, None, 1.5, s8, np.nan)
        with pytest.raises(ValueError):
            mod.bridge(0.0, 0.0, 1.0, 1.0, 0.0, 0, empty, empty, empty, -1, -1, None, 1.5, s8, np.nan)
        with pytest.raises(ValueError):
            mod.bridge(0.0, 0.0, 1.0, 1.0, 0.0, 36, empty, empty, empty, -1, -1, None, 1.5, np.zeros(3), np.nan)
