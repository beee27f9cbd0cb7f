"""Helpers shared by the test folders (plain functions and paths; the fixtures built on
them are in ``conftest.py``).  Import as ``from _helpers import ...``: ``conftest.py``
puts this folder on ``sys.path``."""
from __future__ import annotations

from pathlib import Path

import numpy as np

#: this folder, the repository root, the committed test data (``tests/data``)
TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
DATA = TESTS / "data"


def shared_data(name: str) -> Path:
    """``shared/data/<name>`` (real data sets, not committed): inside the checkout if it
    has a ``shared/`` folder, else next to it.  The path may not exist: callers skip."""
    inside = ROOT / "shared" / "data" / name
    return inside if inside.exists() else ROOT.parent / "shared" / "data" / name


def noisy_ellipse(n: int = 60, seed: int = 0, sigma: float = 1.0) -> np.ndarray:
    """``n`` points equally spaced on the whole ellipse centre (300, 200), semi-axes
    (100, 50), axis-aligned, with isotropic Gaussian noise of ``sigma`` px."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[300 + 100 * np.cos(t), 200 + 50 * np.sin(t)] + sigma * rng.normal(size=(n, 2))


def two_planes_matches(seed: int = 4, n_out: int = 0, box=None) -> np.ndarray:
    """Correspondences ``(n, 4)`` (x1, y1, x2, y2) of ``geomfit.synth.scenes.two_planes_scene``
    with 0.5 px noise; the first ``n_out`` get a second point drawn uniformly in ``box``
    (``(low, high)``; default: the bounding box of the second view's points)."""
    from geomfit.synth import scenes

    rng = np.random.default_rng(seed)
    d = scenes.two_planes_scene().data
    d = d + 0.5 * rng.standard_normal(d.shape)
    if n_out:
        lo, hi = (d[:, 2:].min(0), d[:, 2:].max(0)) if box is None else box
        d[:n_out, 2:] = rng.uniform(lo, hi, (n_out, 2))
    return d


def rotation_matches(seed: int, low: float = 0.0, high: float = 600.0, n: int = 300):
    """Correspondences (x1, x2) of a camera that only rotated (10 degrees about y): x' ~ K R
    K^-1 x, n points uniform in [low, high)^2, noise 0.5 px (F is undetermined)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(low, high, (n, 2))
    k = np.array([[800, 0, 300], [0, 800, 300], [0, 0, 1.0]])
    th = np.radians(10)
    rot = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    xh = np.c_[x, np.ones(len(x))] @ (k @ rot @ np.linalg.inv(k)).T
    x2 = xh[:, :2] / xh[:, 2:]
    return x + 0.5 * rng.standard_normal(x.shape), x2 + 0.5 * rng.standard_normal(x.shape)


def unit_det(f: np.ndarray) -> np.ndarray:
    """``|det F|`` of F scaled to unit Frobenius norm (last two axes): 0 for rank 2."""
    f = f / np.linalg.norm(f, axis=(-1, -2), keepdims=True)
    return np.abs(np.linalg.det(f))


def unit_distance(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance between the directions of ``u`` and ``v`` up to sign (last axis): both
    scaled to unit norm, then ``min(||u - v||, ||u + v||)``."""
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    return np.minimum(np.linalg.norm(u - v, axis=-1), np.linalg.norm(u + v, axis=-1))


def numpy_and_native(fn, *args, **kw):
    """``(reference, fast)``: ``fn(*args, **kw)`` with the detector's native kernels off
    (their NumPy references, ``geomfit.image._kernels.set_native(False)``), then on."""
    from geomfit.image import _kernels

    was = _kernels.set_native(False)
    try:
        ref = fn(*args, **kw)
    finally:
        _kernels.set_native(was)
    return ref, fn(*args, **kw)
