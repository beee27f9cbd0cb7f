"""The compiled ORB and Hamming matcher through geomfit.image (native/include/geomfit/
features): as good as scikit-image's ORB on the motorcycle pair, the true correspondences of
known shifts and rotations found, deterministic for any threading, bad input a clear error
or an empty result.  The kernels alone (the matcher against numpy, fuzzing): tests/native/
test_native_features.py."""

from __future__ import annotations

import numpy as np
import pytest

from geomfit.errors import InvalidParameterError
from geomfit.image import (
    ImageError,
    as_gray,
    epipolar_geometry,
    match_features,
    rectified_validation_error,
)

core = pytest.importorskip("geomfit._native").core()
ORB_ARGS = (2000, 5, 1.2, 0.08, 0.04)


# --------------------------------------------------------------------------- motorcycle pair
def _validation(F, disp):
    """RMS Sampson distance to F of the pair's true correspondences (every 4th pixel)."""
    return rectified_validation_error(F, disp)


def _disparity_error(res, disp):
    """Median |x2 - (x1 - d(x1))| of the inliers (px): how well the matches sit on the truth
    along the epipolar line."""
    r = np.rint(res.x1).astype(int)
    d = disp[r[:, 1], r[:, 0]]
    ok = np.isfinite(d)
    return float(np.median(np.abs(res.x2[ok, 0] - (res.x1[ok, 0] - d[ok]))))


def _views(left, right, disp):
    """The pair and four crops of it (the same crop of both images: still rectified)."""
    a, b = as_gray(left), as_gray(right)
    h, w = a.shape
    out = [(a, b, disp)]
    for sl in (np.s_[: 2 * h // 3], np.s_[h // 3:], np.s_[:, : 2 * w // 3], np.s_[:, w // 3:]):
        out.append((np.ascontiguousarray(a[sl]), np.ascontiguousarray(b[sl]), disp[sl]))
    return out


@pytest.fixture(scope="module")
def pair():
    data = pytest.importorskip("skimage.data")
    left, right, disp = data.stereo_motorcycle()
    return left, right, disp


def test_motorcycle_native_as_good_as_skimage(pair):
    """The issue's accuracy bar, on the pair and four crops of it: at least as many inliers
    as scikit-image's ORB on every view, and the median validation error over the views and
    the median disparity error of the inliers no worse than +10 % (measured: 536 / 461
    inliers on the full pair, medians 0.071 / 0.086 px; docs/features.md)."""
    left, right, disp = pair
    val = {"native": [], "skimage": []}
    for k, (a, b, d) in enumerate(_views(left, right, disp)):
        ref = epipolar_geometry(a, b, backend="skimage")
        nat = epipolar_geometry(a, b, backend="native")
        assert ref.ok and nat.ok
        assert nat.inliers.sum() >= ref.inliers.sum()
        val["native"].append(_validation(nat.F, d))
        val["skimage"].append(_validation(ref.F, d))
        if k == 0:
            assert _disparity_error(nat, d) <= 1.1 * _disparity_error(ref, d)
    assert np.median(val["native"]) <= 1.1 * np.median(val["skimage"])
    assert max(val["native"]) < 0.3


def test_motorcycle_default_is_native(pair):
    left, right, _ = pair
    nat = epipolar_geometry(left, right, backend="native")
    auto = epipolar_geometry(left, right)
    np.testing.assert_array_equal(auto.F, nat.F)
    np.testing.assert_array_equal(auto.matches.x1, nat.matches.x1)


def test_native_matches_have_the_same_types(pair):
    left, right, _ = pair
    m = match_features(left, right, n_keypoints=500, backend="native")
    assert m.x1.dtype == np.float64 and m.x1.shape == (len(m), 2) and m.x2.shape == (len(m), 2)
    assert m.distance.dtype == np.float64 and m.ratio.dtype == np.float64
    assert m.n_keypoints == (500, 500)
    assert (m.ratio < 0.8).all() and (m.distance >= 0).all() and (m.distance <= 256).all()
    h, w = left.shape[:2]
    for x in (m.x1, m.x2):
        assert (x >= 0).all() and (x[:, 0] <= w - 1).all() and (x[:, 1] <= h - 1).all()


def test_backend_is_checked():
    img = np.zeros((50, 50))
    with pytest.raises(InvalidParameterError, match="backend"):
        match_features(img, img, backend="opencv")
    with pytest.raises(InvalidParameterError, match="n_keypoints"):
        match_features(img, img, n_keypoints=-1)


# --------------------------------------------------------------------------- known motions
@pytest.fixture(scope="module")
def gray(pair):
    return as_gray(pair[0])


def test_integer_shift_keypoints_repeat_exactly_on_level_0(gray):
    """A crop shifts the image by whole pixels: the full-resolution level is the same
    pixels, so its FAST corners, Harris responses and descriptors are the same (away from
    the crop's border); the matches are the true correspondences, to within the pixel of
    the coarser levels (1.2**4 = 2.07 px at the fifth; their grids differ between the crop
    and the original)."""
    dx, dy = 9, 5
    a = np.ascontiguousarray(gray[dy:, dx:])
    xy1, d1, l1, _, _ = core.orb_detect(np.ascontiguousarray(gray), *ORB_ARGS)
    xy2, d2, l2, _, _ = core.orb_detect(a, *ORB_ARGS)
    k1 = {(int(x), int(y)): d for (x, y, lev), d in zip(l1, d1) if lev == 0}
    k2 = {(int(x) + dx, int(y) + dy): d for (x, y, lev), d in zip(l2, d2) if lev == 0}
    common = set(k1) & set(k2)
    assert len(common) >= 0.6 * min(len(k1), len(k2)) and len(common) >= 300
    assert all(np.array_equal(k1[c], k2[c]) for c in common)
    m = match_features(gray, a, backend="native")
    err = np.hypot(*(m.x2 + [dx, dy] - m.x1).T)
    assert len(m) >= 500 and np.mean(err < 1.0) >= 0.85 and np.mean(err < 2.5) >= 0.99


@pytest.mark.parametrize("angle", [90.0, 30.0])
def test_rotation_true_correspondences_found(gray, angle):
    """A rotation about the centre (90 degrees: exact pixels; 30: bilinear resampling):
    the intensity-centroid orientation steers the tests, so the true correspondences are
    found (unsteered BRIEF finds almost none at 30 degrees)."""
    ndi = pytest.importorskip("scipy.ndimage")
    h, w = gray.shape
    if angle == 90.0:
        rot = np.ascontiguousarray(np.rot90(gray))  # (x, y) -> (y, w - 1 - x)

        def true(x):
            return np.stack([x[:, 1], w - 1 - x[:, 0]], 1)
    else:
        t = np.deg2rad(angle)
        c = np.array([(h - 1) / 2, (w - 1) / 2])
        R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])  # (row, col) out -> in
        rot = ndi.affine_transform(gray, R, offset=c - R @ c, order=1, mode="constant", cval=0.5)
        Rinv = R.T

        def true(x):
            rc = x[:, ::-1]
            return ((rc - c) @ Rinv.T + c)[:, ::-1]
    m = match_features(gray, rot, backend="native")
    err = np.hypot(*(m.x2 - true(m.x1)).T)
    good = err < 2.0
    assert good.sum() >= 150 and good.mean() >= 0.85


def test_tiny_constant_nan_and_large_images():
    pytest.importorskip("skimage")
    const = np.full((200, 300), 0.5)
    for a, b in ((np.zeros((6, 6)), np.zeros((6, 6))), (const, const), (np.zeros((1, 5000)), const)):
        m = match_features(a, b, backend="native")
        assert len(m) == 0
        res = epipolar_geometry(a, b, backend="native")
        assert not res.ok and np.isnan(res.F).all()
        assert "too few matches: 0" in res.message and "none: constant, featureless" in res.message
    bad = const.copy()
    bad[10, 10] = np.nan
    with pytest.raises(ImageError, match="non-finite"):
        match_features(bad, const)
    with pytest.raises(ImageError, match="non-finite"):
        epipolar_geometry(const, np.where(const > 0, np.inf, 0.0))
    # a large textured image: 2000 keypoints at most, inside it
    big = np.random.default_rng(1).random((3000, 2500))
    xy, desc, _, _, _ = core.orb_detect(big, *ORB_ARGS)
    assert len(xy) == 2000 and (xy[:, 0] < 2500).all() and (xy[:, 1] < 3000).all()


# --------------------------------------------------------------------------- determinism
def test_deterministic_for_any_threading(gray):
    """No shared state in the kernel: the same keypoints and descriptors called again, and
    from four threads at once, as from one; match_features (two threads) the same twice."""
    from concurrent.futures import ThreadPoolExecutor

    img = np.ascontiguousarray(gray)
    ref = core.orb_detect(img, *ORB_ARGS)
    with ThreadPoolExecutor(max_workers=4) as pool:
        outs = list(pool.map(lambda _: core.orb_detect(img, *ORB_ARGS), range(8)))
    for out in outs + [core.orb_detect(img, *ORB_ARGS)]:
        for a, b in zip(ref, out):
            np.testing.assert_array_equal(a, b)
    rot = np.ascontiguousarray(np.rot90(gray))
    m1 = match_features(gray, rot, backend="native")
    m2 = match_features(gray, rot, backend="native")
    np.testing.assert_array_equal(m1.x1, m2.x1)
    np.testing.assert_array_equal(m1.x2, m2.x2)


def test_cross_checked_matches_are_symmetric(pair):
    """Without the (one-sided) ratio test the mutual-best matches of (a, b) are those of
    (b, a), swapped; with it, every match is still mutual."""
    left, right, _ = pair
    ab = match_features(left, right, max_ratio=1.01, backend="native")
    ba = match_features(right, left, max_ratio=1.01, backend="native")
    assert len(ab) > 500
    fwd = {(tuple(p), tuple(q)) for p, q in zip(ab.x1, ab.x2)}
    bwd = {(tuple(q), tuple(p)) for p, q in zip(ba.x1, ba.x2)}
    assert fwd == bwd
    m = match_features(left, right, backend="native")
    assert {(tuple(p), tuple(q)) for p, q in zip(m.x1, m.x2)} <= fwd


_NO_SKIMAGE = """
import sys
import numpy as np

class Block:
    def find_spec(self, name, path=None, target=None):
        if name == "skimage" or name.startswith("skimage."):
            raise ImportError("blocked " + name)
        return None

sys.meta_path.insert(0, Block())
from geomfit.image import match_features
from geomfit.image._deps import MissingExtraError

img = np.load(sys.argv[1])
m = match_features(img, np.ascontiguousarray(np.rot90(img)))
print(len(m), "skimage" in sys.modules)
try:
    match_features(img, img, backend="skimage")
except MissingExtraError:
    print("missing")
"""


def test_native_path_needs_no_scikit_image(gray, tmp_path):
    import subprocess
    import sys

    path = tmp_path / "gray.npy"
    np.save(path, np.ascontiguousarray(gray))
    out = subprocess.run([sys.executable, "-c", _NO_SKIMAGE, str(path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    n, loaded, missing = out.stdout.split()
    ref = match_features(gray, np.ascontiguousarray(np.rot90(gray)), backend="native")
    assert int(n) == len(ref) and loaded == "False" and missing == "missing"


def test_rectified_validation_error_of_the_true_geometry():
    """A rectified pair's F = [e1]_x (horizontal epipolar lines) gives zero error for any
    disparity map; a tilted F does not; NaN for a non-finite F."""
    F = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    disp = np.random.default_rng(0).uniform(0, 20, (40, 60))
    disp[:5] = np.nan
    assert rectified_validation_error(F, disp) < 1e-12
    tilted = F.copy()
    tilted[0, 2] = 0.01
    assert rectified_validation_error(tilted, disp) > 1e-3
    assert np.isnan(rectified_validation_error(np.full((3, 3), np.nan), disp))
