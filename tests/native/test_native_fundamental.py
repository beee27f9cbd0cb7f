"""The native fundamental-matrix kernel (geomfit._core.fit_fundamental) against the NumPy
path of geomfit.fit_fundamental, its definition.

Every native method is compared with ``backend="numpy"`` over batch shapes, rank modes,
weights, point covariances, start values, options, ragged batches, degenerate, planar and
failing problems: u to 1e-9 (up to sign), the same status, cost / sigma / residuals /
homography cost / covariance to ~1e-8 relative, the same EFNS extras.  Also: results
bit-identical for any thread count and batch composition, the two kernel builds, the
backend switch, the extreme inputs of the issue (never status OK with NaN; F in the user's
coordinates reproduces the residuals or the status says it cannot be represented), and
hypothesis fuzzing.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import geomfit
from geomfit import _native
from geomfit.errors import InvalidParameterError, Status
from geomfit.synth.scenes import make_two_view, planar_scene, sphere_scene, two_planes_scene

METHODS = list(_native.FUNDAMENTAL_NATIVE_METHODS)
CONSTRAINED = ("efns", "direct")
#: options tried for each method (besides the defaults)
OPTIONS = {
    "fns": [{"init": "hyper_ls"}, {"stabilized": True}, {"safeguard": False}],
    "heiv": [{"init": "hyper_ls"}],
    "pgn": [{"safeguard": False}],
    "efns": [{"init": "ls"}, {"init": "taubin"}, {"safeguard": False},
             {"safeguard": False, "correct": False}, {"efns_tol": 1e-8}],
    "direct": [{"init": "ls"}, {"init": "ls_svd"}, {"init": "taubin"}],
}

_BOX = make_two_view(np.random.default_rng(2).uniform(-150, 150, (60, 3)))
SCENES = {"planes": two_planes_scene(), "sphere": sphere_scene(), "box": _BOX}


def noisy(scene, p, sigma, seed):
    return SCENES[scene].noisy(sigma, p, rng=np.random.default_rng(seed))


def u_dist(a, b):
    """max |a - b| up to sign, per problem (both NaN counts as 0)."""
    d = np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))
    both_nan = np.isnan(a).all(-1) & np.isnan(b).all(-1)
    return np.where(both_nan, 0.0, d)


def compare(nat, ref, utol=1e-9, rtol=1e-8):
    assert isinstance(nat, _native.NativeFundamentalFit) and not isinstance(ref, _native.NativeFundamentalFit)
    np.testing.assert_array_equal(nat.status, ref.status)
    assert nat.u.shape == ref.u.shape and nat.residuals.shape == ref.residuals.shape
    assert np.all(u_dist(nat.u, ref.u) <= utol), np.max(u_dist(nat.u, ref.u))
    ok = np.asarray(ref.ok)
    for name, atol in (("cost", 1e-8), ("sigma", 1e-6)):
        a, b = np.asarray(getattr(nat, name)), np.asarray(getattr(ref, name))
        np.testing.assert_allclose(a[ok], b[ok], rtol=rtol, atol=atol)
        assert np.all(np.isnan(a[~ok]))
    scale = np.nanmax(np.abs(ref.residuals)) if np.isfinite(ref.residuals).any() else 1.0
    np.testing.assert_allclose(nat.residuals, ref.residuals, rtol=0, atol=max(1e-7 * scale, 1e-8))
    ne, re = nat._extra, ref._extra
    assert set(ne) == set(re)
    np.testing.assert_array_equal(ne["n_points"], re["n_points"])
    if "planar" in re:
        np.testing.assert_array_equal(ne["planar"], re["planar"])
        np.testing.assert_allclose(ne["homography_cost"], re["homography_cost"], rtol=1e-8, atol=1e-8)
    assert ne.get("rank") == re.get("rank")
    for key in ("zero_disparity", "unrepresentable"):
        if key in re or key in ne:
            np.testing.assert_array_equal(ne.get(key, False), re.get(key, False))
    np.testing.assert_allclose(ne["norm"], re["norm"], rtol=1e-12)
    if "u_norm" in re:
        assert np.all(u_dist(ne["u_norm"][ok], re["u_norm"][ok]) <= utol)
    # (on noise-free data J is at rounding level, ~1e-26 px^2, and whether the last EFNS
    # iterate lies above the best one, "recovered", is decided by rounding; where the data
    # do not determine F, the planar problems, EFNS wanders: compared where the fit is OK)
    noisy_j = ok & ~(np.asarray(ref.cost) < 1e-12)
    for key in ("efns_converged", "recovered", "efns_iter"):
        if key in re:
            np.testing.assert_array_equal(np.asarray(ne[key])[noisy_j], np.asarray(re[key])[noisy_j])
    cn, cr = nat.normalized_cov, ref.normalized_cov
    np.testing.assert_allclose(cn[ok], cr[ok], rtol=1e-6, atol=1e-6 * np.nanmax(np.abs(cr[ok]), initial=0))
    assert np.all(np.isnan(cn[~ok]))
    # the derived outputs agree too
    np.testing.assert_allclose(np.abs(nat.F[ok]), np.abs(ref.F[ok]), atol=10 * utol)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("bshape", [(), (1,), (3, 2)])
@pytest.mark.parametrize("sigma", [0.0, 0.5, 2.0])
def test_native_equals_numpy(method, bshape, sigma):
    p = int(np.prod(bshape))
    x1, x2 = noisy("planes", p, sigma, seed=hash((method, bshape, sigma)) % 1000)
    x1, x2 = x1.reshape(bshape + x1.shape[-2:]), x2.reshape(bshape + x2.shape[-2:])
    nat = geomfit.fit_fundamental(x1, x2, method, backend="native", errors="nan")
    ref = geomfit.fit_fundamental(x1, x2, method, backend="numpy", errors="nan")
    compare(nat, ref)
    assert np.all(nat.status == Status.OK)
    det = np.linalg.det(nat.F)
    assert np.all(np.abs(det) < 1e-12)  # rank 2 (svd correction or constrained)
    if sigma == 0.0:  # noise-free: exact
        assert np.nanmax(np.abs(nat.residuals)) < 1e-8
        assert np.all(u_dist(nat.u.reshape(-1, 9), SCENES["planes"].u[None]) < 1e-9)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scene", ["sphere", "box"])
def test_native_equals_numpy_scenes_and_rank_modes(method, scene):
    x1, x2 = noisy(scene, 12, 1.5, seed=len(method))
    ranks = (None, "svd", "keep") if method in CONSTRAINED else (None, "optimal", "keep")
    for rank in ranks:
        nat = geomfit.fit_fundamental(x1, x2, method, rank=rank, backend="native", errors="nan")
        ref = geomfit.fit_fundamental(x1, x2, method, rank=rank, backend="numpy", errors="nan")
        compare(nat, ref)
        if rank != "keep" or method in CONSTRAINED:
            assert np.all(np.abs(np.linalg.det(nat.F)) < 1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_native_options_weights_cov_u0(method):
    x1, x2 = noisy("planes", 6, 1.0, seed=3)
    n = x1.shape[1]
    rng = np.random.default_rng(4)
    w = rng.uniform(0.2, 3.0, (6, n))
    w[:, :5] = 0.0
    a = rng.uniform(0.3, 2.0, (6, n))
    cov = np.zeros((6, n, 4, 4))
    cov[..., 0, 0] = a
    cov[..., 1, 1] = 1.0 / a
    cov[..., 0, 1] = cov[..., 1, 0] = 0.3
    cov[..., 2, 2] = 1.5
    cov[..., 3, 3] = 0.7
    cases = [{"weights": w}, {"cov": cov}, {"cov": np.diag([2.0, 1.0, 0.5, 1.0])},
             {"weights": w * 1e200}, {"weights": w * 1e-200}, {"weights": w, "cov": cov}]
    cases += [dict(o) for o in OPTIONS.get(method, [])]
    if geomfit.METHODS[method].iterative:
        start = geomfit.fit_fundamental(x1, x2, "taubin", rank="keep", backend="numpy").u
        cases.append({"u0": start})
    for kw in cases:
        nat = geomfit.fit_fundamental(x1, x2, method, backend="native", errors="nan", **kw)
        ref = geomfit.fit_fundamental(x1, x2, method, backend="numpy", errors="nan", **kw)
        compare(nat, ref)
        assert np.all(nat.ok), kw


@pytest.mark.parametrize("method", METHODS)
def test_native_ragged_degenerate_planar_and_failing(method):
    x1, x2 = noisy("planes", 3, 0.7, seed=8)
    pl = planar_scene()
    p1, p2 = pl.noisy(0.5, 1, rng=np.random.default_rng(9))
    t = np.linspace(0, 1, 12)[:, None]
    line1, line2 = np.c_[100 + 300 * t, 50 + 200 * t], np.c_[80 + 250 * t, 90 + 100 * t]
    nan1 = x1[2].copy()
    nan1[3] = np.nan
    sub = np.random.default_rng(10).choice(x1.shape[1], 20, replace=False)  # (both planes)
    s1 = [x1[0][sub], x1[1], x1[2][:7], line1, p1[0], nan1, np.full((12, 2), 5.0)]
    s2 = [x2[0][sub], x2[1], x2[2][:7], line2, p2[0], x2[2], np.full((12, 2), 9.0)]
    nat = geomfit.fit_fundamental(s1, s2, method, backend="native", errors="nan")
    ref = geomfit.fit_fundamental(s1, s2, method, backend="numpy", errors="nan")
    compare(nat, ref)
    assert list(nat.status) == [Status.OK, Status.OK, Status.TOO_FEW_POINTS, Status.DEGENERATE,
                                Status.DEGENERATE, Status.NON_FINITE, Status.DEGENERATE]
    assert nat._extra["planar"][4] and not nat._extra["planar"][3]
    assert np.isnan(nat.residuals[0, 20:]).all()  # the padding
    # each problem alone gives bitwise the same result as inside the batch
    for i in (0, 1, 4):
        one = geomfit.fit_fundamental(s1[i], s2[i], method, backend="native", errors="nan")
        assert one.status == nat.status[i]
        np.testing.assert_array_equal(one.u, nat.u[i])


def test_planar_scenes_flagged_both_paths():
    sc = planar_scene()
    x1, x2 = sc.noisy(1.0, 10, rng=np.random.default_rng(12))
    for method in ("efns", "fns", "ls"):
        nat = geomfit.fit_fundamental(x1, x2, method, errors="nan")
        ref = geomfit.fit_fundamental(x1, x2, method, errors="nan", backend="numpy")
        assert np.all(nat.status == Status.DEGENERATE) and np.all(nat._extra["planar"])
        compare(nat, ref)
    for scene in ("planes", "sphere"):  # not flagged, even at sigma = 3
        x1, x2 = noisy(scene, 10, 3.0, seed=13)
        assert np.all(geomfit.fit_fundamental(x1, x2, errors="nan").status == Status.OK)


def test_zero_disparity_and_fit_correspondences():
    """Two identical images (every match with zero disparity): DEGENERATE with the reason,
    on both paths; fit_correspondences (the robust refit's entry) without the planar test."""
    from geomfit.two_view import fit_correspondences

    x1, x2 = noisy("planes", 3, 1.0, seed=31)
    x2 = x2.copy()
    x2[1] = x1[1]
    for method in ("efns", "fns"):
        nat = geomfit.fit_fundamental(x1, x2, method, errors="nan")
        ref = geomfit.fit_fundamental(x1, x2, method, errors="nan", backend="numpy")
        compare(nat, ref)
        assert list(nat.status) == [Status.OK, Status.DEGENERATE, Status.OK]
        assert list(nat._extra["zero_disparity"]) == [False, True, False]
        assert "zero disparity" in nat.message
    pl = planar_scene()
    p1, p2 = pl.noisy(0.5, 2, rng=np.random.default_rng(32))
    data = np.concatenate([p1, p2], -1)
    for planar_check in (True, False):
        nat = fit_correspondences(data, "efns", planar_check=planar_check, errors="nan")
        ref = fit_correspondences(data, "efns", planar_check=planar_check, errors="nan",
                                  backend="numpy")
        assert isinstance(nat, _native.NativeFundamentalFit)
        compare(nat, ref)
        assert np.all(nat.status == (Status.DEGENERATE if planar_check else Status.OK))


@pytest.mark.parametrize("method", ["efns", "fns", "ls", "direct"])
def test_bit_identical_for_any_thread_count_and_batch(method):
    x1, x2 = noisy("box", 400, 1.0, seed=11)  # 24,000 points: two threads
    one = geomfit.fit_fundamental(x1, x2, method, errors="nan", n_threads=1)
    two = geomfit.fit_fundamental(x1, x2, method, errors="nan", n_threads=2)
    many = geomfit.fit_fundamental(x1, x2, method, errors="nan", n_threads=7)
    for other in (two, many):
        np.testing.assert_array_equal(one.u, other.u)
        np.testing.assert_array_equal(one.status, other.status)
        np.testing.assert_array_equal(one.residuals, other.residuals)
        np.testing.assert_array_equal(one.n_iter, other.n_iter)
    idx = [5, 17, 399]
    sub = geomfit.fit_fundamental(x1[idx], x2[idx], method, errors="nan", n_threads=2)
    np.testing.assert_array_equal(sub.u, one.u[idx])


@pytest.fixture
def isa_base():
    """The baseline kernel build for the test, then the best one again."""
    core = _native.core()
    yield core.set_isa("base")
    core.set_isa("")


@pytest.mark.parametrize("method", METHODS)
def test_kernel_builds_agree(method, isa_base):
    """The AVX2 + FMA build (where the processor has it) and the baseline build give the
    same fits up to rounding, and each matches the NumPy reference."""
    x1, x2 = noisy("sphere", 10, 1.0, seed=5)
    x1[3, :60] = x1[3, 0]  # a degenerate problem: the same status in both builds
    base = geomfit.fit_fundamental(x1, x2, method, errors="nan")
    core = _native.core()
    assert core.set_isa("") in ("avx2", "base")
    fast = geomfit.fit_fundamental(x1, x2, method, errors="nan")
    np.testing.assert_array_equal(base.status, fast.status)
    assert np.all(u_dist(base.u, fast.u) <= 1e-11)
    core.set_isa("base")
    compare(base, geomfit.fit_fundamental(x1, x2, method, errors="nan", backend="numpy"))


def test_backend_switch():
    x1, x2 = noisy("planes", 1, 0.5, seed=1)
    x1, x2 = x1[0], x2[0]
    assert isinstance(geomfit.fit_fundamental(x1, x2), _native.NativeFundamentalFit)
    ref = geomfit.fit_fundamental(x1, x2, backend="numpy")
    assert not isinstance(ref, _native.NativeFundamentalFit)
    with pytest.raises(InvalidParameterError, match="backend"):
        geomfit.fit_fundamental(x1, x2, backend="gpu")
    with pytest.raises(InvalidParameterError, match="n_threads"):
        geomfit.fit_fundamental(x1, x2, n_threads=0)
    for kw in ({"method": "ml"}, {"method": "cfns"}, {"normalize_data": True},
               {"method": "efns", "init": "bogus"}):
        with pytest.raises(InvalidParameterError, match="no native kernel"):
            geomfit.fit_fundamental(x1, x2, backend="native", **kw)
    # auto: the NumPy path for those (which validates as before)
    assert geomfit.fit_fundamental(x1, x2, "fns", normalize_data=True).ok
    with pytest.raises(InvalidParameterError, match="init"):
        geomfit.fit_fundamental(x1, x2, "efns", init="bogus")
    with pytest.raises(InvalidParameterError, match="does not take"):
        geomfit.fit_fundamental(x1, x2, "ls", init="fns")


@pytest.mark.parametrize("method", ["efns", "fns", "ls", "direct"])
@pytest.mark.parametrize("offset", [0.0, 1e4, 1e6, 1e8, 1e10, 1e12])
def test_far_from_origin_never_ok_with_nan(method, offset):
    """Both images shifted far from the origin: the returned F reproduces the residuals in
    the user's coordinates, or the status is NUMERICAL and the message says that F cannot
    be represented there (issue 21: at 1e10 the NumPy path said OK with sigma 0.52 px
    while the points lay up to 6.2 px from their epipolar lines).  Both paths now flag
    1e9 and beyond."""
    x1, x2 = noisy("planes", 4, 1.0, seed=21)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = geomfit.fit_fundamental(x1 + offset, x2 + offset, method, errors="nan")
    ok = np.asarray(f.ok)
    assert np.all(np.isfinite(f.u[ok])) and np.all(np.isnan(f.u[~ok]))
    assert np.all(f.status[~ok] == Status.NUMERICAL)
    if (~ok).any():
        assert "cannot be represented" in f.message
    # where OK: F in pixels gives the reported residuals (the kernel's rule: the median of
    # |r_user - r| / (RMS spread + |r|) at most 1e-5; here evaluated with other rounding)
    fu = geomfit.FundamentalModel()
    for i in np.flatnonzero(ok):
        d = np.concatenate([x1[i], x2[i]], -1)
        rms = np.sqrt(np.mean(np.sum((d - d.mean(0)) ** 2, -1)) / 2)
        d = d + offset
        xi = fu.embed(d)
        tr = fu.jacobian_rows(d)
        r = xi @ f.u[i] / np.sqrt(np.sum((tr @ f.u[i]) ** 2, axis=-1))
        res = f.residuals[i]
        assert np.median(np.abs(r - res) / (rms + np.abs(res))) < 2e-5
    if offset <= 1e6:
        assert np.all(ok)
    if offset >= 1e10:
        assert not np.any(ok)
        ref = geomfit.fit_fundamental(x1 + offset, x2 + offset, method, errors="nan", backend="numpy")
        assert not np.any(ref.ok)


@pytest.mark.parametrize("method", ["efns", "fns", "ls", "direct", "taubin", "hyper_ls"])
@pytest.mark.parametrize("scale", [1e-300, 1e-90, 1e-5, 1e50, 1e300])
def test_extreme_scales_never_ok_with_nan(method, scale):
    """x * 1e-90 and x * 1e50 (issue 21: status OK, F all NaN and a RuntimeWarning on the
    NumPy path): fitted like the unscaled data where F is representable, else NUMERICAL."""
    x1, x2 = noisy("planes", 3, 1.0, seed=22)
    ref = geomfit.fit_fundamental(x1, x2, method, errors="nan")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = geomfit.fit_fundamental(x1 * scale, x2 * scale, method, errors="nan")
    ok = np.asarray(f.ok)
    assert np.all(np.isfinite(f.u[ok])) and np.all(np.isnan(f.u[~ok]))
    assert np.all(f.status[~ok] == Status.NUMERICAL)
    if 1e-90 <= scale <= 1e50:  # representable: the same F (f0 fixed, so u scales)
        assert np.all(ok)
        if method == "ls":  # (not invariant: its metric has f0 against the data's scale)
            return
        fs = geomfit.FundamentalModel().to_opencv(f.u)
        fr = geomfit.FundamentalModel().to_opencv(ref.u)
        d = np.diag([1.0, 1.0, 1.0 / scale])  # x_h -> (s x, s y, 1): F_cv ∝ D F_s D
        back = np.einsum("ij,pjk,kl->pil", d, fs, d)
        back /= np.max(np.abs(back), axis=(-1, -2), keepdims=True)
        back /= np.linalg.norm(back, axis=(-1, -2), keepdims=True)
        s = np.sign(np.sum(back * fr, axis=(-1, -2)))
        np.testing.assert_allclose(back * s[:, None, None], fr, atol=1e-7)
        np.testing.assert_allclose(f.sigma, ref.sigma * scale, rtol=1e-6)
    else:
        assert "cannot be represented" in f.message or not ok.any()


def test_kernel_rejects_malformed_arrays():
    core = _native.core()
    x = np.zeros((10, 4))
    off = np.array([0, 10], dtype=np.int64)
    args = (8, 600.0, 1e-10, 100, 0, False, True, -1, -1.0, True, 0, True, 1)
    with pytest.raises(ValueError, match="x must be"):
        core.fit_fundamental(np.zeros((10, 2)), off, None, None, None, *args)
    with pytest.raises(ValueError, match="offsets"):
        core.fit_fundamental(x, np.array([0, 11], dtype=np.int64), None, None, None, *args)
    with pytest.raises(ValueError, match="w must be"):
        core.fit_fundamental(x, off, np.ones(9), None, None, *args)
    with pytest.raises(ValueError, match="cov must be"):
        core.fit_fundamental(x, off, None, np.ones((10, 2, 2)), None, *args)
    with pytest.raises(ValueError, match="u0 must be"):
        core.fit_fundamental(x, off, None, None, np.ones((1, 6)), *args)
    with pytest.raises(ValueError, match="method"):
        core.fit_fundamental(x, off, None, None, None, 99, *args[1:])
    with pytest.raises(ValueError, match="rank"):
        core.fit_fundamental(x, off, None, None, None, *args[:10], 7, True, 1)


def test_covariance_and_epipoles_of_a_native_fit():
    x1, x2 = noisy("planes", 2, 1.0, seed=30)
    nat = geomfit.fit_fundamental(x1, x2)
    ref = geomfit.fit_fundamental(x1, x2, backend="numpy")
    np.testing.assert_allclose(nat.F_cov, ref.F_cov, rtol=1e-6, atol=1e-14)
    for a, b in zip(nat.epipoles, ref.epipoles):
        np.testing.assert_allclose(a, b, rtol=1e-8)
    for a, b in zip(nat.epipole_cov, ref.epipole_cov):
        np.testing.assert_allclose(a, b, rtol=1e-5)
    # the result pickles with its covariance, and to_dict has the same keys
    import pickle

    back = pickle.loads(pickle.dumps(nat))
    np.testing.assert_array_equal(back.normalized_cov, nat.normalized_cov)
    assert set(nat.to_dict()) == set(ref.to_dict())


# --- hypothesis ---------------------------------------------------------------------------

FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, 1.0, -1.0, 1e-300, -1e300, 1e300, 1e154, 1e-154, 5e-324]),
    st.floats(-1e3, 1e3),
)


@st.composite
def correspondences(draw):
    kind = draw(st.sampled_from(["random", "scene", "equal", "dups", "planar"]))
    n = draw(st.integers(0, 16))
    if kind == "random":
        vals = draw(st.lists(st.tuples(FLOATS, FLOATS, FLOATS, FLOATS), min_size=n, max_size=n))
        d = np.array(vals, dtype=float).reshape(n, 4)
    else:
        scale = draw(st.sampled_from([1e-300, 1e-150, 1e-6, 1.0, 1e8, 1e150, 1e300]))
        off = draw(st.sampled_from([0.0, 1.0, 1e6, 1e12, -1e300]))
        if kind == "scene":
            sc = SCENES[draw(st.sampled_from(list(SCENES)))]
            d = sc.data[:max(n, 1)]
        elif kind == "planar":
            d = planar_scene().data[:max(n, 1)]
        elif kind == "equal":
            d = np.ones((max(n, 1), 4))
        else:
            d = np.repeat(SCENES["box"].data[:3], 5, axis=0)
        with np.errstate(all="ignore"):
            d = d * scale + off
    wkind = draw(st.sampled_from(["none", "ones", "zeros", "huge", "tiny", "random"]))
    w = None
    if wkind != "none":
        w = {"ones": np.ones(len(d)), "zeros": np.zeros(len(d)),
             "huge": np.full(len(d), 1e300), "tiny": np.full(len(d), 1e-300)}.get(wkind)
        if w is None:
            w = np.array(draw(st.lists(st.sampled_from([0.0, 1.0, 2.5, 1e-200, 1e200]),
                                       min_size=len(d), max_size=len(d))))
    return d, w


@pytest.mark.parametrize("method", ["efns", "fns", "ls", "direct", "hyper_ls", "heiv"])
@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prob=correspondences())
def test_native_adversarial(method, prob):
    """No crash, no warning, and never a silent wrong answer: a problem reported OK (or
    MAX_ITER) has a finite unit rank-2 u, a non-negative cost and finite (or +inf) residuals
    at its finite points."""
    d, w = prob
    if len(d) == 0:
        d = np.zeros((0, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = geomfit.fit_fundamental(d[:, :2], d[:, 2:], method, weights=w, errors="nan",
                                      backend="native")
    if res.ok:
        assert np.all(np.isfinite(res.u))
        np.testing.assert_allclose(np.linalg.norm(res.u), 1.0, rtol=1e-12)
        with np.errstate(all="ignore"):  # (LAPACK's det of an exactly singular F warns)
            det = np.linalg.det(res.u.reshape(3, 3))
        assert abs(det) < 1e-10
        assert res.cost >= 0
        fin = np.isfinite(d).all(-1)
        assert np.all(np.isfinite(res.residuals[fin]) | np.isinf(res.residuals[fin]))
    else:
        assert np.all(np.isnan(res.u))
