"""Model-specific entry points: :func:`ransac_conic` and :func:`ransac_fundamental`."""

from __future__ import annotations

from .._validation import as_correspondences
from ._core import RobustFit, ransac
from .estimators import MIN_TRIALS_F, ConicEstimator, FundamentalEstimator
from .options import RobustOptions

__all__ = ["ransac_conic", "ransac_fundamental", "MIN_TRIALS_F"]


def ransac_conic(
    points,
    *,
    threshold: float | None = None,
    f0: float = 600.0,
    method: str | None = None,
    lo_method: str | None = None,
    rng=None,
    options: RobustOptions | None = None,
    backend: str = "auto",
    n_threads: int | None = None,
    **kwargs,
) -> RobustFit:
    """Robust conic fit: 5-point sample consensus, then the optimal fit on the inliers.

    Parameters
    ----------
    points : array_like, (..., N, 2)
        Pixel coordinates, outliers included (leading axes: independent problems,
        see :func:`geomfit.robust.ransac`).
    threshold : float, default 2.0
        Inlier threshold on the Sampson distance to the conic (pixels; about the
        orthogonal distance).  ``2.5``-``3`` times the noise level is the usual choice.
        (None: ``options.threshold``, else 2.0.)
    f0 : float, default 600
    method : str, optional
        Registered method of the final refit (default ``"ml"``, exact maximum
        likelihood; ``"fns"`` if ``ml`` is not registered).
    lo_method : str, optional
        Method of the local-optimization refits (default ``"taubin"``).
    rng : Generator, int or None
        Same seed, same result.
    options : RobustOptions, optional
        Every other setting (:class:`~geomfit.RobustOptions`; the keyword arguments
        override it).
    backend : {"auto", "native", "numpy"}
        The compiled consensus loop (default where the options allow it) or the Python one
        (see :func:`geomfit.robust.ransac`).
    n_threads : int, optional
        Threads over the problems of a batch (None: all cores); the results do not
        depend on it.
    **kwargs
        Fields of :class:`~geomfit.RobustOptions` (``scoring``, ``confidence``,
        ``min_trials``, ``max_trials``, ...), as in :func:`geomfit.robust.ransac`.

    Returns
    -------
    RobustFit
        ``.fit`` is a :class:`~geomfit.ConicFit` (``.ellipse``, ``.cov``, ...).

    Examples
    --------
    >>> import numpy as np, geomfit
    >>> rng = np.random.default_rng(0)
    >>> t = np.linspace(0, 4 * np.pi / 3, 60)
    >>> arc = np.stack([300 + 200 * np.cos(t), 250 + 100 * np.sin(t)], -1)
    >>> pts = np.concatenate([arc + 0.3 * rng.standard_normal(arc.shape),
    ...                       rng.uniform([100, 150], [500, 350], (40, 2))])
    >>> r = geomfit.ransac_conic(pts, threshold=1.0, rng=1)
    >>> r.stop_reason, bool(r.inliers[:60].mean() > 0.95)
    ('converged', True)
    >>> bool(np.allclose(r.fit.ellipse.semi_axes, [200, 100], atol=2))
    True
    """
    from ..models import ConicModel

    est = ConicEstimator(ConicModel(f0=f0))
    return ransac(est, points, options, backend=backend, n_threads=n_threads,
                  threshold=_threshold(threshold, options, 2.0), rng=rng,
                  lo_method=lo_method, final_method=method, **kwargs)


def _threshold(threshold, options, default: float):
    """The keyword, else the options' threshold, else the entry point's default."""
    if threshold is not None:
        return threshold
    if options is not None and getattr(options, "threshold", None) is not None:
        return options.threshold
    return default


def ransac_fundamental(
    x1,
    x2,
    *,
    threshold: float | None = None,
    f0: float = 600.0,
    solver: str = "7pt",
    method: str | None = None,
    lo_method: str | None = None,
    rng=None,
    options: RobustOptions | None = None,
    backend: str = "auto",
    n_threads: int | None = None,
    **kwargs,
) -> RobustFit:
    """Robust fundamental matrix: 7-point (or 8-point) sample consensus, then the
    optimal constrained fit (EFNS, ``det F = 0``) on the inliers.

    Parameters
    ----------
    x1, x2 : array_like, (..., N, 2)
        Tentative correspondences (pixels) in image 1 and image 2.
    threshold : float, default 1.0
        Inlier threshold on the Sampson distance of ``(x, y, x', y')`` to the epipolar
        variety (pixels).  For isotropic noise sigma in both images an inlier's Sampson
        distance is about N(0, sigma^2) (it is about ``1/sqrt(2)`` times the distance of
        ``x'`` to its epipolar line when both images contribute alike); use ``2.5`` to
        ``3`` sigma.  (None: ``options.threshold``, else 1.0.)
    f0 : float, default 600
    solver : {"7pt", "8pt"}
        Minimal solver: 7 points with up to 3 real solutions (default), or 8 points
        (linear, SVD rank-2 correction).
    method : str, optional
        Final refit (default ``"efns"``; ``"ml"`` for exact ML, ``"direct"`` is faster).
    lo_method : str, optional
        Local-optimization refits (default ``"direct"``: LM on the rank-2 manifold;
        ``"fns"`` if it is not registered; unconstrained methods are followed by the
        SVD rank-2 correction).
    rng, options, backend, n_threads, **kwargs
        As in :func:`ransac_conic`; ``min_trials`` defaults to :data:`MIN_TRIALS_F`.

    Returns
    -------
    RobustFit
        ``.fit`` is a :class:`~geomfit.FundamentalFit` (``.F`` in OpenCV convention,
        ``.epipoles``, ``.cov``, ...).
    """
    from ..models.fundamental import FundamentalModel

    data = as_correspondences(x1, x2)
    est = FundamentalEstimator(FundamentalModel(f0=f0), solver=solver)
    return ransac(est, data, options, backend=backend, n_threads=n_threads,
                  threshold=_threshold(threshold, options, 1.0), rng=rng,
                  lo_method=lo_method, final_method=method, **kwargs)
