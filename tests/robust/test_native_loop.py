"""The native consensus loop (``backend="native"``, the default for the built-in models)
against the Python loop (``backend="numpy"``): the same answers on clean scenes, the same
accuracy on noisy ones, the same statuses and messages on bad input, results independent
of the thread count (issue 21)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import geomfit
from _helpers import rotation_matches
from geomfit import InvalidParameterError, Status
from geomfit.robust import FundamentalEstimator, ransac

BACKENDS = ("numpy", "native")


def _two_planes(n_grid=(10, 15), sigma=1.0, eps=0.3, seed=0):
    from geomfit.synth.scenes import two_planes_scene

    sc = two_planes_scene(n_grid)
    n = sc.data.shape[0]
    rng = np.random.default_rng(seed)
    out = np.sort(np.random.default_rng(12345).choice(n, int(round(eps * n)), replace=False))
    d = sc.data + sigma * rng.standard_normal(sc.data.shape)
    d[out] = rng.uniform(0, 600, (out.size, 4))
    truth = np.ones(n, bool)
    truth[out] = False
    return sc, d, truth


def _arc(seed=0, n_in=80, n_out=120, sigma=0.3):
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, n_in)
    arc = np.stack([300 + 200 * np.cos(t), 250 + 100 * np.sin(t)], -1)
    pts = np.concatenate([arc + sigma * rng.standard_normal(arc.shape),
                          rng.uniform([50, 100], [550, 400], (n_out, 2))])
    return pts, np.r_[np.ones(n_in, bool), np.zeros(n_out, bool)]


@pytest.mark.parametrize("trim", [math.inf, 3.0])
def test_clean_fundamental_same_inliers(trim):
    """Small noise, 30% clutter: both loops find the same inliers (the true ones) and
    the same F to the accuracy of the data.  At this threshold (5 sigma) the 3-sigma trim
    of step 7 acts: it may drop a true inlier of the Gaussian's tail (0.27% of them)."""
    _, d, truth = _two_planes(sigma=0.1)
    r = {b: geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=0.5, rng=1, backend=b,
                                       trim_sigmas=trim)
         for b in BACKENDS}
    assert np.array_equal(r["numpy"].inliers, r["native"].inliers)
    if trim == math.inf:
        assert np.array_equal(r["native"].inliers, truth)
    else:
        assert not (r["native"].inliers & ~truth).any() and r["native"].n_inliers >= truth.sum() - 2
    for b in BACKENDS:
        assert r[b].stop_reason == "converged" and r[b].ok
    u1, u2 = r["numpy"].u, r["native"].u
    assert min(np.linalg.norm(u1 - u2), np.linalg.norm(u1 + u2)) < 1e-6


def test_clean_conic_same_inliers():
    pts, truth = _arc(sigma=0.05)
    r = {b: geomfit.ransac_conic(pts, threshold=0.5, rng=2, backend=b) for b in BACKENDS}
    assert np.array_equal(r["numpy"].inliers, r["native"].inliers)
    assert np.array_equal(r["native"].inliers[:80], truth[:80])
    assert r["native"].inliers[80:].sum() <= 2  # (clutter that falls on the ellipse)
    np.testing.assert_allclose(r["native"].fit.ellipse.semi_axes, [200, 100], atol=0.1)
    np.testing.assert_allclose(r["native"].u, r["numpy"].u, atol=1e-9)


@pytest.mark.parametrize("eps", [0.3, 0.5])
def test_noisy_fundamental_same_accuracy(eps):
    """sigma = 1 px, threshold 3 px, 12 trials: the RMS error D of the two loops within
    15% of each other and near the KCR bound; recall and precision alike."""
    model = geomfit.FundamentalModel()
    us = {b: [] for b in BACKENDS}
    tp = {b: 0 for b in BACKENDS}
    fp = {b: 0 for b in BACKENDS}
    for k in range(12):
        sc, d, truth = _two_planes(sigma=1.0, eps=eps, seed=100 + k)
        for b in BACKENDS:
            r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=k, backend=b)
            assert r.ok
            us[b].append(r.u)
            tp[b] += int(np.sum(r.inliers & truth))
            fp[b] += int(np.sum(r.inliers & ~truth))
    kcr = float(geomfit.kcr_rms(model, sc.data[truth], sc.u, 1.0))
    dd = {b: geomfit.rms_bias(np.array(us[b]), sc.u, model)[0] for b in BACKENDS}
    assert 0.85 < dd["native"] / dd["numpy"] < 1.15, dd
    assert dd["native"] / kcr < 1.35, (dd, kcr)
    assert abs(tp["native"] - tp["numpy"]) <= 0.01 * tp["numpy"]
    assert fp["native"] <= 1.5 * fp["numpy"] + 5


@pytest.mark.parametrize("scoring", ["ransac", "lmeds"])
def test_other_scorings_agree(scoring):
    _, d, truth = _two_planes(sigma=0.5, eps=0.3, seed=7)
    r = {b: geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=3, backend=b,
                                       scoring=scoring) for b in BACKENDS}
    for b in BACKENDS:
        assert r[b].ok and r[b].scoring == scoring
        assert np.mean(r[b].inliers == truth) > 0.97
    assert np.mean(r["numpy"].inliers == r["native"].inliers) > 0.98


def test_eight_point_solver():
    _, d, truth = _two_planes(sigma=0.5, eps=0.3, seed=8)
    r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0, solver="8pt",
                                   backend="native")
    assert r.ok and np.mean(r.inliers == truth) > 0.97


def test_same_result_for_any_thread_count_and_repeat():
    """A batch of problems: each problem's samples depend only on (seed, problem, trial)."""
    ds = np.stack([_two_planes(sigma=1.0, eps=0.4, seed=s)[1] for s in range(4)])
    runs = [geomfit.ransac_fundamental(ds[..., :2], ds[..., 2:], threshold=3.0, rng=5,
                                       backend="native", n_threads=t) for t in (1, 2, 3, 1)]
    for r in runs[1:]:
        assert np.array_equal(r.inliers, runs[0].inliers)
        assert np.array_equal(r.n_trials, runs[0].n_trials)
        assert np.array_equal(r.model_u, runs[0].model_u)
        assert np.array_equal(r.u, runs[0].u)
    assert np.all(runs[0].ok)
    # generators seeded alike give the same result (the seed is drawn from them)
    g = [geomfit.ransac_fundamental(ds[..., :2], ds[..., 2:], threshold=3.0,
                                    rng=np.random.default_rng(5), backend="native") for _ in range(2)]
    assert np.array_equal(g[0].u, g[1].u) and np.array_equal(g[0].inliers, g[1].inliers)
    pts, _ = _arc()
    c = [geomfit.ransac_conic(np.stack([pts, pts[::-1]]), threshold=1.0, rng=9, backend="native",
                              n_threads=t) for t in (1, 2)]
    assert np.array_equal(c[0].u, c[1].u) and np.array_equal(c[0].inliers, c[1].inliers)


def _bad_inputs():
    rng = np.random.default_rng(10)
    x1, x2 = rotation_matches(4, 50, 550)
    same = rng.uniform(0, 600, (300, 2))
    clutter = rng.uniform(0, 600, (300, 4))
    nan = x1.copy()
    nan[:] = np.nan
    part = x1.copy()
    part[:295] = np.nan
    return {
        "too_few": (x1[:6], x2[:6], "too_few_points", Status.TOO_FEW_POINTS),
        "all_nan": (nan, x2, "too_few_points", Status.TOO_FEW_POINTS),
        "mostly_nan": (part, x2, "too_few_points", Status.TOO_FEW_POINTS),
        "identical": (same, same.copy(), "degenerate_data", Status.DEGENERATE),
        "outliers": (clutter[:, :2], clutter[:, 2:], "no_consensus", Status.DEGENERATE),
        "rotation": (x1, x2, "degenerate_data", Status.DEGENERATE),
    }


@pytest.mark.parametrize("case", list(_bad_inputs()))
def test_bad_input_same_status_and_message(case):
    x1, x2, reason, status = _bad_inputs()[case]
    r = {b: geomfit.ransac_fundamental(x1, x2, threshold=1.5, rng=0, backend=b) for b in BACKENDS}
    for b in BACKENDS:
        assert r[b].stop_reason == reason, (b, r[b].message)
        assert Status(int(r[b].status)) == status and not r[b].ok
        assert np.isnan(r[b].u).all() and not r[b].inliers.any() or reason == "degenerate_data"
    m1, m2 = r["numpy"].message, r["native"].message
    if case in ("too_few", "all_nan", "mostly_nan", "identical"):
        assert m1 == m2
    elif case == "outliers":
        assert "by chance" in m2 and "final fit" not in m2
    else:
        assert "homography" in m2 and "undetermined" in m2


def test_conic_bad_input():
    rng = np.random.default_rng(3)
    for pts, reason in ((rng.uniform(0, 600, (4, 2)), "too_few_points"),
                        (rng.uniform(0, 600, (300, 2)), "no_consensus"),
                        (np.stack([np.arange(50.0), 2 * np.arange(50.0)], -1), "no_valid_model")):
        r = {b: geomfit.ransac_conic(pts, threshold=1.0, rng=0, backend=b) for b in BACKENDS}
        for b in BACKENDS:
            assert r[b].stop_reason == reason and not r[b].ok and np.isnan(r[b].u).all()
        if reason != "no_consensus":
            assert r["numpy"].message == r["native"].message


def test_backend_choice():
    _, d, _ = _two_planes(sigma=0.5)
    x1, x2 = d[:, :2], d[:, 2:]
    with pytest.raises(InvalidParameterError, match="backend"):
        geomfit.ransac_fundamental(x1, x2, backend="gpu")
    with pytest.raises(InvalidParameterError, match="n_threads"):
        geomfit.ransac_fundamental(x1, x2, n_threads=0)
    # a method without a native kernel: "auto" takes the Python loop, "native" refuses
    with pytest.raises(InvalidParameterError, match="no native kernel"):
        geomfit.ransac_fundamental(x1, x2, threshold=1.5, lo_method="ml", backend="native")
    r = geomfit.ransac_fundamental(x1, x2, threshold=1.5, lo_method="ml", rng=0, max_trials=150)
    assert r.ok

    class MyEstimator(FundamentalEstimator):  # a model written in Python
        pass

    est = MyEstimator(geomfit.FundamentalModel())
    with pytest.raises(InvalidParameterError, match="native loop covers"):
        ransac(est, d, threshold=1.5, backend="native")
    assert ransac(est, d, threshold=1.5, rng=0).ok


def test_native_is_the_default(monkeypatch):
    """``backend="auto"`` runs the native loop for the built-in models (the Python loop's
    ``_consensus`` is never called)."""
    from geomfit.robust import _core

    def boom(*a, **k):
        raise AssertionError("the Python loop ran")

    monkeypatch.setattr(_core, "_consensus", boom)
    _, d, _ = _two_planes(sigma=0.5)
    assert geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0).ok
    pts, _ = _arc()
    assert geomfit.ransac_conic(pts, threshold=1.0, rng=0).ok


@pytest.mark.parametrize("backend", BACKENDS)
def test_influence_rounds(backend):
    """The bounded-influence step's extra round (F default 1): the weights stay positive
    exactly on the inliers, every inlier lies within the threshold of the final fit, the
    round changes the set only by points the weighted fit judges (a few), and a negative
    count is refused."""
    _, d, truth = _two_planes(n_grid=(20, 25), eps=0.5, seed=7)
    r = {k: geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=3, backend=backend,
                                       influence_rounds=k) for k in (0, 1)}
    for k in (0, 1):
        assert r[k].ok
        w = r[k].weights
        assert np.array_equal(w > 0, r[k].inliers)
        assert r[k].inliers.sum() >= 140
    assert np.sum(r[0].inliers != r[1].inliers) <= 0.05 * truth.sum()
    res = np.abs(r[1].fit.residuals)
    assert np.all(res[r[1].inliers] <= 3.0 * 1.05)
    default = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=3, backend=backend)
    np.testing.assert_array_equal(default.inliers, r[1].inliers)
    with pytest.raises(InvalidParameterError, match="influence_rounds"):
        geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, backend=backend, influence_rounds=-1)
