"""Every knob of the ellipse detector, with its unit and what it controls.

:class:`DetectorParams` is a frozen dataclass: ``DetectorParams()`` holds the defaults,
``DetectorParams(min_axis=3)`` or ``params.replace(min_axis=3)`` a variant, and
:func:`geomfit.image.detect_ellipses` takes one (``params=``) plus keyword overrides.
The fields are grouped by the stage that reads them (:mod:`geomfit.image.detect`); how
the defaults were measured is in ``docs/tuning-detector.md``.

Units: ``px`` pixels; ``gray/px`` gray levels (image in [0, 1]) per pixel; ``deg``
degrees; ``fraction`` a number in [0, 1]; ``ratio`` a dimensionless factor; ``sigmas``
standard deviations (of the quantity named); ``count`` an integer; ``flag`` a bool.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from ...errors import GeomfitWarning, InvalidParameterError

__all__ = ["DetectorParams", "DetectorBudgetWarning", "knob_table", "budget_warning"]


class DetectorBudgetWarning(GeomfitWarning):
    """The detector's per-image budget (``max_pair_tests``, ``max_pair_fits`` of
    :class:`DetectorParams`) capped the hypotheses of an image: some arc pairs were not
    tried (large textured images).  Raise the budget to try them all."""


def budget_warning(message: str) -> None:
    """Warn (:class:`DetectorBudgetWarning`) that a budget capped the hypotheses."""
    import warnings

    warnings.warn(message, DetectorBudgetWarning, stacklevel=2)


def _knob(default, unit: str, doc: str, *, stage: str):
    return field(default=default, metadata={"unit": unit, "doc": doc, "stage": stage})


def _edges(default, unit, doc):
    return _knob(default, unit, doc, stage="edges")


def _chains(default, unit, doc):
    return _knob(default, unit, doc, stage="chains")


def _arcs(default, unit, doc):
    return _knob(default, unit, doc, stage="arcs")


def _hyp(default, unit, doc):
    return _knob(default, unit, doc, stage="hypotheses")


def _evid(default, unit, doc):
    return _knob(default, unit, doc, stage="evidence")


def _refine(default, unit, doc):
    return _knob(default, unit, doc, stage="refinement")


def _merge(default, unit, doc):
    return _knob(default, unit, doc, stage="merge")


def _fine(default, unit, doc):
    return _knob(default, unit, doc, stage="fine pass")


def _bounds(default, unit, doc):
    return _knob(default, unit, doc, stage="bounds")


@dataclass(frozen=True)
class DetectorParams:
    """The settings of :func:`geomfit.image.detect_ellipses` (all keyword, all with
    defaults; the table of fields, units and meanings is appended below).

    >>> p = DetectorParams(min_axis=3.0)
    >>> p.min_axis, p.replace(sigma=2.0).sigma, DetectorParams.unit("tol")
    (3.0, 2.0, 'px')
    """

    # ----------------------------------------------------------------- edges
    sigma: float = _edges(1.5, "px", "Gaussian smoothing of the edge detector")
    low: float = _edges(0.008, "gray/px", "Canny hysteresis low threshold on the gradient magnitude")
    high: float = _edges(0.02, "gray/px", "Canny hysteresis high threshold (a step of contrast h peaks "
                         "at h / (2.5 sigma))")
    noise: Any = _edges("auto", "gray", "image noise std; 'auto' estimates it, None keeps low/high "
                        "as given")
    noise_low: float = _edges(3.0, "sigmas", "low threshold at least this many gradient-noise stds")
    noise_high: float = _edges(5.0, "sigmas", "high threshold at least this many gradient-noise stds")
    noise_ref: bool = _edges(True, "flag", "noise-limited only where the noise raises the thresholds "
                             "above the high given (not above high lowered by the contrast gain)")
    contrast_ref: float = _edges(0.75, "gray", "low/high scale by min(1, (p99 - p1) / this) of the gray "
                                 "levels (0: off)")
    edge_border: int = _edges(2, "px", "pixels this close to the image border are not edges")
    blur_k: float = _edges(0.96, "ratio", "measured / true width of the gradient peaks (blur estimate)")
    blur_min_points: int = _edges(50, "count", "fewer strong edge points give no blur estimate")
    # ----------------------------------------------------------------- chains
    link_angle: float = _chains(35.0, "deg", "largest angle between the gradients of linked edge pixels")
    join_gap: float = _chains(5.0, "px", "chain ends this close that continue each other are joined "
                              "(pass 3's adjacent arcs; 0: off)")
    join_angle: float = _chains(35.0, "deg", "largest angle between joined ends' normals and tangents")
    join_min: int = _chains(2, "count", "chain pieces of at least this many pixels take part in joins")
    # ----------------------------------------------------------------- arcs
    min_arc_points: int = _arcs(8, "count", "shorter arcs are ignored")
    split_min_radius: float = _arcs(6.0, "px", "a chain is cut where its normal turns faster than "
                                    "1 / this (a corner)")
    max_reversal: float = _arcs(12.0, "deg", "a chain is cut where its normal turns back this far "
                                "(an inflection)")
    split_window: int = _arcs(2, "count", "the corner test's turning is measured over +- this many points")
    reversal_nsig: float = _arcs(3.0, "sigmas", "noise-limited images: the reversal limit grows to this "
                                 "many direction-noise stds (0: off)")
    phi_smooth: float = _arcs(2.0, "points", "noise-limited images: smoothing (points) of the normal "
                              "angles before splitting")
    phi_factor: float = _arcs(0.7, "ratio", "noise-limited images: the reversal limit is "
                              "reversal_nsig * this * direction noise")
    loop_points: int = _arcs(12, "count", "chains of at least this many points closing round a small "
                             "ellipse are kept whole (0: off)")
    loop_max_points: int = _arcs(400, "count", "longest chain kept whole as a loop")
    loop_turning: float = _arcs(200.0, "deg", "a loop kept whole turns at least this much")
    loop_residual: float = _arcs(0.12, "px", "a loop kept whole fits its ellipse within this RMS")
    loop_max_dist: float = _arcs(0.5, "px", "... and no point of it lies farther off")
    arc_fit_points: int = _arcs(150, "count", "points per arc in the arcs' own conic fits")
    arc_trim_nsig: float = _arcs(2.5, "sigmas", "an arc's refit leaves out points beyond this many "
                                 "times its RMS ...")
    arc_trim_floor: float = _arcs(1.0, "px", "... and beyond this distance")
    arc_samples: int = _arcs(12, "count", "samples per arc in the agreement and pair tests")
    # ----------------------------------------------------------------- hypotheses
    tol: float = _hyp(1.5, "px", "distance within which edge points and arcs lie on an ellipse")
    max_normal_angle: float = _hyp(30.0, "deg", "largest angle between an edge gradient and the "
                                   "ellipse normal")
    min_seed_turning: float = _hyp(20.0, "deg", "an arc starts a hypothesis only if its normal turns "
                                   "this much ...")
    min_seed_points: int = _hyp(12, "count", "... and it has this many points")
    seed_axis: float = _hyp(0.5, "ratio", "a seed's own ellipse needs a semi-minor axis of only "
                            "this times min_axis")
    max_hypotheses: int = _hyp(200, "count", "at most this many single-arc hypotheses (the longest arcs)")
    grow_agreement: float = _hyp(0.25, "fraction", "an arc joins a growing hypothesis when this "
                                 "fraction of its samples lie on the conic")
    grow_rounds: int = _hyp(6, "count", "rounds of growing")
    grow_trials: int = _hyp(4, "count", "where adding all agreeing arcs fails, this many are tried alone")
    band_nsig: float = _hyp(0.0, "sigmas", "growing candidates may also lie within this many stds of "
                            "the conic's curve band (0: off)")
    merge_ratio: float = _hyp(2.0, "ratio", "a union of arcs passes the merge test with an RMS of at most "
                              "this times the arcs' pooled RMS ...")
    merge_floor: float = _hyp(0.1, "px", "... plus this in quadrature")
    group_within: float = _hyp(0.9, "fraction", "... and this fraction of its points within tol")
    group_fit_points: int = _hyp(300, "count", "points per group in the merge-test fits")
    max_pairs: int = _hyp(200, "count", "at most this many arc pairs start hypotheses (pass 2; 0: off)")
    pair_gap: float = _hyp(45.0, "deg", "the two arcs of a pair lie at least this far apart on their "
                           "ellipse")
    pair_turning: float = _hyp(5.0, "deg", "arcs turning at least this much take part in the pairs")
    pair_std: float = _hyp(0.15, "ratio", "a pair's ellipse has centre and semi-axis stds of at most "
                           "this times its semi-minor axis")
    pair_points: int = _hyp(8, "count", "arcs shorter than min_seed_points but of this many points pair "
                            "too (0: off)")
    max_pair_arcs: int = _hyp(250, "count", "at most this many arcs take part in the pairs")
    pair_fit_points: int = _hyp(60, "count", "points per arc in the pair union fits")
    adj_residual: float = _hyp(0.12, "px", "pass 3 (adjacent arcs) reports only fits within this RMS")
    reconsider: float = _hyp(0.5, "fraction", "pass 2b: detections below this support release their "
                             "arcs to new pairs (0: off)")
    reconsider_share: float = _hyp(0.5, "fraction", "a new ellipse explains a released one when it holds "
                                   "this fraction of its points ...")
    reconsider_gain: float = _hyp(1.5, "ratio", "... and replaces it with this times its support ...")
    reconsider_subset: float = _hyp(0.8, "fraction", "... or when it holds this fraction of its points "
                                    "(0: off)")
    reconsider_pairs: int = _hyp(32, "count", "pass 2b grows at most this many pairs")
    reconsider_avoid: float = _hyp(0.15, "ratio", "pass 2b does not accept ellipses within this relative "
                                   "size of the released ones")
    loc_factor: float = _hyp(1.2247, "ratio", "noise-limited images: localization noise = this * sigma "
                             "* gradient noise / |gradient|")
    loc_pool: float = _hyp(1.0, "ratio", "noise-limited images: the pooled RMS is at least this times "
                           "the localization noise")
    loc_residual: float = _hyp(2.0, "ratio", "noise-limited images: the residual limit is at least this "
                               "times the localization noise")
    loc_adj: float = _hyp(1.5, "ratio", "noise-limited images: adj_residual is at least this times the "
                          "localization noise")
    # ----------------------------------------------------------------- evidence
    min_support: float = _evid(0.2, "fraction", "smallest fraction of the perimeter covered by edge "
                               "points (0.25: a 90-degree arc of a circle)")
    support_prefilter: float = _evid(0.7, "ratio", "hypotheses below this times min_support skip the "
                                     "final fits")
    pair_bridge: float = _evid(0.4, "fraction", "a pair's ellipse needs edge points over this fraction of "
                               "a gap between its arcs")
    pair_short_bridge: float = _evid(0.8, "fraction", "... this fraction for a pair with a short arc")
    bridge_margin: float = _evid(2.0, "px", "the bridge test ignores the ellipse within this of the "
                                 "image border (< 0: all counts)")
    bridge_inside: float = _evid(0.15, "fraction", "a gap less than this much inside the image is open")
    occluded_bridge: float = _evid(0.8, "fraction", "a gap explained by edges and occlusion for this "
                                   "fraction counts as covered (> 1: off)")
    occluded_dist: float = _evid(2.0, "sigmas", "occlusion test: the arcs' intensities are read this "
                                 "many edge sigmas inside and outside")
    occluded_gap_dist: float = _evid(1.0, "sigmas", "... and the gap's this many edge sigmas")
    occluded_edge: float = _evid(0.3, "ratio", "an occluded bin has no edge: its two samples differ by "
                                 "less than this times the contrast ...")
    occluded_diff: float = _evid(0.5, "ratio", "... and their mean differs from the ellipse and its "
                                 "surroundings by more than this times the contrast")
    occluded_support: float = _evid(0.25, "fraction", "occlusion counts only for ellipses this well "
                                    "covered")
    max_claimed: float = _evid(0.5, "fraction", "an ellipse with more of its points in better ones is "
                               "not reported")
    # ----------------------------------------------------------------- refinement
    method: str = _refine("fns", "name", "conic method of the final fit (any geomfit.METHODS conic "
                          "method)")
    max_residual: float = _refine(0.45, "px", "largest RMS Sampson distance of an ellipse's edge points")
    min_axis: float = _refine(6.0, "px", "smallest semi-minor axis reported")
    max_axis: Any = _refine(None, "px", "largest semi-major axis reported (None: twice the image "
                            "diagonal)")
    min_axis_ratio: float = _refine(0.12, "ratio", "thinner ellipses (b / a below this) are not reported")
    gather_arc_fraction: float = _refine(0.6, "fraction", "an arc's points are gathered only if this "
                                         "fraction of the arc lies on the ellipse")
    gather_unbiased: bool = _refine(True, "flag", "the gathered points' merge test may also pass on "
                                    "points moved by the curvature bias")
    gather_nsig: float = _refine(3.0, "sigmas", "the second gather takes points within this many times "
                                 "the first fit's RMS ...")
    gather_min_tol: float = _refine(0.75, "px", "... but at least this (and at most tol)")
    regather: float = _refine(1.1, "ratio", "the fit is gathered again and kept when that set has this "
                              "times the points (0: off) ...")
    regather_rise: float = _refine(1.2, "ratio", "... and an RMS at most this times the first ...")
    regather_floor: float = _refine(0.15, "px", "... or at most this")
    regather_arc_fraction: float = _refine(0.25, "fraction", "gather_arc_fraction of the second gather")
    regather_trim: bool = _refine(True, "flag", "a failing second gather is retried without its outliers")
    regather_keep: float = _refine(0.9, "fraction", "... and keeps this fraction of the first set")
    regather_shift: float = _refine(0.1, "ratio", "... when its centre and semi-axes move by at most this "
                                    "times the semi-major axis")
    trim_nsig: float = _refine(3.0, "sigmas", "the reported fit leaves out residuals beyond this many "
                               "robust stds (0: off) ...")
    trim_floor: float = _refine(0.2, "px", "... and beyond this")
    trim_keep: float = _refine(0.8, "fraction", "... unless fewer than this fraction of the points remain")
    trim_shift: float = _refine(0.25, "ratio", "a trimmed fit below min_support that moved more than this "
                                "of its size is dropped")
    interference_sigmas: float = _refine(3.0, "sigmas", "points with a foreign edge within this many edge "
                                         "sigmas are left out of the reported fit (0: off) ...")
    foreign_dist: float = _refine(1.0, "px", "... foreign: an edge pixel farther than this off the ellipse")
    interference_keep: float = _refine(0.5, "fraction", "... as long as this fraction of points and "
                                       "support remain")
    max_rel_std: float = _refine(0.5, "ratio", "fits with a semi-axis std above this times the semi-axis "
                                 "are not reported (0: off)")
    # ----------------------------------------------------------------- merge
    merge_fragments: bool = _merge(True, "flag", "detections that are pieces of one ellipse are merged")
    merge_screen: float = _merge(1.5, "ratio", "only unions whose HyperLS RMS is within this times the "
                                 "merge limit get the optimal fit")
    stroke_sigmas: float = _merge(4.5, "sigmas", "concentric detections of opposite polarity this many "
                                  "edge sigmas apart are one drawn line (0: off)")
    duplicate_rel: float = _merge(0.06, "ratio", "ellipses within this relative size of a reported one "
                                  "are duplicates")
    # ----------------------------------------------------------------- fine pass
    fine: bool = _fine(True, "flag", "also detect at fine_scale * sigma the ellipses whose edges merge "
                       "with another edge at sigma")
    fine_scale: float = _fine(2.0 / 3.0, "ratio", "smoothing of the fine pass relative to sigma (0: off)")
    fine_support: float = _fine(0.38, "fraction", "a fine-pass ellipse needs this support ...")
    fine_residual: float = _fine(0.2, "px", "... this RMS at most ...")
    fine_rel_std: float = _fine(0.15, "ratio", "... and semi-axis stds of at most this times the semi-axes")
    fine_support_pinned: float = _fine(0.25, "fraction", "a pinned fine-pass ellipse needs only this "
                                       "support ...")
    fine_pinned: float = _fine(0.01, "ratio", "... pinned: semi-axis stds at most this times the "
                               "semi-axes ...")
    fine_pinned_length: float = _fine(100.0, "px", "... and at least this much perimeter covered")
    fine_support_wide: float = _fine(0.6, "fraction", "a pinned one with this support may have an RMS "
                                     "up to fine_residual_wide")
    fine_residual_wide: float = _fine(0.3, "px", "RMS limit of such a pinned, well supported one")
    fine_duplicate: float = _fine(0.1, "ratio", "fine-pass ellipses within this relative size of a "
                                  "found one are duplicates")
    fine_explained: float = _fine(0.5, "fraction", "fine-pass ellipses with this fraction of their "
                                  "points on found ones are dropped")
    # ----------------------------------------------------------------- bounds
    max_ellipses: Any = _bounds(None, "count", "report at most this many (best supported first; None: all)")
    max_pair_tests: int = _bounds(250_000, "count", "budget of arc-pair convexity tests per pass; beyond "
                                  "it only the longest arcs pair, with a DetectorBudgetWarning")
    max_pair_fits: int = _bounds(50_000, "count", "budget of arc-pair union fits per pass; beyond it the "
                                 "pairs with the most points, with a DetectorBudgetWarning")
    chunk: int = _bounds(4096, "count", "candidates per chunk in the batched tests (bounds memory)")
    overlap_pixels: int = _bounds(2_500_000, "count", "images up to this many pixels compute the fine "
                                  "pass's edges, chains and arcs in a second thread while the main scale "
                                  "runs (the same result, sooner; 0: one thread)")

    # ----------------------------------------------------------------- methods
    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            unit = f.metadata["unit"]
            if f.name == "noise":
                ok = v is None or v == "auto" or (isinstance(v, (int, float)) and not isinstance(v, bool)
                                                  and math.isfinite(v) and v >= 0)
                if not ok:
                    raise InvalidParameterError(
                        f"noise must be a non-negative number, 'auto' or None, got {v!r}")
                continue
            if f.name in ("max_axis", "max_ellipses") and v is None:
                continue
            if unit == "flag":
                if not isinstance(v, (bool,)) and v not in (0, 1):
                    raise InvalidParameterError(f"{f.name} must be True or False, got {v!r}")
                continue
            if unit == "name":
                if not isinstance(v, str):
                    raise InvalidParameterError(f"{f.name} must be a string, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InvalidParameterError(f"{f.name} must be a number ({unit}), got {v!r}")
            if not math.isfinite(v):
                raise InvalidParameterError(f"{f.name} must be finite, got {v!r}")
            if unit == "count" and v != int(v):
                raise InvalidParameterError(f"{f.name} must be an integer count, got {v!r}")
        positive = ("sigma", "tol", "min_axis", "chunk", "arc_samples", "max_pair_tests", "max_pair_fits",
                    "grow_rounds")
        for name in positive:
            if not getattr(self, name) > 0:
                raise InvalidParameterError(f"{name} must be positive, got {getattr(self, name)!r}")
        for name in ("low", "high", "min_support", "max_residual", "min_axis_ratio", "overlap_pixels"):
            if getattr(self, name) < 0:
                raise InvalidParameterError(f"{name} must be non-negative, got {getattr(self, name)!r}")
        if self.max_axis is not None and not (isinstance(self.max_axis, (int, float))
                                              and not isinstance(self.max_axis, bool) and self.max_axis > 0):
            raise InvalidParameterError(f"max_axis must be a positive number of pixels or None, "
                                        f"got {self.max_axis!r}")
        if self.max_axis is not None and self.max_axis < self.min_axis:
            raise InvalidParameterError(f"min_axis ({self.min_axis}) must not exceed max_axis "
                                        f"({self.max_axis})")
        if self.max_ellipses is not None and not (isinstance(self.max_ellipses, int)
                                                  and not isinstance(self.max_ellipses, bool)
                                                  and self.max_ellipses >= 0):
            raise InvalidParameterError(f"max_ellipses must be a non-negative integer or None, "
                                        f"got {self.max_ellipses!r}")
        if not 0 <= self.max_normal_angle <= 90:
            raise InvalidParameterError(f"max_normal_angle must be in [0, 90] degrees, "
                                        f"got {self.max_normal_angle!r}")
        if self.min_support > 1:
            raise InvalidParameterError(f"min_support must be in [0, 1], got {self.min_support!r}")
        if self.low > self.high:
            raise InvalidParameterError(f"low ({self.low}) must not exceed high ({self.high})")

    def replace(self, **changes) -> DetectorParams:
        """A copy with ``changes`` (unknown names raise :class:`InvalidParameterError`)."""
        check_names(changes)
        return dataclasses.replace(self, **changes)

    @classmethod
    def unit(cls, name: str) -> str:
        """The unit of the field ``name``."""
        return _FIELDS[name].metadata["unit"]

    @classmethod
    def describe(cls, name: str) -> str:
        """The one-line meaning of the field ``name``."""
        return _FIELDS[name].metadata["doc"]

    def changed(self) -> dict:
        """The fields that differ from the defaults."""
        ref = DetectorParams()
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) != getattr(ref, f.name)}


_FIELDS = {f.name: f for f in dataclasses.fields(DetectorParams)}


def check_names(changes: dict) -> None:
    """Raise :class:`InvalidParameterError` for names that are not fields."""
    bad = sorted(set(changes) - set(_FIELDS))
    if bad:
        import difflib

        hints = []
        for b in bad:
            close = difflib.get_close_matches(b, list(_FIELDS), n=1)
            hints.append(f"{b!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise InvalidParameterError(f"unknown detector parameter(s): {', '.join(hints)}; "
                                    f"see geomfit.image.DetectorParams")


def knob_table() -> str:
    """The fields as a text table: stage, name, default, unit, meaning."""
    lines = []
    stage = None
    for f in dataclasses.fields(DetectorParams):
        if f.metadata["stage"] != stage:
            stage = f.metadata["stage"]
            lines.append(f"{stage}:")
        lines.append(f"    {f.name} = {f.default!r} [{f.metadata['unit']}]: {f.metadata['doc']}")
    return "\n".join(lines)


DetectorParams.__doc__ += "\n    Fields (default [unit]: meaning)\n    --------------------------------\n" + "\n".join(
    "    " + line for line in knob_table().splitlines()) + "\n"
