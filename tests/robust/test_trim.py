"""Step 7 of ``ransac`` (``trim_sigmas``, ``trim_gate``): where the threshold is loose for
the data's noise, inliers with studentized residuals beyond 3 sigma_hat are dropped and
the fit repeated; elsewhere nothing changes (docs/robust.md, "The 3-sigma trim")."""

from __future__ import annotations

import math

import numpy as np
import pytest

import geomfit
from geomfit import InvalidParameterError
from geomfit.synth.scenes import two_planes_scene


def _scene(sigma, eps=0.3, n_band=0, seed=0):
    """The two-planes scene (300 points), a fraction ``eps`` replaced by uniform clutter
    and ``n_band`` more by matches moved 8.5-11.5 sigma off their true epipolar lines in image 2
    (Sampson distances of 6-8 sigma: gross errors inside a loose threshold).  Returns data
    (N, 4), the true u, the mask of clean points."""
    sc = two_planes_scene((10, 15))
    rng = np.random.default_rng(seed)
    d = sc.data + sigma * rng.standard_normal(sc.data.shape)
    n = len(d)
    idx = rng.permutation(n)
    out, band = idx[: int(eps * n)], idx[int(eps * n): int(eps * n) + n_band]
    d[out] = rng.uniform(0, 600, (out.size, 4))
    f = sc.u.reshape(3, 3)
    f0 = 600.0
    for i in band:  # (x2 moved along the normal of its epipolar line)
        x1 = np.r_[d[i, :2] / f0, 1.0]
        line = f @ x1
        nrm = line[:2] / np.hypot(*line[:2])
        d[i, 2:] += rng.choice([-1, 1]) * rng.uniform(8.5, 11.5) * sigma * nrm
    clean = np.ones(n, bool)
    clean[out] = clean[band] = False
    return d, sc.u, clean


def _err(r, u):
    v = np.asarray(r.fit.u)
    return float(min(np.linalg.norm(v - u), np.linalg.norm(v + u)))


def test_tight_threshold_changes_nothing():
    """At 3 sigma (under trim_gate * sigma_hat) the trim does not act: bitwise the result
    without it."""
    d, _, _ = _scene(1.0)
    a = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0)
    b = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0, trim_sigmas=math.inf)
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.fit.u, b.fit.u)


@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_loose_threshold_drops_gross_errors_in_the_band(backend):
    """Threshold 10 sigma: five matches 6-8 sigma (Sampson) off their epipolar lines pass
    it and inflate sigma_hat by half; the trim drops them (all but one or two), keeps
    every clean point, and F is closer to the truth than without it (mean over seeds)."""
    errs = {True: [], False: []}
    for seed in range(8):
        d, u, clean = _scene(0.25, n_band=5, seed=seed)
        for trim in (True, False):
            r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=2.5, rng=seed, backend=backend,
                                           trim_sigmas=3.0 if trim else math.inf)
            assert r.ok
            errs[trim].append(_err(r, u))
            if trim:
                assert (r.inliers & ~clean).sum() <= 2
                assert (r.inliers & clean).sum() >= clean.sum() - 2  # (the Gaussian's tail)
                assert r.fit.sigma < 1.2 * 0.25
    assert np.mean(errs[True]) < 0.8 * np.mean(errs[False])


def test_batch_problems_are_trimmed_on_their_own():
    """In a batch, a problem where the trim acts and one where it does not (its threshold
    is under 3.2 sigma_hat): the second as without the trim, the first with fewer inliers."""
    d1, _, clean = _scene(0.25, n_band=5, seed=1)
    d2, _, _ = _scene(0.9, seed=2)
    x = np.stack([d1, d2])
    kw = dict(threshold=2.5, rng=5)
    on = geomfit.ransac_fundamental(x[..., :2], x[..., 2:], **kw)
    off = geomfit.ransac_fundamental(x[..., :2], x[..., 2:], trim_sigmas=math.inf, **kw)
    assert on.ok.all() and off.ok.all()
    # (the same inliers; refitted with the batch from its own fit, to the last digits)
    assert np.array_equal(on.inliers[1], off.inliers[1]) and np.allclose(on.fit.u[1], off.fit.u[1], atol=1e-12)
    assert on.inliers[0].sum() < off.inliers[0].sum() and not (on.inliers[0] & ~clean).sum() > 2


def test_conics_are_not_trimmed_by_default():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, 100)
    pts = np.c_[300 + 120 * np.cos(t), 200 + 60 * np.sin(t)] + 0.2 * rng.standard_normal((100, 2))
    a = geomfit.ransac_conic(pts, threshold=3.0, rng=0)
    b = geomfit.ransac_conic(pts, threshold=3.0, rng=0, trim_sigmas=math.inf)
    assert np.array_equal(a.inliers, b.inliers) and a.inliers.all()


@pytest.mark.parametrize("bad", [{"trim_sigmas": 0}, {"trim_sigmas": -3.0}, {"trim_sigmas": "x"},
                                 {"trim_gate": 0}, {"trim_gate": math.inf}, {"trim_gate": math.nan}])
def test_bad_trim_options(bad):
    d, _, _ = _scene(1.0)
    with pytest.raises(InvalidParameterError, match="trim_"):
        geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0, **bad)
