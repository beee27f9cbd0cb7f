"""Synthetic test images: anti-aliased filled ellipses and polygons with known parameters.

Pixel convention (the one of the whole package): ``(x, y) = (column, row)``, the centre of
pixel ``[r, c]`` at ``(c, r)``.  A shape covering a fraction ``f`` of a pixel's area
contributes ``f`` of its value (area sampling on a ``supersample x supersample`` grid), so
the boundary of a rendered ellipse is exactly the true ellipse and an edge detector's
points should lie on it.

Nothing here needs scikit-image.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Shape", "TrueEllipse", "SyntheticScene", "SceneScore", "render", "random_scene", "ellipse_boundary",
    "over_background", "score_detections", "dot_grid",
]


@dataclass(frozen=True)
class Shape:
    """A filled shape: ``kind`` ``"ellipse"`` (``center``, ``semi_axes``, ``angle``) or
    ``"polygon"`` (convex, ``vertices`` (K, 2)); ``value`` its gray level."""

    kind: str
    value: float
    center: tuple[float, float] = (0.0, 0.0)
    semi_axes: tuple[float, float] = (1.0, 1.0)
    angle: float = 0.0
    vertices: np.ndarray | None = None

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of the points ``(x, y)`` (any equal shapes) inside the shape."""
        if self.kind == "ellipse":
            ct, st = np.cos(self.angle), np.sin(self.angle)
            dx, dy = x - self.center[0], y - self.center[1]
            u = (ct * dx + st * dy) / self.semi_axes[0]
            v = (-st * dx + ct * dy) / self.semi_axes[1]
            return u * u + v * v <= 1.0
        vt = np.asarray(self.vertices, dtype=float)
        nxt = np.roll(vt, -1, axis=0)
        area2 = np.sum(vt[:, 0] * nxt[:, 1] - nxt[:, 0] * vt[:, 1])
        sgn = 1.0 if area2 >= 0 else -1.0
        ok = np.ones(np.broadcast_shapes(np.shape(x), np.shape(y)), dtype=bool)
        for (x0, y0), (x1, y1) in zip(vt, nxt):
            ok &= sgn * ((x1 - x0) * (y - y0) - (y1 - y0) * (x - x0)) >= 0
        return ok

    def bbox(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)``."""
        if self.kind == "ellipse":
            a, b = self.semi_axes
            ct, st = np.cos(self.angle), np.sin(self.angle)
            hx = np.hypot(a * ct, b * st)
            hy = np.hypot(a * st, b * ct)
            return self.center[0] - hx, self.center[0] + hx, self.center[1] - hy, self.center[1] + hy
        vt = np.asarray(self.vertices, dtype=float)
        return vt[:, 0].min(), vt[:, 0].max(), vt[:, 1].min(), vt[:, 1].max()


@dataclass(frozen=True)
class TrueEllipse:
    """Ground truth of a rendered ellipse.

    ``visible_fraction``: fraction of the boundary (uniform in the eccentric anomaly
    ``t``, 720 samples) that is inside the image, not covered by a later shape (0.1 px and
    1.5 px inside the boundary) and with contrast at least
    ``min_contrast`` across it (1.5 px on either side); ``visible_deg`` = 360 times it;
    ``full``: visible_fraction >= 0.99.
    """

    center: tuple[float, float]
    semi_axes: tuple[float, float]
    angle: float
    value: float
    visible_fraction: float
    layer: int

    @property
    def visible_deg(self) -> float:
        return 360.0 * self.visible_fraction

    @property
    def full(self) -> bool:
        return self.visible_fraction >= 0.99


@dataclass(frozen=True)
class SyntheticScene:
    """A rendered scene: ``image`` (H, W) float with noise, ``clean`` without, the shapes
    in drawing order, and the truth of every ellipse."""

    image: np.ndarray
    clean: np.ndarray
    shapes: list[Shape]
    ellipses: list[TrueEllipse] = field(default_factory=list)
    noise: float = 0.0


def ellipse_boundary(center, semi_axes, angle, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (K, 2) at eccentric anomalies ``t`` and the outward unit normals (K, 2)."""
    a, b = semi_axes
    ct, st = np.cos(angle), np.sin(angle)
    ex, ey = a * np.cos(t), b * np.sin(t)
    p = np.stack([center[0] + ct * ex - st * ey, center[1] + st * ex + ct * ey], -1)
    nx, ny = np.cos(t) / a, np.sin(t) / b  # gradient of (u/a)^2 + (v/b)^2 in the frame
    n = np.stack([ct * nx - st * ny, st * nx + ct * ny], -1)
    return p, n / np.linalg.norm(n, axis=-1, keepdims=True)


def render(
    shape: tuple[int, int],
    shapes: list[Shape],
    background: float | np.ndarray = 0.5,
    supersample: int = 4,
) -> np.ndarray:
    """Render ``shapes`` in order (later on top) over ``background`` with area sampling.

    Parameters
    ----------
    shape : (H, W)
    shapes : list of Shape
    background : float or (H, W) array
    supersample : int
        Samples per pixel along each axis (coverage resolution ``1 / supersample**2``).

    Returns
    -------
    (H, W) float64 image.
    """
    h, w = shape
    img = np.broadcast_to(np.asarray(background, dtype=float), (h, w)).copy()
    s = int(supersample)
    off = (np.arange(s) + 0.5) / s - 0.5
    for sh in shapes:
        x0, x1, y0, y1 = sh.bbox()
        c0, c1 = max(int(np.floor(x0)) - 1, 0), min(int(np.ceil(x1)) + 2, w)
        r0, r1 = max(int(np.floor(y0)) - 1, 0), min(int(np.ceil(y1)) + 2, h)
        if c0 >= c1 or r0 >= r1:
            continue
        cols = np.arange(c0, c1)
        rows = np.arange(r0, r1)
        xs = (cols[:, None] + off[None, :]).ravel()  # (nc*s)
        ys = (rows[:, None] + off[None, :]).ravel()  # (nr*s)
        inside = sh.inside(xs[None, :], ys[:, None])  # (nr*s, nc*s)
        cov = inside.reshape(r1 - r0, s, c1 - c0, s).mean(axis=(1, 3))
        sub = img[r0:r1, c0:c1]
        img[r0:r1, c0:c1] = sub * (1.0 - cov) + sh.value * cov
    return img


def _top_layer(shapes: list[Shape], x: np.ndarray, y: np.ndarray) -> np.ndarray:
    top = np.full(np.shape(x), -1)
    for k, sh in enumerate(shapes):
        top[sh.inside(x, y)] = k
    return top


def _values(shapes: list[Shape], top: np.ndarray, background: float) -> np.ndarray:
    vals = np.array([background] + [s.value for s in shapes])
    return vals[top + 1]


def truth_of(
    shapes: list[Shape], shape: tuple[int, int], background: float = 0.5, min_contrast: float = 0.08,
    margin: float = 2.0, n_samples: int = 720,
) -> list[TrueEllipse]:
    """Ground truth (:class:`TrueEllipse`) of every ellipse among ``shapes``."""
    h, w = shape
    t = np.linspace(0.0, 2 * np.pi, n_samples, endpoint=False)
    out = []
    for k, sh in enumerate(shapes):
        if sh.kind != "ellipse":
            continue
        p, n = ellipse_boundary(sh.center, sh.semi_axes, sh.angle, t)
        pin, pout, pon = p - 1.5 * n, p + 1.5 * n, p - 0.1 * n
        top_in = _top_layer(shapes, pin[:, 0], pin[:, 1])
        top_on = _top_layer(shapes, pon[:, 0], pon[:, 1])
        top_out = _top_layer(shapes, pout[:, 0], pout[:, 1])
        v_out = _values(shapes, top_out, background)
        inimg = (p[:, 0] >= margin) & (p[:, 0] <= w - 1 - margin) & (p[:, 1] >= margin) & (
            p[:, 1] <= h - 1 - margin
        )
        vis = inimg & (top_on == k) & (top_in == k) & (top_out != k) & (np.abs(sh.value - v_out) >= min_contrast)
        out.append(
            TrueEllipse(
                center=tuple(float(c) for c in sh.center),
                semi_axes=tuple(float(c) for c in sh.semi_axes),
                angle=float(sh.angle),
                value=float(sh.value),
                visible_fraction=float(np.mean(vis)),
                layer=k,
            )
        )
    return out


def _random_polygon(rng: np.random.Generator, h: int, w: int, value: float) -> Shape:
    kind = rng.integers(3)
    cx, cy = rng.uniform(0, w), rng.uniform(0, h)
    th = rng.uniform(0, np.pi)
    ct, st = np.cos(th), np.sin(th)
    if kind == 0:  # rectangle
        hw, hh = rng.uniform(8, 0.25 * w), rng.uniform(8, 0.25 * h)
    elif kind == 1:  # bar / thick line
        hw, hh = rng.uniform(0.15 * w, 0.5 * w), rng.uniform(1.5, 4.0)
    else:  # triangle
        r = rng.uniform(10, 0.25 * min(h, w))
        ang = np.sort(rng.uniform(0, 2 * np.pi, 3))
        v = np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang)], -1)
        return Shape("polygon", value, vertices=v)
    loc = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh]])
    v = np.stack([cx + ct * loc[:, 0] - st * loc[:, 1], cy + st * loc[:, 0] + ct * loc[:, 1]], -1)
    return Shape("polygon", value, vertices=v)


def _contrasting(rng: np.random.Generator, background: float) -> float:
    """A gray level at least 0.2 away from ``background``."""
    while True:
        v = float(rng.uniform(0.05, 0.95))
        if abs(v - background) >= 0.2:
            return v


def random_scene(
    rng: np.random.Generator | int | None = None,
    shape: tuple[int, int] = (240, 320),
    n_ellipses: tuple[int, int] = (1, 4),
    n_clutter: tuple[int, int] = (2, 6),
    n_occluders: tuple[int, int] = (0, 2),
    axis_range: tuple[float, float] = (12.0, 90.0),
    ratio_range: tuple[float, float] = (0.4, 0.95),
    min_minor: float = 8.0,
    noise: float = 0.02,
    background: float = 0.5,
    supersample: int = 4,
) -> SyntheticScene:
    """A random scene: polygon clutter, then ellipses (some partly outside the image or
    under other ellipses), then polygon occluders, Gaussian noise of std ``noise``.

    Parameters
    ----------
    rng : Generator, int or None
    shape : (H, W)
    n_ellipses, n_clutter, n_occluders : (low, high) inclusive ranges of counts
    axis_range : range of the semi-major axis (pixels)
    ratio_range : range of ``b / a``
    min_minor : smallest semi-minor axis (pixels)
    noise : float
        Standard deviation of the additive Gaussian noise (gray levels in [0, 1]).

    Returns
    -------
    SyntheticScene
    """
    rng = np.random.default_rng(rng)
    h, w = shape
    shapes: list[Shape] = []
    for _ in range(rng.integers(n_clutter[0], n_clutter[1] + 1)):
        shapes.append(_random_polygon(rng, h, w, _contrasting(rng, background)))
    centers: list[tuple[float, float, float]] = []
    n_e = int(rng.integers(n_ellipses[0], n_ellipses[1] + 1))
    amax = min(axis_range[1], 0.45 * min(h, w))
    for _ in range(n_e):
        for _try in range(50):
            a = float(rng.uniform(axis_range[0], amax))
            b = max(a * float(rng.uniform(*ratio_range)), min(min_minor, a))
            cx, cy = float(rng.uniform(0.1 * w, 0.9 * w)), float(rng.uniform(0.1 * h, 0.9 * h))
            if all(np.hypot(cx - x, cy - y) > 0.6 * (a + r) for x, y, r in centers):
                break
        centers.append((cx, cy, a))
        shapes.append(
            Shape("ellipse", _contrasting(rng, background), center=(cx, cy), semi_axes=(a, b),
                  angle=float(rng.uniform(-np.pi / 2, np.pi / 2)))
        )
    for _ in range(rng.integers(n_occluders[0], n_occluders[1] + 1)):
        shapes.append(_random_polygon(rng, h, w, _contrasting(rng, background)))
    clean = render(shape, shapes, background, supersample)
    img = clean + noise * rng.standard_normal(clean.shape)
    return SyntheticScene(
        image=img, clean=clean, shapes=shapes, ellipses=truth_of(shapes, shape, background), noise=noise
    )


def dot_grid(
    rng: np.random.Generator | int | None = None,
    shape: tuple[int, int] = (300, 400),
    radius: float = 6.0,
    spacing: float = 30.0,
    rows: int = 7,
    cols: int = 9,
    value: float = 0.1,
    background: float = 0.9,
    noise: float = 0.01,
    supersample: int = 4,
) -> SyntheticScene:
    """A calibration target seen obliquely: a ``rows x cols`` grid of dark circles of
    ``radius`` px, ``spacing`` px apart, under a random affine view (rotation within
    +-0.5 rad, the grid compressed to 0.6-1.0 along one axis, scaled 0.9-1.1 along the
    other, sheared by up to 0.3), so every dot is an ellipse of the same shape.

    Parameters
    ----------
    rng : Generator, int or None
    shape : (H, W)
    radius, spacing : float
        Of the circles on the target (pixels before the view).
    rows, cols : int
    value, background : float
        Gray levels of the dots and of the target.
    noise : float
        Standard deviation of the additive Gaussian noise.

    Returns
    -------
    SyntheticScene
    """
    rng = np.random.default_rng(rng)
    th = rng.uniform(-0.5, 0.5)
    sx, sy, sh = rng.uniform(0.6, 1.0), rng.uniform(0.9, 1.1), rng.uniform(-0.3, 0.3)
    view = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) @ np.array([[sx, sh], [0.0, sy]])
    u, sv, _ = np.linalg.svd(view)  # a circle of radius r maps to semi-axes r * sv
    angle = float(np.arctan2(u[1, 0], u[0, 0]))
    mid = np.array([shape[1] / 2.0, shape[0] / 2.0])
    shapes = [
        Shape("ellipse", value, center=tuple(mid + view @ np.array([(j - (cols - 1) / 2) * spacing,
                                                                      (i - (rows - 1) / 2) * spacing])),
              semi_axes=(float(sv[0] * radius), float(sv[1] * radius)), angle=angle)
        for i in range(rows) for j in range(cols)
    ]
    clean = render(shape, shapes, background, supersample)
    img = clean + noise * rng.standard_normal(clean.shape)
    return SyntheticScene(image=img, clean=clean, shapes=shapes, ellipses=truth_of(shapes, shape, background),
                          noise=noise)


def over_background(
    scene: SyntheticScene, background: np.ndarray, noise: float | None = None,
    rng: np.random.Generator | int | None = None, supersample: int = 4,
) -> SyntheticScene:
    """The shapes of ``scene`` rendered over another ``background``, e.g. a crop of a
    texture photograph (its texture is no ellipse: detections on it are false).

    Parameters
    ----------
    scene : SyntheticScene
    background : (H, W) array of gray levels, the scene's shape
    noise : float, optional
        Standard deviation of the Gaussian noise added (default: the scene's).
    rng : Generator, int or None
    supersample : int

    Returns
    -------
    SyntheticScene
        Its truth is that of the shapes, with the contrast rule of :func:`truth_of` taken
        against the mean of ``background``.
    """
    bg = np.asarray(background, dtype=float)
    if bg.shape != scene.image.shape:
        raise ValueError(f"background has shape {bg.shape}, the scene {scene.image.shape}")
    nz = scene.noise if noise is None else float(noise)
    clean = render(bg.shape, scene.shapes, bg, supersample)
    img = clean + nz * np.random.default_rng(rng).standard_normal(clean.shape)
    truth = truth_of(scene.shapes, bg.shape, float(bg.mean()))
    return SyntheticScene(image=img, clean=clean, shapes=list(scene.shapes), ellipses=truth, noise=nz)


@dataclass(frozen=True)
class SceneScore:
    """How a detector did on one :class:`SyntheticScene` (see :func:`score_detections`).

    Attributes
    ----------
    true_positives, false_positives : int
        Detections on / off a rendered ellipse.
    false : list of int
        Indices (into the detections) of the false positives.
    missed : list of int
        Indices (into ``scene.ellipses``) of ellipses with at least ``min_visible_deg`` of
        visible boundary that no detection matches.
    errors : list of tuple
        For each matched full ellipse: ``(index, centre error (px), largest semi-axis
        error (px), angle error (degrees), b / a)``.
    """

    true_positives: int
    false_positives: int
    false: list[int]
    missed: list[int]
    errors: list[tuple[int, float, float, float, float]]


def _sampson_distance(center, semi_axes, angle, pts: np.ndarray) -> np.ndarray:
    """First-order distances of ``pts`` (K, 2) to an ellipse (the conic's value over its
    gradient norm, in pixels)."""
    ct, st = np.cos(angle), np.sin(angle)
    dx, dy = pts[:, 0] - center[0], pts[:, 1] - center[1]
    u = (ct * dx + st * dy) / semi_axes[0]
    v = (-st * dx + ct * dy) / semi_axes[1]
    q = u * u + v * v - 1.0
    gu, gv = 2 * u / semi_axes[0], 2 * v / semi_axes[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q / np.hypot(gu, gv)


def score_detections(
    scene: SyntheticScene, found, tol: float = 1.5, frac: float = 0.8, center_frac: float = 0.25,
    min_visible_deg: float = 90.0,
) -> SceneScore:
    """Score detected ellipses against a scene's truth.

    A detection is *on* a true ellipse when at least ``frac`` of its edge points lie within
    ``tol`` px of it (first-order distance); it *matches* that ellipse when it is on it and
    its centre is within ``center_frac`` times the true semi-major axis.  A detection on no
    true ellipse is a false positive.

    Parameters
    ----------
    scene : SyntheticScene
    found : sequence of objects with ``center``, ``semi_axes``, ``angle`` and ``points``
        (K, 2), e.g. :class:`geomfit.image.DetectedEllipse`
    tol, frac, center_frac, min_visible_deg : float

    Returns
    -------
    SceneScore

    Examples
    --------
    >>> from geomfit.image import detect_ellipses
    >>> scene = random_scene(3)
    >>> s = score_detections(scene, detect_ellipses(scene.image))
    >>> s.false_positives, s.missed
    (0, [])
    """
    truths = scene.ellipses
    on = np.zeros((len(found), len(truths)), dtype=bool)
    for i, det in enumerate(found):
        pts = np.asarray(det.points, dtype=float).reshape(-1, 2)
        for j, t in enumerate(truths):
            d = _sampson_distance(t.center, t.semi_axes, t.angle, pts)
            on[i, j] = pts.shape[0] > 0 and float(np.mean(np.abs(d) <= tol)) >= frac
    tp = int(on.any(1).sum())
    missed, errors = [], []
    for j, t in enumerate(truths):
        match = [
            i for i in range(len(found))
            if on[i, j] and np.hypot(*(np.asarray(found[i].center) - t.center)) < center_frac * t.semi_axes[0]
        ]
        if t.visible_deg >= min_visible_deg and not match:
            missed.append(j)
        if t.full and match:
            d = found[match[0]]
            dang = (float(d.angle) - t.angle + np.pi / 2) % np.pi - np.pi / 2
            errors.append((
                j,
                float(np.hypot(*(np.asarray(d.center) - t.center))),
                float(np.abs(np.asarray(d.semi_axes) - t.semi_axes).max()),
                float(abs(np.degrees(dang))),
                t.semi_axes[1] / t.semi_axes[0],
            ))
    false = [i for i in range(len(found)) if not on[i].any()]
    return SceneScore(tp, len(false), false, missed, errors)
