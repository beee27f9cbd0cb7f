"""The feature kernels of geomfit._core (native/include/geomfit/features) alone: the
Hamming matcher equals numpy's distances, the ORB kernel never crashes nor returns NaN on
any size, NaN / inf / huge pixels or valid settings, and refuses invalid settings.  Run by
tools/sanitize.sh under ASan + UBSan."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from geomfit import _native

core = _native.core()


def _nearest_float(d1, d2):
    from geomfit.image.features import _nearest_float as f

    return f(d1, d2)


# --------------------------------------------------------------------------- Hamming matcher
@settings(max_examples=40, deadline=None)
@given(n=st.integers(0, 40), m=st.integers(0, 40), seed=st.integers(0, 2**32 - 1),
       bits=st.sampled_from([0.02, 0.5]))
def test_hamming_matches_the_float_product(n, m, seed, bits):
    rng = np.random.default_rng(seed)
    a = rng.random((n, 256)) < bits
    b = rng.random((m, 256)) < bits
    if m >= 1 and n >= 1:
        b[0] = a[0]  # an exact match (distance 0)
    pa = np.packbits(a, axis=1, bitorder="little")
    pb = np.packbits(b, axis=1, bitorder="little")
    best, d1, d2, back = core.hamming_match(pa, pb)
    assert best.shape == d1.shape == d2.shape == (n,) and back.shape == (m,)
    if n == 0 or m == 0:
        assert (best == -1).all() and (back == -1).all()
        return
    full = (a[:, None, :] != b[None, :, :]).sum(-1)
    np.testing.assert_array_equal(d1, full.min(1))
    np.testing.assert_array_equal(full[np.arange(n), best], d1)
    np.testing.assert_array_equal(back, full.argmin(0))  # ties: the first, as argmin
    if m >= 2:
        np.testing.assert_array_equal(d2, np.sort(full, 1)[:, 1])
        rb, rd1, rd2, rback = _nearest_float(a, b)
        np.testing.assert_array_equal(rd1, d1)
        np.testing.assert_array_equal(rd2, d2)
        np.testing.assert_array_equal(rback, back)


def test_hamming_rejects_wrong_shapes():
    with pytest.raises((ValueError, TypeError)):
        core.hamming_match(np.zeros((3, 16), np.uint8), np.zeros((3, 32), np.uint8))


# --------------------------------------------------------------------------- bad input
_floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@example(h=40, w=46, seed=0, special=[0.0] * 7 + [3.4028235677973366e38], n=2, scales=1, down=2.0, thr=0.0)
@example(h=80, w=80, seed=1, special=[1e300, -1e300, float("nan"), float("inf")], n=50, scales=3, down=1.2,
         thr=0.0)
@given(h=st.integers(0, 80), w=st.integers(0, 80), seed=st.integers(0, 2**32 - 1),
       special=st.lists(_floats, max_size=8), n=st.integers(0, 50),
       scales=st.integers(1, 8), down=st.floats(1.01, 4.0), thr=st.floats(0.0, 2.0))
def test_orb_kernel_never_crashes(h, w, seed, special, n, scales, down, thr):
    """Any size (0 x 0 .. 80 x 80), NaN / inf / huge pixels, any valid settings: valid
    arrays of consistent shapes, keypoints inside the image."""
    rng = np.random.default_rng(seed)
    img = rng.random((h, w))
    if img.size and special:
        idx = rng.integers(0, img.size, len(special))
        img.flat[idx] = special
    xy, desc, lxy, ang, resp = core.orb_detect(img, n, scales, down, thr, 0.04)
    k = len(xy)
    assert k <= n and xy.shape == (k, 2) and desc.shape == (k, 32) and desc.dtype == np.uint8
    assert lxy.shape == (k, 3) and ang.shape == (k,) and resp.shape == (k,)
    if k:
        assert np.isfinite(xy).all() and (xy >= 0).all()
        assert (xy[:, 0] <= w - 1).all() and (xy[:, 1] <= h - 1).all()
        assert np.isfinite(ang).all() and (np.abs(ang) <= np.pi + 1e-6).all()
        assert (lxy[:, 2] >= 0).all() and (lxy[:, 2] < scales).all()
    pyr = core.orb_pyramid(img, scales, down)
    assert len(pyr) >= 1 and pyr[0][0].shape == (h, w)


def test_orb_kernel_rejects_bad_settings():
    img = np.zeros((64, 64))
    for args in ((-1, 5, 1.2, 0.08, 0.04), (10, 0, 1.2, 0.08, 0.04), (10, 5, 1.0, 0.08, 0.04),
                 (10, 5, float("nan"), 0.08, 0.04), (10, 5, 1.2, -1.0, 0.04), (10, 5, 1.2, 0.08, 2.0)):
        with pytest.raises(ValueError):
            core.orb_detect(img, *args)




@settings(max_examples=25, deadline=None)
@given(n=st.integers(0, 1200), m=st.integers(0, 300), seed=st.integers(0, 2**32 - 1),
       bits=st.sampled_from([0.01, 0.5]))
def test_hamming_same_for_any_thread_count(n, m, seed, bits):
    """Rows split over threads (blocks of >= 256): the same result for 1 .. 5 threads and
    for every core (0), ties in the columns included (few set bits: many equal distances)."""
    rng = np.random.default_rng(seed)
    a = np.packbits(rng.random((n, 256)) < bits, axis=1, bitorder="little")
    b = np.packbits(rng.random((m, 256)) < bits, axis=1, bitorder="little")
    ref = core.hamming_match(a, b, 1)
    for t in (0, 2, 3, 5):
        for x, y in zip(ref, core.hamming_match(a, b, t)):
            np.testing.assert_array_equal(x, y)
