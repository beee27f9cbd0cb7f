"""Reading images and converting them to the float gray level the detectors use."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..errors import GeomfitError
from ._deps import require

__all__ = ["ImageError", "load_image", "as_gray", "as_rgb"]


class ImageError(GeomfitError, ValueError):
    """An input is not a usable image: unreadable file, wrong shape or dtype, non-finite
    values."""


#: the files :func:`_read_with_pillow` reads itself (imageio reads them with Pillow too)
_PILLOW_SUFFIXES = (".png", ".jpg", ".jpeg")


def _read_with_pillow(p: Path) -> np.ndarray | None:
    """A single-frame 8-bit gray, RGB or RGBA PNG / JPEG read directly with Pillow, the
    reader imageio uses for them (the same array; importing imageio costs ~0.1 s of a
    cold start); None for anything else or any failure (imageio reads it, or says why
    it cannot)."""
    if p.suffix.lower() not in _PILLOW_SUFFIXES:
        return None
    try:
        from PIL import Image

        with Image.open(p) as im:
            if im.mode not in ("L", "RGB", "RGBA") or getattr(im, "n_frames", 1) != 1:
                return None
            arr = np.asarray(im)
    except Exception:  # noqa: BLE001 - no Pillow, or a file it cannot read: imageio decides
        return None
    return arr if arr.dtype == np.uint8 else None


def load_image(source) -> np.ndarray:
    """Read an image file or check an array.

    Parameters
    ----------
    source : str, pathlib.Path or array_like
        A file scikit-image / imageio can read (PNG, JPEG, TIFF, ...) or an array
        ``(H, W)`` (gray), ``(H, W, 1)``, ``(H, W, 3)`` (RGB) or ``(H, W, 4)`` (RGBA).

    Returns
    -------
    ndarray
        The image as stored (dtype kept), 2-D or ``(H, W, 3|4)``.

    Raises
    ------
    ImageError
        Missing or unreadable file, not an image, wrong shape, non-finite or
        non-numeric values.
    """
    if isinstance(source, (str, Path)):
        p = Path(source)
        if not p.exists():
            raise ImageError(f"{source}: no such file")
        if p.is_dir():
            raise ImageError(f"{source}: is a directory, not an image")
        if p.stat().st_size == 0:
            raise ImageError(f"{source}: empty file, not an image")
        arr = _read_with_pillow(p)
        if arr is not None:
            return _check(arr, str(source))
        # imageio, scikit-image's own reader (a dependency of the extra): importing
        # skimage.io would import SciPy (skimage.color), 0.5-1 s of a cold start
        iio = require("imageio.v3")
        try:
            with warnings.catch_warnings():  # imageio tries (deprecated) plugins in turn
                warnings.simplefilter("ignore")
                arr = np.asarray(iio.imread(str(p)))
        except Exception as exc:  # noqa: BLE001 - every reader failure means "not an image"
            # (imageio's first line; not its advice to install video plugins for a bad PNG)
            why = (str(exc).strip().splitlines() or [""])[0].replace("``", "`")
            raise ImageError(
                f"{source}: not a readable image (corrupt, truncated or not an image format"
                f" imageio reads; {type(exc).__name__}: {why})"
            ) from None
        if arr.dtype == object or arr.ndim == 0:
            raise ImageError(f"{source}: not a readable image")
        if arr.ndim == 4:  # animated / multi-page: first frame
            arr = arr[0]
        return _check(arr, str(source))
    return _check(source, "image")


def _check(arr, name: str) -> np.ndarray:
    try:
        a = np.asarray(arr)
    except Exception as exc:  # noqa: BLE001
        raise ImageError(f"{name}: not an array ({exc})") from None
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ImageError(f"{name}: expected a numeric image, got dtype {a.dtype}")
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.ndim == 3 and a.shape[-1] == 2:  # gray + alpha
        a = np.concatenate([np.repeat(a[..., :1], 3, -1), a[..., 1:]], -1)
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))):
        raise ImageError(
            f"{name}: expected an image of shape (H, W), (H, W, 3) or (H, W, 4), got {a.shape}"
        )
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ImageError(f"{name}: empty image of shape {a.shape}")
    if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
        raise ImageError(f"{name}: image has non-finite values")
    return a


def _to_unit_float(a: np.ndarray) -> np.ndarray:
    """8- and 16-bit integers scaled by their dtype's range; floats are expected in [0, 1]
    (noise may overshoot a little), and float images with values above 2 are taken as
    0-255 data (divided by 255) or, beyond 255, divided by their maximum.  Wider integers
    (int32, int64, ...: what arithmetic on pixel arrays returns) are taken as floats: the
    range of their dtype (2**63 for int64) would leave 0-255 data without contrast."""
    if np.issubdtype(a.dtype, np.integer) and a.dtype.itemsize <= 2:
        info = np.iinfo(a.dtype)
        lo = min(info.min, 0)
        return (a.astype(np.float64) - lo) / float(info.max - lo)
    f = np.asarray(a, dtype=np.float64)  # (float64 input: not copied; nothing writes to it)
    top = float(f.max()) if f.size else 0.0
    if top > 2.0:
        f = f / (255.0 if top <= 255.0 else top)
    return f


def as_rgb(image) -> np.ndarray:
    """``(H, W, 3)`` float RGB in [0, 1] (gray replicated; alpha composited on white)."""
    a = _to_unit_float(load_image(image))
    if a.ndim == 2:
        return np.repeat(a[..., None], 3, -1)
    if a.shape[-1] == 4:
        alpha = np.clip(a[..., 3:], 0.0, 1.0)
        return a[..., :3] * alpha + (1.0 - alpha)
    return a


def as_gray(image) -> np.ndarray:
    """``(H, W)`` float64 luminance (the Rec. 709 weights of :func:`skimage.color.rgb2gray`),
    in [0, 1] for integer images; RGBA is composited on white first."""
    a = load_image(image)
    if a.ndim == 2:
        return _to_unit_float(a)
    rgb = as_rgb(a)
    return rgb @ np.array([0.2125, 0.7154, 0.0721])
