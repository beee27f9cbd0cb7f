"""The detector as a list of stages (:func:`run`), at one scale (:func:`detect_at`) and
at the finer scale (:func:`fine_pass`).

In: a gray image and :class:`~geomfit.image.detect.params.DetectorParams`.  Out: the
detected ellipses and the edges and arcs of the main scale.
"""

from __future__ import annotations

import copy

import numpy as np

from ..edges import EdgePoints, edge_points
from .arcs import Arcs, find_arcs, measure_arcs
from .chains import find_chains
from .context import Scale
from .evidence import explained
from .merge import similar
from .params import DetectorParams
from .passes import grow_and_fit

__all__ = ["run", "detect_at", "fine_pass", "resolved"]


def resolved(p: DetectorParams, shape: tuple[int, int]) -> DetectorParams:
    """``p`` with ``max_axis`` a number (None: twice the diagonal of an image of ``shape``)."""
    if p.max_axis is not None:
        return p
    q = copy.copy(p)
    object.__setattr__(q, "max_axis", 2.0 * float(np.hypot(*shape)))
    return q


def contrast_gain(gray: np.ndarray, p: DetectorParams) -> float:
    """The factor of the hysteresis thresholds: ``min(1, (p99 - p1) / contrast_ref)`` of
    the gray levels (1 where ``contrast_ref`` is 0, ``noise`` is None or the image empty):
    a dimmed image gives the ellipses of the original."""
    if p.contrast_ref > 0 and p.noise is not None and gray.size:  # (None: thresholds as given)
        lo_p, hi_p = np.percentile(gray[::2, ::2], [1.0, 99.0])
        return min(1.0, float(hi_p - lo_p) / p.contrast_ref)
    return 1.0


def run(gray: np.ndarray, p: DetectorParams, keep: bool = True) -> tuple[list, EdgePoints | None, Arcs | None]:
    """Detect the ellipses of ``gray`` (a float image in [0, 1]).

    1. edges, chains, arcs, hypotheses, evidence, refinement and merge at ``sigma``
       (:func:`detect_at`), with the hysteresis thresholds scaled by the image's
       contrast (:func:`contrast_gain`);
    2. fits that do not determine their size dropped (``max_rel_std``);
    3. (``fine``, not in noise-limited images) the same at ``fine_scale * sigma`` on the
       edge points no ellipse explains (:func:`fine_pass`);
    4. ordered by covered perimeter, at most ``max_ellipses``.

    Returns the ellipses and the edge points and arcs of step 1 (None, None with
    ``keep=False``: they are let go before the finer scale, which lowers the peak memory of
    a large image by their size).
    """
    p = resolved(p, gray.shape)
    low, high = p.low, p.high
    gain = contrast_gain(gray, p)
    if gain > 0:
        low, high = low * gain, high * gain
    ref_high = p.high if p.noise_ref else None
    if isinstance(p.noise, str):  # ("auto": estimated once for both scales)
        from ..edges import noise_level

        q = copy.copy(p)
        object.__setattr__(q, "noise", noise_level(np.asarray(gray, dtype=float)))
        p = q
    ep, arcs, found = detect_at(gray, p, p.sigma, low, high, ref_high=ref_high)
    if p.max_rel_std > 0:  # fits that do not determine the ellipse's size
        found = [e for e in found if not (np.asarray(e.std[2:4]) > p.max_rel_std * e.semi_axes).any()]
    noise_limited = ep.grad_noise != 0
    if not keep:
        ep = arcs = None
    if p.fine and p.fine_scale > 0 and not noise_limited:
        found = found + fine_pass(gray, found, p, p.sigma * p.fine_scale, low, high)
        found.sort(key=lambda e: -e.support * e.perimeter)
    if p.max_ellipses is not None:
        found = found[: int(p.max_ellipses)]
    return found, ep, arcs


def detect_at(gray, p: DetectorParams, sigma: float, low: float, high: float, preclaim=None, join=True,
              ref_high=None):
    """Edges at scale ``sigma`` (thresholds ``low``, ``high``), their chains and arcs, and
    the ellipses the passes accept (:func:`~.passes.grow_and_fit`); ``preclaim(ep)``
    gives the edge points already explained (the fine pass), ``join=False`` leaves out
    the third pass (adjacent arcs).  Returns ``ep, arcs, found``."""
    ep = edge_points(gray, sigma=sigma, low=low, high=high, border=p.edge_border, noise=p.noise,
                     limited_above=ref_high, noise_low=p.noise_low, noise_high=p.noise_high,
                     blur_k=p.blur_k, blur_min_points=p.blur_min_points)
    chains = find_chains(ep, p, join=join)
    arcs = find_arcs(ep, chains.pieces, p)
    if not arcs.index:
        return ep, arcs, []
    S = Scale(ep=ep, arcs=measure_arcs(ep, arcs, p), p=p,
              cosmin=float(np.cos(np.deg2rad(p.max_normal_angle))), sigma=sigma)
    found = grow_and_fit(S, joined=chains.joined, preclaimed=None if preclaim is None else preclaim(ep))
    return ep, arcs, found


def fine_pass(gray, found, p: DetectorParams, fine_sigma: float, low: float, high: float) -> list:
    """Ellipses found at the finer scale ``fine_sigma`` that the detection at ``sigma``
    missed (an edge 2-4 px from a neighbouring edge merges with it at ``sigma``).

    The edge points of the finer scale that lie on the ellipses ``found`` start claimed
    and start no hypothesis; the rest is detected as at ``sigma`` (without the third
    pass).  A fine-scale ellipse is reported only when it is well determined and well
    supported (``fine_support``, or ``fine_support_pinned`` with ``fine_pinned`` and
    ``fine_pinned_length``; ``fine_residual``, or ``fine_residual_wide`` for a pinned one
    with ``fine_support_wide``; ``fine_rel_std``: a finer scale sees more texture) and is
    not one of ``found`` again (``fine_duplicate``, ``fine_explained``)."""
    tol, cosmin = p.tol, float(np.cos(np.deg2rad(p.max_normal_angle)))
    _, _, extra = detect_at(gray, p, fine_sigma, low, high,
                            preclaim=lambda ep: explained(found, ep.xy, ep.normal, tol, cosmin), join=False)
    out: list = []
    for e in extra:
        rel = float(np.max(np.asarray(e.std[2:4]) / e.semi_axes))
        pinned = rel <= p.fine_pinned and e.support * e.perimeter >= p.fine_pinned_length
        if rel > p.fine_rel_std or (e.residual > p.fine_residual and not (
            pinned and e.support >= p.fine_support_wide and e.residual <= p.fine_residual_wide
        )):
            continue
        if e.support < p.fine_support and not (e.support >= p.fine_support_pinned and pinned):
            continue
        if any(similar(e.center, e.semi_axes, f, p.fine_duplicate) for f in found + out):
            continue
        if explained(found + out, e.points, None, tol, 0.0).mean() >= p.fine_explained:
            continue
        out.append(e)
    return out
