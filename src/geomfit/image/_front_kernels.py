"""The detector's front end (edges, arcs) in single native calls
(native/include/geomfit/image/front.hpp, native/front_bindings.cpp), each with its NumPy
reference.

* :func:`edge_front`: gradient, magnitude, non-maximum suppression, hysteresis and the
  sub-pixel positions of :func:`geomfit.image.edges.edge_points` (reference
  :func:`edge_front_numpy`).
* :func:`arc_pieces`: the normal angles, arclengths and the split into arcs of every
  chain of :func:`geomfit.image.detect.arcs.split_arcs` (its NumPy code, per chain, is
  the reference).
* :func:`edge_chains`: the chains of :func:`geomfit.image.detect.chains.edge_chains` with
  the work over the edge pixels only (reference
  :func:`geomfit.image.detect.chains.edge_chains_numpy`).
* :func:`join_walk`: the joins of :func:`geomfit.image.detect.chains.join_chains` (closest
  end pairs first) and the walk along each group of joined chains (its Python loop is
  the reference).
* :func:`chain_turnings`: the total turning of the normal along each chain (reference
  :func:`chain_turnings_numpy`).

Each function runs the compiled kernel when the extension has it and the detector's
kernels are on (:func:`geomfit.image._kernels.set_native`, ``GEOMFIT_IMAGE_NATIVE``), else
its reference (or returns None where the caller holds the reference); both give the same
arrays, bitwise (``tests/image/test_front_kernels.py``).
"""

from __future__ import annotations

import numpy as np

from . import _kernels, _ndi

__all__ = ["edge_front", "edge_front_numpy", "arc_pieces", "chain_turnings", "chain_turnings_numpy", "join_walk", "edge_chains"]


def _mod(name: str):
    mod = _kernels.native()
    return mod if mod is not None and hasattr(mod, name) else None


def _flat(chains: list) -> tuple[np.ndarray, np.ndarray]:
    """The chains' indices one after the other (int64) and their offsets (C + 1)."""
    off = np.zeros(len(chains) + 1, dtype=np.int64)
    if not chains:
        return np.zeros(0, dtype=np.int64), off
    off[1:] = np.cumsum([c.size for c in chains])
    return np.ascontiguousarray(np.concatenate(chains), dtype=np.int64), off


def angles(normal: np.ndarray) -> np.ndarray:
    """(M,) the angle ``arctan2(ny, nx)`` of each unit normal."""
    return np.ascontiguousarray(np.arctan2(normal[:, 1], normal[:, 0]))


def edge_front_numpy(g: np.ndarray, sigma: float, low: float, high: float, border: int):
    """The edge stage of :func:`geomfit.image.edges.edge_points` after the thresholds:
    ``(smooth, kept)`` with ``smooth`` the image smoothed by the Gaussian of ``sigma`` and
    ``kept`` None (no edge pixel) or ``(r, c, m0, nx, ny, mp, mm, x, y)``: the pixels of
    :func:`geomfit.image.edges.nms_hysteresis` and their sub-pixel positions (the
    parabola's peak through ``mm, m0, mp`` along the normal, at most half a pixel off)."""
    # (the filters of the gradient and of the smoothed image, the smoothing along the
    # rows shared: the same arrays as three gaussian_filter calls)
    rows = _ndi.gaussian_filter1d(g, sigma, 0, 0)
    gx = _ndi.gaussian_filter1d(rows, sigma, 1, 1)
    smooth = _ndi.gaussian_filter1d(rows, sigma, 0, 1)
    del rows  # (the image-sized arrays go as soon as they are used: peak memory)
    gy = _ndi.gaussian_filter1d(_ndi.gaussian_filter1d(g, sigma, 1, 0), sigma, 0, 1)
    mag = np.hypot(gx, gy)
    kept = _kernels.nms_hysteresis(mag, gx, gy, low, high, border)
    del mag, gx, gy
    if kept is None:
        return smooth, None
    r, c, m0, nx, ny, mp, mm = kept
    den = mm - 2.0 * m0 + mp
    with np.errstate(divide="ignore", invalid="ignore"):
        delta = np.where(den < 0, 0.5 * (mm - mp) / den, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    return smooth, (r, c, m0, nx, ny, mp, mm, c + delta * nx, r + delta * ny)


def edge_front(g: np.ndarray, sigma: float, low: float, high: float, border: int):
    """:func:`edge_front_numpy` of a 2-D image in one native call where it can (``border``
    >= 1), else the reference."""
    mod = _mod("edge_front")
    if mod is None or border < 1 or g.ndim != 2:
        return edge_front_numpy(g, sigma, low, high, border)
    radius = int(4.0 * float(sigma) + 0.5)
    k0 = np.ascontiguousarray(_ndi.gaussian_kernel1d(sigma, 0, radius)[::-1])
    k1 = np.ascontiguousarray(_ndi.gaussian_kernel1d(sigma, 1, radius)[::-1])
    g = np.ascontiguousarray(g, dtype=np.float64)
    # (the output and the working arrays from NumPy's allocator: huge pages for large
    # images, fewer page faults; the working arrays go when the call returns)
    smooth = np.empty_like(g)
    work = [np.empty_like(g) for _ in range(3)]
    r, c, m0, nx, ny, mp, mm, x, y = mod.edge_front(g, k0, k1, float(low), float(high), int(border), smooth, *work,
                                                   np.empty(2 * g.size, dtype=np.uint8))
    del work
    return smooth, ((r, c, m0, nx, ny, mp, mm, x, y) if r.size else None)


def arc_pieces(ep, chains: list, min_radius: float, max_reversal: float, window: int, min_points: int,
               rev: np.ndarray, smooth: np.ndarray, phi_smooth: float):
    """The arcs of :func:`geomfit.image.detect.arcs.split_arcs` in one native call:
    ``(chain, start, stop, turning, length)`` arrays, one entry per arc (by chain, pieces
    in order), for the ``chains`` (each >= ``min_points``) with reversal limits ``rev``
    (nan: ``max_reversal``) and the angles of the chains ``smooth`` smoothed by a Gaussian
    of ``phi_smooth`` points.  None when the kernel is off, ``window`` < 1 or a value is
    not finite: the caller runs the NumPy code (its reference)."""
    mod = _mod("arc_pieces")
    if mod is None or window < 1:
        return None
    idx, off = _flat(chains)
    sm = np.ascontiguousarray(np.asarray(smooth, dtype=bool) & (phi_smooth > 0), dtype=np.uint8)
    if sm.any():
        radius = int(4.0 * float(phi_smooth) + 0.5)
        ks = np.ascontiguousarray(_ndi.gaussian_kernel1d(phi_smooth, 0, radius)[::-1])
    else:
        ks = np.ones(1)
    return mod.arc_pieces(idx, off, angles(ep.normal), np.ascontiguousarray(ep.xy, dtype=np.float64),
                          np.ascontiguousarray(rev, dtype=np.float64), sm, ks, 1.0 / min_radius, float(max_reversal),
                          int(window), int(min_points))


def chain_turnings_numpy(normal: np.ndarray, chains: list) -> list[float]:
    """Total turning (radians) of the normal along each chain: ``|phi[-1] - phi[0]|`` of
    its unwrapped angle."""
    out = []
    for ch in chains:
        nrm = normal[ch]
        phi = np.unwrap(np.arctan2(nrm[:, 1], nrm[:, 0]))
        out.append(abs(float(phi[-1] - phi[0])) if ch.size else 0.0)
    return out


def chain_turnings(normal: np.ndarray, chains: list) -> list[float] | None:
    """:func:`chain_turnings_numpy` in one native call (None when the kernel is off: the
    caller runs its NumPy code)."""
    mod = _mod("chain_turnings")
    if mod is None:
        return None
    if not chains:
        return []
    idx, off = _flat(chains)
    return mod.chain_turnings(idx, off, angles(normal)).tolist()


def join_walk(chains: list, p: np.ndarray, q: np.ndarray, dist: np.ndarray, min_length: int) -> list | None:
    """The joined chains of :func:`geomfit.image.detect.chains.join_chains` from its
    candidate end pairs ``(p, q)`` (ends ``2 c``, ``2 c + 1`` of chain ``c``; of different
    chains) at distances ``dist``, in one native call; None when the kernel is off or a
    distance is not finite (the caller runs its Python loop)."""
    mod = _mod("join_walk")
    if mod is None or not np.isfinite(dist).all():
        return None
    idx, off = _flat(chains)
    flat, bounds = mod.join_walk(idx, off, np.ascontiguousarray(p, dtype=np.int64),
                                 np.ascontiguousarray(q, dtype=np.int64), np.ascontiguousarray(dist, dtype=np.float64),
                                 int(min_length))
    b = bounds.tolist()
    return [flat[b[k]:b[k + 1]] for k in range(len(b) - 1)]


def edge_chains(rc: np.ndarray, normal: np.ndarray, shape: tuple[int, int], cosmax: float,
                min_length: int) -> list[np.ndarray] | None:
    """The chains of :func:`geomfit.image.detect.chains.edge_chains` for edge pixels in
    raster order (as :func:`geomfit.image.edges.edge_points` gives them), over the edge
    pixels only; None when the kernel is off or the pixels are not in raster order (the
    caller runs the other kernel or the NumPy code)."""
    mod = _mod("front_edge_chains")
    if mod is None:
        return None
    out = mod.front_edge_chains(np.ascontiguousarray(rc, dtype=np.int64).reshape(-1, 2),
                                np.ascontiguousarray(normal, dtype=np.float64).reshape(-1, 2),
                                int(shape[0]), int(shape[1]), float(cosmax), int(min_length))
    if out is None:
        return None
    nodes, off = out
    b = off.tolist()
    return [nodes[b[k]:b[k + 1]] for k in range(len(b) - 1)]
