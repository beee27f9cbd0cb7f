"""Feature matching and two-view (epipolar) geometry from an image pair.

:func:`match_features`: ORB keypoints and binary descriptors (Rublee, Rabaud, Konolige and
Bradski 2011, "ORB: an efficient alternative to SIFT or SURF"), matched by Hamming distance
with Lowe's ratio test (Lowe 2004, "Distinctive image features from scale-invariant
keypoints") and a mutual-best (cross) check.  Two implementations (``backend``): geomfit's
compiled ORB and popcount matcher (``native/include/geomfit/features``, the default), and
scikit-image's ``ORB`` with the distances as one float matrix product (the reference);
docs/features.md.  :func:`epipolar_geometry`: the matches, a robust fundamental matrix
(:func:`geomfit.ransac_fundamental`), then the optimal refinement on the inliers
(``fit_fundamental(method="efns")``: extended FNS, the rank-constrained minimizer of the
Sampson error, Kanatani & Sugaya (2007) sec. 4.4), the inliers re-selected by the Sampson
distance of the refined F and refitted once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InvalidParameterError, Status
from ._deps import require
from ._io import ImageError, as_gray

__all__ = ["Matches", "EpipolarResult", "match_features", "epipolar_geometry", "sampson_fundamental",
           "rectified_validation_error", "BACKENDS"]


@dataclass(frozen=True)
class Matches:
    """Putative correspondences: ``x1``, ``x2`` (N, 2) pixel ``(x, y)``; ``distance`` (N,)
    Hamming distances; ``ratio`` (N,) best / second-best distance; ``n_keypoints`` in each
    image."""

    x1: np.ndarray
    x2: np.ndarray
    distance: np.ndarray
    ratio: np.ndarray
    n_keypoints: tuple[int, int]

    def __len__(self) -> int:
        return int(self.x1.shape[0])


@dataclass(frozen=True, eq=False)
class EpipolarResult:
    """Result of :func:`epipolar_geometry`.

    Attributes
    ----------
    F : (3, 3) fundamental matrix, OpenCV convention ``x2_h^T F x1_h = 0`` (unit Frobenius
        norm; NaN when it could not be estimated)
    matches : Matches
    inliers : (N,) bool mask over the matches
    residuals : (N,) Sampson distances (pixels) of all matches to ``F``
    status : Status
    fit : FundamentalFit of the final refinement (``cov``, ``F_std``, ``epipoles``, ...), or None
    robust : str, how the inliers were found (``"geomfit.ransac_fundamental"``)
    note : str, why the robust fit failed (:attr:`geomfit.RobustFit.message`; empty when
        it did not)
    """

    F: np.ndarray
    matches: Matches
    inliers: np.ndarray
    residuals: np.ndarray
    status: Status
    fit: Any = field(default=None, repr=False)
    robust: str = ""
    note: str = field(default="", repr=False)

    @property
    def x1(self) -> np.ndarray:
        return self.matches.x1[self.inliers]

    @property
    def x2(self) -> np.ndarray:
        return self.matches.x2[self.inliers]

    @property
    def ok(self) -> bool:
        return self.status in (Status.OK, Status.MAX_ITER)

    @property
    def message(self) -> str:
        """What the status means for this pair, in words."""
        if self.note and not self.ok:
            return self.note
        if self.status == Status.TOO_FEW_POINTS:
            return (f"too few matches: {int(self.inliers.sum())} inliers of {len(self.matches)} "
                    "matches, 8 needed")
        extra = getattr(self.fit, "_extra", None) or {}
        if self.status == Status.DEGENERATE and bool(np.any(extra.get("planar", False))):
            return (f"the {int(self.inliers.sum())} inlier matches fit one homography (a planar "
                    "scene, or a camera that only rotated): they do not determine F")
        return self.status.describe()

    def __repr__(self) -> str:
        """Two lines: status, inliers and matches; F's rank and the noise level (or why
        it failed)."""
        from .._summary import epipolar_summary

        return epipolar_summary(self)

    def to_dict(self) -> dict:
        """The flat fields of :func:`geomfit.schema.fundamental_row` of the final fit
        (``method, n_points`` (the inliers), ``sigma, rank, e1_x .. e2_y, F11 .. F33``;
        NaN without a fit), then this pair's entries (``status`` name, ``message``,
        ``F``, ``n_matches``, ``n_inliers``, ...)."""
        from ..schema import FUNDAMENTAL_KEYS, fundamental_row

        if self.fit is not None and not np.ndim(self.fit.status):
            d = fundamental_row(self.fit)
        else:
            d = dict.fromkeys(FUNDAMENTAL_KEYS, float("nan"))
            d.update(method=None, n_points=int(self.inliers.sum()), n_iter=0, rank=-1)
        med = float(np.median(self.residuals[self.inliers])) if self.inliers.any() else float("nan")
        return d | {
            "status": self.status.name,
            "message": self.message,
            "F": np.asarray(self.F).tolist(),
            "n_matches": len(self.matches),
            "n_inliers": int(self.inliers.sum()),
            "n_keypoints": list(self.matches.n_keypoints),
            "median_inlier_sampson_px": med,
            # error bars of F (first order, from the inliers' residual noise level)
            "F_std": (np.asarray(self.fit.F_std).tolist() if self.fit is not None
                      else np.full((3, 3), np.nan).tolist()),
            "sigma_px": float(self.fit.sigma) if self.fit is not None else float("nan"),
            "robust": self.robust,
        }


#: ORB settings (scikit-image): 5 pyramid levels of scale 1.2 (instead of 8: ~25% faster,
#: same accuracy on the Middlebury pair) and a FAST threshold of 0.08, OpenCV's default
#: (20 / 255) and scikit-image's; with 0.05, scikit-image's ``corner_peaks`` (a Python
#: loop over the FAST candidates) was half of the ORB time (motorcycle pair, same runs:
#: 2.9 -> 2.1 s warm; 456 -> 461 inliers, median disparity error 0.37 -> 0.39 px,
#: epipolar lines 0.46 -> 0.57 px off horizontal at worst)
ORB_OPTIONS = {"n_scales": 5, "fast_threshold": 0.08}


#: ``backend`` values of :func:`match_features` / :func:`epipolar_geometry`
BACKENDS = ("auto", "native", "skimage")


def _core_or_none():
    from .. import _native

    try:
        return _native.core()
    except ImportError:
        return None


def _resolve_backend(backend) -> str:
    """``"auto"`` -> ``"native"`` when the compiled core imports, else ``"skimage"``."""
    if backend not in BACKENDS:
        raise InvalidParameterError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "skimage":
        return backend
    if _core_or_none() is None:
        if backend == "native":
            raise ImportError("backend='native' needs geomfit's compiled extension geomfit._core, "
                              "which could not be imported (use backend='skimage')")
        return "skimage"
    return "native"


def _orb(gray: np.ndarray, n_keypoints: int):
    """scikit-image's ORB: ((N, 2) x, y; (N, 256) bool descriptors)."""
    feature = require("skimage.feature")
    orb = feature.ORB(n_keypoints=n_keypoints, **ORB_OPTIONS)
    try:
        orb.detect_and_extract(gray)
    except (RuntimeError, ValueError, IndexError):  # too small / featureless images
        return np.zeros((0, 2)), np.zeros((0, 256), dtype=bool)
    kp = np.asarray(orb.keypoints, dtype=float)
    if kp.size == 0:
        return np.zeros((0, 2)), np.zeros((0, 256), dtype=bool)
    return kp[:, ::-1].copy(), np.asarray(orb.descriptors, dtype=bool)


#: harris_k of ORB (scikit-image's default, the Harris and Stephens 1988 constant of ORB)
HARRIS_K = 0.04
#: pyramid scale factor between levels (ORB's 1.2)
DOWNSCALE = 1.2


def _orb_native(gray: np.ndarray, n_keypoints: int):
    """geomfit's compiled ORB (GIL released): ((N, 2) x, y; (N, 32) uint8 descriptors)."""
    xy, desc, _, _, _ = _core_or_none().orb_detect(
        gray, int(n_keypoints), ORB_OPTIONS["n_scales"], DOWNSCALE, ORB_OPTIONS["fast_threshold"],
        HARRIS_K)
    return xy, desc


def _nearest_float(d1: np.ndarray, d2: np.ndarray):
    """Nearest / second nearest of each row of d1 in d2 (bool (N, 256), (M, 256)), and the
    nearest row of d1 of each of d2: Hamming distances as one product |a| + |b| - 2 a.b."""
    a = d1.astype(np.float32)
    b = d2.astype(np.float32)
    ham = a.sum(1)[:, None] + b.sum(1)[None, :] - 2.0 * (a @ b.T)
    part = np.argpartition(ham, 1, axis=1)[:, :2]
    r = np.arange(ham.shape[0])
    dd = ham[r[:, None], part]
    order = np.argsort(dd, axis=1)
    return part[r, order[:, 0]], dd[r, order[:, 0]], dd[r, order[:, 1]], np.argmin(ham, axis=0)


def _check_gray(g: np.ndarray, which: str) -> np.ndarray:
    if not np.isfinite(g).all():
        raise ImageError(f"{which} has non-finite pixel values (NaN or inf)")
    return np.ascontiguousarray(g, dtype=np.float64)


def match_features(
    image1, image2, *, n_keypoints: int = 2000, max_ratio: float = 0.8, cross_check: bool = True,
    max_distance: int | None = None, backend: str = "auto",
) -> Matches:
    """Match ORB features between two images.

    Parameters
    ----------
    image1, image2 : array_like or path
        Any sizes; gray, RGB or RGBA; finite values.
    n_keypoints : int
        Keypoints per image (the strongest by the Harris measure).
    max_ratio : float
        Lowe's ratio test: keep a match when its Hamming distance is below ``max_ratio``
        times the second best.
    cross_check : bool
        Keep only mutual best matches.
    max_distance : int, optional
        Largest Hamming distance (of 256 bits) accepted.
    backend : {"auto", "native", "skimage"}
        ``"native"``: geomfit's compiled ORB and Hamming matcher (``"auto"`` when the
        extension imports); ``"skimage"``: scikit-image's ORB and a float matrix product
        (the reference; needs the ``image`` extra).  The two ORBs are the same algorithm
        with different details (docs/features.md), so their keypoints differ.

    Returns
    -------
    Matches (possibly empty: tiny or featureless images give no keypoints)
    """
    which = _resolve_backend(backend)
    if isinstance(n_keypoints, bool) or not isinstance(n_keypoints, (int, np.integer)) or n_keypoints < 0:
        raise InvalidParameterError(f"n_keypoints must be a non-negative integer, got {n_keypoints!r}")
    g1, g2 = _check_gray(as_gray(image1), "image1"), _check_gray(as_gray(image2), "image2")
    # the two images in two threads (the compiled ORB and scikit-image's filters release
    # the GIL)
    from concurrent.futures import ThreadPoolExecutor

    orb = _orb_native if which == "native" else _orb
    with ThreadPoolExecutor(max_workers=2) as pool:
        f1 = pool.submit(orb, g1, n_keypoints)
        f2 = pool.submit(orb, g2, n_keypoints)
        (k1, d1), (k2, d2) = f1.result(), f2.result()
    empty = Matches(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), (len(k1), len(k2)))
    if len(k1) < 2 or len(k2) < 2:
        return empty
    if which == "native":
        best, d_best, d_second, back = _core_or_none().hamming_match(d1, d2)
        d_best = d_best.astype(float)
        d_second = d_second.astype(float)
    else:
        best, d_best, d_second, back = _nearest_float(d1, d2)
    r = np.arange(len(k1))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(d_second > 0, d_best / d_second, 1.0)
    keep = ratio < max_ratio
    if cross_check:
        keep &= back[best] == r
    if max_distance is not None:
        keep &= d_best <= max_distance
    i1 = np.flatnonzero(keep)
    i2 = best[keep]
    return Matches(k1[i1], k2[i2], np.asarray(d_best[keep], float), np.asarray(ratio[keep], float),
                   (len(k1), len(k2)))


def sampson_fundamental(F: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distances (pixels) of correspondences (N, 2) to fundamental matrices
    ``F`` (3, 3) or (B, 3, 3) (OpenCV convention); (N,) or (B, N)."""
    F = np.asarray(F, dtype=float)
    h1 = np.concatenate([x1, np.ones((x1.shape[0], 1))], 1)
    h2 = np.concatenate([x2, np.ones((x2.shape[0], 1))], 1)
    fx1 = h1 @ np.swapaxes(F, -1, -2)  # rows: F x1
    ftx2 = h2 @ F  # rows: F^T x2
    num = np.sum(h2 * fx1, -1)
    den = fx1[..., 0] ** 2 + fx1[..., 1] ** 2 + ftx2[..., 0] ** 2 + ftx2[..., 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(num) / np.sqrt(den)


def rectified_validation_error(F: np.ndarray, disparity: np.ndarray, step: int = 4) -> float:
    """RMS Sampson distance (pixels) to ``F`` of the true correspondences of a rectified pair
    with ground-truth ``disparity`` (left image's pixels, NaN / inf where unknown): (x, y) in
    the left image matches (x - d, y) in the right, sampled every ``step`` pixels each way.
    NaN when ``F`` is not finite."""
    F = np.asarray(F, dtype=float)
    disparity = np.asarray(disparity, dtype=float)
    if not np.isfinite(F).all():
        return float("nan")
    ys, xs = np.mgrid[0:disparity.shape[0]:step, 0:disparity.shape[1]:step]
    d = disparity[ys, xs]
    ok = np.isfinite(d) & (xs - d >= 0)
    x1 = np.stack([xs[ok], ys[ok]], 1).astype(float)
    x2 = x1 - np.stack([d[ok], np.zeros(int(ok.sum()))], 1)
    return float(np.sqrt(np.mean(sampson_fundamental(F, x1, x2) ** 2)))


def _too_few(matches: Matches) -> str:
    k1, k2 = matches.n_keypoints
    msg = f"too few matches: {len(matches)}, 8 needed ({k1} and {k2} keypoints"
    if min(k1, k2) == 0:
        which = "both images have" if k1 == k2 == 0 else ("image1 has" if k1 == 0 else "image2 has")
        msg += (f"; {which} none: constant, featureless or smaller than {2 * _ORB_BORDER + 1} x "
                f"{2 * _ORB_BORDER + 1} px")
    return msg + ")"


#: ORB keeps keypoints this far from the border (native and scikit-image alike)
_ORB_BORDER = 16


def epipolar_geometry(
    image1, image2, *, matches: Matches | None = None, threshold: float = 1.0,
    n_trials: int | None = None, method: str = "efns", rng: np.random.Generator | int | None = 0,
    n_keypoints: int = 2000, max_ratio: float = 0.8, backend: str = "auto",
) -> EpipolarResult:
    """Fundamental matrix of an image pair: matches -> robust F -> optimal refinement.

    Parameters
    ----------
    image1, image2 : array_like or path (sizes may differ)
    matches : Matches, optional
        Precomputed correspondences (default :func:`match_features`).
    threshold : float
        Inlier threshold on the Sampson distance (pixels).
    n_trials : int, optional
        At most this many minimal samples (``max_trials`` of
        :func:`geomfit.ransac_fundamental`; default its own, 10,000).
    method : str
        Method of the final refinement (:func:`geomfit.fit_fundamental`).
    rng : Generator, int or None
    n_keypoints, max_ratio, backend
        Passed to :func:`match_features` (without ``matches``).

    Returns
    -------
    EpipolarResult
        Failures raise nothing: ``status`` and ``message`` say why (``TOO_FEW_POINTS``
        with fewer than 8 matches or inliers; ``DEGENERATE`` when the matches cannot
        determine F: identical images, every match with zero disparity; matches
        explained by one homography, a planar scene or a pure rotation; no consensus
        among them), F NaN.
    """
    from .. import fit_fundamental, ransac_fundamental

    if matches is None:
        matches = match_features(image1, image2, n_keypoints=n_keypoints, max_ratio=max_ratio,
                                 backend=backend)
    elif not isinstance(matches, Matches):
        raise ImageError("matches must be a geomfit.image.Matches")
    x1, x2 = matches.x1, matches.x2
    n = x1.shape[0]
    nan_f = np.full((3, 3), np.nan)
    if n < 8:
        return EpipolarResult(nan_f, matches, np.zeros(n, bool), np.full(n, np.nan), Status.TOO_FEW_POINTS,
                              note=_too_few(matches))
    gen = np.random.default_rng(rng)
    robust = "geomfit.ransac_fundamental"
    kw = {} if n_trials is None else {"max_trials": int(n_trials), "min_trials": min(100, int(n_trials))}
    r = ransac_fundamental(x1, x2, threshold=threshold, rng=gen, **kw)
    inl = np.asarray(r.inliers, dtype=bool).reshape(-1)
    if not bool(r.ok):
        return EpipolarResult(nan_f, matches, inl, np.full(n, np.nan), Status(int(r.status)),
                              fit=r.fit, robust=robust, note=r.message)
    fit = None
    F = nan_f
    for _ in range(3):  # refine, re-select, refine
        if inl.sum() < 8:
            return EpipolarResult(nan_f, matches, inl, np.full(n, np.nan), Status.TOO_FEW_POINTS,
                                  robust=robust)
        fit = fit_fundamental(x1[inl], x2[inl], method=method, errors="nan")
        if not fit.ok:
            break
        F = fit.F
        d = sampson_fundamental(F, x1, x2)
        new = d <= threshold
        if np.array_equal(new, inl):
            break
        inl = new
    status = Status(int(fit.status)) if fit is not None else Status.NUMERICAL
    res = sampson_fundamental(F, x1, x2) if np.isfinite(F).all() else np.full(n, np.nan)
    return EpipolarResult(F, matches, inl, res, status, fit=fit, robust=robust)
