"""Two views: no silent wrong answers (issue 21).

* every fundamental-matrix method at data scales 1e-300 .. 1e300 and offsets, in both
  ``errors`` modes: the returned F is self-checked in the user's coordinates (it reproduces
  the fit's residuals) or the status is NUMERICAL with a message, never OK with NaN;
* the robust fits (``ransac_fundamental``, ``ransac_conic``) at the same scales;
* bad input (too few points, 100% outliers, NaN, identical images, a pure rotation): a
  status and a message from ``ransac_fundamental``, ``fit_fundamental`` and
  ``epipolar_geometry``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import geomfit
from _helpers import rotation_matches
from geomfit import DegenerateInputError, Status
from geomfit.fit import ELLIPSE_METHODS

METHODS_F = sorted(m for m in geomfit.METHODS if m not in ELLIPSE_METHODS)
INVARIANT = {m for m in METHODS_F if geomfit.METHODS[m].invariant}
#: extreme scales where F cannot be represented in double precision (its entries would
#: span more than 1e600), and representable ones
UNREPRESENTABLE = (1e-300, 1e300)
SCALES = (1e-300, 1e-90, 1.0, 1e50, 1e300)
USABLE = (Status.OK, Status.MAX_ITER)


def _sampson_cv(F, x1, x2):
    """Sampson distances (pixels) of ``x1 <-> x2`` to the OpenCV-convention ``F``,
    evaluated in the given coordinates (what a user of ``fit.F`` computes)."""
    with np.errstate(all="ignore"):
        h1 = np.c_[x1, np.ones(len(x1))]
        h2 = np.c_[x2, np.ones(len(x2))]
        fx1 = h1 @ F.T
        ftx2 = h2 @ F
        num = np.sum(h2 * fx1, axis=1)
        den = fx1[:, 0] ** 2 + fx1[:, 1] ** 2 + ftx2[:, 0] ** 2 + ftx2[:, 1] ** 2
        return np.abs(num) / np.sqrt(den)


@pytest.fixture(scope="module")
def pair():
    from geomfit.synth.scenes import two_planes_scene

    sc = two_planes_scene()
    rng = np.random.default_rng(0)
    x1 = sc.x1 + 0.5 * rng.standard_normal(sc.x1.shape)
    x2 = sc.x2 + 0.5 * rng.standard_normal(sc.x2.shape)
    return x1, x2


@pytest.fixture(scope="module")
def reference(pair):
    x1, x2 = pair
    return {m: geomfit.fit_fundamental(x1, x2, m, errors="nan") for m in METHODS_F}


def _check_one(f, x1, x2, scale):
    """The invariants of any result: usable -> finite outputs that reproduce the residuals
    in the user's coordinates; failed -> NaN outputs and a message."""
    st = Status(int(f.status))
    if st in USABLE:
        assert np.isfinite(f.u).all() and np.isfinite(f.F).all() and np.isfinite(f.sigma)
        r = _sampson_cv(f.F, x1, x2)
        spread = np.sqrt(np.mean(np.sum((np.c_[x1, x2] - np.mean(np.c_[x1, x2], 0)) ** 2, 1)) / 2)
        assert np.median(np.abs(r - np.abs(f.residuals))) <= 1e-5 * spread, "F does not reproduce its residuals"
    else:
        assert np.isnan(f.u).all() and np.isnan(f.F).all() and np.isnan(f.sigma)
        assert f.message and st.name != "OK"
    return st


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("method", METHODS_F)
def test_every_method_at_every_scale(pair, reference, method, scale):
    """Data scaled by 1e-300 .. 1e300: never OK with NaN, never a warning.  Where F is
    representable, the similarity-invariant methods give the unscaled fit (sigma scaled,
    F mapped); at 1e+-300 the status is NUMERICAL and the message says F cannot be
    represented in the data's coordinates; errors="raise" raises exactly then."""
    x1, x2 = pair[0] * scale, pair[1] * scale
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = geomfit.fit_fundamental(x1, x2, method, errors="nan")
    st = _check_one(f, x1, x2, scale)
    ref = reference[method]
    if scale in UNREPRESENTABLE:
        assert st == Status.NUMERICAL
        spec = geomfit.METHODS[method]
        if spec.invariant or spec.metric_aware:  # (fitted in normalized coordinates)
            assert "cannot be represented in the data's coordinates" in f.message
    elif method in INVARIANT:
        assert st == Status(int(ref.status))
        if st in USABLE:
            assert float(f.sigma) / scale == pytest.approx(float(ref.sigma), rel=1e-6)
            # F maps: x_s = s x  ->  F_s ∝ D^-1 F D^-1, D = diag(s, s, 1)
            d = np.array([scale, scale, 1.0])
            back = d[:, None] * f.F * d[None, :]
            back /= np.abs(back).max()  # (entries of order s^2: rescale before squaring)
            back /= np.linalg.norm(back)
            dist = min(np.linalg.norm(back - ref.F), np.linalg.norm(back + ref.F))
            assert dist < 1e-6
    # errors="raise": raises exactly for the failures, with the same message
    if st in USABLE:
        geomfit.fit_fundamental(x1, x2, method, errors="raise")
    else:
        with pytest.raises(DegenerateInputError) as exc:
            geomfit.fit_fundamental(x1, x2, method, errors="raise")
        assert str(exc.value) == f.message


@pytest.mark.parametrize("scale", (1e-90, 8e-82, 1e50))
def test_issue_examples_scaled_data(pair, reference, scale):
    """The issue's cases: efns and the seven unconstrained methods gave OK with F all NaN
    (and a RuntimeWarning) at 1e-90 and a wrong sigma at 1e50."""
    x1, x2 = pair[0] * scale, pair[1] * scale
    for method in ("efns", "fns", "taubin", "hyper_ls", "heiv", "pgn", "renormalization",
                   "hyper_renormalization"):
        f = geomfit.fit_fundamental(x1, x2, method)
        assert Status(int(f.status)) in USABLE and np.isfinite(f.F).all()
        assert float(f.sigma) / scale == pytest.approx(float(reference[method].sigma), rel=1e-6)


@pytest.mark.parametrize("method", METHODS_F)
@pytest.mark.parametrize("offset, ok", [(1e8, True), (1e10, False)])
def test_offsets(pair, reference, method, offset, ok):
    """Both images shifted by 1e8 px: the invariant methods give the unshifted fit (the
    user-coordinate residuals agree to about 3e-4 px); at 1e10 px F written in those
    coordinates no longer reproduces its residuals (the issue: sigma 0.52 px while the
    true points lay up to 6.2 px from their epipolar lines): NUMERICAL with the message."""
    x1, x2 = pair[0] + offset, pair[1] + offset
    for errors in ("nan", "raise"):
        try:
            f = geomfit.fit_fundamental(x1, x2, method, errors=errors)
        except DegenerateInputError as exc:
            assert errors == "raise" and not (ok and method in INVARIANT)
            assert str(exc)
            continue
        st = _check_one(f, x1, x2, 1.0)
        if method in INVARIANT:
            if ok:
                assert st == Status(int(reference[method].status))
                assert float(f.sigma) == pytest.approx(float(reference[method].sigma), rel=1e-3)
            else:
                assert st == Status.NUMERICAL and "cannot be represented" in f.message


def test_rank_correction_uses_the_normalized_fit(pair):
    """The rank-2 step of unconstrained methods starts from the fit's normalized estimate
    (``u_norm``), not from the user's ``u`` mapped back (which lost every digit at 1e50)."""
    x1, x2 = pair
    a = geomfit.fit_fundamental(x1, x2, "fns")
    b = geomfit.fit_fundamental(x1 * 1e50, x2 * 1e50, "fns")
    assert np.allclose(np.abs(b.residuals) / 1e50, np.abs(a.residuals), rtol=1e-6, atol=1e-9)
    assert abs(float(geomfit.FundamentalModel().constraints(b._extra["u_norm"])[0])) < 1e-12


# --- robust fits -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cluttered():
    from geomfit.synth.scenes import two_planes_scene

    sc = two_planes_scene((10, 15))
    rng = np.random.default_rng(3)
    d = sc.data + rng.standard_normal(sc.data.shape)
    out = rng.choice(d.shape[0], 90, replace=False)
    d[out] = rng.uniform(0, 600, (90, 4))
    r = geomfit.ransac_fundamental(d[:, :2], d[:, 2:], threshold=3.0, rng=0)
    return d, r


@pytest.mark.parametrize("scale, offset", [(1e-90, 0.0), (1e50, 0.0), (1.0, 1e8), (1e-300, 0.0), (1e300, 0.0)])
def test_ransac_fundamental_at_any_scale(cluttered, scale, offset):
    """The consensus runs on normalized data: the same inliers at any scale; the final fit
    is self-checked in the user's coordinates (NUMERICAL with the message where F cannot
    be represented, never OK with NaN)."""
    d, ref = cluttered
    x = d * scale + offset
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = geomfit.ransac_fundamental(x[:, :2], x[:, 2:], threshold=3.0 * scale, rng=0)
    assert np.mean(r.inliers == ref.inliers) > 0.99
    st = Status(int(r.status))
    if scale in UNREPRESENTABLE:
        assert st == Status.NUMERICAL and r.stop_reason == "refit_failed"
        assert np.isnan(r.u).all() and "cannot be represented" in r.message
    else:
        assert st in USABLE and r.stop_reason == "converged"
        assert float(r.sigma) / scale == pytest.approx(float(ref.sigma), rel=1e-3)
        res = _sampson_cv(r.F, x[:, :2], x[:, 2:])
        assert np.median(np.abs(res - np.abs(r.fit.residuals))[r.inliers]) <= 1e-5 * 200 * scale


def test_ransac_conic_far_from_the_origin():
    """``ransac_conic(points + 1e8)`` gave status OK with a NaN centre: the consensus now
    runs on normalized points (it finds the arc), the conic cannot be written at that
    offset: NUMERICAL with the message; at 1e5 the fit is fine."""
    rng = np.random.default_rng(1)
    t = np.linspace(0, 2 * np.pi, 80)
    arc = np.stack([300 + 100 * np.cos(t), 200 + 50 * np.sin(t)], -1)
    pts = np.concatenate([arc + 0.3 * rng.standard_normal(arc.shape), rng.uniform(0, 600, (120, 2))])
    ref = geomfit.ransac_conic(pts, rng=1)
    near = geomfit.ransac_conic(pts + 1e5, rng=1)
    assert near.ok and np.array_equal(near.inliers, ref.inliers)
    np.testing.assert_allclose(near.ellipse.center - 1e5, ref.ellipse.center, atol=1e-4)
    far = geomfit.ransac_conic(pts + 1e8, rng=1)
    assert not far.ok and Status(int(far.status)) == Status.NUMERICAL
    assert far.stop_reason == "refit_failed" and np.array_equal(far.inliers, ref.inliers)
    assert "cannot be represented" in far.message
    assert np.isnan(far.ellipse.center).all()


# --- bad input: a status and a message -------------------------------------------------------


def _matches(x1, x2):
    from geomfit.image.features import Matches

    n = len(x1)
    return Matches(np.asarray(x1, float), np.asarray(x2, float), np.zeros(n), np.zeros(n), (n, n))


def _epipolar(x1, x2):
    pytest.importorskip("skimage")
    from geomfit.image import epipolar_geometry

    return epipolar_geometry(None, None, matches=_matches(x1, x2), threshold=1.5, rng=0)


@pytest.fixture(scope="module")
def rotation():
    """A camera that only rotated (10 degrees about y): x' ~ K R K^-1 x, noise 0.5 px."""
    return rotation_matches(7)


def test_identical_images():
    """Every match with zero disparity: F is undetermined; said at once (no sampling),
    not '0 inliers of 300 matches'."""
    x = np.random.default_rng(2).uniform(0, 600, (300, 2))
    r = geomfit.ransac_fundamental(x, x.copy(), rng=0)
    assert r.stop_reason == "degenerate_data" and Status(int(r.status)) == Status.DEGENERATE
    assert r.n_trials == 0 and np.isnan(r.u).all()
    assert "zero disparity" in r.message and "undetermined" in r.message
    f = geomfit.fit_fundamental(x, x, errors="nan")
    assert Status(int(f.status)) == Status.DEGENERATE and "zero disparity" in f.message
    with pytest.raises(DegenerateInputError, match="zero disparity"):
        geomfit.fit_fundamental(x, x)
    e = _epipolar(x, x)
    assert e.status == Status.DEGENERATE and "zero disparity" in e.message


def test_pure_rotation(rotation):
    """All matches obey one homography: F is undetermined; ransac_fundamental said
    'converged, OK' with 298 inliers before."""
    x1, x2 = rotation
    r = geomfit.ransac_fundamental(x1, x2, threshold=1.5, rng=0)
    assert not r.ok and r.stop_reason == "degenerate_data"
    assert Status(int(r.status)) == Status.DEGENERATE and np.isnan(r.u).all()
    assert "homography" in r.message and "undetermined" in r.message
    f = geomfit.fit_fundamental(x1, x2, errors="nan")
    assert Status(int(f.status)) == Status.DEGENERATE and "homography" in f.message
    e = _epipolar(x1, x2)
    assert e.status == Status.DEGENERATE and "homography" in e.message


def test_all_outliers():
    rng = np.random.default_rng(10)
    x = rng.uniform(0, 600, (300, 4))
    r = geomfit.ransac_fundamental(x[:, :2], x[:, 2:], threshold=1.5, rng=0)
    assert r.stop_reason == "no_consensus" and Status(int(r.status)) == Status.DEGENERATE
    assert "by chance" in r.message and "final fit" not in r.message
    e = _epipolar(x[:, :2], x[:, 2:])
    assert e.status == Status.DEGENERATE and "by chance" in e.message


def test_too_few_and_nan(rotation):
    x1, x2 = rotation
    r = geomfit.ransac_fundamental(x1[:6], x2[:6], rng=0)
    assert r.stop_reason == "too_few_points" and Status(int(r.status)) == Status.TOO_FEW_POINTS
    assert "6 point(s) with finite coordinates; a minimal sample needs 7" in r.message
    f = geomfit.fit_fundamental(x1[:7], x2[:7], errors="nan")
    assert Status(int(f.status)) == Status.TOO_FEW_POINTS and "too few points" in f.message
    e = _epipolar(x1[:7], x2[:7])
    assert e.status == Status.TOO_FEW_POINTS and "8 needed" in e.message
    # NaN: never sampled; all NaN -> too few finite points, said so
    bad = x1.copy()
    bad[:] = np.nan
    r = geomfit.ransac_fundamental(bad, x2, rng=0)
    assert r.stop_reason == "too_few_points" and "300 of the 300 are NaN or infinite" in r.message
    f = geomfit.fit_fundamental(bad, x2, errors="nan")
    assert Status(int(f.status)) == Status.NON_FINITE and "non-finite" in f.message
    e = _epipolar(bad, x2)
    assert not e.ok and "NaN" in e.message
