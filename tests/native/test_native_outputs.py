"""What a native conic batch keeps: a big batch's residuals are computed on first access
(bitwise the numbers the fit computed), so that its outputs stay smaller than its input;
the records of the uncorrected estimate exist only with the hyperaccurate correction."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from test_native import arcs

import geomfit
from geomfit import _native


def _fits(monkeypatch, eager: bool, *args, **kw):
    monkeypatch.setattr(_native, "EAGER_RESIDUAL_POINTS", 1 << 40 if eager else 0)
    return geomfit.fit_conic(*args, **kw)


def _batch(p=40, n=30, seed=3):
    x = arcs(p, n=n, sigma=0.6, seed=seed)
    x[5, 3] = np.nan  # (a non-finite point: NaN residual, a failed problem)
    x[7] += 1e7  # (far from the origin)
    x[9, :, 1] = x[9, :, 0]  # (degenerate: a line)
    return x


CASES = [
    ("hyper_ls", {}),
    ("fns", {}),
    ("ml", {}),
    ("fns", {"hyperaccurate": True}),
    ("ml", {"hyperaccurate": True}),
    ("iterative_reweight", {}),
]


@pytest.mark.parametrize("method,kw", CASES)
@pytest.mark.parametrize("extra", ["none", "weights", "cov"])
def test_lazy_residuals_are_the_fits_own(monkeypatch, method, kw, extra):
    x = _batch()
    if extra == "weights":
        w = np.random.default_rng(1).uniform(0.5, 2.0, x.shape[:-1])
        w[5, 3] = 0.0  # (the non-finite point unused: the problem is fitted)
        w[11] *= 1e200  # (weights rescaled by a power of two inside the kernel)
        kw = dict(kw, weights=w)
    elif extra == "cov":
        kw = dict(kw, cov=np.array([[1.0, 0.2], [0.2, 0.5]]))
    eager = _fits(monkeypatch, True, x, method, errors="nan", **kw)
    lazy = _fits(monkeypatch, False, x, method, errors="nan", **kw)
    assert lazy._raw[2] is None  # (not kept by the kernel)
    np.testing.assert_array_equal(lazy.status, eager.status)
    np.testing.assert_array_equal(lazy.u, eager.u)
    # bitwise, NaN where NaN, the sign of every residual included
    np.testing.assert_array_equal(lazy.residuals, eager.residuals)
    assert np.array_equal(np.signbit(lazy.residuals), np.signbit(eager.residuals))
    np.testing.assert_array_equal(lazy.sigma, eager.sigma)
    assert np.isnan(lazy.residuals[5]).all() or extra == "weights"


def test_lazy_residuals_single_problem_and_fast_lane(monkeypatch):
    x = arcs(1, n=50, sigma=0.4, seed=8)[0]
    for method in ("hyper_ls", "fns", "ml", "taubin"):
        eager = _fits(monkeypatch, True, x, method)
        lazy = _fits(monkeypatch, False, x, method)
        np.testing.assert_array_equal(lazy.residuals, eager.residuals)


def test_lazy_residuals_survive_pickle_and_selection(monkeypatch):
    x = _batch()
    eager = _fits(monkeypatch, True, x, "fns", errors="nan")
    lazy = _fits(monkeypatch, False, x, "fns", errors="nan")
    back = pickle.loads(pickle.dumps(lazy))
    np.testing.assert_array_equal(back.residuals, eager.residuals)
    sub = _fits(monkeypatch, False, x, "fns", errors="nan")[2:6]
    np.testing.assert_array_equal(sub.residuals, eager.residuals[2:6])


@pytest.mark.parametrize("method", ["fns", "hyper_ls", "ml"])
def test_big_batch_outputs_smaller_than_twice_the_input(method):
    """The arrays a batch result holds before any field is read: at most 2x the input for
    ml (its corrected points are the input's size), 1x for the others."""
    x = arcs(4000, n=20, sigma=0.5, seed=4)  # (80,000 points: above EAGER_RESIDUAL_POINTS)
    assert x.shape[0] * x.shape[1] > _native.EAGER_RESIDUAL_POINTS
    f = geomfit.fit_conic(x, method)
    raw = f._raw
    held = sum(a.nbytes for a in raw[:4] if a is not None)
    limit = 2.0 if method == "ml" else 1.0
    assert held <= limit * x.nbytes, (held / x.nbytes)


def test_uncorrected_records_only_with_the_correction():
    x = arcs(3, n=40, sigma=0.5, seed=2)
    plain = geomfit.fit_conic(x, "fns")
    hyper = geomfit.fit_conic(x, "fns", hyperaccurate=True)
    assert plain._raw[0].shape[1] < hyper._raw[0].shape[1]
    assert "uncorrected_u" not in plain._extra
    # the covariance is that of the estimate before the correction in both
    np.testing.assert_allclose(hyper.cov, geomfit.fit_conic(x, "fns", hyperaccurate=True,
                                                            backend="numpy").cov,
                               rtol=1e-6, atol=1e-14)
    np.testing.assert_allclose(plain.cov, geomfit.fit_conic(x, "fns", backend="numpy").cov,
                               rtol=1e-6, atol=1e-14)
