"""What the stages after the arcs share about one scale of one image: the edge points,
the measured arcs, the settings, and the bookkeeping of the passes (which detections are
provisional, which points each detection gathered)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

from .conics import BoxQuery, RingQuery

if TYPE_CHECKING:  # pragma: no cover
    from ..edges import EdgePoints
    from .arcs import ArcSet
    from .params import DetectorParams

__all__ = ["Scale"]


@dataclass
class Scale:
    """One scale of the detection.

    Attributes
    ----------
    ep : EdgePoints
    arcs : ArcSet
    p : DetectorParams
        The settings, ``max_axis`` resolved to a number.
    cosmin : float
        ``cos(max_normal_angle)``.
    sigma : float
        The edge detector's smoothing at this scale (pixels).
    provisional : set of int
        ``id()`` of detections reported only as possible second sides of a drawn line.
    owned : list of (n,) int arrays
        The gathered points of each accepted detection, in order.
    avoid : list of DetectedEllipse
        Ellipses not to accept again (pass 2b).
    """

    ep: EdgePoints
    arcs: ArcSet
    p: DetectorParams
    cosmin: float
    sigma: float
    provisional: set = field(default_factory=set)
    owned: list = field(default_factory=list)
    avoid: list[Any] = field(default_factory=list)

    @cached_property
    def arc_bounds(self) -> dict:
        """:func:`~.hypotheses.arc_bounds` of the arcs' samples (once per scale)."""
        from .hypotheses import arc_bounds

        return arc_bounds(self.arcs.sx, self.arcs.sn)

    @cached_property
    def arc_points(self) -> tuple:
        """``(flat, off)``: the arcs' edge-point indices one arc after the other and the
        offsets of each arc in them (A + 1,)."""
        import numpy as np

        index = self.arcs.arcs.index
        sizes = np.array([g.size for g in index], dtype=np.int64)
        off = np.zeros(len(index) + 1, dtype=np.int64)
        np.cumsum(sizes, out=off[1:])
        flat = np.concatenate(index) if index else np.zeros(0, dtype=np.int64)
        return flat, off

    @cached_property
    def queries(self) -> tuple[BoxQuery, RingQuery]:
        """The box and ring queries of the edge points (built once per scale)."""
        return BoxQuery(self.ep.xy), RingQuery(self.ep.xy)
