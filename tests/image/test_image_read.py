"""load_image reads 8-bit PNG / JPEG with Pillow itself (no imageio import on a cold
start): the same arrays as imageio; other files go to imageio."""

from __future__ import annotations

import numpy as np
import pytest

from geomfit.image import load_image
from geomfit.image._io import _read_with_pillow

Image = pytest.importorskip("PIL.Image")
iio = pytest.importorskip("imageio.v3")


def test_pillow_reads_what_imageio_reads(tmp_path):
    rng = np.random.default_rng(0)
    rgb = (rng.random((31, 47, 3)) * 255).astype(np.uint8)
    cases = {"rgb.png": rgb, "gray.png": rgb[..., 0], "rgba.png": np.dstack([rgb, rgb[..., :1]]),
             "q.jpg": rgb, "g.JPEG": rgb[..., 1]}
    for name, a in cases.items():
        Image.fromarray(a).save(tmp_path / name, **({"format": "JPEG"} if name.endswith("JPEG") else {}))
        got = _read_with_pillow(tmp_path / name)
        want = np.asarray(iio.imread(str(tmp_path / name)))
        assert got is not None and got.dtype == want.dtype == np.uint8
        assert np.array_equal(got, want), name
        assert np.array_equal(load_image(tmp_path / name), want)
    assert np.array_equal(_read_with_pillow(tmp_path / "rgb.png"), rgb)  # (lossless)


def test_other_files_go_to_imageio(tmp_path):
    rgb = (np.random.default_rng(1).random((20, 30, 3)) * 255).astype(np.uint8)
    Image.fromarray(rgb).convert("P").save(tmp_path / "pal.png")
    Image.fromarray(rgb[..., 0].astype(np.uint16) * 257).save(tmp_path / "g16.png")
    Image.fromarray(rgb).save(tmp_path / "x.tif")
    for name in ("pal.png", "g16.png", "x.tif"):
        assert _read_with_pillow(tmp_path / name) is None
        assert np.array_equal(load_image(tmp_path / name), np.asarray(iio.imread(str(tmp_path / name))))
    (tmp_path / "bad.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    assert _read_with_pillow(tmp_path / "bad.png") is None
    from geomfit.image import ImageError

    with pytest.raises(ImageError, match="not a readable image"):
        load_image(tmp_path / "bad.png")


def test_detection_leaves_a_float_image_as_it_was():
    """as_gray does not copy a float64 gray image; the detector must not write to it."""
    from geomfit.image import as_gray, detect_ellipses
    from geomfit.image.synthetic import random_scene

    img = random_scene(4).image
    before = img.copy()
    assert np.shares_memory(as_gray(img), img)
    detect_ellipses(img)
    assert np.array_equal(img, before)
