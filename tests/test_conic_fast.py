"""The moment-based conic kernels (``geomfit.methods._conic_fast``) against the generic
path and the slow references.

``geomfit.fit`` uses the kernels for LS, Taubin, HyperLS and FNS on large batches with
identity point covariances; these tests force them on (``FAST_MIN_PROBLEMS = 1``) and
compare every output with the generic implementation (forced with the kernels off)
and with the obviously correct loops of ``tests/reference.py``.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import geomfit
from geomfit import Status
from geomfit.methods import _conic_fast as cf
from geomfit.synth import ellipse_points
from reference import fit_reference, same_up_to_sign

FIT = importlib.import_module("geomfit.fit")
FAST = list(cf.FAST_METHODS)
# (the sigma = 1e-6 problems have cond(M) ~ 3e14: on problem 1 of seed 2 the kernel's
# eigen-decomposition path and the generic gen_eig_max path are each 1.7e-9 from the
# 60-digit solution of the same 6 x 6 matrices, and differ by 1e-9; the statistical
# error of that fit is 3e-6)
TOL_U = {"ls": 1e-9, "taubin": 1e-8, "hyper_ls": 1e-8, "fns": 1e-8}


def _fit(x, method, fast: bool, monkeypatch, **kw):
    monkeypatch.setattr(FIT, "FAST_MIN_PROBLEMS", 1 if fast else 10**9)
    spy = []
    orig = FIT._run_fast

    def run_fast(*a, **k):
        spy.append(1)
        return orig(*a, **k)

    monkeypatch.setattr(FIT, "_run_fast", run_fast)
    res = geomfit.fit_conic(x, method=method, errors="nan", **kw)
    return res, bool(spy)


def _mixed_batch(seed: int, npts: int = 40) -> np.ndarray:
    """Ellipses of many shapes, arcs, noise levels and offsets, plus hyperbola-like
    short noisy arcs."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(24):
        a = rng.uniform(20, 300)
        b = a * rng.uniform(0.1, 1.0)
        c = rng.uniform(-1e3, 1e3, 2) if k % 5 else rng.uniform(-3e4, 3e4, 2)
        t0 = rng.uniform(0, 2 * np.pi)
        span = rng.uniform(0.6, 2 * np.pi)
        p = ellipse_points(tuple(c), (a, b), rng.uniform(-np.pi, np.pi), npts, (t0, t0 + span))
        sigma = [0.0, 1e-6, 0.3, 1.0, 3.0, 8.0][k % 6]
        out.append(p + sigma * rng.standard_normal(p.shape))
    return np.stack(out)


def _compare(a, b, method):
    np.testing.assert_array_equal(a.status, b.status)
    ok = a.status == 0
    d = same_up_to_sign(a.u[ok], b.u[ok])
    assert np.all(d < TOL_U[method]), d.max()
    # (noise-free problems: J and sigma are rounding noise, compared absolutely)
    np.testing.assert_allclose(a.cost[ok], b.cost[ok], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(a.residuals[ok], b.residuals[ok], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(a.sigma[ok], b.sigma[ok], rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(np.isnan(a.residuals), np.isnan(b.residuals))
    np.testing.assert_allclose(a.normalized_cov[ok], b.normalized_cov[ok], rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("method", FAST)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_equals_generic(method, seed, monkeypatch):
    x = _mixed_batch(seed)
    fast, used = _fit(x, method, True, monkeypatch)
    assert used
    slow, used_slow = _fit(x, method, False, monkeypatch)
    assert not used_slow
    _compare(fast, slow, method)
    if method == "fns":
        # the same iteration: the counts agree up to one step at the tolerance edge; on a
        # slowly contracting problem (~100 steps) rounding differences of the BLAS move the
        # step at which the tolerance is met by more, so there the counts agree within 25%
        slack = np.maximum(1, 0.25 * np.minimum(fast.n_iter, slow.n_iter))
        assert np.all(np.abs(fast.n_iter - slow.n_iter) <= slack)


@pytest.mark.parametrize("method", FAST)
def test_fast_with_weights_and_padding(method, monkeypatch):
    x = _mixed_batch(7)
    rng = np.random.default_rng(3)
    w = rng.uniform(0.2, 3.0, x.shape[:-1])
    w[:, -5:] = 0.0
    x = x.copy()
    x[::3, -5:] = np.nan  # padding may be NaN
    fast, used = _fit(x, method, True, monkeypatch, weights=w)
    assert used
    slow, _ = _fit(x, method, False, monkeypatch, weights=w)
    _compare(fast, slow, method)
    # zero weight = point removed (sigma = 8 px problems excluded: there FNS may not
    # converge, and the LM finish can then end in another local minimum of J on either
    # path, generic or fast alike)
    cut, _ = _fit(x[:, :-5], method, True, monkeypatch, weights=w[:, :-5])
    ok = (fast.status == 0) & (np.arange(x.shape[0]) % 6 != 5)
    assert np.all(same_up_to_sign(fast.u[ok], cut.u[ok]) < TOL_U[method])


@pytest.mark.parametrize("method", FAST)
def test_fast_vs_reference_loops(method, monkeypatch):
    rng = np.random.default_rng(11)
    truth = ellipse_points((310.0, 240.0), (150.0, 70.0), 0.4, 30, (0.3, 4.0))
    x = truth + rng.standard_normal((6,) + truth.shape)
    w = rng.uniform(0.3, 3.0, x.shape[:-1])
    kw = {"tol": 1e-14, "max_iter": 500} if method == "fns" else {}
    for weights in (None, w):
        res, used = _fit(x, method, True, monkeypatch, weights=weights, **kw)
        assert used
        for i in range(x.shape[0]):
            ref = fit_reference(
                method, x[i], 600.0, None if weights is None else weights[i], None,
                normalize=geomfit.METHODS[method].invariant,
            )
            assert same_up_to_sign(res.u[i], ref) < TOL_U[method]


@pytest.mark.parametrize("method", FAST)
def test_fast_bad_problems_in_a_batch(method, monkeypatch):
    """NaN, too few, identical, collinear and duplicated-point problems get their status
    and leave the others untouched."""
    rng = np.random.default_rng(5)
    truth = ellipse_points((100.0, 50.0), (80.0, 30.0), 0.2, 20, (0.0, 5.0))
    x = truth + 0.5 * rng.standard_normal((8,) + truth.shape)
    x[1, 3] = np.nan
    x[2] = 7.0  # all points equal
    x[3, :, 1] = 2.0 * x[3, :, 0] + 1.0  # collinear
    x[4, 10:] = x[4, :10]  # 10 distinct points, duplicated: still fine
    w = np.ones(x.shape[:-1])
    w[5, 4:] = 0.0  # 4 effective points
    fast, _ = _fit(x, method, True, monkeypatch, weights=w)
    slow, _ = _fit(x, method, False, monkeypatch, weights=w)
    np.testing.assert_array_equal(fast.status, slow.status)
    assert fast.status[1] == Status.NON_FINITE
    assert fast.status[2] == Status.DEGENERATE
    assert fast.status[3] == Status.DEGENERATE
    assert fast.status[5] == Status.TOO_FEW_POINTS
    good = [0, 4, 6, 7]
    assert np.all(fast.status[good] == 0)
    assert np.all(same_up_to_sign(fast.u[good], slow.u[good]) < TOL_U[method])
    alone, _ = _fit(x[good], method, True, monkeypatch)
    assert np.all(same_up_to_sign(fast.u[good], alone.u) < TOL_U[method])


@pytest.mark.parametrize("method", FAST)
def test_fast_noise_free_and_extreme_scales(method, monkeypatch):
    u_true = geomfit.ellipse_to_conic((40.0, -20.0), (90.0, 35.0), 0.7)
    truth = ellipse_points((40.0, -20.0), (90.0, 35.0), 0.7, 25, (0.0, 2.5))
    scales = np.array([1.0, 1e-6, 1e6, 1e-150, 1e150])
    x = np.stack([truth * s for s in scales])
    fast, _ = _fit(x, method, True, monkeypatch)
    slow, _ = _fit(x, method, False, monkeypatch)
    np.testing.assert_array_equal(fast.status, slow.status)
    assert same_up_to_sign(fast.u[0], u_true) < 1e-10
    ok = fast.status == 0
    assert np.all(same_up_to_sign(fast.u[ok], slow.u[ok]) < 1e-8)


@pytest.mark.parametrize("method", ["hyper_ls", "fns"])
def test_fast_chunking(method, monkeypatch):
    x = _mixed_batch(9, npts=30)
    one, _ = _fit(x, method, True, monkeypatch)
    monkeypatch.setattr(cf, "PTS_CHUNK", 16 * 30)
    many, _ = _fit(x, method, True, monkeypatch)
    _compare(one, many, method)


def test_fns_options_on_fast_path(monkeypatch):
    x = _mixed_batch(4)
    for opts in ({"init": "hyper_ls"}, {"stabilized": True}, {"safeguard": False}):
        fast, used = _fit(x, "fns", True, monkeypatch, **opts)
        assert used
        slow, _ = _fit(x, "fns", False, monkeypatch, **opts)
        _compare(fast, slow, "fns")


def test_not_used_where_it_does_not_apply(monkeypatch):
    x = _mixed_batch(2)
    for kw in ({"cov": np.eye(2)}, {"u0": np.ones(6)}, {"normalize_data": False}):
        _, used = _fit(x, "fns", True, monkeypatch, **kw)
        assert not used
    _, used = _fit(x, "ml", True, monkeypatch)
    assert not used


def test_moments_both_layouts_agree():
    rng = np.random.default_rng(0)
    x, y = rng.standard_normal((2, 40, 17))
    w = rng.uniform(0, 2, (40, 17))
    for ww in (None, w):
        small = cf.conic_moments(x[:10], y[:10], None if ww is None else ww[:10])
        full = cf.conic_moments(x, y, ww)
        big = full[..., :10]
        np.testing.assert_allclose(small, big, rtol=1e-13, atol=1e-13)
        wt = np.ones_like(x) if ww is None else ww
        for p in range(7):
            for q in range(7 - p):
                ref = np.sum(wt * x**p * y**q, axis=-1)
                np.testing.assert_allclose(full[p, q], ref, rtol=1e-12, atol=1e-12)


def test_hyper_ls_matrix_matches_generic():
    """N_H from the power sums equals the generic per-point sums (seed 003 eq. 51)."""
    from geomfit.fit import build_problem
    from geomfit.methods.algebraic import hyper_ls_matrix

    rng = np.random.default_rng(1)
    truth = ellipse_points((0.0, 0.0), (1.2, 0.6), 0.3, 30, (0.0, 4.0))
    x = truth + 0.01 * rng.standard_normal((5,) + truth.shape)
    model = geomfit.ConicModel(f0=1.0)
    prob = build_problem(model, x, np.ones(x.shape[:-1]), None)
    ref, _ = hyper_ls_matrix(prob)
    mu = cf.conic_moments(x[..., 0], x[..., 1], None)
    mom = cf._gather(mu.reshape(49, -1), cf._M_IDX, cf._M_CF)
    np.testing.assert_allclose(np.moveaxis(mom, -1, 0), prob.moment(), rtol=1e-12, atol=1e-12)
    mpinv = np.stack([np.linalg.pinv(m, rcond=1e-12, hermitian=True) for m in prob.moment()])
    # rank-5 inverse from the exact eigen-decomposition
    for i, m in enumerate(prob.moment()):
        wv, vv = np.linalg.eigh(m)
        mpinv[i] = (vv[:, 1:] / wv[1:]) @ vv[:, 1:].T
    got = cf._hyper_ls_matrix(mu, np.moveaxis(mpinv, 0, -1))
    np.testing.assert_allclose(np.moveaxis(got, -1, 0), ref, rtol=1e-8, atol=1e-8 * np.abs(ref).max())


def test_ldl_solve_matches_numpy():
    rng = np.random.default_rng(2)
    a = rng.standard_normal((50, 6, 6))
    a = a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(6)
    a[::7] -= 0.05 * np.eye(6)  # some indefinite-ish ones
    b = rng.standard_normal((50, 6))
    x, ok = cf._ldl_solve(np.moveaxis(a, 0, -1), np.ascontiguousarray(b.T))
    ref = np.linalg.solve(a, b[..., None])[..., 0]
    np.testing.assert_allclose(x.T[ok], ref[ok], rtol=1e-8, atol=1e-10)
    assert ok.mean() > 0.9


# --- property test: random garbage through the kernels, as in test_bad_input -------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from test_bad_input import _problems  # noqa: E402


# (derandomized, for a deterministic CI.  With random seeds this test used to fail now
# and then: weights like 1e300 overflowed the generic path's moment sums (NUMERICAL) but
# not the kernel's; weights are now rescaled by a power of two (rescale_weights), and
# 3000 random examples and 12 other seeds pass)
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(_problems(), st.sampled_from(FAST))
def test_property_fast_path_matches_generic(problem, method):
    import warnings

    x, w, _ = problem
    old = FIT.FAST_MIN_PROBLEMS
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            FIT.FAST_MIN_PROBLEMS = 1
            fast = geomfit.fit_conic(x, method, weights=w, errors="nan")
            FIT.FAST_MIN_PROBLEMS = 10**9
            slow = geomfit.fit_conic(x, method, weights=w, errors="nan")
    finally:
        FIT.FAST_MIN_PROBLEMS = old
    np.testing.assert_array_equal(fast.status, slow.status)
    ok = np.asarray(fast.status) == 0
    assert np.isfinite(fast.u[ok]).all()
    # random data: some problems are nearly degenerate, where both paths return a valid but
    # poorly determined u; compare where the fit is well conditioned (J relative to the
    # data's spread is not at rounding level and u is stable)
    if ok.any():
        d = same_up_to_sign(np.atleast_2d(fast.u)[np.atleast_1d(ok)],
                            np.atleast_2d(slow.u)[np.atleast_1d(ok)])
        cf_ = np.atleast_1d(fast.cost)[np.atleast_1d(ok)]
        cs_ = np.atleast_1d(slow.cost)[np.atleast_1d(ok)]
        # either the same u or (ill-posed random data) the same cost
        assert np.all((d < 1e-6) | np.isclose(cf_, cs_, rtol=1e-6, atol=1e-9)), (d, cf_, cs_)


def test_fast_blocks(monkeypatch):
    """Large batches run in blocks of FAST_BLOCK problems: the same results."""
    x = _mixed_batch(12, npts=20)
    one, _ = _fit(x, "hyper_ls", True, monkeypatch)
    monkeypatch.setattr(FIT, "FAST_BLOCK", 5)
    many, _ = _fit(x, "hyper_ls", True, monkeypatch)
    _compare(one, many, "hyper_ls")
    x[7, 0] = np.nan  # a failed problem inside a block
    many, _ = _fit(x, "fns", True, monkeypatch)
    monkeypatch.setattr(FIT, "FAST_BLOCK", 10**6)
    one, _ = _fit(x, "fns", True, monkeypatch)
    _compare(one, many, "fns")


# --- ragged batches -----------------------------------------------------------------------
@pytest.mark.parametrize("method", ["hyper_ls", "fns", "ml"])
def test_ragged_list_equals_separate_fits(method):
    rng = np.random.default_rng(21)
    sets = []
    for k in range(12):
        n = int(rng.integers(6, 60))
        p = ellipse_points((200.0 + k, 100.0), (80.0, 40.0 + k), 0.1 * k, n, (0.0, 4.0))
        sets.append(p + 0.5 * rng.standard_normal(p.shape))
    res = geomfit.fit_conic(sets, method=method)
    assert res.u.shape == (12, 6) and res.residuals.shape == (12, max(len(p) for p in sets))
    for k, p in enumerate(sets):
        one = geomfit.fit_conic(p, method=method)
        assert same_up_to_sign(res.u[k], one.u) < 1e-8
        np.testing.assert_allclose(res.cost[k], one.cost, rtol=1e-7)
        np.testing.assert_allclose(res.residuals[k, : len(p)], one.residuals, rtol=1e-6, atol=1e-9)
        assert np.isnan(res.residuals[k, len(p):]).all()
    # ellipse=True pads too; weights as a list
    w = [np.ones(len(p)) for p in sets]
    ell = geomfit.fit_conic(sets, method=method, weights=w, ellipse=True)
    assert np.all(same_up_to_sign(ell.u, res.u) < 1e-8)


def test_pad_ragged_errors():
    with pytest.raises(geomfit.ShapeError):
        geomfit.pad_ragged([])
    with pytest.raises(geomfit.ShapeError):
        geomfit.pad_ragged([np.zeros((3, 2)), np.zeros((4, 3))])
    with pytest.raises(geomfit.ShapeError):
        geomfit.fit_conic([np.zeros((6, 2)), np.ones((7, 2))], weights=np.ones(7))
    pts, w = geomfit.pad_ragged([np.zeros((3, 2)), np.ones((5, 2))], [np.full(3, 2.0), np.ones(5)])
    assert pts.shape == (2, 5, 2) and np.isnan(pts[0, 3:]).all()
    np.testing.assert_array_equal(w[0], [2, 2, 2, 0, 0])


@pytest.mark.parametrize("method", ["taubin", "hyper_ls", "fns"])
def test_ragged_groups_by_length(method, monkeypatch):
    """A ragged batch is fitted in groups of similar length, each on its own points
    (FAST_GROUP problems a group): the same results as one padded batch."""
    rng = np.random.default_rng(8)
    sets = []
    for k in range(30):
        n = int(rng.integers(6, 50))
        p = ellipse_points((150.0, 90.0 + k), (70.0, 30.0), 0.2, n, (0.0, 4.5))
        sets.append(p + 0.4 * rng.standard_normal(p.shape))
    sets[4] = np.full((9, 2), 3.0)  # a degenerate one inside a group
    pts, w = geomfit.pad_ragged(sets)
    one, _ = _fit(pts, method, True, monkeypatch, weights=w)
    monkeypatch.setattr(FIT, "FAST_GROUP", 4)
    grouped, used = _fit(pts, method, True, monkeypatch, weights=w)
    assert used
    _compare(one, grouped, method)
    assert grouped.status[4] == Status.DEGENERATE


@pytest.mark.parametrize("eig_path", [True, False])
@pytest.mark.parametrize("method", ["ls", "taubin", "hyper_ls"])
def test_ill_conditioned_arcs_stay_on_the_kernels(method, eig_path, monkeypatch):
    """Short noisy arcs (30 and 85 degrees, image-like pixel coordinates) make M so ill
    conditioned that the kernel's Cholesky / power iteration gives up on most of them;
    the algebraic methods then solve the same 6 x 6 matrices by eigen-decomposition
    (no per-point pass on the generic path) and agree with the generic methods.  Both
    the eigen-decomposition path of small batches (``EIG_BATCH``) and the kernel with its
    fallback of large ones."""
    if not eig_path:
        monkeypatch.setattr(cf, "EIG_BATCH", {})
    rng = np.random.default_rng(5)
    t = rng.uniform(0, 1, (60, 80)) * np.where(np.arange(60) % 2, 0.5, 1.5)[:, None]
    t = t + rng.uniform(0, 2 * np.pi, (60, 1))
    x = np.stack([300 + 60 * np.cos(t), 200 + 40 * np.sin(t)], -1)
    x = x + 0.1 * rng.standard_normal(x.shape)
    rest = []
    orig = FIT._run_fast

    def run_fast(*a, **k):
        r = orig(*a, **k)
        rest.append(len(r))
        return r

    monkeypatch.setattr(FIT, "FAST_MIN_PROBLEMS", 1)
    monkeypatch.setattr(FIT, "_run_fast", run_fast)
    fast = geomfit.fit_conic(x, method=method, errors="nan", f0=600.0)
    assert rest == [0]
    monkeypatch.setattr(FIT, "FAST_MIN_PROBLEMS", 10**9)
    slow = geomfit.fit_conic(x, method=method, errors="nan", f0=600.0)
    np.testing.assert_array_equal(fast.status, slow.status)
    assert np.all(same_up_to_sign(fast.u, slow.u) < 1e-8)
    np.testing.assert_allclose(fast.residuals, slow.residuals, rtol=1e-6, atol=1e-9)
