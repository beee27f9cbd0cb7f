"""The detector's loops in native code (``geomfit._core``, native/image_bindings.cpp), each
with the NumPy code it replaces kept as its reference.

Each function here runs the compiled kernel when the extension is there and has it, else
the NumPy reference; both give the same arrays (bitwise: the same operations in the same
order; ``tests/image/test_image_kernels.py`` compares them on synthetic scenes,
photographs and random images).  :func:`set_native` (or ``GEOMFIT_IMAGE_NATIVE=0`` in the
environment) turns the kernels off, to time or check the references.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["native", "set_native", "correlate1d", "diff_medians", "nms_hysteresis", "edge_chains", "split_arcs", "padded", "padded_flat", "merge_test", "pairs_within", "on_conic", "on_conic_at", "interfered", "ellipses_of", "agreement_near", "ring_many",
           "convex_pairs"]

_enabled = os.environ.get("GEOMFIT_IMAGE_NATIVE", "1").strip().lower() not in ("0", "false", "no", "off")
_mod = None
_tried = False


def native():
    """The compiled module when it has the detector's kernels and they are on, else None."""
    global _mod, _tried
    if not _enabled:
        return None
    if not _tried:
        _tried = True
        try:
            from .._native import core

            mod = core()
        except ImportError:
            mod = None
        _mod = mod if mod is not None and hasattr(mod, "edge_nms") else None
    return _mod


def set_native(on: bool) -> bool:
    """Use the native kernels (True) or the NumPy references (False); returns the previous
    setting."""
    global _enabled
    was, _enabled = _enabled, bool(on)
    return was


def _c(a: np.ndarray, dtype) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=dtype)


def correlate1d(a: np.ndarray, weights: np.ndarray, sym: int, axis: int) -> np.ndarray | None:
    """:func:`geomfit.image._ndi.correlate1d_nearest` of a 2-D float image natively (None
    when the kernel is off: the caller runs the NumPy code)."""
    mod = native()
    if mod is None or a.ndim != 2:
        return None
    return mod.correlate1d(_c(a, np.float64), _c(weights, np.float64), int(sym), int(axis))


def diff_medians(g: np.ndarray) -> tuple | None:
    """The two medians of :func:`geomfit.image.edges.noise_level` of a 2-D image ``(median
    of the finite neighbour differences, median of their absolute deviations)``, ``()``
    when no difference is finite; None when the kernel is off."""
    mod = native()
    if mod is None:
        return None
    out = mod.diff_medians(_c(g, np.float64))
    return () if out is None else out


def _f64(a) -> np.ndarray:
    """``a`` as float64, strides kept (a copy only for another dtype)."""
    return np.asarray(a, dtype=np.float64)


def nms_hysteresis(mag: np.ndarray, gx: np.ndarray, gy: np.ndarray, low: float, high: float,
                   border: int):
    """:func:`geomfit.image.edges.nms_hysteresis` (the same arrays), natively when it can."""
    mod = native()
    if mod is None or border < 1:
        from .edges import nms_hysteresis as reference

        return reference(mag, gx, gy, low, high, border)
    out = mod.edge_nms(_c(mag, np.float64), _c(gx, np.float64), _c(gy, np.float64), float(low), float(high),
                       int(border))
    return out if out[0].size else None


def edge_chains(rc: np.ndarray, normal: np.ndarray, shape: tuple[int, int], cosmax: float,
                min_length: int) -> list[np.ndarray] | None:
    """The chains of :func:`geomfit.image.detect.chains.edge_chains` natively (None when
    the kernel is off or missing: the caller runs the NumPy code)."""
    mod = native()
    if mod is None:
        return None
    nodes, off = mod.edge_chains(_c(rc, np.int64).reshape(-1, 2), _c(normal, np.float64).reshape(-1, 2),
                                 int(shape[0]), int(shape[1]), float(cosmax), int(min_length))
    return [nodes[a:b] for a, b in zip(off[:-1].tolist(), off[1:].tolist())]


def on_conic(u, px, py, nx, ny, tol, cosmin: float, f0: float) -> np.ndarray | None:
    """:func:`geomfit.image.detect.conics.on_conic` natively, for ``u`` (6, P) and the four
    point arrays of one shape (K, P), (P,) or (M, 1) (None otherwise, or when the kernel is
    off: the caller runs the NumPy code)."""
    mod = native()
    if mod is None or not isinstance(u, np.ndarray) or u.ndim != 2 or u.shape[0] != 6:
        return None
    shape = np.shape(px)
    if not (np.shape(py) == np.shape(nx) == np.shape(ny) == shape):
        return None
    p = u.shape[1]
    if shape == (p,) or (len(shape) == 2 and shape[1] == p):
        k = 1 if len(shape) == 1 else shape[0]
        sr, sc, out_shape = p, 1, shape
    elif len(shape) == 2 and shape[1] == 1:
        k, sr, sc, out_shape = shape[0], 1, 0, (shape[0], p)
    else:
        return None
    t = np.broadcast_to(np.asarray(tol, dtype=np.float64), (p,))
    # (1-D views are passed with their strides; 2-D ones flattened, a copy only when not
    # contiguous)
    flat = [_f64(a) if np.ndim(a) == 1 else _c(a, np.float64).reshape(-1) for a in (px, py, nx, ny)]
    out = mod.on_conic(_f64(u), *flat, k, sr, sc, _c(t, np.float64), float(cosmin), float(f0))
    return out.reshape(out_shape)


def on_conic_at(u, tol, which, idx, xy, normal, cosmin: float, f0: float) -> np.ndarray | None:
    """:func:`geomfit.image.detect.conics.on_conic_at` natively, for ``u`` (G, 6), ``tol``
    (G,) and points ``xy``, ``normal`` (M, 2) (None when the kernel is off or missing: the
    caller runs the NumPy code)."""
    mod = native()
    if mod is None or not hasattr(mod, "on_conic_at"):
        return None
    return mod.on_conic_at(_c(u, np.float64).reshape(-1, 6), _c(tol, np.float64).reshape(-1),
                           _c(which, np.int64).reshape(-1), _c(idx, np.int64).reshape(-1),
                           _c(xy, np.float64).reshape(-1, 2), _c(normal, np.float64).reshape(-1, 2),
                           float(cosmin), float(f0))


def interfered(u, pts, xy, radius: float, foreign_dist: float, f0: float) -> np.ndarray | None:
    """:func:`geomfit.image.detect.evidence.interfered` natively (the same booleans; None
    when the kernel is off or missing, or for non-finite points or radius: the caller runs
    the NumPy code)."""
    mod = native()
    if mod is None or not hasattr(mod, "interfered"):
        return None
    return mod.interfered(_c(u, np.float64).reshape(6), _c(pts, np.float64).reshape(-1, 2),
                          _c(xy, np.float64).reshape(-1, 2), float(radius), float(foreign_dist), float(f0))


def split_arcs(profiles: list, min_radius: float, max_reversal: float, window: int,
               min_points: int) -> list | None:
    """The pieces ``[(start, stop), ...]`` of :func:`geomfit.image.detect.arcs._split_one`
    for each ``(chain, phi, s, simple, rev)`` of ``profiles`` (rev nan: ``max_reversal``),
    natively in one call; None when the kernel is off, ``window`` < 1 or a value is not
    finite (the caller runs the NumPy code)."""
    mod = native()
    if mod is None or window < 1:
        return None
    if not profiles:
        return []
    phi = np.concatenate([pr[1] for pr in profiles])
    s = np.concatenate([pr[2] for pr in profiles])
    if not (np.isfinite(phi).all() and np.isfinite(s).all()):
        return None
    off = np.zeros(len(profiles) + 1, dtype=np.int64)
    off[1:] = np.cumsum([pr[1].size for pr in profiles])
    rev = np.array([max_reversal if np.isnan(pr[4]) else float(pr[4]) for pr in profiles], dtype=np.float64)
    chain, start, stop = mod.split_arcs(_c(phi, np.float64), _c(s, np.float64), off, rev, 1.0 / min_radius,
                                        int(window), int(min_points))
    out: list = [[] for _ in profiles]
    for c, a, b in zip(chain.tolist(), start.tolist(), stop.tolist()):
        out[c].append((a, b))
    return out


def padded(groups: list, xy: np.ndarray, max_points: int | None):
    """:func:`geomfit.image.detect.fits.padded` natively (None when the kernel is off or
    there are no groups: the caller runs the NumPy code)."""
    mod = native()
    if mod is None or not groups:
        return None
    sizes = np.array([g.size for g in groups], dtype=np.int64)
    return padded_flat(np.concatenate(groups), sizes, xy, max_points)


def padded_flat(flat: np.ndarray, sizes: np.ndarray, xy: np.ndarray, max_points: int | None,
                lmax: int | None = None):
    """:func:`padded` of the groups given as their indices one after the other ``flat``
    and their ``sizes`` (G,) (None when the kernel is off or there are no groups); ``lmax``:
    the batch's width when it is to be wider than its longest group (the width of a
    larger batch these groups are part of: the same rows, so the same fits)."""
    mod = native()
    if mod is None or not sizes.size:
        return None
    sizes = _c(sizes, np.int64)
    mp = -1 if max_points is None else int(max_points)
    n_sel = sizes if mp < 0 else np.minimum(sizes, mp)
    lmax = max(int(n_sel.max(initial=0)), 5, 0 if lmax is None else int(lmax))
    return mod.padded(_c(flat, np.int64), sizes, _c(xy, np.float64).reshape(-1, 2), mp, lmax)


def merge_test(groups: list, xy: np.ndarray, max_points: int | None, pooled: np.ndarray, loc: np.ndarray,
               params, f0: float):
    """The merge test of :func:`geomfit.image.detect.fits.check_groups` natively (its padded
    batch, HyperLS fit, RMS, fraction within ``tol``, limit and the conics' validity in one
    call): ``ok, u, rms / limit`` of the groups, or None when the kernel is off, there are
    no groups or a conic's norm overflows (the caller runs the NumPy code).  ``params``:
    tol, group_within, min_axis, max_axis, merge_ratio, merge_floor, loc_pool,
    loc_residual, max_residual."""
    if not groups:
        return None
    sizes = np.array([g.size for g in groups], dtype=np.int64)
    out = merge_test_flat(np.concatenate(groups), sizes, xy, max_points, pooled, loc, params, f0)
    return None if out is None else out[:3]


def merge_test_flat(flat: np.ndarray, sizes: np.ndarray, xy: np.ndarray, max_points: int | None,
                    pooled: np.ndarray, loc: np.ndarray, params, f0: float, want_cov: bool = False):
    """:func:`merge_test` of the groups given as their indices one after the other
    ``flat`` and their ``sizes`` (G,): ``ok, u, rms / limit, status`` (``status`` (G,) the
    fits' :class:`geomfit.errors.Status` codes), with ``want_cov`` also ``sigma`` (G,) (the
    fits' ``sigma``) and the ``normalized_cov`` (K, 6, 6) of the K groups where ``ok``, in
    their order; or None (as :func:`merge_test`)."""
    mod = native()
    if mod is None or not sizes.size or not hasattr(mod, "merge_test"):
        return None
    sizes = _c(sizes, np.int64)
    mp = -1 if max_points is None else int(max_points)
    n_sel = sizes if mp < 0 else np.minimum(sizes, mp)
    lmax = max(int(n_sel.max(initial=0)), 5)
    return mod.merge_test(_c(flat, np.int64), sizes, _c(xy, np.float64).reshape(-1, 2), mp, lmax,
                          _c(pooled, np.float64).reshape(-1), _c(loc, np.float64).reshape(-1),
                          np.array(params, dtype=np.float64), 2, float(f0), bool(want_cov))


def pairs_within(xy: np.ndarray, queries: np.ndarray | None, r: float):
    """:func:`geomfit.image._ndi.pairs_within` natively (None when the kernel is off, or
    for non-finite points or more than ~1e12 cells a side: the caller runs the NumPy
    code)."""
    mod = native()
    if mod is None:
        return None
    xy = _c(xy, np.float64).reshape(-1, 2)
    qs = None if queries is None else _c(queries, np.float64).reshape(-1, 2)
    both = xy if qs is None else np.concatenate([xy, qs])
    if not np.isfinite(both).all() or float(np.ptp(both, axis=0).max()) / float(r) > 1e12:
        return None
    return mod.pairs_within(xy, qs, float(r))


def ellipses_of(u: np.ndarray, f0: float):
    """``geomfit.models.conic.conic_to_ellipse`` of conics ``u`` (G, 6), non-finite
    entries read as 0 (:func:`geomfit.image.detect.conics.ellipses_of`), natively but for
    the angle's arctangent and wrap (NumPy's); None when the kernel is off or a norm
    overflows (the caller runs the NumPy code)."""
    mod = native()
    if mod is None or u.ndim != 2 or u.shape[1] != 6:
        return None
    out = mod.conic_geometry(_c(u, np.float64), float(f0))
    if out is None:
        return None
    from ..models.conic import wrap_angle

    kind, center, semi, y2, x2 = out
    with np.errstate(all="ignore"):
        angle = wrap_angle(0.5 * np.arctan2(y2, x2) + np.pi / 2)
    angle = np.where(kind == _ELLIPSE, angle, np.nan)
    return center.reshape(-1, 2), semi.reshape(-1, 2), angle, kind


_ELLIPSE = 0  # (ConicType.ELLIPSE, checked in tests/image/test_image_kernels.py)


def agreement_near(cc, half, ell, ca, sa, ea, ec, bs, r_lo, r_hi, u, pre: dict, tol: float, cosmin: float,
                   f0: float) -> np.ndarray | None:
    """The (S, A) fractions of :func:`geomfit.image.detect.hypotheses.agreement_near`
    natively, from its per-conic arrays (centres ``cc``, box half-sides ``half``,
    ``ell``, the ring's ``cos``, ``sin``, semi-axes ``ea``, ``ec``, ``bs`` and bounds) and
    the arcs' bounds ``pre`` (:func:`~geomfit.image.detect.hypotheses.arc_bounds`); None
    when the kernel is off."""
    mod = native()
    if mod is None:
        return None
    d = [_c(a, np.float64) for a in (cc[:, 0], cc[:, 1], half)]
    rest = [_c(np.broadcast_to(a, half.shape), np.float64) for a in (ca, sa, ea, ec, bs, r_lo, r_hi)]
    arcs = [_c(pre[k], np.float64) for k in ("lo", "hi", "m", "rho", "sxx", "sxy", "snx", "sny")]
    return mod.agreement_near(*d, _c(ell, np.bool_), *rest, _c(np.asarray(u).T, np.float64), *arcs, float(tol),
                              float(cosmin), float(f0))


def ring_many(ring, centers, semis, angles, tols, on=None):
    """:meth:`geomfit.image.detect.conics.RingQuery.many` natively: ``(which, idx)``
    (None when the kernel is off or there is no ellipse: the caller runs the NumPy code).
    The angles' cosines and sines are NumPy's, of the whole array (the per-ellipse NumPy
    code takes them one by one: the same values wherever NumPy's cos and sin are the C
    library's; elsewhere within an ulp, which the query's margin covers)."""
    mod = native()
    if mod is None or len(centers) == 0:
        return None
    ang = np.asarray(angles, dtype=np.float64).reshape(-1)
    with np.errstate(invalid="ignore"):
        ct, st = np.cos(ang), np.sin(ang)
    return mod.ring_many(_c(ring.cx, np.float64), _c(ring.cy, np.float64), _c(ring.cells, np.int64),
                         _c(ring.start, np.int64), _c(ring.order, np.int64), float(ring.half),
                         _c(centers, np.float64).reshape(-1, 2), _c(semis, np.float64).reshape(-1, 2), _c(ct, np.float64),
                         _c(st, np.float64), _c(np.broadcast_to(np.asarray(tols, dtype=np.float64), ang.shape), np.float64),
                         int(ring.nx), float(ring.lo[0]), float(ring.lo[1]), float(ring.cell),
                         *((None, None, None, None, 0.0, 0.0) if on is None else _on_args(*on)))


def _on_args(u, tol, xy, normal, cosmin, f0):
    """The on-conic arguments of ``ring_many`` (:meth:`RingQuery.many_on_conic`)."""
    return (_c(u, np.float64).reshape(-1, 6), _c(tol, np.float64).reshape(-1), _c(xy, np.float64).reshape(-1, 2),
            _c(normal, np.float64).reshape(-1, 2), float(cosmin), float(f0))


def convex_pairs(x: np.ndarray, nin: np.ndarray, ii: np.ndarray, jj: np.ndarray, tol: float) -> np.ndarray | None:
    """:func:`geomfit.image.detect.hypotheses.convex_pairs` natively (the same booleans;
    None when the kernel is off or missing)."""
    mod = native()
    if mod is None or not hasattr(mod, "convex_pairs") or x.ndim != 3 or x.shape[1] < 2:
        return None
    return mod.convex_pairs(_c(x, np.float64), _c(nin, np.float64), _c(ii, np.int64).reshape(-1),
                            _c(jj, np.int64).reshape(-1), float(tol))


def bridge(center, semi, angle: float, nbins: int, pa, pb, pts, shape, smooth, sigma: float, p,
           need) -> float | None:
    """:func:`geomfit.image.detect.evidence.bridge_numpy` natively (the same value; None
    when the kernel is off or missing)."""
    mod = native()
    if mod is None or not hasattr(mod, "bridge") or not 1 <= nbins <= 2**26:
        return None
    h, w = (-1, -1) if shape is None else (int(shape[0]), int(shape[1]))
    sm = None if smooth is None else _c(smooth, np.float64)
    if sm is not None and (sm.ndim != 2 or sm.size == 0):
        return None
    settings = np.array([p.bridge_margin, p.bridge_inside, p.occluded_bridge, p.occluded_dist, p.occluded_gap_dist,
                         p.occluded_edge, p.occluded_diff, p.occluded_support], dtype=np.float64)
    return mod.bridge(float(center[0]), float(center[1]), float(semi[0]), float(semi[1]), float(angle), int(nbins),
                      _c(pa, np.float64).reshape(-1, 2), _c(pb, np.float64).reshape(-1, 2),
                      _c(pts, np.float64).reshape(-1, 2), h, w, sm, float(sigma), settings,
                      float("nan") if need is None else float(need))
