"""The passes over the hypotheses of one scale, and the acceptance of their ellipses.

In: the :class:`~geomfit.image.detect.context.Scale` of one scale (edge points, measured
arcs, settings).  Out: the accepted ellipses, ordered by covered perimeter.

1. Single-arc hypotheses (:func:`~.hypotheses.single_arc_seeds`), grown and accepted.
2. Pairs of the arcs that no accepted ellipse explains (:func:`pair_pass`), kept where
   edge evidence bridges a gap between the two arcs.
3. (2b) The arcs of weakly supported detections again (:func:`reconsider`).
4. Pairs of free, clean arcs that follow each other across a junction gap, accepted only
   with a reported RMS within ``adj_residual``.
5. Fragments and the two sides of drawn lines merged (:mod:`~.merge`).

Each pass goes hypotheses -> evidence -> refinement through :func:`accept`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .conics import RingQuery, perimeter, valid_ellipse
from .context import Scale
from .evidence import bridge, bridge_args, polarity, support
from .fits import check_groups, loc_noise, max_residual
from .hypotheses import (
    adjacent_pairs,
    grow,
    members,
    pair_candidates,
    seed_pairs,
    seed_shaped,
    single_arc_seeds,
)
from .merge import close, merge_fragments, merge_strokes, similar
from .refine import fit_hypotheses, make_ellipse, trim

__all__ = ["grow_and_fit", "accept", "pair_pass", "reconsider", "distinct", "distinct_dense"]


def distinct(member: np.ndarray, alen: np.ndarray) -> np.ndarray:
    """Rows of ``member`` (H, A) to keep: the first of each set of identical hypotheses,
    and not one whose arcs (weighted by length ``alen``) a bigger one contains.

    The shared lengths of every two rows are summed over the arcs they share (each arc:
    its rows, all pairs of them), not by a dense (H, A) x (A, H) product: the product goes
    to a threaded BLAS, whose threads' wake-ups cost 15-40 ms a call on a busy machine
    (coffee: 118 of its ~1.5 s; 2 ms with one BLAS thread).  :func:`distinct_dense` is
    the product, the reference."""
    if member.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    keep = _first_rows(member)
    m = member[keep]
    h = m.shape[0]
    row, arc = np.nonzero(m)
    order = np.argsort(arc, kind="stable")
    row, arc = row[order], arc[order]
    cnt = np.bincount(arc, minlength=m.shape[1])
    start = np.cumsum(cnt) - cnt
    k = cnt[arc]  # each (row, arc) entry pairs with the k rows of its arc
    tot = int(k.sum())
    pos = np.arange(tot) - np.repeat(np.cumsum(k) - k, k)
    ii = np.repeat(row, k)
    jj = row[np.repeat(start[arc], k) + pos]
    inter = np.bincount(ii * h + jj, weights=np.repeat(alen[arc], k), minlength=h * h).reshape(h, h)
    size = (m * alen[None, :]).sum(-1)
    sub = (inter >= size[:, None] - 1e-9) & (size[None, :] > size[:, None] + 1e-9)
    return keep[~sub.any(-1)]


def distinct_dense(member: np.ndarray, alen: np.ndarray) -> np.ndarray:
    """:func:`distinct` by the dense product of the rows (the reference)."""
    if member.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    keep = _first_rows(member)
    m = member[keep]
    wlen = m * alen[None, :]
    inter = wlen @ m.T.astype(float)
    size = wlen.sum(-1)
    sub = (inter >= size[:, None] - 1e-9) & (size[None, :] > size[:, None] + 1e-9)
    return keep[~sub.any(-1)]


def _first_rows(member: np.ndarray) -> np.ndarray:
    """The first of each set of identical rows of ``member``, in order."""
    # (rows as bytes: np.unique(axis=0) on the bool matrix sorts structured rows, 10-50x slower)
    packed = np.ascontiguousarray(np.packbits(member, axis=1))
    rows = packed.view(np.dtype((np.void, packed.shape[1]))).ravel()
    _, first = np.unique(rows, return_index=True)
    return np.sort(first)


def grow_and_fit(S: Scale, joined=None, preclaimed: np.ndarray | None = None) -> list:
    """The passes of the module docstring on one scale.

    Parameters
    ----------
    S : Scale
    joined : list of (n,) int arrays, optional
        The joined chains of :func:`~.chains.find_chains` (None: no pass 3).
    preclaimed : (M,) bool, optional
        Edge points already explained (the fine pass): they start claimed, and arcs with
        more than half of their points among them start no hypothesis.

    Returns
    -------
    list of DetectedEllipse
        Ordered by covered perimeter, largest first.
    """
    A, p, ep = S.arcs, S.p, S.ep
    na = len(A)
    if na == 0:
        return []
    arc_of, arc_n = A.arc_of, A.n
    claimed = np.zeros(len(ep), dtype=bool) if preclaimed is None else preclaimed.copy()
    out: list = []
    # 1. single arcs
    seeds = single_arc_seeds(S, preclaimed)
    if seeds.size:
        member, uu = grow(members(seeds.size, na, seeds), A.u[seeds], A.cov[seeds], S)
        accept(member, uu, claimed, out, S)
    # 2. pairs of arcs that no accepted ellipse explains (growing from one arc is greedy:
    #    it can drift away along rough neighbours before reaching the far side)
    free = np.bincount(arc_of[claimed & (arc_of >= 0)], minlength=na) <= 0.5 * arc_n
    pair_pass(free, None, claimed, out, S)
    # 2b. a weakly supported detection may hold the arcs of a better ellipse
    if p.reconsider > 0:
        reconsider(out, claimed, S)
    # 3. pairs of free arcs that continue each other across a junction gap whose union is
    #    one smooth conic arc turning enough; their ellipses must fit within adj_residual
    adjacent = adjacent_pairs(S, joined) if joined is not None else None
    if adjacent is not None and adjacent.shape[0]:
        free = np.bincount(arc_of[claimed & (arc_of >= 0)], minlength=na) <= 0.5 * arc_n
        rough = A.noise > p.max_residual
        adj = adjacent[free[adjacent].all(-1) & ~rough[adjacent].any(-1)]
        adj = adj[(A.arcs.turning[adj].sum(-1) >= np.deg2rad(p.min_seed_turning))
                  & (arc_n[adj].sum(-1) >= p.min_seed_points)]
        shaped = seed_shaped(S)
        adj = adj[~(shaped[adj[:, 0]] & shaped[adj[:, 1]])] if p.max_pairs > 0 else adj
        if adj.shape[0]:
            groups = [np.concatenate([A.arcs.index[i], A.arcs.index[j]]) for i, j in adj]
            pooled = np.sqrt(A.ss[adj].sum(-1) / arc_n[adj].sum(-1))
            okg, ug, _ = check_groups(groups, pooled, ep, p, p.seed_axis * p.min_axis, p.max_axis)
            adj, ug = adj[okg], ug[okg]
            if adj.shape[0]:
                member, uu = grow(members(adj.shape[0], na, adj[:, 0], adj[:, 1]), ug,
                                  np.zeros(ug.shape + (6,)), S)
                accept(member, uu, claimed, out, S, max_reported=p.adj_residual)
    out = merge_fragments(out, ep, p, S.sigma, skip=S.provisional)
    out = merge_strokes(out, ep, p, S.sigma, provisional=S.provisional)
    out.sort(key=lambda e: -e.support * e.perimeter)
    return out


def accept(member, u, claimed, out, S: Scale, pairs=None, need=None, max_reported=None) -> None:
    """Final fits of grown hypotheses; append the accepted ellipses to ``out`` (best
    supported first) and mark their edge points in ``claimed`` (both updated in place).

    A hypothesis is reported when its final fit (:func:`~.refine.fit_hypotheses`) is a
    valid ellipse with an RMS within the residual limit, ``b / a >= min_axis_ratio``,
    support >= ``min_support``, and (``pairs`` (H, 2): the arc pairs the hypotheses grew
    from) edge points over ``need`` (H,) of a gap between the two arcs (default
    ``pair_bridge``, :func:`~.evidence.bridge`); then, best covered perimeter first, when
    at most ``max_claimed`` of its points belong to better ones, it is not a near-copy of
    one (unless it may be the other side of a drawn line: kept provisionally for
    :func:`~.merge.merge_strokes`), its trimmed fit (:func:`~.refine.trim`) did not move
    away from its points, and (pass 3, ``max_reported``) its reported RMS is small.
    ``S.owned`` receives the gathered points of each accepted ellipse; ``S.avoid``:
    ellipses not to accept again (pass 2b)."""
    A, p, ep = S.arcs, S.p, S.ep
    index = A.arcs.index
    min_axis, max_axis, edge_sigma = p.min_axis, p.max_axis, S.sigma
    if pairs is not None and need is None:
        need = np.full(len(pairs), p.pair_bridge)
    keep = distinct(member, A.arcs.length)
    member, u = member[keep], u[keep]
    if pairs is not None:
        pairs, need = pairs[keep], need[keep]
    sel, fits = fit_hypotheses(member, u, S)
    if not fits:
        return
    if pairs is not None:
        pairs, need = pairs[sel], need[sel]
    cands = []
    oks, cens, semis, angs = valid_ellipse(np.stack([np.asarray(fk.u) for fk, _, _ in fits]), min_axis, max_axis)
    lims = max_residual(loc_noise([gk for _, _, gk in fits], ep, p), p)
    for k, (fk, rk, gk) in enumerate(fits):
        cen, semi, ang = cens[k], semis[k], angs[k]
        if not (oks[k] and bool(fk.ok)) or rk > lims[k] or semi[1] < p.min_axis_ratio * semi[0]:
            continue
        sup = support(cen, semi, ang, ep.xy[gk])
        if sup < p.min_support:
            continue
        if pairs is not None and bridge(cen, semi, ang, ep.xy[index[pairs[k, 0]]],
                                        ep.xy[index[pairs[k, 1]]], ep.xy[gk], **bridge_args(ep, p),
                                        need=need[k]) < need[k]:
            continue
        cands.append((sup * perimeter(*semi), k, sup, cen, semi, float(ang)))
    cands.sort(key=lambda t: -t[0])
    trimmed = trim([fits[k] for _, k, *_ in cands], S)
    for (_, k, sup, cen, semi, ang), tr in zip(cands, trimmed):
        fk, rk, g = fits[k]
        pol = polarity(np.asarray(fk.u), ep.xy[g], ep.normal[g])
        # a near-copy of a reported ellipse is a duplicate, unless it may be the other side
        # of a thin line (opposite polarity, concentric, close: kept provisionally, for
        # merge_strokes, which drops it if it is not)
        sim = [e for e in out if similar(cen, semi, e, p.duplicate_rel)]
        # (pass 2b: not the released detections again, before or after the trim)
        if any(similar(cen, semi, e, p.reconsider_avoid)
               or (tr is not None and similar(tr[3], tr[4], e, p.reconsider_avoid)) for e in S.avoid):
            continue
        if claimed[g].mean() > p.max_claimed:
            continue
        if tr is not None and support(tr[3], tr[4], tr[5], ep.xy[g]) < p.min_support and not (
            close(tr[3], tr[4], cen, semi, p.trim_shift)
        ):
            continue  # the trim took it elsewhere, away from its points (an unstable fit)
        line = bool(sim) and p.stroke_sigmas > 0 and all(
            e.polarity == -pol != 0 and np.hypot(*(cen - e.center)) <= 1.0
            and np.abs(semi - e.semi_axes).max() <= p.stroke_sigmas * edge_sigma for e in sim
        )
        if sim and not line:
            continue
        if max_reported is not None and (tr[1] if tr is not None else rk) > max(
            max_reported, p.loc_adj * loc_noise([tr[2] if tr is not None else g], ep, p)[0]
        ):
            continue
        claimed[g] = True
        S.owned.append(g)
        gr = g
        if tr is not None:  # the reported fit: without the outlying points (support:
            fk, rk, gr, cen, semi, ang = tr  # still of all the gathered points)
            sup = support(cen, semi, ang, ep.xy[g])
        out.append(make_ellipse(fk, rk, cen, semi, ang, ep.xy[gr].copy(), sup, edge_sigma, polarity=pol))
        if line:
            S.provisional.add(id(out[-1]))


def pair_pass(free, must, claimed, out, S: Scale) -> None:
    """Pass 2 on the arcs ``free``: their pairs (:func:`~.hypotheses.seed_pairs`; only
    those with an arc of the (A,) bool ``must``, when given, at most
    ``reconsider_pairs``), grown, kept where edge points bridge a gap between the two arcs
    (``pair_bridge``, or ``pair_short_bridge`` with an arc of fewer than
    ``min_seed_points``), final-fitted and accepted into ``out`` (:func:`accept`).  Where
    its arcs leave the gap open, the edge points in no arc near the grown ellipse count
    too (a side cut into pieces shorter than ``min_arc_points``)."""
    A, p, ep = S.arcs, S.p, S.ep
    index, arc_of, arc_n, tol = A.arcs.index, A.arc_of, A.n, p.tol
    na = len(A)
    cand = pair_candidates(free, S)
    pairs, upair = seed_pairs(cand, S, must=None if must is None else must[cand],
                              max_pairs=None if must is None else p.reconsider_pairs)
    if not pairs.shape[0]:
        return
    member, uu = grow(members(pairs.shape[0], na, pairs[:, 0], pairs[:, 1]), upair,
                      np.zeros(upair.shape + (6,)), S)
    # only pairs that growing linked by edge evidence go on to the final fits
    okv, cen, semi, ang = valid_ellipse(uu, p.min_axis, p.max_axis)
    need = np.where(arc_n[pairs].min(-1) < p.min_seed_points, p.pair_short_bridge, p.pair_bridge)
    # (one test with the loose points: adding points never lowers the coverage)
    loose = np.flatnonzero(arc_of < 0)
    ks = np.flatnonzero(okv)
    extra = [np.zeros(0, dtype=np.int64)] * len(ks)
    if loose.size and ks.size:  # the loose points on each grown conic, all at once
        lxy = ep.xy[loose]
        which, near = RingQuery(lxy).many_on_conic(cen[ks], semi[ks], ang[ks], np.full(ks.size, float(tol)), uu[ks],
                                                   lxy, ep.normal[loose], S.cosmin)
        box = loose[near]
        bounds = np.searchsorted(which, np.arange(ks.size + 1))
        extra = [box[bounds[j]:bounds[j + 1]] for j in range(ks.size)]
    bargs = bridge_args(ep, p)
    for j, k in enumerate(ks):
        pts_k = ep.xy[np.concatenate([extra[j]] + [index[a] for a in np.flatnonzero(member[k])])]
        okv[k] = bridge(cen[k], semi[k], ang[k], ep.xy[index[pairs[k, 0]]],
                        ep.xy[index[pairs[k, 1]]], pts_k, **bargs, need=need[k]) >= need[k]
    if okv.any():
        accept(member[okv], uu[okv], claimed, out, S, pairs=pairs[okv], need=need[okv])


def reconsider(out, claimed, S: Scale) -> None:
    """Pass 2b: a second chance for the arcs of weakly supported detections.

    A wrong ellipse accepted early on part of a true one's arcs claims them, and the pairs
    of pass 2 that would give the true ellipse need them.  Here the detections with
    ``support < reconsider`` (not the provisional stroke copies) release their points,
    and pass 2 runs again on the pairs with a released arc (the ``reconsider_pairs`` best
    determined ones), with ellipses like the released ones excluded.  A new ellipse
    replaces the released detections that it explains (at least ``reconsider_share`` of
    the gathered points of each among its own) when its support is at least
    ``reconsider_gain`` times theirs, or it explains at least ``reconsider_subset`` of
    their points, and it has more points than each; the other released detections stay
    as they were.  ``out``, ``claimed`` and ``S.owned`` are updated in place."""
    A, p = S.arcs, S.p
    owned, arc_of, arc_n = S.owned, A.arc_of, A.n
    na = arc_n.size
    weak = {i for i, e in enumerate(out) if e.support < p.reconsider and id(e) not in S.provisional}
    if not weak:
        return
    base = np.zeros_like(claimed)  # the points of the detections that stay
    for i in range(len(out)):
        if i not in weak:
            base[owned[i]] = True
    free_now = np.bincount(arc_of[claimed & (arc_of >= 0)], minlength=na) <= 0.5 * arc_n
    free = np.bincount(arc_of[base & (arc_of >= 0)], minlength=na) <= 0.5 * arc_n
    released = free & ~free_now
    if not released.any():
        return
    out2: list = []
    claimed2 = base.copy()
    S2 = dataclasses.replace(S, owned=[], provisional=set(), avoid=[out[i] for i in sorted(weak)])
    pair_pass(free, released, claimed2, out2, S2)
    drop: set[int] = set()
    add = []
    for e, g in zip(out2, S2.owned):
        if id(e) in S2.provisional or any(
            similar(e.center, e.semi_axes, o, p.duplicate_rel) for k, o in enumerate(out) if k not in weak
        ):
            continue
        share = {i: np.isin(owned[i], g).mean() for i in sorted(weak - drop)}
        beaten = [i for i, sh in share.items() if sh >= p.reconsider_share]
        if beaten and all((e.support >= p.reconsider_gain * out[i].support or (
                p.reconsider_subset > 0 and share[i] >= p.reconsider_subset))
                and g.size > owned[i].size for i in beaten):
            drop.update(beaten)
            add.append((e, g))
    if not add:
        return
    keep = [k for k in range(len(out)) if k not in drop]
    out[:] = [out[k] for k in keep] + [e for e, _ in add]
    owned[:] = [owned[k] for k in keep] + [g for _, g in add]
    claimed[:] = False
    for g in owned:
        claimed[g] = True
