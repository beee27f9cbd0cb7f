"""The compiled kernels (geomfit._core) against the NumPy generic path, their definition.

Every native method is compared with ``backend="numpy"`` over batch shapes, weights,
ragged batches, point covariances, start values, options, degenerate and failing
problems: u to 1e-9 (up to sign), the same status, cost / residuals / sigma / covariance
to ~1e-8 relative.  Also: results bit-identical for any thread count and batch
composition, the backend switch, and the extreme inputs that used to come back as
status OK with NaN outputs.
"""

from __future__ import annotations

import numpy as np
import pytest

import geomfit
from geomfit import _native
from geomfit.errors import InvalidParameterError, ShapeError, Status

METHODS = list(_native.NATIVE_METHODS)
#: options tried for each method (besides the defaults)
OPTIONS = {
    "fns": [{"init": "hyper_ls"}, {"stabilized": True}, {"safeguard": False}],
    "ml": [{"init": "hyper_ls"}, {"inner": "heiv"}],
    "heiv": [{"init": "hyper_ls"}],
    "pgn": [{"init": "hyper_ls"}],
    "guaranteed_ellipse": [{"starts": "all"}],
}


def arcs(p, n=60, sigma=0.5, arc=(0.0, 3.5), center=(320.0, 240.0), axes=(150.0, 80.0),
         seed=0):
    rng = np.random.default_rng(seed)
    t0 = rng.uniform(0, 2 * np.pi, p)
    t = t0[:, None] + np.linspace(arc[0], arc[1], n)[None, :]
    th = rng.uniform(0, np.pi, p)[:, None]
    x = axes[0] * np.cos(t)
    y = axes[1] * np.sin(t)
    pts = np.stack([center[0] + x * np.cos(th) - y * np.sin(th),
                    center[1] + x * np.sin(th) + y * np.cos(th)], -1)
    return pts + rng.normal(0, sigma, pts.shape)


def u_dist(a, b):
    """max |a - b| up to sign, per problem (NaN-aware: both NaN counts as 0)."""
    d = np.minimum(np.abs(a - b).max(-1), np.abs(a + b).max(-1))
    both_nan = np.isnan(a).all(-1) & np.isnan(b).all(-1)
    return np.where(both_nan, 0.0, d)


#: guaranteed_ellipse's LM stops on a relative change of J of 1e-15, decided by rounding:
#: the reference itself moves by 1e-8..1e-7 in u when the points are reordered, and flips
#: OK <-> MAX_ITER at the iteration limit; it is compared at that precision
LOOSE = {"guaranteed_ellipse": 1e-6,
         # the reference's iterative_reweight works in the user's coordinates, whose moment
         # matrix has a condition number ~1e17: its steps jitter at ~1e-8 and it may stop
         # at MAX_ITER where the kernel (in normalized coordinates, with the metric)
         # converges; both are the same fixed point to ~1e-8
         "iterative_reweight": 1e-7}


def compare(nat, ref, utol=1e-9, rtol=1e-8):
    if nat.method in LOOSE:
        utol, rtol = LOOSE[nat.method], 1e-7
        same = (nat.status == ref.status) | (np.asarray(nat.ok) & np.asarray(ref.ok))
        assert np.all(same)
    else:
        np.testing.assert_array_equal(nat.status, ref.status)
    assert nat.u.shape == ref.u.shape and nat.residuals.shape == ref.residuals.shape
    assert np.all(u_dist(nat.u, ref.u) <= utol), np.max(u_dist(nat.u, ref.u))
    ok = np.asarray(ref.ok)
    # (absolute floors: noise-free data have J at rounding level, 1e-14..1e-10 px^2)
    for name, atol in (("cost", 1e-8), ("sigma", 1e-5)):
        a, b = np.asarray(getattr(nat, name)), np.asarray(getattr(ref, name))
        np.testing.assert_allclose(a[ok], b[ok], rtol=rtol, atol=atol)
        assert np.all(np.isnan(a[~ok]))
    scale = np.nanmax(np.abs(ref.residuals)) if np.isfinite(ref.residuals).any() else 1.0
    np.testing.assert_allclose(nat.residuals, ref.residuals, rtol=0, atol=max(1e-7 * scale, 1e-8))
    cn, cr = nat.normalized_cov, ref.normalized_cov
    # (iterative_reweight is not similarity invariant, and the reference evaluates its
    # first-order covariance (sum W P xi xi^T P)^- in the user's coordinates; the kernel
    # evaluates it in normalized coordinates and maps it by the Jacobian of u = N[K u'],
    # as the reference does for every invariant method.  The two first-order forms differ
    # by O(sigma): 1-7 % here)
    ctol = 0.1 if nat.method == "iterative_reweight" else 1e-6
    np.testing.assert_allclose(cn[ok], cr[ok], rtol=ctol, atol=ctol * np.nanmax(np.abs(cr[ok]), initial=0))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("bshape", [(), (1,), (3, 2)])
@pytest.mark.parametrize("sigma", [0.0, 0.5, 2.0])
def test_native_equals_numpy(method, bshape, sigma):
    p = int(np.prod(bshape))
    x = arcs(p, sigma=sigma, seed=hash((method, bshape, sigma)) % 1000).reshape(bshape + (60, 2))
    nat = geomfit.fit_conic(x, method, backend="native", errors="nan")
    ref = geomfit.fit_conic(x, method, backend="numpy", errors="nan")
    compare(nat, ref)
    # noise-free data: exact
    if sigma == 0.0:
        assert np.all(nat.status == 0)
        assert np.nanmax(np.abs(nat.residuals)) < 1e-8


@pytest.mark.parametrize("method", METHODS)
def test_native_options_weights_cov_u0(method):
    x = arcs(8, n=40, sigma=0.8, arc=(0, 2.5), seed=3)
    rng = np.random.default_rng(4)
    w = rng.uniform(0.2, 3.0, (8, 40))
    w[:, :5] = 0.0
    a = rng.uniform(0.3, 2.0, (8, 40))
    cov = np.zeros((8, 40, 2, 2))
    cov[..., 0, 0] = a
    cov[..., 1, 1] = 1.0 / a
    cov[..., 0, 1] = cov[..., 1, 0] = 0.3
    cases = [{"weights": w}, {"cov": cov}, {"cov": np.array([[2.0, 0.5], [0.5, 1.0]])},
             {"weights": w * 1e200}, {"weights": w * 1e-200}]
    cases += [dict(o) for o in OPTIONS.get(method, [])]
    spec = geomfit.METHODS[method]
    if spec.iterative:
        u0 = geomfit.fit_conic(x, "taubin", backend="numpy").u
        cases.append({"u0": u0})
    for kw in cases:
        nat = geomfit.fit_conic(x, method, backend="native", errors="nan", **kw)
        ref = geomfit.fit_conic(x, method, backend="numpy", errors="nan", **kw)
        compare(nat, ref)


@pytest.mark.parametrize("method", METHODS)
def test_native_ragged_and_failing_problems(method):
    rng = np.random.default_rng(7)
    good = arcs(3, n=50, sigma=0.5, seed=8)
    sets = [good[0][:12], good[1], good[2][:30],
            np.column_stack([np.linspace(0, 100, 20), np.linspace(5, 50, 20)]),  # a line
            good[0][:4],  # too few
            np.repeat(good[1][:3], 4, axis=0),  # repeated points
            np.full((10, 2), 7.0)]  # all equal
    nanset = good[2].copy()
    nanset[3] = np.nan
    sets.append(nanset)
    nat = geomfit.fit_conic(sets, method, backend="native", errors="nan")
    ref = geomfit.fit_conic(sets, method, backend="numpy", errors="nan")
    compare(nat, ref)
    assert nat.status[3] == Status.DEGENERATE and nat.status[4] == Status.TOO_FEW_POINTS
    assert nat.status[7] == Status.NON_FINITE
    # each problem alone gives bitwise the same result as inside the batch
    for i, s in enumerate(sets):
        one = geomfit.fit_conic(s, method, backend="native", errors="nan")
        assert one.status == nat.status[i]
        np.testing.assert_array_equal(one.u, nat.u[i])
    del rng


@pytest.mark.parametrize("method", METHODS)
def test_bit_identical_for_any_thread_count_and_batch(method):
    x = arcs(300, n=80, sigma=1.0, seed=11)
    one = geomfit.fit_conic(x, method, errors="nan", n_threads=1)
    two = geomfit.fit_conic(x, method, errors="nan", n_threads=2)
    allc = geomfit.fit_conic(x, method, errors="nan")
    for other in (two, allc):
        np.testing.assert_array_equal(one.u, other.u)
        np.testing.assert_array_equal(one.status, other.status)
        np.testing.assert_array_equal(one.residuals, other.residuals)
    sub = geomfit.fit_conic(x[[5, 17, 299]], method, errors="nan", n_threads=2)
    np.testing.assert_array_equal(sub.u, one.u[[5, 17, 299]])


@pytest.mark.parametrize("method", ["hyper_ls", "fns", "ml"])
def test_selection_covariance_is_the_batch_rows(method):
    """A selection of a batch made before the batch's covariances computes only its own
    problems' (NativeConicFit.__getitem__): the same numbers as the rows of the batch's."""
    rng = np.random.default_rng(4)
    x = arcs(40, n=30, sigma=0.5, seed=3)
    w = (rng.random(x.shape[:-1]) < 0.8).astype(float)
    sets = [x[i, : 8 + i % 20] for i in range(40)]
    pad = np.zeros_like(w)  # (padded rows: zero weights after each problem's points)
    for i in range(40):
        pad[i, : 6 + i % 25] = 1.0
    for data, kw in ((x, {}), (x, {"weights": w}), (x, {"cov": np.diag([1.0, 2.0])}), (sets, {}),
                     (x, {"weights": pad}), (x, {"weights": pad, "cov": np.diag([1.0, 2.0])})):
        full = geomfit.fit_conic(data, method, errors="nan", **kw)
        ref = full.normalized_cov
        for idx in (3, [4, 1, 7], slice(2, 9), np.arange(40) % 3 == 0, np.array([[0, 5], [6, 2]])):
            sel = geomfit.fit_conic(data, method, errors="nan", **kw)[idx]
            np.testing.assert_array_equal(sel.normalized_cov, ref[idx])
            np.testing.assert_array_equal(sel.ellipse_std, full[idx].ellipse_std)
            np.testing.assert_array_equal(sel.u, full.u[idx])
    sel = geomfit.fit_conic(x, method, errors="nan")[[2, 3]][1]  # (a selection of a selection)
    np.testing.assert_array_equal(sel.normalized_cov, geomfit.fit_conic(x, method, errors="nan").normalized_cov[3])


@pytest.mark.parametrize("method", ["hyper_ls", "fns", "ml", "taubin"])
def test_prepared_fit_is_the_facade_fit(method):
    """fit_conic_prepared (the detector's padded batches straight on the kernel) gives the
    façade's fit_conic(..., weights=w, errors="nan"): every field, bitwise."""
    from geomfit.fit import _conic_model

    rng = np.random.default_rng(8)
    x = np.ascontiguousarray(arcs(30, n=40, sigma=0.5, seed=5))
    w = (rng.random(x.shape[:-1]) < 0.8).astype(float)
    w[3, 4:] = 0.0  # (a problem with too few points)
    a = _native.fit_conic_prepared(_conic_model(600.0), x, w, method)
    b = geomfit.fit_conic(x, method, weights=w, errors="nan")
    for f in ("u", "residuals", "status", "sigma", "cost", "n_iter", "normalized_cov"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    np.testing.assert_array_equal(a.ellipse.semi_axes, b.ellipse.semi_axes)
    np.testing.assert_array_equal(a[[2, 3]].ellipse_std, b[[2, 3]].ellipse_std)


@pytest.fixture
def isa_base():
    """The baseline kernel build for the test, then the best one again."""
    core = _native.core()
    yield core.set_isa("base")
    core.set_isa("")


@pytest.mark.parametrize("method", METHODS)
def test_kernel_builds_agree(method, isa_base):
    """The AVX2 + FMA build (where the processor has it) and the baseline build give the
    same fits up to rounding, and each matches the NumPy reference (compare)."""
    x = arcs(40, n=50, sigma=1.0, seed=5)
    x[3, :45] = x[3, 0]  # a degenerate problem: the same status in both builds
    base = geomfit.fit_conic(x, method, errors="nan")
    core = _native.core()
    best = core.set_isa("")
    assert best in ("avx2", "base")
    fast = geomfit.fit_conic(x, method, errors="nan")
    np.testing.assert_array_equal(base.status, fast.status)
    tol = LOOSE.get(method, 1e-11)
    assert np.all(u_dist(base.u, fast.u) <= tol)
    core.set_isa("base")
    compare(base, geomfit.fit_conic(x, method, errors="nan", backend="numpy"))


def test_backend_switch():
    x = arcs(1, sigma=0.3, seed=1)[0]
    with pytest.raises(InvalidParameterError, match="backend"):
        geomfit.fit_conic(x, backend="gpu")
    with pytest.raises(InvalidParameterError, match="n_threads"):
        geomfit.fit_conic(x, n_threads=0)
    # a method without a kernel, or an option the kernel does not take
    with pytest.raises(InvalidParameterError, match="no native kernel"):
        geomfit.fit(geomfit.FundamentalModel(), np.zeros((10, 4)), "efns", backend="native")
    with pytest.raises(InvalidParameterError, match="no native kernel"):
        geomfit.fit_conic(x, "fns", normalize_data=True, backend="native")
    f = geomfit.fit_conic(x, "fns", normalize_data=True)  # auto: the generic path
    assert f.ok


@pytest.mark.parametrize("offset", [1e5, 1e6, 1e7, 1e9])
@pytest.mark.parametrize("method", ["hyper_ls", "fns"])
def test_far_from_origin_never_ok_with_nan(offset, method):
    """An ellipse far from the origin: its parameters are exact (computed from the fit in
    normalized coordinates), or the status says the conic cannot be represented."""
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    e = np.stack([320 + 150 * np.cos(t), 240 + 80 * np.sin(t)], -1)
    for backend in ("native", "numpy"):
        f = geomfit.fit_conic(e + offset, method, errors="nan", backend=backend)
        if f.ok:
            assert np.all(np.isfinite(f.u))
            np.testing.assert_allclose(f.ellipse.center, [320 + offset, 240 + offset], rtol=0, atol=1e-6 * offset)
            np.testing.assert_allclose(f.ellipse.semi_axes, [150, 80], rtol=1e-6)
        else:
            assert f.status == Status.NUMERICAL
            assert "cannot be represented" in f.message or backend == "numpy"
    nat = geomfit.fit_conic(e + offset, method, errors="nan")
    if offset <= 1e6:  # the native self-check in user coordinates passes up to here (at
        # 1e7 the user-coordinate conic reproduces the residuals to ~1e-4 px only)
        assert nat.ok


def test_thin_ellipse_far_out():
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    e = np.stack([2200 + 100 * np.cos(t), 2200 + 1.0 * np.sin(t)], -1)
    f = geomfit.fit_conic(e, "fns")
    np.testing.assert_allclose(f.ellipse.center, [2200, 2200], atol=1e-6)
    np.testing.assert_allclose(f.ellipse.semi_axes, [100, 1], rtol=1e-8)


def test_extreme_scales_documented():
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    e = np.stack([320 + 150 * np.cos(t), 240 + 80 * np.sin(t)], -1)
    for scale in (1e-300, 1e-200, 1e-160, 1e55, 1e150, 1e300):
        f = geomfit.fit_conic(e * scale, "fns", errors="nan")
        if f.ok:
            assert np.all(np.isfinite(f.u))
            np.testing.assert_allclose(f.ellipse.semi_axes, [150 * scale, 80 * scale], rtol=1e-6)
        else:
            assert f.status in (Status.NUMERICAL, Status.DEGENERATE)
            assert np.all(np.isnan(f.u))


@pytest.mark.parametrize("bad", [np.zeros((10, 2)) + 1j, np.array([["a", "b"]] * 6),
                                 np.array([[object(), 1]] * 6, dtype=object)])
def test_non_real_input_raises(bad):
    with pytest.raises(ShapeError, match="real numeric"):
        geomfit.fit_conic(bad)


def test_kernel_rejects_malformed_arrays():
    """The binding checks what it must to stay memory-safe."""
    core = _native.core()
    x = np.zeros((10, 2))
    args = (None, None, None, 3, 600.0, 1e-10, 100, 0, False, True, 0, 0, False, False, True, 1)
    with pytest.raises(ValueError):
        core.fit_conic(x, np.array([0, 11], dtype=np.int64), *args)
    with pytest.raises(ValueError):
        core.fit_conic(x, np.array([0, 6, 3, 10], dtype=np.int64), *args)
    with pytest.raises(ValueError):
        core.fit_conic(np.zeros((10, 3)), np.array([0, 10], dtype=np.int64), *args)
    with pytest.raises(ValueError):
        core.fit_conic(x, np.array([0, 10], dtype=np.int64), np.ones(9), *args[1:])


def test_sanitized_build_is_the_one_loaded():
    """tools/sanitize.sh points GEOMFIT_CORE at the ASan build: make sure it is used."""
    import os

    path = os.environ.get("GEOMFIT_CORE")
    if path:
        assert os.path.samefile(_native.core().__file__, path)


@pytest.mark.parametrize("kw", [{}, {"inner": "heiv"}, {"stabilized": True}])
def test_native_ml_corrected_points(kw):
    """ml's corrected points x_hat and reprojection error E against the NumPy path."""
    x = arcs(20, n=40, sigma=0.7, arc=(0, 3.0), seed=21)
    nat = geomfit.fit_conic(x, "ml", backend="native", errors="nan", **kw)
    ref = geomfit.fit_conic(x, "ml", backend="numpy", errors="nan", **kw)
    compare(nat, ref)
    np.testing.assert_allclose(nat.x_hat, ref.x_hat, rtol=0, atol=1e-7)
    np.testing.assert_allclose(nat.reprojection_error, ref.reprojection_error, rtol=1e-8)
    # x_hat lies on the fitted conic
    un = nat._extra["u_norm"]
    nm = nat._extra["norm"]
    xn = (nat.x_hat - nm[:, None, :2]) / nm[:, None, 2:3]
    X, Y = xn[..., 0], xn[..., 1]
    alg = (un[:, None, 0] * X * X + 2 * un[:, None, 1] * X * Y + un[:, None, 2] * Y * Y
           + 2 * un[:, None, 3] * X + 2 * un[:, None, 4] * Y + un[:, None, 5])
    assert np.max(np.abs(alg)) < 1e-10


@pytest.mark.parametrize("method", ["fns", "ml", "heiv", "pgn"])
def test_native_hyperaccurate_correction(method):
    """hyperaccurate=True: the kernel's correction against the NumPy path's."""
    x = arcs(12, n=30, sigma=0.8, arc=(0, 2.5), seed=31)
    w = np.random.default_rng(32).uniform(0.5, 2.0, (12, 30))
    for kw in ({}, {"weights": w}):
        nat = geomfit.fit_conic(x, method, hyperaccurate=True, backend="native", errors="nan", **kw)
        ref = geomfit.fit_conic(x, method, hyperaccurate=True, backend="numpy", errors="nan", **kw)
        compare(nat, ref)
        assert nat._extra["hyperaccurate"] is True
        assert np.all(u_dist(nat._extra["uncorrected_u"], ref._extra["uncorrected_u"]) < 1e-9)
        assert np.all(u_dist(nat.u, nat._extra["uncorrected_u"]) > 1e-7)  # it did correct
        if method == "ml":
            np.testing.assert_allclose(nat.x_hat, ref.x_hat, rtol=0, atol=1e-7)
            np.testing.assert_allclose(nat.reprojection_error, ref.reprojection_error, rtol=1e-8)
