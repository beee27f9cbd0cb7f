"""``RobustOptions.min_work``: at least ``min_work / N`` trials on a problem of N points
(the fundamental matrix's default 60000: more trials than ``min_trials`` only for small
problems; docs/robust.md, "Small near-planar pairs")."""

from __future__ import annotations

import numpy as np
import pytest

import geomfit
from geomfit import InvalidParameterError
from geomfit.robust.estimators import MIN_TRIALS_F, MIN_WORK_F
from geomfit.synth.scenes import two_planes_scene


def _data(n_grid, seed=0):
    sc = two_planes_scene(n_grid)
    rng = np.random.default_rng(seed)
    return sc.data + 0.5 * rng.standard_normal(sc.data.shape)


@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_small_problems_get_more_trials(backend):
    d = _data((5, 6))  # (60 matches, no clutter: the adaptive count alone stops at once)
    r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0, backend=backend)
    assert r.ok and r.n_trials >= MIN_WORK_F // len(d) > MIN_TRIALS_F
    r0 = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0, backend=backend, min_work=0)
    assert r0.ok and r0.n_trials < r.n_trials


def test_large_problems_are_unchanged():
    d = _data((20, 25))  # (1000 matches: 60000 / 1000 is under min_trials)
    a = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0)
    b = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0, min_work=0)
    assert a.n_trials == b.n_trials and np.array_equal(a.fit.u, b.fit.u)


def test_max_trials_caps_it_and_bad_values_raise():
    d = _data((5, 6))
    r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, rng=0, max_trials=150)
    assert r.n_trials <= 150
    for bad in (-1, 1.5, "x"):
        with pytest.raises(InvalidParameterError, match="min_work"):
            geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=1.5, min_work=bad)
