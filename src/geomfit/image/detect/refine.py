"""Stage 6, refinement: the optimal fit of each hypothesis on all the edge points near it,
its error bars, and the trimmed fit that is reported.

In: grown hypotheses (their arcs ``member`` and conics ``u``) of one scale.  Out: per
hypothesis a ``(fit, rms, points)`` triple (:func:`fit_hypotheses`), and for the accepted
ones the fit without outlying and interfered points (:func:`trim`), as
:class:`~geomfit.image.detect.result.DetectedEllipse` (:func:`make_ellipse`).

The final fit (:func:`~geomfit.image.detect.fits.final_fit`) is FNS by default: it
minimizes the Sampson error ``J`` (docs/math.md §3), and its first-order covariance is
the KCR bound at the estimate (docs/math.md §9), scaled for the correlation of
neighbouring edge points (:func:`~geomfit.image.detect.fits.correlation_length`).
"""

from __future__ import annotations

import numpy as np

from .conics import valid_conic, valid_ellipse
from .context import Scale
from .evidence import gather, interfered, support
from .fits import (
    correlation_length,
    final_fit,
    fit_batch,
    fit_rms,
    loc_noise,
    merge_limit,
    padded,
    unbiased,
)
from .result import DetectedEllipse

__all__ = ["fit_hypotheses", "trim", "outlier_limit", "make_ellipse"]


def fit_hypotheses(member: np.ndarray, u: np.ndarray, S: Scale):
    """Final fits of grown hypotheses on all nearby edge points.

    1. The edge points on each conic are gathered (:func:`~.evidence.gather`, ``tol``)
       and fitted (HyperLS); the set is kept where the fit passes the merge test set by
       the hypothesis' own arcs (also, ``gather_unbiased``, after the curvature-bias
       shift); otherwise the arcs' points are used.
    2. Only ellipses with ``support_prefilter * min_support`` go on: gathered again
       within ``gather_nsig`` times the first RMS (``gather_min_tol`` .. ``tol``) and
       fitted with the final method (:func:`~.fits.final_fit`); a fit that fails the
       merge test falls back to the arcs' points.
    3. ``regather``: the gathered set of a hypothesis from a short arc covers only what
       its conic reached; the final fit is gathered once more (full ``tol``, arcs counted
       from ``regather_arc_fraction``; noise-limited images keep the first gather's
       rules) and the refit on the larger set is kept where it still passes the merge
       test with an RMS within ``regather_rise`` times the first (or ``regather_floor``),
       or, ``regather_trim``, after leaving out its outliers when it moved by at most
       ``regather_shift``.

    Returns
    -------
    sel : (K,) int
        The hypotheses (rows of ``member``) that reached the final fit.
    fits : list of (fit, rms, group)
        Their fits (a :class:`~geomfit.result.ConicFit` of one problem), RMS residuals
        and edge-point index groups.
    """
    A, p, ep = S.arcs, S.p, S.ep
    index, arc_of, arc_n = A.arcs.index, A.arc_of, A.n
    tol, method, edge_sigma = p.tol, p.method, S.sigma
    min_axis, max_axis = p.min_axis, p.max_axis
    pooled = np.sqrt((member @ A.ss) / (member @ arc_n))
    mgroups = [np.concatenate([index[a] for a in np.flatnonzero(m)]) for m in member]
    limit = merge_limit(pooled, loc_noise(mgroups, ep, p), p)
    groups = gather(u, ep, np.full(u.shape[0], float(tol)), S.cosmin, arc_of, arc_n, p.gather_arc_fraction,
                    S.queries)
    groups = [g if g.size >= 6 else mg for g, mg in zip(groups, mgroups)]
    pts, wts = padded(groups, ep.xy)
    fit0 = fit_batch(pts, wts, "hyper_ls")
    rms0 = fit_rms(fit0, wts)
    good0 = fit0.ok & valid_conic(fit0.u, min_axis, max_axis) & (rms0 <= limit)
    u = np.where(good0[:, None], fit0.u, u)
    if p.gather_unbiased and not good0.all():  # ... or on the points moved by the curvature bias
        # (the rows that failed only: each row's shift, fit and RMS are its own)
        bad0 = np.flatnonzero(~good0)
        wb = wts[bad0]
        fitc = fit_batch(unbiased(pts[bad0], np.asarray(fit0.u)[bad0], np.hypot(edge_sigma, ep.blur)), wb, "hyper_ls")
        rmsc = fit_rms(fitc, wb)
        ok_c = fitc.ok & valid_conic(fitc.u, min_axis, max_axis) & (rmsc <= limit[bad0])
        rescued = np.zeros_like(good0)
        rescued[bad0] = ok_c
        u = u.copy()
        u[bad0[ok_c]] = np.asarray(fitc.u)[ok_c]
        rms0 = np.asarray(rms0, dtype=float).copy()
        rms0[bad0[ok_c]] = rmsc[ok_c]
        good0 |= rescued
    # only ellipses with a chance of enough support go on to the final fit
    okv, cen, semi, ang = valid_ellipse(u, min_axis, max_axis)
    for k in np.flatnonzero(okv):
        g = groups[k] if good0[k] else mgroups[k]
        okv[k] = support(cen[k], semi[k], ang[k], ep.xy[g]) >= p.support_prefilter * p.min_support
    sel = np.flatnonzero(okv)
    if sel.size == 0:
        return sel, []
    u, good0, rms0, limit = u[sel], good0[sel], rms0[sel], limit[sel]
    mgroups = [mgroups[k] for k in sel]
    tol_s = np.clip(p.gather_nsig * rms0, p.gather_min_tol, tol)
    groups = gather(u, ep, tol_s, S.cosmin, arc_of, arc_n, p.gather_arc_fraction, S.queries)
    groups = [g if (ok0 and g.size >= 6) else mg for g, mg, ok0 in zip(groups, mgroups, good0)]
    fit, resid = final_fit(groups, ep.xy, ep.blur, method, edge_sigma)
    bad = ~(fit.ok & (resid <= limit))
    if bad.any():
        fb, rb = final_fit([mgroups[k] for k in np.flatnonzero(bad)], ep.xy, ep.blur, method, edge_sigma)
    fits = []
    j = 0
    for k in range(len(groups)):
        if bad[k]:
            fits.append((fb[j], float(rb[j]), mgroups[k]))
            j += 1
        else:
            fits.append((fit[k], float(resid[k]), groups[k]))
    if p.regather > 0:
        _regather(fits, fit, resid, groups, limit, tol_s, bad, S)
    return sel, fits


def _regather(fits, fit, resid, groups, limit, tol_s, bad, S: Scale) -> None:
    """Step 3 of :func:`fit_hypotheses` (``fits`` updated in place).  Only where the image
    noise did not raise the edge thresholds (``EdgePoints.grad_noise == 0``): in
    noise-limited images 1.5 px is ~5 localization sigmas, and the wider gather pulled
    foreign points into fits of the same RMS."""
    A, p, ep = S.arcs, S.p, S.ep
    method, edge_sigma = p.method, S.sigma
    idx = np.flatnonzero(~bad & np.asarray(fit.ok))
    wide = ep.grad_noise == 0
    if not idx.size:
        return
    g2 = gather(np.asarray(fit.u)[idx], ep, np.full(idx.size, float(p.tol)) if wide else tol_s[idx],
                S.cosmin, A.arc_of, A.n,
                min_arc_fraction=p.regather_arc_fraction if wide else p.gather_arc_fraction, queries=S.queries)
    more = [(k, g) for k, g in zip(idx, g2) if g.size >= p.regather * groups[k].size]
    if not more:
        return
    f2, r2 = final_fit([g for _, g in more], ep.xy, ep.blur, method, edge_sigma)
    ok2 = np.asarray(f2.ok) & valid_ellipse(np.asarray(f2.u), p.min_axis, p.max_axis)[0]
    retry = []
    for j2, (k, g) in enumerate(more):
        rise = max(p.regather_rise * resid[k], p.regather_floor if wide else 0.0)
        if bool(ok2[j2]) and r2[j2] <= min(limit[k], rise):
            fits[k] = (f2[j2], float(r2[j2]), g)
        elif wide and p.regather_trim and bool(f2.ok[j2]) and resid[k] <= p.regather_floor:
            # second chance: without the set's outlying points
            r = np.abs(np.asarray(f2.residuals)[j2, : g.size])
            gt = g[r <= outlier_limit(r, p)]
            if gt.size >= p.regather * groups[k].size and np.isin(groups[k], gt).mean() >= p.regather_keep:
                retry.append((k, gt, rise))
    if not retry:
        return
    f3, r3 = final_fit([g for _, g, _ in retry], ep.xy, ep.blur, method, edge_sigma)
    ok3, c3, s3, _ = valid_ellipse(np.asarray(f3.u), p.min_axis, p.max_axis)
    ok3 &= np.asarray(f3.ok)
    _, c1, s1, _ = valid_ellipse(np.asarray(fit.u)[[k for k, _, _ in retry]], p.min_axis, p.max_axis)
    near = (np.hypot(*(c3 - c1).T) <= p.regather_shift * s1[:, 0]) & (
        np.abs(s3 - s1).max(-1) <= p.regather_shift * s1[:, 0])
    for j3, (k, g, rise) in enumerate(retry):
        if bool(ok3[j3] and near[j3]) and r3[j3] <= min(limit[k], rise):
            fits[k] = (f3[j3], float(r3[j3]), g)


def outlier_limit(r: np.ndarray, p) -> float:
    """Residual above which a point of absolute residuals ``r`` is an outlier:
    ``trim_nsig`` robust standard deviations (``1.4826`` times the median of ``|r|``), at
    least ``trim_floor`` px."""
    return max(p.trim_nsig * 1.4826 * float(np.median(r)), p.trim_floor)


def trim(fits, S: Scale):
    """Refit each accepted ``(fit, rms, group)`` without its outlying points (residual
    above ``trim_nsig`` robust standard deviations, ``1.4826 MAD``, and above
    ``trim_floor`` px, unless fewer than ``trim_keep`` would remain): edges of clutter
    touching an ellipse, and ellipse edge points pulled off by a nearby edge, pass the
    gathering tolerance but bias the fit.  The points with a foreign edge within
    ``interference_sigmas * sigma`` (see :func:`~.evidence.interfered`) are left out too,
    as long as at least ``interference_keep`` of the points and of the support remain.
    Returns per fit ``(fit, rms, group, center, semi_axes, angle)`` or None (nothing
    trimmed, or the refit is not a valid ellipse)."""
    p, ep = S.p, S.ep
    out: list = [None] * len(fits)
    if p.trim_nsig <= 0 or not fits:
        return out
    interference = p.interference_sigmas > 0 and len(ep) > 0
    groups, which = [], []
    for k, (fk, _, g) in enumerate(fits):
        r = np.abs(np.asarray(fk.residuals)[: g.size])
        if not np.isfinite(r).all():
            continue
        keep = r <= outlier_limit(r, p)
        if keep.sum() < max(6, p.trim_keep * g.size):
            keep = np.ones(g.size, dtype=bool)  # too many outliers to trim them
        if interference:
            clean = keep & ~interfered(np.asarray(fk.u), ep.xy[g], ep, p.interference_sigmas * S.sigma,
                                       p.foreign_dist)
            if not clean.all() and clean.sum() >= max(6, p.interference_keep * g.size):
                okv, cen, semi, ang = valid_ellipse(np.asarray(fk.u)[None], p.min_axis, p.max_axis)
                if okv[0] and support(cen[0], semi[0], ang[0], ep.xy[g[clean]]) >= p.interference_keep * (
                    support(cen[0], semi[0], ang[0], ep.xy[g])
                ):
                    keep = clean
        if keep.all():
            continue
        groups.append(g[keep])
        which.append(k)
    if not groups:
        return out
    fit, resid = final_fit(groups, ep.xy, ep.blur, p.method, S.sigma)
    okv, cen, semi, ang = valid_ellipse(np.asarray(fit.u), p.min_axis, p.max_axis)
    for j, k in enumerate(which):
        if okv[j] and bool(fit.ok[j]):
            out[k] = (fit[j], float(resid[j]), groups[j], cen[j], semi[j], float(ang[j]))
    return out


def make_ellipse(fk, rk: float, center, semi, angle: float, points: np.ndarray, sup: float,
                 sigma: float, **extra) -> DetectedEllipse:
    """The :class:`DetectedEllipse` of a final fit ``fk`` (one problem) with RMS ``rk``:
    its standard errors times ``sqrt(correlation_length(sigma))``."""
    return DetectedEllipse(
        center=np.array(center, dtype=float), semi_axes=np.array(semi, dtype=float), angle=float(angle),
        std=np.asarray(fk.ellipse_std) * np.sqrt(correlation_length(sigma)),
        u=np.asarray(fk.u).copy(), points=points, support=float(sup), residual=float(rk), fit=fk, **extra,
    )
