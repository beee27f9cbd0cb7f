"""The memoized option resolution of :func:`geomfit.robust.ransac`
(:func:`geomfit.robust.options.resolve_cached`): the same options as the uncached path."""

import numpy as np
import pytest

import geomfit
from geomfit import ConicModel, InvalidParameterError, RobustOptions
from geomfit.robust.estimators import ConicEstimator
from geomfit.robust.options import from_keywords, resolve, resolve_cached


def _plain(est, options, kwargs):
    return resolve(est.options, from_keywords(options, kwargs), est.model)


@pytest.mark.parametrize("options", [None, RobustOptions(confidence=0.9, rng=7)])
@pytest.mark.parametrize("kwargs", [
    {"threshold": 1.5, "rng": 3},
    {"threshold": 1.5, "rng": None, "lo_method": None},
    {"threshold": 2, "influence": None, "rng": np.random.default_rng(1)},
    {"threshold": 2.0, "influence": "auto", "final_method": "fns"},
])
def test_cached_equals_uncached(options, kwargs):
    est = ConicEstimator(ConicModel())
    for _ in range(2):  # a miss, then a hit
        got = resolve_cached(est, options, dict(kwargs))
        want = _plain(est, options, dict(kwargs))
        assert got == want
        assert type(got.threshold) is type(want.threshold)


def test_rng_is_per_call():
    est = ConicEstimator(ConicModel())
    a = resolve_cached(est, None, {"threshold": 1.5, "rng": 1})
    b = resolve_cached(est, None, {"threshold": 1.5, "rng": 2})
    assert (a.rng, b.rng) == (1, 2)


def test_unhashable_and_invalid_values():
    est = ConicEstimator(ConicModel())
    o = resolve_cached(est, None, {"threshold": np.float64(1.5), "max_trials": [10][0]})
    assert o.max_trials == 10
    with pytest.raises(InvalidParameterError):
        resolve_cached(est, None, {"threshold": -1.0})
    with pytest.raises(InvalidParameterError):  # unhashable: resolved (and checked) uncached
        resolve_cached(est, None, {"threshold": 1.5, "confidence": np.array([0.99, 0.9])})
    with pytest.raises(InvalidParameterError):
        resolve_cached(est, {"threshold": 1.0}, {})


def test_results_equal_with_a_warm_cache():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, 60)
    pts = np.concatenate([np.stack([300 + 200 * np.cos(t), 250 + 100 * np.sin(t)], -1),
                          rng.uniform(100, 500, (40, 2))])
    r1 = geomfit.ransac_conic(pts, threshold=1.0, rng=4)
    r2 = geomfit.ransac_conic(pts, threshold=1.0, rng=4)
    assert np.array_equal(r1.inliers, r2.inliers)
    assert np.array_equal(np.asarray(r1.fit.u), np.asarray(r2.fit.u))
