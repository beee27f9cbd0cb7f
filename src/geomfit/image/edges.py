"""Stage 1, edges: sub-pixel edge points of an image, with its noise and blur estimates
(the per-pixel work in one native call, :func:`geomfit.image._front_kernels.edge_front`,
whose NumPy reference runs where the compiled core is missing; see :mod:`._ndi`).

In: a gray image.  Out: :class:`EdgePoints`.

:func:`edge_points`: Canny (Gaussian-derivative gradient, non-maximum suppression along
the gradient, hysteresis) with each edge pixel moved to the sub-pixel maximum of the
gradient magnitude along the gradient (parabola through three samples);
:func:`noise_level` estimates the image noise that raises the thresholds and
:func:`edge_blur` the blur of the image's edges.  The next stages, chains and arcs
(:func:`edge_chains`, :func:`join_chains`, :func:`split_arcs`, re-exported here), are in
:mod:`geomfit.image.detect.chains` and :mod:`geomfit.image.detect.arcs`.

Coordinates: ``(x, y) = (column, row)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import _front_kernels, _kernels, _ndi

__all__ = ["EdgePoints", "noise_level", "gradient_noise", "edge_points", "edge_chains", "join_chains", "split_arcs", "Arcs"]


@dataclass(frozen=True)
class EdgePoints:
    """Edge pixels of an image.

    Attributes
    ----------
    xy : (M, 2) sub-pixel positions ``(x, y)``
    normal : (M, 2) unit gradient directions (pointing to the brighter side)
    strength : (M,) gradient magnitude (gray levels per pixel, after smoothing)
    rc : (M, 2) int pixel ``(row, col)``
    shape : image shape ``(H, W)``
    grad_noise : float
        Standard deviation of one component of the smoothed gradient of the image noise
        where that noise raised the hysteresis thresholds (a noise-limited image), else 0.
    sigma : float
        Smoothing of the edge detector (pixels).
    blur : float
        Estimated blur of the image's edges (pixels, a Gaussian's standard deviation)
        before the detector's smoothing, from the width of the gradient peaks across the
        strongest edges (:func:`edge_blur`); 0 for a sharp image.
    smooth : (H, W) array or None
        The image smoothed by the Gaussian of ``sigma`` (gray levels), for tests of the
        intensities along a hypothesized boundary (None for an empty or tiny image).
    """

    xy: np.ndarray
    normal: np.ndarray
    strength: np.ndarray
    rc: np.ndarray
    shape: tuple[int, int]
    # (grad_noise = 0: the noise-adaptive rules downstream, arc splitting and residual
    # limits, are exactly inactive at low noise)
    grad_noise: float = 0.0
    sigma: float = 0.0
    blur: float = 0.0
    smooth: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.xy.shape[0])


def gradient(gray: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian-derivative gradient ``(gx, gy)`` (d/dx along columns, d/dy along rows)."""
    g = np.asarray(gray, dtype=float)
    gx = _ndi.gaussian_filter(g, sigma, (0, 1))
    gy = _ndi.gaussian_filter(g, sigma, (1, 0))
    return gx, gy


def noise_level(gray: np.ndarray) -> float:
    """Robust estimate of the standard deviation of white noise in an image: 1.4826 times
    the median absolute deviation of the differences of neighbouring pixels (rows and
    columns), over sqrt 2.  Edges and texture occupy few pixels and barely move the median;
    on textured photographs it is an upper bound."""
    g = np.asarray(gray, dtype=float)
    if g.ndim == 2:  # (the native kernel: the same two medians)
        fast = _kernels.diff_medians(g)
        if fast is not None:
            return 0.0 if fast == () else float(1.4826 * fast[1] / np.sqrt(2.0))
    d = np.concatenate([np.diff(g, axis=0).ravel(), np.diff(g, axis=1).ravel()])
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def gradient_noise(noise: float, sigma: float, high: float, noise_high: float,
                   limited_above: float | None = None) -> float:
    """The standard deviation of the gradient's noise at ``sigma`` for image noise
    ``noise`` (``noise / (sqrt(8 pi) sigma^2)``) where it raises the high threshold
    (``noise_high`` times it above ``high``) and, with ``limited_above``, above that
    too; else 0 (not noise-limited).  :func:`edge_points`'s ``grad_noise``, known before
    its edges."""
    gstd = noise / (np.sqrt(8.0 * np.pi) * sigma * sigma)
    if noise_high * gstd <= high:
        return 0.0  # not noise-limited
    if limited_above is not None and noise_high * gstd <= limited_above:
        return 0.0  # thresholds raised, but not noise-limited by the reference
    return float(gstd)


def edge_points(
    gray: np.ndarray, sigma: float = 1.5, low: float = 0.01, high: float = 0.02, border: int = 2,
    noise: float | str | None = None, limited_above: float | None = None, *,
    noise_low: float = 3.0, noise_high: float = 5.0, blur_k: float = 0.96, blur_min_points: int = 50,
) -> EdgePoints:
    """Canny edges with sub-pixel positions.

    Parameters
    ----------
    gray : (H, W) float image
    sigma : float
        Standard deviation of the Gaussian smoothing (pixels).
    low, high : float
        Hysteresis thresholds on the gradient magnitude, in gray levels per pixel (a step
        of height ``h`` smoothed with ``sigma`` has a peak gradient ``h / (2.507 sigma)``).
    border : int
        Pixels this close to the image border are not edges (the smoothing is unreliable
        there).
    noise : float, "auto" or None
        Standard deviation of the image noise (gray levels), or ``"auto"`` to estimate it
        (:func:`noise_level`).  The thresholds become at least ``noise_low`` and
        ``noise_high`` times the standard deviation ``noise / (sqrt(8 pi) sigma^2)`` of a
        gradient component of that noise, so that noisy images do not drown in noise
        edges (a noise-only pixel exceeds k such stds with probability exp(-k^2 / 2): 1%
        and 4e-6 at the defaults; photographs, with noise estimates of 0.008-0.012, stay
        at the fixed thresholds, which rise from a noise of about 0.045 at sigma 1.5).
        None: ``low`` and ``high`` as given.
    limited_above : float, optional
        Report the image as noise-limited (``grad_noise`` > 0, which loosens the rules
        downstream) only where ``noise_high`` gradient-noise stds exceed this threshold
        (default ``high``); the thresholds are raised all the same.
        :func:`geomfit.image.detect_ellipses` passes its ``high`` before the contrast
        gain, so that lowering the thresholds of a low-contrast image does not make it
        noise-limited by itself.
    blur_k, blur_min_points
        Of the blur estimate, :func:`edge_blur`.
    """
    g = np.asarray(gray, dtype=float)
    h, w = g.shape
    gstd = 0.0
    if noise is not None:
        if isinstance(noise, str):
            if noise != "auto":
                raise ValueError(f"noise must be a non-negative number, 'auto' or None, got {noise!r}")
            nz = noise_level(g)
        else:
            nz = float(noise)
            if not (np.isfinite(nz) and nz >= 0):
                raise ValueError(f"noise must be a non-negative number, 'auto' or None, got {noise!r}")
        raised = gradient_noise(nz, sigma, high, noise_high)
        # (the thresholds raised, but not noise-limited by the reference limited_above)
        gstd = gradient_noise(nz, sigma, high, noise_high, limited_above)
        low, high = max(low, noise_low * raised), max(high, noise_high * raised)
    empty = EdgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2), int), (h, w), gstd, sigma)
    if h < 2 * border + 3 or w < 2 * border + 3:
        return empty
    # (gradient, non-maximum suppression, hysteresis and the sub-pixel positions: one
    # native call where there is one)
    smooth, kept = _front_kernels.edge_front(g, sigma, low, high, border)
    empty = replace(empty, smooth=smooth)
    if kept is None:
        return empty
    r, c, m0, nx, ny, mp, mm, x, y = kept
    return EdgePoints(
        xy=np.stack([x, y], -1), normal=np.stack([nx, ny], -1), strength=m0, rc=np.stack([r, c], -1),
        shape=(h, w), grad_noise=float(gstd), sigma=float(sigma), smooth=smooth,
        blur=edge_blur(m0, mp, mm, sigma, k=blur_k, min_points=blur_min_points),
    )


def nms_hysteresis(mag: np.ndarray, gx: np.ndarray, gy: np.ndarray, low: float, high: float,
                   border: int):
    """Non-maximum suppression and hysteresis, the NumPy reference of the native kernel
    (:func:`geomfit.image._kernels.nms_hysteresis` picks one).

    The pixels at least ``border`` from the image's edges (none for ``border`` 0) with
    ``mag >= low`` whose magnitude ``m0`` is >= the bilinear sample ``mp`` one pixel
    forward along the gradient ``(nx, ny) = (gx, gy) / m0`` and > the sample ``mm`` one
    pixel back, kept when their 8-connected group of such pixels reaches ``high``.
    Returns ``(r, c, m0, nx, ny, mp, mm)`` in raster order, or None when none survives.
    """
    h, w = mag.shape
    cand = mag >= low
    cand[:border] = cand[-border:] = False
    cand[:, :border] = cand[:, -border:] = False
    r, c = np.nonzero(cand)
    if r.size == 0:
        return None
    m0 = mag[r, c]
    nx, ny = gx[r, c] / m0, gy[r, c] / m0
    # gradient magnitude one pixel forward / backward along the gradient (bilinear)
    mp = _ndi.bilinear_nearest(mag, r + ny, c + nx)
    mm = _ndi.bilinear_nearest(mag, r - ny, c - nx)
    keep = (m0 >= mp) & (m0 > mm)
    r, c, m0, nx, ny, mp, mm = (a[keep] for a in (r, c, m0, nx, ny, mp, mm))
    # hysteresis: 8-connected groups of surviving pixels that reach `high`
    nms = np.zeros((h, w), dtype=bool)
    nms[r, c] = True
    lab, nlab = _ndi.label8(nms)
    if nlab == 0:
        return None
    lr = lab[r, c]
    strong = np.zeros(nlab + 1, dtype=bool)
    strong[lr[m0 >= high]] = True
    keep = strong[lr]
    if not keep.any():
        return None
    return tuple(a[keep] for a in (r, c, m0, nx, ny, mp, mm))


def edge_blur(m0: np.ndarray, mp: np.ndarray, mm: np.ndarray, sigma: float, k: float = 0.96,
              min_points: int = 50) -> float:
    """Blur of an image's edges before smoothing, from the gradient peaks across them.

    Across a step edge blurred by a Gaussian of ``s`` and smoothed by the detector's
    ``sigma``, the gradient magnitude is a Gaussian of ``S^2 = s^2 + sigma^2 + 1/12``
    (the pixel's box): the magnitudes ``mp``, ``mm`` one pixel on either side of the peak
    ``m0`` give ``S^2 = -1 / (2 ln((mp + mm) / (2 m0)))``.  The median over the stronger
    half of the edge points, corrected by ``k`` (the measured peak width is ``k`` times the
    true one: bilinear sampling at +-1 px of a sampled Gaussian-derivative response,
    0.94-0.97 on rendered anti-aliased scenes blurred by 0-2.5 px), gives ``s`` (0 when the
    image is as sharp as its pixels, or with fewer than ``min_points`` points).  Used to widen the
    curvature-bias correction of the final fits (``sigma^2 -> sigma^2 + s^2``).
    """
    if m0.size < min_points:
        return 0.0
    strong = m0 >= np.median(m0)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (mp[strong] + mm[strong]) / (2.0 * m0[strong])
        s2 = -1.0 / (2.0 * np.log(q))
    s2 = s2[np.isfinite(s2) & (q > 0) & (q < 1)]
    if s2.size < min_points:
        return 0.0
    b2 = float(np.median(s2)) / k**2 - sigma * sigma - 1.0 / 12.0
    return float(np.sqrt(b2)) if b2 > 0 else 0.0


# the chain and arc stages (their functions lived here first)
from .detect.arcs import Arcs, split_arcs  # noqa: E402
from .detect.chains import edge_chains, join_chains  # noqa: E402
