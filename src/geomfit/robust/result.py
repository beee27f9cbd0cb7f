"""The result of a robust fit: :class:`RobustFit` (and :data:`STOP_REASONS`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import Status

__all__ = ["RobustFit", "STOP_REASONS"]

#: values of :attr:`RobustFit.stop_reason`
STOP_REASONS = (
    "converged",  # the adaptive number of trials for the requested confidence was reached
    "max_trials",  # stopped at max_trials before that (the result is the best found)
    "too_few_points",  # fewer finite points than a minimal sample
    "degenerate_data",  # the data cannot determine the model (RobustFit.message says why)
    "no_valid_model",  # every sample was degenerate or gave no valid candidate
    "no_consensus",  # the best model's support is explained by chance (see ``significance``)
    "refit_failed",  # the final refit failed on the consensus set (status says why)
)

@dataclass(frozen=True, eq=False, repr=False)
class RobustFit:
    """Result of a robust fit (:func:`ransac`, :func:`geomfit.ransac_conic`,
    :func:`geomfit.ransac_fundamental`).

    Batched like the input: ``B`` is its batch shape (``()`` for one problem).

    Attributes
    ----------
    fit : FitResult (ConicFit, FundamentalFit)
        The final refit by the registered method ``fit.method`` on the inliers (points
        outside get weight 0: ``fit.residuals`` are the Sampson distances of *all*
        points, ``fit.cov`` / ``fit.std`` the error bars from the inliers).  Failed
        problems: status not OK, outputs NaN.
    inliers : (B, N) bool
        The points the final fit used: the inliers recomputed with the first final refit
        (``|d_a| <= threshold``, or the deletion-residual test with ``leverage``); the
        fit was repeated on them if they had changed.  Usually equal to
        ``|fit.residuals| <= threshold``; a point on the edge of the band may differ.
    n_trials : (B,) int
        Minimal samples drawn (degenerate ones included).
    score : (B,) float
        Consensus score of the final model in the scoring's own units: MSAC
        ``sum_a min(d_a^2, t_s^2)`` (px^2, lower is better; ``t_s`` the scoring
        threshold, see :func:`ransac`); RANSAC the number of points within ``t_s``;
        LMedS ``median_a d_a^2`` (px^2).  NaN for failed problems.
    stop_reason : str or (B,) object ndarray of str
        One of :data:`STOP_REASONS`.
    scoring : str
    threshold : float
        Inlier threshold on the Sampson distance (pixels).
    model_u : (B, n)
        Best consensus model before the final refit (minimal solution or local
        optimization; may violate internal constraints, e.g. a rank-3 F after an
        unconstrained LO refit).
    n_candidates : (B,) int
        Candidate models scored.
    log10_nfa : (B,) float
        ``log10`` of the number of false alarms of the best model (chance-consensus
        test, :func:`ransac`); below 0 = significant.
    """

    fit: Any
    inliers: np.ndarray
    n_trials: np.ndarray
    score: np.ndarray
    stop_reason: Any
    scoring: str
    threshold: float
    model_u: np.ndarray
    n_candidates: np.ndarray
    log10_nfa: np.ndarray
    _extra: dict = field(default_factory=dict, repr=False)

    @property
    def u(self) -> np.ndarray:
        """``fit.u``: the final estimate."""
        return self.fit.u

    @property
    def status(self) -> np.ndarray:
        """``fit.status`` (:class:`~geomfit.Status`); DEGENERATE when no model was found."""
        return self.fit.status

    @property
    def ok(self) -> np.ndarray:
        """(B,) bool: a usable final fit."""
        return self.fit.ok

    @property
    def weights(self) -> np.ndarray:
        """(B, N) weights of the final fit: 1 on the inliers, 0 elsewhere, below 1 on
        high-leverage inliers when the influence bound is on (``ransac(influence=...)``)."""
        w = self._extra.get("weights")
        return self.inliers.astype(float) if w is None else w

    @property
    def n_inliers(self) -> np.ndarray:
        return np.sum(self.inliers, axis=-1)

    @property
    def inlier_ratio(self) -> np.ndarray:
        return self.n_inliers / self.inliers.shape[-1]

    def __getattr__(self, name: str):
        # delegate model views (ellipse, F, epipoles, cov, std, ...) to the final fit
        if name.startswith("_") or name == "fit":
            raise AttributeError(name)
        return getattr(self.fit, name)

    def __repr__(self) -> str:
        """A short summary (:func:`geomfit._summary.robust_summary`): the inliers, trials
        and stop reason, then the final fit; one line for a batch."""
        from .._summary import robust_summary

        return robust_summary(self)

    def _described(self, limit: int | None = None) -> list:
        """Per problem (flat), ``(note, mask)`` from the estimator's ``describe`` hook on
        its final inliers (None, None where the fit failed); computed on first use for
        the first ``limit`` problems (all: None) and kept."""
        spec = self._extra.get("describe")
        if spec is None:
            return []
        describe, xf, t, usable = spec
        done = self._extra.setdefault("described", [])
        masks = self.inliers.reshape(-1, self.inliers.shape[-1])
        stop = len(usable) if limit is None else min(limit, len(usable))
        for i in range(len(done), stop):
            if not usable[i]:
                done.append((None, None))
                continue
            sel = np.flatnonzero(masks[i])
            note, m = describe(xf[i][sel], float(t))
            full = None
            if m is not None:
                full = np.zeros(masks.shape[-1], dtype=bool)
                full[sel[np.asarray(m, dtype=bool)]] = True
            done.append((note, full))
        return done[:stop]

    @property
    def plane_inliers(self) -> np.ndarray:
        """(B, N) bool: the final inliers on one homography (fundamental matrix:
        :func:`geomfit.robust.planes.dominant_plane`; all False for other models and
        failed fits).  Computed when first read (~1 ms a problem).  When they are at
        least half of the inliers :attr:`message` notes a dominant plane: F then rests
        on the matches off it (Chum, Werner & Matas 2005)."""
        shape = np.shape(self.inliers)
        out = np.zeros(shape, dtype=bool)
        flat = out.reshape(-1, shape[-1])
        for i, (_, m) in enumerate(self._described()):
            if m is not None:
                flat[i] = m
        return out

    #: problems of a batch whose dominant-plane test :attr:`message` runs at most
    MESSAGE_DESCRIBE_LIMIT = 256

    @property
    def message(self) -> str:
        """What happened, in words.  When every problem converged with a usable final fit
        (and nothing is to be noted): the final fit's :attr:`~geomfit.FitResult.message`.
        Else, per problem, the consensus (inliers, trials, stop reason) and why it failed
        (too few finite points, data that cannot determine the model, no consensus, the
        final fit's failure, ...), then the final fit's message.  One string for the
        whole batch (problems prefixed by their batch index)."""
        reasons = np.atleast_1d(np.asarray(self.stop_reason, dtype=object))
        notes = self._extra.get("notes")
        notes = np.atleast_1d(np.asarray(notes, dtype=object)) if notes is not None else None
        described = self._described(self.MESSAGE_DESCRIBE_LIMIT)
        if any(d[0] for d in described):
            notes = (np.full(reasons.size, None, dtype=object) if notes is None
                     else notes.reshape(-1).copy())
            for i, (d, _) in enumerate(described):
                if d:
                    notes[i] = d if notes[i] is None else f"{notes[i]}; {d}"
        fine = np.isin(reasons, ("converged", "max_trials")) & np.atleast_1d(self.ok)
        if fine.all() and (notes is None or all(v is None for v in notes.flat)):
            return self.fit.message
        ni = np.atleast_1d(self.n_inliers)
        nt = np.atleast_1d(self.n_trials)
        npts = self.inliers.shape[-1]
        batch = np.ndim(self.fit.status) > 0
        fit_msg = self.fit.message
        out = []
        for i in range(reasons.size):
            why = str(reasons.flat[i])
            note = "" if notes is None or notes.flat[i] is None else str(notes.flat[i])
            if why in ("converged", "max_trials", "refit_failed"):
                head = (f"{self.scoring}: {int(ni.flat[i])}/{npts} inliers (t = {self.threshold:g} px), "
                        f"{int(nt.flat[i])} trials, stopped: {why}")
            else:
                head = f"{why}"
            msg = head + (f": {note}" if note else "")
            out.append(f"[{i}] {msg}" if batch else msg)
        tried = np.isin(reasons, ("converged", "max_trials", "refit_failed", "degenerate_data"))
        tried &= np.atleast_1d(self.n_inliers) > 0
        return "; ".join(out) + (f" | final fit: {fit_msg}" if tried.any() else "")

    def summary(self) -> str:
        """One line per problem: inliers, trials, stop reason, status."""
        st = np.atleast_1d(self.status)
        reasons = np.atleast_1d(np.asarray(self.stop_reason, dtype=object))
        ni = np.atleast_1d(self.n_inliers)
        nt = np.atleast_1d(self.n_trials)
        npts = self.inliers.shape[-1]
        lines = []
        for i in range(st.size):
            lines.append(
                f"{self.scoring}: {int(ni.flat[i])}/{npts} inliers (t = {self.threshold:g} px), "
                f"{int(nt.flat[i])} trials, stopped: {reasons.flat[i]}, "
                f"final {self.fit.method}: {Status(int(st.flat[i])).name}"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """``fit.to_dict()`` (its ``n_points``: the points the final fit used, with
        non-zero weight) and ``robust``: :func:`geomfit.schema.robust_fields`."""
        from ..schema import robust_fields

        d = self.fit.to_dict()
        d["robust"] = robust_fields(self)
        return d
