"""The few image operations of the edge detector, in numpy alone.

Importing any SciPy subpackage costs 0.5-1 s on a cold start (SciPy's array-API layer
imports ``numpy.f2py`` and ``numpy.testing``); the detector needs only Gaussian
(derivative) filters, bilinear sampling, 8-connected labelling and the ordering of
path-shaped graphs, so a cold ``geomfit detect`` imports no SciPy at all.  The filters
follow ``scipy.ndimage`` exactly (same kernels, same symmetric summation order: the
results are bitwise equal, ``tests/image/test_image.py`` checks them against SciPy).
"""

from __future__ import annotations

import numpy as np

from . import _kernels


def gaussian_kernel1d(sigma: float, order: int, radius: int) -> np.ndarray:
    """``scipy.ndimage``'s 1-D Gaussian (derivative) kernel: ``exp(-x^2 / 2 sigma^2)``
    normalized to unit sum, times the polynomial of the ``order``-th derivative."""
    x = np.arange(-radius, radius + 1)
    sigma2 = sigma * sigma
    phi = np.exp(-0.5 / sigma2 * x**2)
    phi = phi / phi.sum()
    if order == 0:
        return phi
    rng = np.arange(order + 1)
    q = np.zeros(order + 1)
    q[0] = 1
    qd = np.diag(rng[1:], 1) + np.diag(np.ones(order) / -sigma2, -1)
    for _ in range(order):
        q = qd.dot(q)
    return (x[:, None] ** rng).dot(q) * phi


def correlate1d_nearest(a: np.ndarray, weights: np.ndarray, axis: int) -> np.ndarray:
    """``scipy.ndimage.correlate1d(a, weights, axis, mode="nearest")`` for an odd-length
    symmetric or antisymmetric ``weights`` (SciPy's summation order: the centre tap, then
    the pairs of taps from the outermost in)."""
    a = np.asarray(a, dtype=float)
    size1 = weights.size // 2
    if weights.size % 2 == 0:
        raise ValueError("odd-length weights only")
    sym = 1 if np.all(weights[::-1] == weights) else (-1 if np.all(weights[::-1] == -weights) else 0)
    if sym == 0:
        raise ValueError("symmetric or antisymmetric weights only")
    if a.ndim == 2:  # (the native kernel: the same sums in the same order)
        fast = _kernels.correlate1d(a, weights, sym, axis % 2)
        if fast is not None:
            return fast
    a = np.moveaxis(a, axis, -1)
    n = a.shape[-1]
    pad = np.concatenate([np.repeat(a[..., :1], size1, -1), a, np.repeat(a[..., -1:], size1, -1)], -1)
    out = pad[..., size1 : size1 + n] * weights[size1]
    for k in range(size1, 0, -1):  # j = -k: (iline[-k] +- iline[k]) * w[size1 - k]
        left = pad[..., size1 - k : size1 - k + n]
        right = pad[..., size1 + k : size1 + k + n]
        out += ((left + right) if sym > 0 else (left - right)) * weights[size1 - k]
    return np.moveaxis(out, -1, axis)


def gaussian_filter1d(a: np.ndarray, sigma: float, order: int = 0, axis: int = -1,
                      truncate: float = 4.0) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter1d(a, sigma, axis, order, mode="nearest")``."""
    radius = int(truncate * float(sigma) + 0.5)
    return correlate1d_nearest(a, gaussian_kernel1d(sigma, order, radius)[::-1], axis)


def gaussian_filter(a: np.ndarray, sigma: float, order: tuple[int, ...]) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(a, sigma, order, mode="nearest")`` (one ``sigma``
    for every axis; the axes filtered in turn, as SciPy does)."""
    out = np.asarray(a, dtype=float)
    for axis, o in enumerate(order):
        out = gaussian_filter1d(out, sigma, o, axis)
    return out


def bilinear_nearest(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``img`` sampled at ``(rows, cols)`` by bilinear interpolation, the border replicated
    outside (``scipy.ndimage.map_coordinates(img, [rows, cols], order=1,
    mode="nearest")``)."""
    h, w = img.shape
    r0 = np.floor(rows)
    c0 = np.floor(cols)
    tr, tc = rows - r0, cols - c0
    r0 = r0.astype(np.int64)
    c0 = c0.astype(np.int64)
    ra, rb = np.clip(r0, 0, h - 1), np.clip(r0 + 1, 0, h - 1)
    ca, cb = np.clip(c0, 0, w - 1), np.clip(c0 + 1, 0, w - 1)
    wr0, wc0 = 1 - tr, 1 - tc
    flat = np.ascontiguousarray(img).ravel()  # (flat indices: 2-3x faster than img[ra, ca])
    ra, rb = ra * w, rb * w
    # (SciPy's order of the four products and sums: bitwise equal)
    return flat[ra + ca] * wr0 * wc0 + flat[ra + cb] * wr0 * tc + flat[rb + ca] * tr * wc0 + flat[rb + cb] * tr * tc


def components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(n,) component label of each node of the undirected graph with edges ``(i, j)``:
    the smallest node index of its component (hooking to the smaller root and pointer
    jumping, vectorized; O(log n) rounds for the paths and blobs of edge maps)."""
    f = np.arange(n)
    if i.size == 0:
        return f
    while True:
        fi, fj = f[i], f[j]
        lo = np.minimum(fi, fj)
        g = f.copy()
        np.minimum.at(g, fi, lo)
        np.minimum.at(g, fj, lo)
        while True:  # shortcut to the roots
            gg = g[g]
            if np.array_equal(gg, g):
                break
            g = gg
        if np.array_equal(g, f):
            return f
        f = g


def label8(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected labels of a boolean image: ``(labels, count)`` with 0 for the
    background and 1..count numbered by first pixel in raster order (as
    ``scipy.ndimage.label(mask, np.ones((3, 3)))``)."""
    h, w = mask.shape
    idx = np.full((h + 2, w + 2), -1, dtype=np.int64)
    r, c = np.nonzero(mask)
    n = r.size
    lab = np.zeros((h, w), dtype=np.int64)
    if n == 0:
        return lab, 0
    idx[r + 1, c + 1] = np.arange(n)
    ii, jj = [], []
    for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1)):
        nb = idx[r + 1 + dr, c + 1 + dc]
        ok = nb >= 0
        ii.append(np.flatnonzero(ok))
        jj.append(nb[ok])
    root = components(n, np.concatenate(ii), np.concatenate(jj))
    uniq, inv = np.unique(root, return_inverse=True)  # roots are first pixels: raster order
    lab[r, c] = inv + 1
    return lab, int(uniq.size)


def pairs_within(xy: np.ndarray, r: float, queries: np.ndarray | None = None):
    """Index pairs ``(q, p)`` with ``|queries[q] - xy[p]| <= r`` (all of them; ``queries``
    None: the pairs ``q < p`` of ``xy`` itself, as ``cKDTree.query_pairs``), by a grid of
    cells of side ``r``; sorted by ``(q, p)``."""
    self_pairs = queries is None
    qs = xy if self_pairs else queries
    empty = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if len(xy) == 0 or len(qs) == 0 or not r > 0:
        return empty
    fast = _kernels.pairs_within(xy, queries, r)  # (the native kernel: the same pairs)
    if fast is not None:
        return fast
    lo = np.minimum(xy.min(0), qs.min(0))
    cell = float(r)
    cxy = np.floor((xy - lo) / cell).astype(np.int64)
    cq = np.floor((qs - lo) / cell).astype(np.int64)
    ny = int(max(cxy[:, 1].max(), cq[:, 1].max())) + 3
    key = (cxy[:, 0] + 1) * ny + (cxy[:, 1] + 1)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    qi, pj = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            k = (cq[:, 0] + 1 + dx) * ny + (cq[:, 1] + 1 + dy)
            a = np.searchsorted(skey, k, side="left")
            b = np.searchsorted(skey, k, side="right")
            n = b - a
            q = np.repeat(np.arange(len(qs)), n)
            p = order[np.repeat(a - np.cumsum(n) + n, n) + np.arange(int(n.sum()))]
            qi.append(q)
            pj.append(p)
    q, p = np.concatenate(qi), np.concatenate(pj)
    d = qs[q] - xy[p]
    keep = np.hypot(d[:, 0], d[:, 1]) <= r
    if self_pairs:
        keep &= q < p
    q, p = q[keep], p[keep]
    srt = np.lexsort((p, q))
    return q[srt], p[srt]


def path_order(n: int, i: np.ndarray, j: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Hop distance of every node from the nearest of ``seeds`` in the undirected graph
    with edges ``(i, j)`` whose nodes have degree <= 2 (``inf`` where unreachable): the
    positions along paths started at their seeds (a breadth-first search of all paths at
    once)."""
    dist = np.full(n, np.inf)
    nbr = np.full((n, 2), -1, dtype=np.int64)
    if i.size:
        ends = np.concatenate([i, j])
        other = np.concatenate([j, i])
        srt = np.argsort(ends, kind="stable")
        ends, other = ends[srt], other[srt]
        first = np.ones(ends.size, dtype=bool)
        first[1:] = ends[1:] != ends[:-1]
        slot = np.arange(ends.size) - np.maximum.accumulate(np.where(first, np.arange(ends.size), 0))
        if slot.max(initial=0) > 1:
            raise ValueError("path_order needs nodes of degree <= 2")
        nbr[ends, slot] = other
    front = np.unique(np.asarray(seeds, dtype=np.int64))
    dist[front] = 0.0
    d = 0.0
    while front.size:
        d += 1.0
        nxt = nbr[front].ravel()
        nxt = nxt[nxt >= 0]
        nxt = np.unique(nxt[~np.isfinite(dist[nxt])])
        dist[nxt] = d
        front = nxt
    return dist
