"""Ellipse detection on many images at once: :func:`detect_ellipses_many`.

The images are detected in parallel worker processes (one image per task, the results
returned in input order); each detection is :func:`~geomfit.image.detect_ellipses` on
one image, so the result is identical to detecting the images one after the other.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .ellipses import detect_ellipses

__all__ = ["detect_ellipses_many", "resolve_jobs", "parallel_map"]


def resolve_jobs(n_jobs: int | None, n_tasks: int) -> int:
    """The number of worker processes: ``n_jobs`` (None or 0: every core this process may
    use), at most ``n_tasks``, at least 1.  A negative or non-integer ``n_jobs`` raises
    :class:`~geomfit.errors.InvalidParameterError`."""
    from ..errors import InvalidParameterError

    if n_jobs is not None and (isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 0):
        raise InvalidParameterError(f"n_jobs must be None or an integer >= 0, got {n_jobs!r}")
    if not n_jobs:
        try:
            n_jobs = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not on Linux
            n_jobs = os.cpu_count() or 1
    return max(1, min(int(n_jobs), n_tasks))


def parallel_map(fn: Callable, items: list, n_jobs: int | None = None, **kw: Any) -> Iterator:
    """``fn(item, **kw)`` for each item, in input order, in ``resolve_jobs(n_jobs)`` worker
    processes (in this process when that is 1).  ``fn`` must be a module-level function;
    items and results are pickled.  A worker's exception is raised here, at its item."""
    n = resolve_jobs(n_jobs, len(items))
    if n == 1:
        for item in items:
            yield fn(item, **kw)
        return
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial

    from .detect.pipeline import one_thread

    # (the workers fill the cores: each detects in its own thread only)
    with ProcessPoolExecutor(max_workers=n, initializer=one_thread) as pool:
        yield from pool.map(partial(fn, **kw), items, chunksize=1)


def _detect_one(image, params=None, details=False):
    return detect_ellipses(image, params, details=details)


def detect_ellipses_many(images: Iterable, params=None, *, n_jobs: int | None = None,
                         details: bool = False, **overrides) -> list:
    """Detect the ellipses of several images, in parallel processes.

    Parameters
    ----------
    images : iterable of images or paths
        Each as :func:`~geomfit.image.detect_ellipses` takes it (arrays are pickled to
        the workers; paths are read there).
    params, details, **overrides
        As :func:`~geomfit.image.detect_ellipses` (the same for every image; checked once
        before any work starts).
    n_jobs : int, optional
        Worker processes (None or 0, the default: every core this process may use; 1: in
        this process, no workers).  Never more than there are images.

    Returns
    -------
    list of list of DetectedEllipse
        One list per image, in the order of ``images``, identical to
        ``[detect_ellipses(im, params, **overrides) for im in images]``.  An image that
        cannot be detected raises the error ``detect_ellipses`` raises for it.

    Examples
    --------
    >>> from geomfit.image.synthetic import random_scene
    >>> imgs = [random_scene(s).image for s in range(4)]
    >>> [len(f) for f in detect_ellipses_many(imgs, n_jobs=2)] == [
    ...     len(detect_ellipses(im)) for im in imgs]
    True
    """
    from ..errors import InvalidParameterError
    from .detect.params import DetectorParams, check_names

    if params is not None and not isinstance(params, DetectorParams):
        raise InvalidParameterError(f"params must be a DetectorParams, got {type(params).__name__}")
    if overrides:
        check_names(overrides)
        params = (params or DetectorParams()).replace(**overrides)
    items = list(images)
    resolve_jobs(n_jobs, max(len(items), 1))  # (checked even for no images)
    return list(parallel_map(_detect_one, items, n_jobs, params=params, details=details))

