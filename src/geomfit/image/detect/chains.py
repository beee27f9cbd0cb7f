"""Stage 2, chains: edge pixels linked into ordered chains, and chains joined across
junction gaps.

In: :class:`~geomfit.image.edges.EdgePoints`.  Out: :class:`Chains`: ``pieces`` (ordered
index arrays, each a simple curve: junction pixels cut out, loops opened) and, for the
detector's third pass, ``joined`` (the pieces joined end to end across the gaps that the
cut-out junction pixels left on smooth edges).

* :func:`edge_chains`: 8-neighbour links between edge pixels whose gradient directions
  agree; diagonal links that short-cut an L-corner are dropped, junction pixels (three or
  more links) are cut out, loops are opened, and each chain is ordered along the curve
  (one breadth-first search of all chains at once).
* :func:`join_chains`: chain ends that continue each other across a small gap (the joins
  and the walk along each group in one native call where there is one,
  :func:`geomfit.image._front_kernels.join_walk`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import _front_kernels, _kernels, _ndi

if TYPE_CHECKING:  # pragma: no cover
    from ..edges import EdgePoints
    from .params import DetectorParams

__all__ = ["Chains", "find_chains", "edge_chains", "edge_chains_numpy", "join_chains"]


@dataclass(frozen=True)
class Chains:
    """The chains of one image: ``pieces`` (at least ``min(join_min, min_arc_points)``
    pixels when joining, else ``min_arc_points``) and ``joined`` (None when not joining)."""

    pieces: list
    joined: list | None = None


def find_chains(ep: EdgePoints, p: DetectorParams, join: bool = True) -> Chains:
    """The chains of ``ep`` and (``join`` and ``p.join_gap`` > 0) their joins."""
    join = join and p.join_gap > 0
    pieces = edge_chains(ep, max_angle=np.deg2rad(p.link_angle),
                         min_length=min(p.join_min, p.min_arc_points) if join else p.min_arc_points)
    joined = None
    if join:
        joined = join_chains(ep, pieces, max_gap=p.join_gap, max_angle=np.deg2rad(p.join_angle),
                             min_length=p.min_arc_points)
    return Chains(pieces, joined)


def _links(ep: EdgePoints, max_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Accepted 8-neighbour links ``(i, j)`` between edge pixels (each once)."""
    h, w = ep.shape
    m = len(ep)
    idx = np.full((h + 2, w + 2), -1, dtype=np.int64)  # padded index image
    r, c = ep.rc[:, 0] + 1, ep.rc[:, 1] + 1
    idx[r, c] = np.arange(m)
    cosmax = np.cos(max_angle)
    acc = {}
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        j = idx[r + dr, c + dc]
        ok = j >= 0
        jj = np.where(ok, j, 0)
        nj = ep.normal[jj]
        dot = ep.normal[:, 0] * nj[:, 0] + ep.normal[:, 1] * nj[:, 1]
        # the link must run along the edge, not across it (parallel double edges)
        off = np.array([dc, dr], dtype=float) / np.hypot(dr, dc)
        along = np.abs(ep.normal @ off) < 0.92
        ok &= (dot >= cosmax) & along
        grid = np.zeros((h + 2, w + 2), dtype=bool)
        grid[r[ok], c[ok]] = True
        acc[(dr, dc)] = grid
    hz, vt, d1, d2 = acc[(0, 1)], acc[(1, 0)], acc[(1, 1)], acc[(1, -1)]
    # drop diagonal links that short-cut an L-shaped pair of orthogonal links
    sh = np.zeros_like(hz)
    # d1 (r,c)-(r+1,c+1): corners (r,c+1) [hz(r,c) & vt(r,c+1)] and (r+1,c) [vt(r,c) & hz(r+1,c)]
    sh[:-1, :-1] = (hz[:-1, :-1] & vt[:-1, 1:]) | (vt[:-1, :-1] & hz[1:, :-1])
    d1 = d1 & ~sh
    sh = np.zeros_like(hz)
    # d2 (r,c)-(r+1,c-1): corners (r,c-1) [hz(r,c-1) & vt(r,c-1)] and (r+1,c) [vt(r,c) & hz(r+1,c-1)]
    sh[:-1, 1:] = (hz[:-1, :-1] & vt[:-1, :-1]) | (vt[:-1, 1:] & hz[1:, :-1])
    d2 = d2 & ~sh
    ii, jj = [], []
    for grid, (dr, dc) in ((hz, (0, 1)), (vt, (1, 0)), (d1, (1, 1)), (d2, (1, -1))):
        rr, cc = np.nonzero(grid)
        ii.append(idx[rr, cc])
        jj.append(idx[rr + dr, cc + dc])
    return np.concatenate(ii), np.concatenate(jj)


def edge_chains(ep: EdgePoints, max_angle: float = np.deg2rad(35.0), min_length: int = 6) -> list[np.ndarray]:
    """Ordered chains of edge-pixel indices (each a simple curve, ``>= min_length`` pixels).

    Parameters
    ----------
    ep : EdgePoints
    max_angle : float
        Largest angle (radians) between the gradient directions of linked neighbours.
    min_length : int
        Shorter chains are dropped.

    The native kernel over the edge pixels (:func:`geomfit.image._front_kernels.edge_chains`,
    pixels in raster order) or over the image (:func:`geomfit.image._kernels.edge_chains`)
    when there is one, else :func:`edge_chains_numpy` (the same chains).
    """
    if len(ep) == 0:
        return []
    fast = _front_kernels.edge_chains(ep.rc, ep.normal, ep.shape, np.cos(max_angle), min_length)
    if fast is None:  # (pixels not in raster order, or the front-end kernels off)
        fast = _kernels.edge_chains(ep.rc, ep.normal, ep.shape, np.cos(max_angle), min_length)
    return fast if fast is not None else edge_chains_numpy(ep, max_angle, min_length)


def edge_chains_numpy(ep: EdgePoints, max_angle: float = np.deg2rad(35.0), min_length: int = 6) -> list[np.ndarray]:
    """:func:`edge_chains` in NumPy (the reference of the native kernel)."""
    m = len(ep)
    if m == 0:
        return []
    i, j = _links(ep, max_angle)
    deg = np.bincount(i, minlength=m) + np.bincount(j, minlength=m)
    junction = deg >= 3
    ok = ~junction[i] & ~junction[j]
    i, j = i[ok], j[ok]
    _, lab = np.unique(_ndi.components(m, i, j), return_inverse=True)  # numbered by first node
    ncomp = int(lab.max(initial=-1)) + 1
    deg = np.bincount(i, minlength=m) + np.bincount(j, minlength=m)
    # seed of each component: an end (degree 1) if it has one, else its first node (a loop)
    order = np.lexsort((deg != 1, lab))  # per component: degree-1 nodes first
    first = np.ones(order.size, dtype=bool)
    first[1:] = lab[order[1:]] != lab[order[:-1]]
    seeds = order[first]
    comp_size = np.bincount(lab, minlength=ncomp)
    loops = seeds[(deg[seeds] == 2)]
    if loops.size:
        # open each loop: cut the first link of its seed
        is_loop_seed = np.zeros(m, dtype=bool)
        is_loop_seed[loops] = True
        hit = is_loop_seed[i] | is_loop_seed[j]
        owner = np.where(is_loop_seed[i], i, j)
        cut = np.zeros(i.size, dtype=bool)
        hit_idx = np.flatnonzero(hit)
        _, firsts = np.unique(owner[hit_idx], return_index=True)
        cut[hit_idx[firsts]] = True
        i, j = i[~cut], j[~cut]
    big = seeds[comp_size[lab[seeds]] >= min_length]
    if big.size == 0:
        return []
    dist = _ndi.path_order(m, i, j, big)
    sel = np.isfinite(dist) & (comp_size[lab] >= min_length)
    nodes = np.flatnonzero(sel)
    key = np.lexsort((dist[nodes], lab[nodes]))
    nodes = nodes[key]
    cut = np.flatnonzero(np.diff(lab[nodes])) + 1
    bounds = np.concatenate([[0], cut, [nodes.size]])
    long_ = np.flatnonzero(np.diff(bounds) >= min_length)  # (only the kept chains are sliced)
    return [nodes[bounds[k]:bounds[k + 1]] for k in long_.tolist()]


def _end_tangent(xy: np.ndarray, k: int) -> np.ndarray:
    """Unit direction out of the end of an ordered point run.

    Parameters
    ----------
    xy : (n, 2) float
        Ordered points.
    k : int
        The direction runs from the ``k``-th point from the end (or the first point) to
        the end point.

    Returns
    -------
    (2,) float
        Unit vector (zero for a run of coincident points).
    """
    d = xy[-1] - xy[-1 - min(k, xy.shape[0] - 1)]
    n = np.hypot(*d)
    return d / n if n > 0 else d


def _chain_ends(ep: EdgePoints, chains: list[np.ndarray], k: int):
    """(2 C, 2) positions, outward unit tangents (:func:`_end_tangent` of each end) and
    normals of the chains' ends: row 2 c the start of chain c (pointing backwards), 2 c + 1
    its end; all chains at once (the same values as the per-chain code)."""
    sizes = np.array([ch.size for ch in chains], dtype=np.int64)
    flat = np.concatenate(chains)
    first = np.cumsum(sizes) - sizes
    last = first + sizes - 1
    back = np.minimum(k, sizes - 1)
    ends = np.stack([flat[first], flat[last]], 1).reshape(-1)  # (2 C,): start, end, start, ...
    inner = np.stack([flat[first + back], flat[last - back]], 1).reshape(-1)
    pos = ep.xy[ends]
    d = pos - ep.xy[inner]
    n = np.hypot(d[:, 0], d[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        tan = np.where((n > 0)[:, None], d / n[:, None], d)
    return pos, tan, ep.normal[ends]


def join_chains(
    ep: EdgePoints,
    chains: list[np.ndarray],
    max_gap: float = 3.0,
    max_angle: float = np.deg2rad(35.0),
    max_offset: float = 1.0,
    min_length: int = 6,
    tangent_points: int = 4,
) -> list[np.ndarray]:
    """Join chains end to end across the small gaps left by cut-out junction pixels.

    :func:`edge_chains` cuts out every pixel with three or more links; on a smooth edge a
    pixel doubled by noise or by the staircase of a digital curve does that too, so one
    smooth curve can end as several chains separated by 1-3 px.  Two chain ends are
    joined when they are within ``max_gap`` pixels, their edge normals agree within
    ``max_angle`` (same polarity), each end's outward tangent points at the other end
    (the gap leaves each chain's last tangent line by at most ``max_offset`` pixels) and
    the two tangents are antiparallel within ``max_angle``.  Each end joins at most one
    other end (closest first); loops are not closed.  Joined curves may still turn
    sharply at the join: :func:`split_arcs` cuts them at corners and reversals as usual.

    Parameters
    ----------
    ep : EdgePoints
    chains : list of (n,) int arrays
        Ordered chains (:func:`edge_chains`, any ``min_length``).
    max_gap : float
        Largest distance (pixels) between the joined end points.
    max_angle : float
        Largest angle (radians) between the end normals and between the end tangents.
    max_offset : float
        Largest distance (pixels) of each end point from the other chain's end tangent
        line.
    min_length : int
        Joined chains shorter than this are dropped.
    tangent_points : int
        The end tangent is the direction from the ``tangent_points``-th point from the end
        to the end point.

    Returns
    -------
    list of (n,) int arrays
        The joined, ordered chains.
    """
    nc = len(chains)
    if nc < 2:
        return [ch for ch in chains if ch.size >= min_length]
    # ends: 2 c (start of chain c, pointing backwards) and 2 c + 1 (its end)
    pos, tan, nrm = _chain_ends(ep, chains, tangent_points)
    p, q = _ndi.pairs_within(pos, max_gap)
    if p.size == 0:
        return [ch for ch in chains if ch.size >= min_length]
    cosmax = np.cos(max_angle)
    g = pos[q] - pos[p]
    dist = np.hypot(g[:, 0], g[:, 1])
    cross_p = np.abs(tan[p, 0] * g[:, 1] - tan[p, 1] * g[:, 0])
    cross_q = np.abs(tan[q, 0] * g[:, 1] - tan[q, 1] * g[:, 0])
    ok = (p // 2 != q // 2)
    ok &= np.sum(nrm[p] * nrm[q], -1) >= cosmax
    ok &= -np.sum(tan[p] * tan[q], -1) >= cosmax
    ok &= (np.sum(tan[p] * g, -1) >= 0) & (np.sum(tan[q] * g, -1) <= 0)
    ok &= (cross_p <= max_offset) & (cross_q <= max_offset)
    p, q, dist = p[ok], q[ok], dist[ok]
    fast = _front_kernels.join_walk(chains, p, q, dist, min_length)  # (None: the loops below)
    if fast is not None:
        return fast
    mate = np.full(2 * nc, -1)
    root = np.arange(nc)

    def find(c):
        while root[c] != c:
            root[c] = root[root[c]]
            c = root[c]
        return c

    for k in np.argsort(dist, kind="stable"):
        a, b = int(p[k]), int(q[k])
        if mate[a] >= 0 or mate[b] >= 0:
            continue
        ra, rb = find(a // 2), find(b // 2)
        if ra == rb:  # would close a loop
            continue
        root[ra] = rb
        mate[a], mate[b] = b, a
    out = []
    seen = np.zeros(nc, dtype=bool)
    for c in range(nc):
        if seen[c]:
            continue
        # walk to one free end of this group of joined chains
        end = 2 * c
        while mate[end] >= 0:
            end = mate[end] ^ 1  # leave the next chain through its other end
        # end is now a free end; walk from it to the other free end
        parts = []
        start = end
        while True:
            cc = start // 2
            seen[cc] = True
            ch = chains[cc]
            parts.append(ch if start % 2 == 0 else ch[::-1])
            nxt = mate[start ^ 1]
            if nxt < 0:
                break
            start = nxt
        joined = np.concatenate(parts) if len(parts) > 1 else parts[0]
        if joined.size >= min_length:
            out.append(joined)
    return out

