"""Robust estimation (issue 6): minimal solvers, the generic sample-consensus loop, the
public API, bad input, and (slow) the statistical targets."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import geomfit
from geomfit import ConicModel, FundamentalModel, Status
from geomfit.errors import InvalidParameterError
from geomfit.robust import (
    ConicEstimator,
    FundamentalEstimator,
    RobustFit,
    RobustModel,
    RobustOptions,
    estimator_for,
    ransac,
    sampson_distances,
)
from geomfit.robust.estimators import prepare_sampson

# --- the conic scene of the issue: 100 points on a 120-degree arc + 100 outliers ----------
# ellipse: centre (300, 300), semi-axes a = 200, b = 100, axis-aligned; the arc is the
# parametric range t in [0, 2 pi / 3] (x = 300 + 200 cos t, y = 300 + 100 sin t);
# outliers uniform over the arc's bounding box [200, 500] x [300, 400].
A, B, CX, CY = 200.0, 100.0, 300.0, 300.0
SIGMA_C = 0.5
#: 3 sigma: an inlier's Sampson distance is about N(0, sigma^2), P(|d| > 3 sigma) = 0.27%
T_CONIC = 3 * SIGMA_C


def arc_points(n: int = 100) -> np.ndarray:
    t = np.linspace(0.0, 2 * np.pi / 3, n)
    return np.stack([CX + A * np.cos(t), CY + B * np.sin(t)], -1)


ARC = arc_points()
BOX = (ARC.min(axis=0), ARC.max(axis=0))
U_TRUE_C = geomfit.ellipse_to_conic([CX, CY], [A, B], 0.0, 600.0)


def conic_data(rng, trials: int | None = None, n_out: int = 100) -> np.ndarray:
    shape = (100, 2) if trials is None else (trials, 100, 2)
    oshape = (n_out, 2) if trials is None else (trials, n_out, 2)
    inl = ARC + SIGMA_C * rng.standard_normal(shape)
    out = rng.uniform(BOX[0], BOX[1], oshape)
    return np.concatenate([inl, out], axis=-2)


def true_distance(p: np.ndarray) -> np.ndarray:
    """Distance of points (..., 2) to the true ellipse (dense polyline)."""
    from scipy.spatial import cKDTree

    t = np.linspace(0, 2 * np.pi, 40000)
    curve = np.stack([CX + A * np.cos(t), CY + B * np.sin(t)], -1)
    return cKDTree(curve).query(p.reshape(-1, 2))[0].reshape(p.shape[:-1])


# --- minimal solvers -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene():
    from geomfit.synth.scenes import two_planes_scene

    return two_planes_scene((10, 15))


# --- residuals ----------------------------------------------------------------------------


def test_sampson_distances_match_fit_residuals(scene):
    m = FundamentalModel()
    rng = np.random.default_rng(2)
    d = scene.data + rng.standard_normal(scene.data.shape)
    f = geomfit.fit(m, d, "efns")
    r = sampson_distances(np.stack([f.u, scene.u]), prepare_sampson(m, d))
    assert r.shape == (2, d.shape[0])
    np.testing.assert_allclose(r[0], np.abs(f.residuals), rtol=1e-9, atol=1e-9)


def test_fundamental_residuals_match_generic(scene):
    """The epipolar form of FundamentalEstimator.residuals equals the generic Sampson
    distance (non-finite points and candidates included)."""
    m = FundamentalModel()
    rng = np.random.default_rng(21)
    d = scene.data + 3 * rng.standard_normal(scene.data.shape)
    d[5] = np.nan
    u = rng.standard_normal((6, 9))
    u[0] = scene.u
    u[1] = np.nan
    est = FundamentalEstimator(m)
    a = est.residuals(u, est.prepare(d))
    b = sampson_distances(u, prepare_sampson(m, d))
    assert np.array_equal(np.isinf(a), np.isinf(b)) and np.isinf(a[:, 5]).all()
    fin = np.isfinite(b)
    np.testing.assert_allclose(a[fin], b[fin], rtol=1e-10)


@pytest.mark.parametrize("method", ["fns", "taubin", "direct"])
def test_refit_u_is_the_registered_method(scene, method):
    """The LO / influence-bound refit (``refit_u``) computes the registered method on the
    selected points with their weights, as geomfit.fit_fundamental does (unconstrained
    methods followed by the SVD rank-2 correction in the fit's normalized frame), in the
    coordinates of the prepared points; it refuses too few points and returns None."""
    m = FundamentalModel()
    rng = np.random.default_rng(22)
    d = scene.data + rng.standard_normal(scene.data.shape)
    w = rng.uniform(0.2, 1.0, d.shape[0])
    w[:30] = 0.0
    d[:30] = rng.uniform(0, 600, (30, 4))
    est = FundamentalEstimator(m)
    u0 = geomfit.fit(m, d[30:][::4], "fns").u
    u = est.refit_u(est.prepare(d), w, method, u0, tol=1e-12, max_iter=200)
    ref = geomfit.fit_fundamental(d[:, :2], d[:, 2:], method, weights=w, u0=u0, tol=1e-12,
                                  max_iter=200).u
    assert np.linalg.norm(u - ref * np.sign(u @ ref)) < 1e-8
    assert abs(float(m.constraints(u)[0])) < 1e-12
    few = np.zeros(d.shape[0])
    few[50:57] = 1.0
    assert est.refit_u(est.prepare(d), few, method, u0) is None


def test_large_problem_paths_reproducible():
    """N >= preempt_min_points: preemptive scoring, LO refits and the influence-bound
    fits; the same seed gives the same result, and the fit is good."""
    from geomfit.robust.options import GENERIC
    from geomfit.synth.scenes import two_planes_scene

    sc = two_planes_scene((20, 25))
    n = sc.data.shape[0]
    assert n >= GENERIC.preempt_min_points
    rng = np.random.default_rng(28)
    d = sc.data + rng.standard_normal(sc.data.shape)
    out = rng.choice(n, n // 3, replace=False)
    d[out] = rng.uniform(0, 600, (out.size, 4))
    r1 = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=5)
    r2 = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=5)
    assert np.array_equal(r1.u, r2.u) and np.array_equal(r1.inliers, r2.inliers)
    truth = np.ones(n, bool)
    truth[out] = False
    assert np.sum(r1.inliers & truth) / truth.sum() > 0.99
    assert np.sum(r1.inliers & ~truth) / r1.n_inliers < 0.02
    assert bool(r1.ok) and r1.stop_reason == "converged"


def test_leverages_sum_to_dof(scene):
    from geomfit.robust.estimators import leverages

    m = FundamentalModel()
    rng = np.random.default_rng(23)
    d = scene.data + rng.standard_normal(scene.data.shape)
    f = geomfit.fit(m, d, "efns")
    mask = np.ones(d.shape[0], bool)
    mask[:20] = False
    h = leverages(m, d, f.u, mask)
    assert h.shape == (d.shape[0],) and np.all(h >= -1e-12)
    np.testing.assert_allclose(h[mask].sum(), m.dof, rtol=1e-6)


def test_influence_bound_option(scene):
    rng = np.random.default_rng(24)
    d = scene.data + rng.standard_normal(scene.data.shape)
    out = rng.choice(d.shape[0], 90, replace=False)
    d[out] = rng.uniform(0, 600, (90, 4))
    r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0)
    w = r.weights
    assert w.shape == r.inliers.shape and np.all((w > 0) == r.inliers) and w.max() <= 1.0
    r0 = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0, influence=None)
    assert r0.ok and np.array_equal(r0.weights, r0.inliers.astype(float))
    c = geomfit.ransac_conic(conic_data(np.random.default_rng(3)), threshold=T_CONIC, rng=0)
    assert np.array_equal(c.weights, c.inliers.astype(float))  # off for conics
    # an infinite bound is no bound: the same as None
    rinf = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0, influence=np.inf)
    np.testing.assert_array_equal(rinf.u, r0.u)
    for bad in (0.0, -1.0, "x", np.nan):
        with pytest.raises(InvalidParameterError):
            geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0, influence=bad)


# --- the loop -----------------------------------------------------------------------------


def test_ransac_conic_recovers_arc_and_is_reproducible():
    rng = np.random.default_rng(3)
    pts = conic_data(rng)
    r1 = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=7)
    r2 = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=np.random.default_rng(7))
    assert isinstance(r1, RobustFit)
    assert r1.stop_reason == "converged" and int(r1.status) == int(Status.OK)
    assert r1.fit.method == "ml"
    np.testing.assert_array_equal(r1.u, r2.u)
    np.testing.assert_array_equal(r1.inliers, r2.inliers)
    assert r1.n_trials == r2.n_trials
    assert r1.inliers[:100].mean() >= 0.97
    assert r1.inliers[100:].sum() <= 6
    e = r1.fit.ellipse
    np.testing.assert_allclose(e.center, [CX, CY], atol=6)
    np.testing.assert_allclose(e.semi_axes, [A, B], atol=6)
    # error bars and a full-length residual vector
    assert r1.fit.residuals.shape == (200,)
    assert np.isfinite(r1.fit.std).all()
    np.testing.assert_array_equal(r1.inliers, np.abs(r1.fit.residuals) <= T_CONIC)
    # delegation to the fit
    assert r1.ellipse is r1.fit.ellipse
    assert "inliers" in r1.summary()
    assert r1.to_dict()["robust"]["n_inliers"] == int(r1.n_inliers)


@pytest.mark.parametrize("scoring", ["ransac", "lmeds"])
def test_other_scorings(scoring):
    rng = np.random.default_rng(4)
    pts = conic_data(rng, n_out=60)
    r = geomfit.ransac_conic(pts, threshold=T_CONIC, scoring=scoring, rng=0)
    assert r.stop_reason == "converged"
    assert r.inliers[:100].mean() >= 0.97
    assert r.inliers[100:].sum() <= 5
    if scoring == "ransac":
        assert r.score == r.n_inliers


def test_generic_entry_point_and_batch():
    rng = np.random.default_rng(5)
    pts = conic_data(rng, trials=3, n_out=50)
    r = ransac(ConicModel(), pts, threshold=T_CONIC, rng=1)
    assert r.u.shape == (3, 6) and r.inliers.shape == (3, 150)
    assert r.stop_reason.shape == (3,) and list(r.stop_reason) == ["converged"] * 3
    # the same problems one at a time, sharing the generator in the same order
    gen = np.random.default_rng(1)
    for i in range(3):
        ri = ransac(ConicModel(), pts[i], threshold=T_CONIC, rng=gen)
        np.testing.assert_array_equal(ri.inliers, r.inliers[i])
        np.testing.assert_allclose(ri.u, r.u[i], atol=1e-7)
    assert isinstance(estimator_for(ConicModel()), ConicEstimator)


def test_nonfinite_points_are_outliers():
    rng = np.random.default_rng(6)
    pts = conic_data(rng, n_out=40)
    pts[[5, 120], 0] = np.nan
    pts[7, 1] = np.inf
    r = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=0)
    assert r.ok
    assert not r.inliers[[5, 7, 120]].any()
    assert r.inliers[:100].sum() >= 95


def test_ransac_fundamental_small(scene):
    rng = np.random.default_rng(8)
    d = scene.data + rng.standard_normal(scene.data.shape)
    out = rng.choice(d.shape[0], 90, replace=False)
    d[out] = rng.uniform(0, 600, (90, 4))
    r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0)
    truth = np.ones(d.shape[0], bool)
    truth[out] = False
    assert r.stop_reason == "converged" and r.fit.method == "efns"
    assert isinstance(r.fit, geomfit.FundamentalFit)
    assert abs(float(FundamentalModel().constraints(r.u)[0])) < 1e-10
    assert (r.inliers & truth).sum() / truth.sum() >= 0.97
    assert (r.inliers & ~truth).sum() <= 6
    kcr = float(geomfit.kcr_rms(FundamentalModel(), scene.data[truth], scene.u, 1.0))
    err = np.linalg.norm(geomfit.tangent_error(r.u, scene.u, FundamentalModel()))
    assert err < 4 * kcr
    r8 = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, solver="8pt", rng=0, method="direct")
    assert r8.ok and (r8.inliers & truth).sum() / truth.sum() >= 0.97


# --- bad input ------------------------------------------------------------------------------


def test_too_few_points():
    r = geomfit.ransac_conic(ARC[:4], rng=0)
    assert r.stop_reason == "too_few_points"
    assert int(r.status) == int(Status.TOO_FEW_POINTS)
    assert np.isnan(r.u).all() and not r.inliers.any() and r.n_trials == 0


def test_all_outliers_is_a_documented_failure():
    rng = np.random.default_rng(9)
    pts = rng.uniform(BOX[0], BOX[1], (200, 2))
    r = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=0, max_trials=2000)
    assert r.stop_reason == "no_consensus"
    assert int(r.status) == int(Status.DEGENERATE)
    assert np.isnan(r.u).all() and not r.inliers.any()
    assert r.log10_nfa >= 0
    # random correspondences
    rng = np.random.default_rng(10)
    x = rng.uniform(0, 600, (300, 4))
    rf = geomfit.ransac_fundamental(x[:, :2], x[:, 2:], threshold=3.0, rng=0, max_trials=3000)
    assert rf.stop_reason == "no_consensus" and np.isnan(rf.u).all()


def test_all_points_identical():
    r = geomfit.ransac_conic(np.full((50, 2), 3.0), rng=0, max_trials=500)
    assert r.stop_reason == "no_valid_model"
    assert int(r.status) == int(Status.DEGENERATE)
    assert r.n_trials == 500 and np.isnan(r.u).all()


@pytest.mark.parametrize("t", [0.0, -1.0, np.nan, np.inf, "x"])
def test_bad_threshold_raises(t):
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(ARC, threshold=t)


def test_bad_parameters_raise():
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(ARC, scoring="nope")
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(ARC, confidence=1.0)
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(ARC, min_trials=20, max_trials=10)
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(ARC, method="no_such_method")
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_fundamental(ARC, ARC, solver="6pt")
    for ts in (0.0, -1.0, np.nan, "x"):
        with pytest.raises(InvalidParameterError):
            geomfit.ransac_conic(ARC, score_threshold=ts)


def test_score_threshold_default_and_override(scene):
    """F scores at 1.5 x the inlier threshold by default (``score_scale``); conics at 1 x;
    an explicit ``score_threshold`` overrides it, and the inliers stay ``d <= threshold``."""
    rng = np.random.default_rng(5)
    d = scene.data + rng.standard_normal(scene.data.shape)
    d[:60] = rng.uniform(0, 600, (60, 4))
    x1, x2 = d[:, :2], d[:, 2:]
    r = geomfit.ransac_fundamental(x1, x2, threshold=3.0, rng=2)
    r15 = geomfit.ransac_fundamental(x1, x2, threshold=3.0, rng=2, score_threshold=4.5)
    np.testing.assert_array_equal(r.inliers, r15.inliers)
    np.testing.assert_allclose(r.u, r15.u, atol=1e-12)
    assert r.score == pytest.approx(r15.score)
    # the score is MSAC at 4.5 px of the final fit
    res = np.abs(r.fit.residuals)
    assert r.score == pytest.approx(np.sum(np.minimum(np.where(np.isfinite(res), res, np.inf) ** 2, 4.5**2)))
    pts = conic_data(np.random.default_rng(3), n_out=50)
    a = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=1)
    b = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=1, score_threshold=T_CONIC)
    np.testing.assert_array_equal(a.inliers, b.inliers)


def test_max_trials_reached():
    rng = np.random.default_rng(11)
    pts = conic_data(rng, n_out=300)  # 25% inliers: thousands of trials needed
    r = geomfit.ransac_conic(pts, threshold=T_CONIC, rng=0, max_trials=40, min_trials=0)
    assert r.stop_reason == "max_trials"
    assert r.n_trials == 40


# --- CLI options ------------------------------------------------------------------------------


def test_cli_robust_opts():
    from geomfit.cli.robust_opts import (
        add_robust_args,
        robust_json,
        robust_report,
        run_robust_conic,
    )

    p = argparse.ArgumentParser()
    p.add_argument("--method", default=None)
    add_robust_args(p)
    args = p.parse_args(["--robust", "--threshold", "1.5", "--seed", "3"])
    assert args.robust and args.threshold == 1.5 and args.seed == 3
    rng = np.random.default_rng(12)
    pts = conic_data(rng, n_out=50)
    res = run_robust_conic(args, pts)
    ref = geomfit.ransac_conic(pts, threshold=1.5, rng=3)
    np.testing.assert_array_equal(res.inliers, ref.inliers)
    assert any("inliers" in line for line in robust_report(res))
    assert robust_json(res)["n_inliers"] == int(res.n_inliers)
    from geomfit.cli._io import CliError

    with pytest.raises(CliError):
        run_robust_conic(p.parse_args(["--robust", "--threshold", "-1"]), pts)


# --- slow: the statistical targets of the issue ------------------------------------------------


@pytest.mark.slow
def test_conic_recall_precision_100_seeds():
    """Recall >= 0.98 over 100 seeds; precision against the labels is bounded by the
    outliers that fall inside the noise band (indistinguishable): the oracle that
    classifies with the *true* ellipse reaches only about 0.97 here, so the test asks
    precision >= oracle - 0.01 and, counting only the outliers outside the band of the
    true curve as false positives, >= 0.98."""
    rng = np.random.default_rng(100)
    data = conic_data(rng, trials=100)
    r = geomfit.ransac_conic(data, threshold=T_CONIC, rng=0)
    truth = np.zeros((100, 200), bool)
    truth[:, :100] = True
    dist = true_distance(data)
    inband = ~truth & (dist <= T_CONIC)
    tp = np.sum(r.inliers & truth)
    fp = np.sum(r.inliers & ~truth)
    fn = np.sum(~r.inliers & truth)
    fp_out = np.sum(r.inliers & ~truth & ~inband)
    oracle = dist <= T_CONIC
    o_prec = np.sum(oracle & truth) / np.sum(oracle)
    recall, prec, prec_dist = tp / (tp + fn), tp / (tp + fp), tp / (tp + fp_out)
    print(f"recall {recall:.4f} precision {prec:.4f} (oracle {o_prec:.4f}) "
          f"precision w/o in-band outliers {prec_dist:.4f}")
    assert recall >= 0.98
    assert prec >= o_prec - 0.01
    assert prec_dist >= 0.98


@pytest.mark.slow
def test_conic_final_fit_rms_500_trials():
    """RMS error of the robust fit within 5% of the clean-data ml fit on the same
    (true) inliers, 500 trials."""
    rng = np.random.default_rng(200)
    data = conic_data(rng, trials=500)
    r = geomfit.ransac_conic(data, threshold=T_CONIC, rng=0)
    clean = geomfit.fit_conic(data[:, :100], "ml", errors="nan")
    m = ConicModel()
    d_rob, _ = geomfit.rms_bias(r.u, U_TRUE_C, m)
    d_cln, _ = geomfit.rms_bias(clean.u, U_TRUE_C, m)
    print(f"RMS robust {d_rob:.5f} clean ml {d_cln:.5f} ratio {d_rob / d_cln:.4f}")
    assert r.ok.all()
    assert d_rob <= 1.05 * d_cln


def _f_trials(scene, eps: float, trials: int, threshold: float = 3.0):
    m = FundamentalModel()
    n = scene.n_points
    n_out = int(round(eps * n))
    out = np.sort(np.random.default_rng(12345).choice(n, n_out, replace=False))
    truth = np.ones(n, bool)
    truth[out] = False
    us, uc = [], []
    tp = fp = fn = 0
    for k in range(trials):
        rng = np.random.default_rng(1000 + k)
        d = scene.data + rng.standard_normal(scene.data.shape)
        d[out] = rng.uniform(0, 600, (n_out, 4))
        r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=threshold, rng=k)
        us.append(r.u)
        uc.append(geomfit.fit(m, d[truth], "efns", errors="nan").u)
        tp += np.sum(r.inliers & truth)
        fp += np.sum(r.inliers & ~truth)
        fn += np.sum(~r.inliers & truth)
    kcr = float(geomfit.kcr_rms(m, scene.data[truth], scene.u, 1.0))
    d_rob, _ = geomfit.rms_bias(np.array(us), scene.u, m)
    d_cln, _ = geomfit.rms_bias(np.array(uc), scene.u, m)
    return tp / (tp + fn), tp / (tp + fp), d_rob / kcr, d_cln / kcr


@pytest.mark.slow
@pytest.mark.parametrize("eps, trials, rms_bound", [(0.3, 150, 1.15), (0.5, 100, 1.2)])
def test_fundamental_outliers_vs_kcr(scene, eps, trials, rms_bound):
    """Two-planes scene, N = 300, sigma = 1 px, threshold 3 px (3 sigma).

    The issue's target (RMS within 5% of KCR on the inliers) is NOT reached, and no
    classifier that thresholds residuals can reach it on this scene.  Measured over
    200 trials (``_f_trials`` seeds): EFNS on the true inliers 1.02 / 0.96 x KCR at 30 /
    50% clutter (the RMS of 40 trials has a ~10% standard error, so fewer trials cannot
    resolve 5%); EFNS on the points within 3 px of the *true* F 1.00 / 0.98; on the
    points within 3 px of the EFNS fit to the true inliers (the best model the data
    give, then reclassify and refit once) 1.10 / 1.11, and 1.18 / 1.17 when that is
    iterated to a fixed point: all inliers lie on two planes, a clutter pair that
    falls in the epipolar band away from them has leverage 0.4-0.7, pulls the fit
    and then stays in its band.  ``ransac_fundamental`` (influence bound, see
    ``geomfit.robust.ransac``): 1.07 / 1.10 (before it: 1.21 / 1.45).  The bounds
    guard that level with margin for the Monte-Carlo error of ``trials`` trials.
    """
    recall, prec, ratio, ratio_clean = _f_trials(scene, eps, trials=trials)
    print(f"eps {eps}: recall {recall:.4f} precision {prec:.4f} RMS/KCR {ratio:.3f} "
          f"(EFNS on the true inliers {ratio_clean:.3f})")
    assert recall >= 0.98 and prec >= 0.98
    assert ratio <= rms_bound


# --- slow: real data (kusvod2) -------------------------------------------------------------------

@pytest.mark.slow
def test_kusvod2_validation_points(kusvod_dir, bench_robust):
    cv2 = pytest.importorskip("cv2")
    kusvod_pair, sym_epipolar_rms = bench_robust.kusvod_pair, bench_robust.sym_epipolar_rms

    rows = []
    for name in bench_robust.KUSVOD_CONSISTENT[:6]:
        pair = kusvod_pair(kusvod_dir, name)
        if pair is None:
            continue
        x1, x2, v1, v2 = pair
        r = geomfit.ransac_fundamental(x1, x2, threshold=1.0, rng=0)
        fcv, _ = cv2.findFundamentalMat(x1, x2, cv2.USAC_MAGSAC, 1.0, 0.999, 10000)
        ours = sym_epipolar_rms(r.fit.F, v1, v2)
        magsac = sym_epipolar_rms(fcv[:3] if fcv is not None else None, v1, v2)
        rows.append((name, ours, magsac))
        assert r.ok, name
    print(rows)
    assert rows
    # geomfit is never far behind MAGSAC on the clicked points (and usually ahead)
    ours = np.array([o for _, o, _ in rows])
    mag = np.array([m for _, _, m in rows])
    assert np.median(ours) <= 1.25 * np.median(mag)


#: every member RobustModel declares (the loop may use these and nothing else)
PROTOCOL = {"model", "sample_size", "max_solutions", "options", "normalize", "check_data",
            "degenerate", "solve", "prepare", "residuals", "refit_u", "refit", "describe"}


def test_protocol_is_all_the_loop_needs():
    """A duck-typed RobustModel (no geomfit base class) drives the generic loop, and the
    loop touches no attribute that the protocol does not declare (no getattr probing)."""

    class Wrapped:
        def __init__(self):
            self._inner = ConicEstimator(ConicModel())
            self.model = self._inner.model
            self.sample_size = 5
            self.max_solutions = 1
            self.options = RobustOptions(lo_method="fns", final_method="fns")
            self.calls = 0
            self.seen = set()

        def __getattribute__(self, name):
            if not name.startswith("_") and name not in ("calls", "seen"):
                object.__getattribute__(self, "seen").add(name)
            return object.__getattribute__(self, name)

        def normalize(self, x):
            return self._inner.normalize(x)

        def check_data(self, x):
            return None

        def degenerate(self, samples):
            return self._inner.degenerate(samples)

        def solve(self, samples):
            self.calls += 1
            return self._inner.solve(samples)

        def prepare(self, x):
            return self._inner.prepare(x)

        def residuals(self, u, prepared):
            return self._inner.residuals(u, prepared)

        def refit_u(self, prepared, weights, method, u0=None, *, tol=1e-8, max_iter=50):
            return self._inner.refit_u(prepared, weights, method, u0, tol=tol, max_iter=max_iter)

        def refit(self, x, weights, method, u0=None):
            return self._inner.refit(x, weights, method, u0)

        def describe(self, x, threshold):
            return self._inner.describe(x, threshold)

    rng = np.random.default_rng(13)
    pts = conic_data(rng, n_out=50)
    w = Wrapped()
    assert isinstance(w, RobustModel)
    r = ransac(w, pts, threshold=T_CONIC, rng=0)
    assert w.calls > 0 and r.fit.method == "fns"
    assert r.inliers[:100].mean() >= 0.97
    assert w.seen <= PROTOCOL, w.seen - PROTOCOL
    # the protocol declares exactly these members
    declared = {k for k in vars(RobustModel) if not k.startswith("_")}
    declared |= set(RobustModel.__annotations__)
    assert declared == PROTOCOL


def test_robust_options_replace_the_keywords():
    """RobustOptions carries every setting; keywords override it; the model's tuned
    defaults fill what neither sets; unknown names and bad values raise."""
    pts = conic_data(np.random.default_rng(14), n_out=50)
    opts = RobustOptions(threshold=T_CONIC, scoring="ransac", rng=3)
    a = geomfit.ransac_conic(pts, options=opts)
    b = geomfit.ransac_conic(pts, threshold=T_CONIC, scoring="ransac", rng=3)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.scoring == "ransac"
    # keywords win over the options object; unset keywords leave it alone
    c = geomfit.ransac_conic(pts, options=opts, scoring="msac")
    assert c.scoring == "msac" and c.threshold == T_CONIC
    assert geomfit.ransac_conic(pts, options=opts, threshold=2.5).threshold == 2.5
    assert geomfit.ransac_conic(pts, rng=0).threshold == 2.0  # the entry point's default
    assert geomfit.ransac_fundamental(pts, pts + 1.0, rng=0).threshold == 1.0
    # the resolved settings: the conic's tuned values, the generic ones, the caller's
    used = a._extra["options"]
    assert used.lo_method == "taubin" and used.sample_efficiency == 0.3 and used.max_trials == 10000
    f = FundamentalEstimator(FundamentalModel()).options
    assert (f.score_scale, f.influence, f.min_trials, f.leverage) == (1.5, 3.0, 100, True)
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(pts, threshold=1.0, no_such_option=1)
    with pytest.raises(InvalidParameterError):
        RobustOptions().replace(nope=1)
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(pts, options=RobustOptions(threshold=1.0, lo_iterations=-1))
    with pytest.raises(InvalidParameterError):
        ransac(ConicModel(), pts)  # no threshold
    with pytest.raises(InvalidParameterError):
        geomfit.ransac_conic(pts, options={"threshold": 1.0})


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numpy", "native"])
def test_kusvod2_small_sets_use_constrained_lo(kusvod_dir, bench_robust, backend):
    """On small consensus sets the default LO is the constrained ``direct`` search: with
    FNS + SVD rank 2 the consensus search ended on a wrong set of ``leafs`` in 4 of 5 seeds
    (validation error 2.87 px against 0.99 px; threshold 2 px).  Now about 1 run in 10
    ends on a near set (200 seeds: NumPy loop 23, native loop 18 runs with 67-69 instead
    of 71 inliers), so the test counts over 20 seeds."""
    kusvod_pair, sym_epipolar_rms = bench_robust.kusvod_pair, bench_robust.sym_epipolar_rms

    pair = kusvod_pair(kusvod_dir, "leafs")
    if pair is None:
        pytest.skip("leafs pair absent")
    x1, x2, v1, v2 = pair
    errs = [sym_epipolar_rms(geomfit.ransac_fundamental(x1, x2, threshold=2.0, rng=s,
                                                        backend=backend).fit.F, v1, v2)
            for s in range(20)]
    assert sum(e < 1.5 for e in errs) >= 16 and np.median(errs) < 1.0, errs


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numpy", "native"])
def test_kusvod2_near_planar_pairs_at_a_tight_threshold(kusvod_dir, bench_robust, backend):
    """``box`` (165 of its ~200 inliers on one plane) and ``valbonne`` at 1 px: MSAC at the
    inlier threshold preferred a wrong F through the plane (95 / 29 px validation error
    in most seeds); scoring at 1.5 x the threshold (``score_scale``) finds the right one in
    most (20 seeds: 17 / 18 of 20 below 3 px with either loop), and with at least 60000
    point evaluations (``min_work``) in 19-20 of 20."""
    kusvod_pair, sym_epipolar_rms = bench_robust.kusvod_pair, bench_robust.sym_epipolar_rms

    for name, bound in (("box", 3.0), ("valbonne", 3.0)):
        pair = kusvod_pair(kusvod_dir, name)
        if pair is None:
            continue
        x1, x2, v1, v2 = pair
        errs = [sym_epipolar_rms(geomfit.ransac_fundamental(x1, x2, threshold=1.0, rng=s,
                                                            backend=backend).fit.F, v1, v2)
                for s in range(20)]
        assert sum(e < bound for e in errs) >= 18 and np.median(errs) < bound, (name, errs)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numpy", "native"])
def test_kusvod2_loose_threshold(kusvod_dir, bench_robust, backend):
    """At 2 px the median over the 16 pairs was 0.66-0.67 px (1 px: 0.55-0.57): a few
    matches 1-2 px off the true F with high leverage steered the small sets; the 3-sigma
    trim (``trim_sigmas``) takes them out: 0.54-0.58 px (seeds 0-2, either loop; USAC_MAGSAC
    0.566)."""
    pairs = [bench_robust.kusvod_pair(kusvod_dir, n) for n in bench_robust.KUSVOD_CONSISTENT]
    pairs = [p for p in pairs if p is not None]
    if len(pairs) < 16:
        pytest.skip("kusvod2 pairs absent")
    rms = bench_robust.sym_epipolar_rms
    for seed in range(3):
        med = np.median([rms(geomfit.ransac_fundamental(x1, x2, threshold=2.0, rng=seed, backend=backend).fit.F,
                             v1, v2) for x1, x2, v1, v2 in pairs])
        assert med < 0.60, (seed, med)


def test_conic_closed_form_sampson_matches_the_embedding():
    """_compact_refit's residuals of all points: the conic's closed form equals the generic
    embedding / Jacobian-row path (a subclass takes the generic one), NaN where it must."""
    from geomfit.robust._core import _signed_sampson

    class Sub(ConicModel):
        pass

    rng = np.random.default_rng(1)
    x = rng.uniform(0, 600, (3, 50, 2))
    x[1, 3] = np.nan
    u = rng.standard_normal((3, 6))
    ok = np.array([True, True, False])
    a = _signed_sampson(ConicModel(f0=600.0), x, u, ok)
    b = _signed_sampson(Sub(f0=600.0), x, u, ok)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.isnan(a[2]).all() and np.isnan(a[1, 3])
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


def _ellipse_scene(seed: int, t_hi: float, n_in: int = 80, n_out: int = 120):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, t_hi, n_in)
    arc = np.stack([300 + 200 * np.cos(t), 250 + 100 * np.sin(t)], -1)
    return np.concatenate([arc + 0.5 * rng.standard_normal(arc.shape),
                           rng.uniform([50, 100], [550, 400], (n_out, 2))])


def test_conic_closed_efficiency_rule():
    """ConicEstimator.efficiency: eta_closed for an ellipse whose inliers occupy every
    sector of its parametric angle (whatever its pose), eta for an arc, a hyperbola or too
    few points; eta itself where eta_closed is not larger."""
    est = ConicEstimator(ConicModel())
    for ang, cx, cy in ((0.0, 0.0, 0.0), (0.7, 120.0, -40.0), (2.0, -300.0, 500.0)):
        t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
        ca, sa = np.cos(ang), np.sin(ang)
        ex, ey = 500 * np.cos(t), 200 * np.sin(t)
        full = np.stack([cx + ca * ex - sa * ey, cy + sa * ex + ca * ey], -1)
        u = np.asarray(geomfit.fit_conic(full, "ls").u)
        assert est.efficiency(u, full, 0.3, 1.0) == 1.0
        arc = full[t < 4 * np.pi / 3]
        assert est.efficiency(u, arc, 0.3, 1.0) == 0.3
        assert est.efficiency(u, full[:11], 0.3, 1.0) == 0.3
    hyp = np.array([1.0, 0.0, -1.0, 0.0, 0.0, -0.1])
    assert est.efficiency(hyp, full, 0.3, 1.0) == 0.3


@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_conic_closed_consensus_needs_fewer_trials(backend):
    """A full ellipse (80 points, 120 clutter) is found with about the textbook number of
    trials (closed_efficiency 1.0), an arc with 1 / 0.3 of it; closed_efficiency = 0.3
    restores the old count on the ellipse."""
    pts = _ellipse_scene(7, 2 * np.pi)
    r = geomfit.ransac_conic(pts, threshold=1.5, rng=3, backend=backend)
    r03 = geomfit.ransac_conic(pts, threshold=1.5, rng=3, backend=backend, closed_efficiency=0.3)
    assert r.ok and r03.ok
    assert r.inliers[:80].mean() > 0.95 and r03.inliers[:80].mean() > 0.95
    assert 2.5 * r.n_trials <= r03.n_trials
    arc = _ellipse_scene(7, 2 * np.pi / 3)
    ra = geomfit.ransac_conic(arc, threshold=1.5, rng=3, backend=backend)
    ra03 = geomfit.ransac_conic(arc, threshold=1.5, rng=3, backend=backend, closed_efficiency=0.3)
    assert ra.n_trials == ra03.n_trials


def test_closed_efficiency_validated():
    with pytest.raises(InvalidParameterError, match="closed_efficiency"):
        geomfit.ransac_conic(_ellipse_scene(1, 6.0), threshold=1.5, closed_efficiency=1.5)
