"""The native consensus loop (``_core.robust_consensus``) under adversarial input: its own
argument checks, and hypothesis driving ``ransac_fundamental`` / ``ransac_conic`` with NaN,
inf, scales of 1e+-300 and duplicates on the native loop.  No crash, no exception, never
OK (or MAX_ITER) with a non-finite estimate.  (tools/sanitize.sh runs this file under
AddressSanitizer + UBSan.)"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import geomfit
from geomfit import _native
from geomfit.robust import _native_loop
from geomfit.robust.estimators import FundamentalEstimator
from geomfit.robust.options import RobustOptions, resolve

FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, 1.0, -1.0, 1e-300, -1e300, 1e300, 1e154, 1e-154, 5e-324]),
    st.floats(-1e3, 1e3),
)
USABLE = (int(geomfit.Status.OK), int(geomfit.Status.MAX_ITER))


def _args(threshold=1.0):
    est = FundamentalEstimator(geomfit.FundamentalModel())
    o = resolve(est.options, RobustOptions(threshold=threshold), est.model)
    return _native_loop._pack(0, o)


def test_argument_checks():
    c = _native.core()
    pf, pi = _args()
    x = np.random.default_rng(0).uniform(0, 600, (50, 4))
    off = np.array([0, 50], dtype=np.int64)
    ints, dbl, mask, w = c.robust_consensus(0, x, off, pf, pi, 1, 600.0, 7, 1)
    assert ints.shape == (1, 4) and dbl.shape == (1, 19) and mask.shape == (50,) and w.shape == (50,)
    with pytest.raises(ValueError, match="x must be"):
        c.robust_consensus(0, x[:, :2].copy(), off, pf, pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="offsets"):
        c.robust_consensus(0, x, np.array([0, 49], dtype=np.int64), pf, pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="offsets"):
        c.robust_consensus(0, x, np.array([0, 30, 20, 50], dtype=np.int64), pf, pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="finite"):
        bad = x.copy()
        bad[3, 1] = np.nan
        c.robust_consensus(0, bad, off, pf, pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="solver"):
        c.robust_consensus(0, x, off, pf, pi, 1, 600.0, 6, 1)
    with pytest.raises(ValueError, match="options"):
        c.robust_consensus(0, x, off, pf[:5].copy(), pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="invalid robust options"):
        bad_pf = pf.copy()
        bad_pf[0] = -1.0
        c.robust_consensus(0, x, off, bad_pf, pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="invalid robust options"):
        bad_pi = pi.copy()
        bad_pi[7] = 99  # no such method
        c.robust_consensus(0, x, off, pf, bad_pi, 1, 600.0, 7, 1)
    with pytest.raises(ValueError, match="model"):
        c.robust_consensus(2, x, off, pf, pi, 1, 600.0, 7, 1)
    # empty problems and an empty batch
    ints, dbl, mask, w = c.robust_consensus(0, x[:0].copy(), np.array([0, 0], dtype=np.int64), pf, pi, 1, 600.0, 7, 2)
    assert ints[0, 0] == 2  # too_few_points
    ints, dbl, mask, w = c.robust_consensus(0, x[:0].copy(), np.array([0], dtype=np.int64), pf, pi, 1, 600.0, 7, 2)
    assert ints.shape == (0, 4)


@st.composite
def correspondences(draw):
    n = draw(st.integers(0, 40))
    kind = draw(st.sampled_from(["random", "scene", "dups", "equal"]))
    if kind == "random":
        vals = draw(st.lists(FLOATS, min_size=4 * n, max_size=4 * n))
        return np.array(vals, dtype=float).reshape(n, 4)
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    scale = draw(st.sampled_from([1e-300, 1e-150, 1e-6, 1.0, 1e8, 1e150, 1e300]))
    off = draw(st.sampled_from([0.0, 1e6, 1e12, -1e300]))
    if kind == "scene":
        from geomfit.synth.scenes import two_planes_scene

        d = two_planes_scene((6, 6)).data[:max(n, 1)] + rng.standard_normal((min(max(n, 1), 72), 4))
    elif kind == "dups":
        d = np.repeat(rng.uniform(0, 600, (3, 4)), max(n // 3, 1), axis=0)
    else:
        d = np.ones((max(n, 1), 4))
    with np.errstate(all="ignore"):
        d = d * scale + off
    k = draw(st.integers(0, 3))
    if k and d.size:
        d.flat[rng.integers(0, d.size, k)] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    return d


def _no_silent_failure(r):
    st_ = np.atleast_1d(np.asarray(r.status))
    u = np.asarray(r.u).reshape(st_.size, -1)
    for i in range(st_.size):
        if int(st_[i]) in USABLE:
            assert np.isfinite(u[i]).all() and abs(np.linalg.norm(u[i]) - 1) < 1e-8
    assert np.asarray(r.inliers).dtype == bool


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(correspondences(), st.sampled_from([0.5, 3.0, 1e-300, 1e300]), st.sampled_from(["7pt", "8pt"]))
def test_fuzz_ransac_fundamental_native(d, threshold, solver):
    with np.errstate(all="ignore"):
        r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=threshold, rng=0, solver=solver,
                                       backend="native", max_trials=300)
    _no_silent_failure(r)
    assert r.stop_reason in geomfit.robust.STOP_REASONS


@st.composite
def planar_points(draw):
    n = draw(st.integers(0, 40))
    kind = draw(st.sampled_from(["random", "ellipse", "dups", "line"]))
    if kind == "random":
        vals = draw(st.lists(FLOATS, min_size=2 * n, max_size=2 * n))
        return np.array(vals, dtype=float).reshape(n, 2)
    t = np.linspace(0, 2 * np.pi, max(n, 1), endpoint=False)
    pts = {"ellipse": np.stack([np.cos(t), 0.5 * np.sin(t)], -1),
           "dups": np.repeat(np.stack([np.cos(t), np.sin(t)], -1)[:4], 6, axis=0),
           "line": np.stack([t, 2 * t], -1)}[kind]
    scale = draw(st.sampled_from([1e-300, 1e-6, 1.0, 1e8, 1e300]))
    with np.errstate(all="ignore"):
        pts = pts * scale + draw(st.sampled_from([0.0, 1e6, -1e300]))
    if draw(st.booleans()) and pts.size:
        pts[0, 0] = np.nan
    return pts


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(planar_points(), st.sampled_from([0.5, 2.0, 1e-300, 1e300]), st.sampled_from(["msac", "ransac", "lmeds"]))
def test_fuzz_ransac_conic_native(pts, threshold, scoring):
    with np.errstate(all="ignore"):
        r = geomfit.ransac_conic(pts, threshold=threshold, rng=0, backend="native", max_trials=300,
                                 scoring=scoring)
    _no_silent_failure(r)
