"""The detector as a list of stages (:func:`run`): at one scale the front (edges,
chains, measured arcs: :func:`scale_front`) and the back (hypotheses, evidence,
refinement and merge: :func:`scale_back`), and :func:`fine_pass` the finer scale.

In: a gray image and :class:`~geomfit.image.detect.params.DetectorParams`.  Out: the
detected ellipses and the edges and arcs of the main scale.

The finer scale's front does not depend on what the main scale finds (only its back
does, through the points already explained), so for images of up to
``overlap_pixels`` its edge stage (one native call that releases the GIL) runs in a
second thread while the main scale runs; the result is the same as one after the
other (its chains and arcs, Python, stay in the main thread: in the second one they
contend for the GIL).
"""

from __future__ import annotations

import copy
import os
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..edges import EdgePoints, edge_points, gradient_noise
from .arcs import Arcs, ArcSet, find_arcs, measure_arcs
from .chains import Chains, find_chains
from .context import Scale
from .evidence import explained
from .merge import similar
from .params import DetectorParams
from .passes import grow_and_fit

__all__ = ["run", "scale_edges", "scale_front", "scale_back", "fine_pass", "resolved", "Front",
           "one_thread"]

#: set in worker processes that already use every core (:func:`one_thread`)
_ONE_THREAD = False


def one_thread() -> None:
    """Detect in this process's thread only (the initializer of
    :func:`geomfit.image.many.parallel_map`'s workers, which already fill the cores)."""
    global _ONE_THREAD
    _ONE_THREAD = True


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


class _Background:
    """``fn(*args)`` in a thread of its own; :meth:`result` waits for it (and raises what
    it raised).  A plain thread per call, not a pool: a pool's idle thread does not
    survive a fork, and its bookkeeping does."""

    def __init__(self, fn, *args):
        self._out: Any = None
        self._err: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True)
        self._thread.start()

    def _run(self, fn, args) -> None:
        try:
            self._out = fn(*args)
        except BaseException as err:  # (handed to the waiting thread)
            self._err = err

    def result(self):
        self._thread.join()
        if self._err is not None:
            raise self._err
        return self._out


@dataclass
class Front:
    """The front of one scale: its edge points, chains, arcs and (None without arcs) the
    measured arcs."""

    ep: EdgePoints
    chains: Chains
    arcs: Arcs
    measured: ArcSet | None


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
       (:func:`scale_front`, :func:`scale_back`), with the hysteresis thresholds scaled
       by the image's contrast (:func:`contrast_gain`); meanwhile, where step 3 will run
       and the image has at most ``overlap_pixels``, the edge points of the finer scale
       in a second thread;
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
    fine_sigma = p.sigma * p.fine_scale
    wants_fine = p.fine and p.fine_scale > 0
    pending = None
    if (wants_fine and gray.size <= p.overlap_pixels and not _ONE_THREAD and _cores() > 1
            and not (p.noise is not None and gradient_noise(p.noise, p.sigma, high, p.noise_high, ref_high))):
        # (not noise-limited, as the main scale's edge points will say: the fine pass runs)
        pending = _Background(scale_edges, gray, p, fine_sigma, low, high)
    main = scale_front(gray, p, p.sigma, low, high, ref_high=ref_high)
    fine = wants_fine and main.ep.grad_noise == 0
    found = scale_back(main, p, p.sigma)
    if p.max_rel_std > 0:  # fits that do not determine the ellipse's size
        found = [e for e in found if not (np.asarray(e.std[2:4]) > p.max_rel_std * e.semi_axes).any()]
    ep, arcs = (main.ep, main.arcs) if keep else (None, None)
    del main
    if fine:
        front = scale_front(gray, p, fine_sigma, low, high, False, ep=None if pending is None else pending.result())
        found = found + fine_pass(gray, found, p, fine_sigma, low, high, front=front)
        found.sort(key=lambda e: -e.support * e.perimeter)
    elif pending is not None:
        pending.result()  # (not needed after all; its errors are raised all the same)
    if p.max_ellipses is not None:
        found = found[: int(p.max_ellipses)]
    return found, ep, arcs


def scale_edges(gray, p: DetectorParams, sigma: float, low: float, high: float, ref_high=None) -> EdgePoints:
    """The edge points at scale ``sigma`` (thresholds ``low``, ``high``)."""
    return edge_points(gray, sigma=sigma, low=low, high=high, border=p.edge_border, noise=p.noise,
                       limited_above=ref_high, noise_low=p.noise_low, noise_high=p.noise_high,
                       blur_k=p.blur_k, blur_min_points=p.blur_min_points)


def scale_front(gray, p: DetectorParams, sigma: float, low: float, high: float, join: bool = True,
                ref_high=None, ep: EdgePoints | None = None) -> Front:
    """Edges at scale ``sigma`` (:func:`scale_edges`; ``ep``: already computed), their
    chains (``join=False`` leaves out the joined chains of the third pass) and arcs,
    measured."""
    if ep is None:
        ep = scale_edges(gray, p, sigma, low, high, ref_high)
    chains = find_chains(ep, p, join=join)
    arcs = find_arcs(ep, chains.pieces, p)
    return Front(ep, chains, arcs, measure_arcs(ep, arcs, p) if arcs.index else None)


def scale_back(front: Front, p: DetectorParams, sigma: float, preclaim=None) -> list:
    """The ellipses the passes accept (:func:`~.passes.grow_and_fit`) on the arcs of
    ``front``; ``preclaim(ep)`` gives the edge points already explained (the fine pass)."""
    if front.measured is None:
        return []
    S = Scale(ep=front.ep, arcs=front.measured, p=p, cosmin=float(np.cos(np.deg2rad(p.max_normal_angle))),
              sigma=sigma)
    return grow_and_fit(S, joined=front.chains.joined,
                        preclaimed=None if preclaim is None else preclaim(front.ep))


def fine_pass(gray, found, p: DetectorParams, fine_sigma: float, low: float, high: float,
              front: Front | None = None) -> list:
    """Ellipses found at the finer scale ``fine_sigma`` that the detection at ``sigma``
    missed (an edge 2-4 px from a neighbouring edge merges with it at ``sigma``).

    The edge points of the finer scale that lie on the ellipses ``found`` start claimed
    and start no hypothesis; the rest is detected as at ``sigma`` (without the third
    pass; ``front``: that scale's :func:`scale_front`, if already computed).  A fine-scale ellipse is reported only when it is well determined and well
    supported (``fine_support``, or ``fine_support_pinned`` with ``fine_pinned`` and
    ``fine_pinned_length``; ``fine_residual``, or ``fine_residual_wide`` for a pinned one
    with ``fine_support_wide``; ``fine_rel_std``: a finer scale sees more texture) and is
    not one of ``found`` again (``fine_duplicate``, ``fine_explained``)."""
    tol, cosmin = p.tol, float(np.cos(np.deg2rad(p.max_normal_angle)))
    if front is None:
        front = scale_front(gray, p, fine_sigma, low, high, join=False)
    extra = scale_back(front, p, fine_sigma, preclaim=lambda ep: explained(found, ep.xy, ep.normal, tol, cosmin))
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
