"""From images to geometry: ellipse detection, feature matching, epipolar geometry.

Optional extra ``image`` (``pip install "geomfit[image]"``) = **scikit-image** (chosen over
OpenCV: pure-Python wheels, the bundled test images ``coffee`` and ``stereo_motorcycle``,
and ORB / image I/O are all we need).  scikit-image is imported lazily: the ellipse
detector itself runs on numpy alone (arrays in, no extra needed, and no SciPy import on
a cold start); reading and writing
image files and :func:`match_features` / :func:`epipolar_geometry` need the extra and
raise :class:`MissingExtraError` (an ImportError naming the extra) without it.

Public API
----------
detect_ellipses(image, params=None, **overrides) -> list[DetectedEllipse]
detect_ellipses_many(images, params=None, n_jobs=None, **overrides) -> one list per image
    (parallel worker processes, results in input order, identical to one at a time)
DetectorParams: every setting of the detector, with its unit and meaning
match_features(image1, image2, ...) -> Matches
epipolar_geometry(image1, image2, ...) -> EpipolarResult
draw_ellipses(image, ellipses, out=None), draw_epipolar(image1, image2, F, x1, x2, out=None)
load_image(path_or_array), as_gray(image)
:mod:`geomfit.image.synthetic`: rendered test scenes with ground truth
"""

from __future__ import annotations

from ._deps import EXTRA, MissingExtraError, have_skimage
from ._io import ImageError, as_gray, as_rgb, load_image
from .detect.params import DetectorBudgetWarning
from .draw import draw_ellipses, draw_epipolar, write_png
from .ellipses import DEFAULTS, DetectedEllipse, Detection, DetectorParams, detect_ellipses
from .features import (
    EpipolarResult,
    Matches,
    epipolar_geometry,
    match_features,
    rectified_validation_error,
    sampson_fundamental,
)
from .many import detect_ellipses_many

__all__ = [
    "EXTRA",
    "MissingExtraError",
    "have_skimage",
    "ImageError",
    "load_image",
    "as_gray",
    "as_rgb",
    "detect_ellipses",
    "detect_ellipses_many",
    "DetectedEllipse",
    "Detection",
    "DetectorParams",
    "DetectorBudgetWarning",
    "DEFAULTS",
    "match_features",
    "Matches",
    "epipolar_geometry",
    "EpipolarResult",
    "sampson_fundamental",
    "rectified_validation_error",
    "draw_ellipses",
    "draw_epipolar",
    "write_png",
]
