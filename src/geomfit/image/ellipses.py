"""Ellipse detection in images: :func:`detect_ellipses`.

The detector is a pipeline of stages (:mod:`geomfit.image.detect`, one module each):

1. edges (:mod:`geomfit.image.edges`): sub-pixel Canny edge points, the image's noise
   and blur estimates;
2. chains (:mod:`~geomfit.image.detect.chains`): edge pixels linked into ordered chains,
   and chains joined across junction gaps;
3. arcs (:mod:`~geomfit.image.detect.arcs`): chains cut at corners and inflections into
   smooth convex arcs, each with its own conic fit;
4. hypotheses (:mod:`~geomfit.image.detect.hypotheses`): single arcs, arc pairs and
   adjacent arcs, grown by absorbing the arcs that agree (the ellipse growing of Kanatani
   and Ohta 2004, "Automatic detection of circular objects by ellipse growing");
5. evidence (:mod:`~geomfit.image.detect.evidence`): the edge points on each ellipse,
   the perimeter they cover, the edge evidence across a pair's gap (or occlusion);
6. refinement (:mod:`~geomfit.image.detect.refine`): the optimal fit (FNS by default:
   minimizes the Sampson error ``J``, docs/math.md §3) on all the edge points near the
   ellipse, corrected for the curvature bias of smoothed edges, without outliers and
   points pulled by a nearby edge, with error bars (first-order covariance = the KCR
   bound at the estimate, docs/math.md §9);
7. merge (:mod:`~geomfit.image.detect.merge`): fragments of one ellipse and the two sides
   of a drawn line become one;

run at the edge smoothing ``sigma`` and again at a finer one
(:mod:`~geomfit.image.detect.pipeline`).  Every setting is a field of
:class:`~geomfit.image.DetectorParams` (unit and meaning documented there).
"""

from __future__ import annotations

from typing import Any

from ._io import as_gray
from .detect.conics import F0
from .detect.params import DetectorParams, check_names
from .detect.result import DetectedEllipse, Detection

__all__ = ["DetectedEllipse", "Detection", "DetectorParams", "detect_ellipses", "DEFAULTS", "F0"]

#: the defaults of the main settings of :func:`detect_ellipses` (all of them:
#: ``DetectorParams()``)
DEFAULTS: dict[str, Any] = {
    k: getattr(DetectorParams(), k)
    for k in ("sigma", "low", "high", "noise", "min_axis", "max_axis", "min_support", "max_residual",
              "tol", "max_normal_angle", "min_arc_points", "min_seed_turning", "min_seed_points",
              "min_axis_ratio", "method")
}


def detect_ellipses(image, params: DetectorParams | None = None, *, details: bool = False,
                    **overrides) -> list[DetectedEllipse]:
    """Detect ellipses in an image.

    Parameters
    ----------
    image : array_like or path
        Gray ``(H, W)``, RGB ``(H, W, 3)`` or RGBA ``(H, W, 4)`` (composited on white),
        any integer or float dtype (8- and 16-bit integers scaled to [0, 1] by their
        dtype's range; floats, and wider integers, as gray levels in [0, 1], or 0-255
        where they exceed 2), or an image file.
    params : DetectorParams, optional
        The settings (default ``DetectorParams()``); every field is documented there with
        its unit.
    details : bool
        Return a :class:`Detection` (a list with ``.edges`` and ``.arcs`` attached).
    **overrides
        Fields of :class:`DetectorParams` to change (``detect_ellipses(img, min_axis=3)``
        is ``detect_ellipses(img, DetectorParams(min_axis=3))``); unknown names raise
        :class:`~geomfit.errors.InvalidParameterError`.  The main ones:

        * ``sigma`` (1.5 px): Gaussian smoothing of the edge detector.  Perfectly
          hard-edged (binary, aliased) images, such as thresholded masks, can break the
          edge chains at the staircase steps; use ``sigma=2`` or more there (a binary
          140 x 90 px ellipse is then found to 0.05 px).
        * ``low``, ``high`` (0.008, 0.02 gray levels per px): Canny hysteresis thresholds
          (images in [0, 1]; a step of contrast ``h`` has peak gradient
          ``h / (2.5 sigma)``: the defaults find steps of contrast >= ~0.075 and follow
          them down to ~0.03).  In an image of low contrast (the range between its 1st
          and 99th percentile gray levels below ``contrast_ref`` = 0.75) both are scaled
          by that range / 0.75 (not with ``noise=None``).
        * ``noise`` ("auto"): standard deviation of the image noise (gray levels);
          "auto" estimates it (:func:`geomfit.image.edges.noise_level`).  The thresholds
          are raised to at least ``noise_low`` and ``noise_high`` standard deviations
          of the gradient noise: no change for photographs and images with noise below
          ~0.045, fewer noise edges above; where the noise raised them (noise-limited
          images) arc splitting and the residual limits tolerate the expected noise
          (``reversal_nsig``, ``loc_pool``, ``loc_residual``, ``loc_adj``).  None:
          ``low`` and ``high`` as given.
        * ``min_axis``, ``max_axis`` (6 px, None: twice the image diagonal): accepted
          semi-minor (lower bound) and semi-major (upper bound) axes.
        * ``min_support`` (0.2): smallest fraction of the perimeter that edge points
          must cover (0.25 = a 90-degree arc of a circle).
        * ``max_residual`` (0.45 px): largest RMS Sampson distance of the edge points of
          an ellipse (sub-pixel edges of a real ellipse in a sharp image lie within
          ~0.1-0.4 px RMS; unions of unrelated edges rarely do).
        * ``tol`` (1.5 px), ``max_normal_angle`` (30 degrees): edge points and arcs lie
          on an ellipse within this distance and angle of its normal.
        * ``min_arc_points`` (8), ``min_seed_turning`` (20 degrees),
          ``min_seed_points`` (12): shorter arcs are ignored; an arc starts a hypothesis
          when it turns and is long enough.
        * ``min_axis_ratio`` (0.12): thinner ellipses are not reported (on textured
          surfaces they are mostly pairs of nearly parallel edges).
        * ``method`` ("fns"): conic method of the final fit (any :data:`geomfit.METHODS`
          conic method; ``ml`` for the exact maximum-likelihood fit).
        * ``max_ellipses`` (None): keep at most this many (best supported first).
        * ``fine`` (True): also look at the finer scale ``fine_scale * sigma`` (1.0 px by
          default) for ellipses whose edges merge with another edge 2-4 px away (not in
          noise-limited images); reported only when well supported, fitted and
          determined; their ``points`` are edge points of the finer scale.  2-3x the time
          on photographs; False: one scale only.

    Returns
    -------
    list of DetectedEllipse
        Ordered by covered perimeter (``support * perimeter``), largest first; empty when
        there is no ellipse (never an error for a valid image).

    Examples
    --------
    >>> from geomfit.image.synthetic import random_scene
    >>> scene = random_scene(1, n_clutter=(0, 0), n_occluders=(0, 0), n_ellipses=(1, 1))
    >>> found = detect_ellipses(scene.image)
    >>> len(found), bool(abs(found[0].center[0] - scene.ellipses[0].center[0]) < 0.5)
    (1, True)
    >>> len(detect_ellipses(scene.image, min_axis=100.0))
    0
    """
    from ..errors import InvalidParameterError
    from .detect.pipeline import run

    if params is None:
        params = DetectorParams()
    elif not isinstance(params, DetectorParams):
        raise InvalidParameterError(f"params must be a DetectorParams, got {type(params).__name__}")
    if overrides:
        check_names(overrides)
        params = params.replace(**overrides)
    gray = as_gray(image)
    found, ep, arcs = run(gray, params, keep=details)
    if details:
        return Detection(found, edges=ep, arcs=arcs)
    return found
