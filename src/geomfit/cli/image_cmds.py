"""``geomfit detect``, ``geomfit epipolar`` and the photograph ``geomfit demo``.

Wiring (in :mod:`geomfit.cli`): ``image_cmds.add_parsers(sub)`` adds ``detect`` and
``epipolar``; the ``demo`` subcommand calls :func:`run_demo`, which runs ``detect`` on
scikit-image's ``coffee`` photograph and writes the overlay, or, without the ``image``
extra, says which extra to install and runs the synthetic demo (:func:`demo.run`).
Exit status: 0 success (also when no ellipse is found), 1 when the epipolar geometry
could not be estimated from the images, 2 for unreadable inputs and usage errors.
"""

from __future__ import annotations

import json
import time

from ._io import CliError

__all__ = ["add_parsers", "run_detect", "run_epipolar", "run_demo", "DEMO_OUT"]

#: where ``geomfit demo`` writes its overlay unless ``--out`` is given
DEMO_OUT = "geomfit-demo-coffee.png"


def add_parsers(sub) -> None:
    """Add the ``detect`` and ``epipolar`` subcommands to an argparse subparsers object."""
    p = sub.add_parser(
        "detect",
        help="detect ellipses in an image (needs the 'image' extra for files)",
        description="Detect ellipses (edges -> arcs -> ellipse growing -> optimal FNS fit with "
        "error bars) and optionally draw them over the image.",
    )
    p.add_argument("image", nargs="+",
                   help="image file(s) (PNG, JPEG, TIFF, ...) or folders of them")
    p.add_argument("--out", metavar="FILE",
                   help="FILE.png: an overlay of one image (ellipses and their edge points); "
                   "FILE.csv / .json / .parquet: a table of the detections, one row per ellipse, "
                   "column 'image' the file's name")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="detect on a Dask cluster, one task per image (a scheduler address, "
                   "'local', or 'local:N' for N local workers; needs the 'distributed' extra)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="worker processes for several images (default: every core; 1: one "
                   "image after the other in this process; the results are the same)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--points", action="store_true", help="include the edge points in the JSON")
    p.add_argument("--sigma", type=float, default=None, help="edge smoothing in pixels (default 1.5)")
    p.add_argument("--noise", default=None,
                   help="image noise std in gray levels [0, 1], 'auto' (default: estimated; "
                   "raises the edge thresholds on noisy images) or 'none' (fixed thresholds)")
    p.add_argument("--min-support", type=float, default=None,
                   help="smallest covered fraction of the perimeter (default 0.2)")
    p.add_argument("--min-axis", type=float, default=None,
                   help="smallest semi-minor axis in pixels (default 6; 3 for small markers)")
    p.add_argument("--max-axis", type=float, default=None,
                   help="largest semi-major axis in pixels (default: twice the image diagonal)")
    p.add_argument("--max-ellipses", type=int, default=None, help="report at most this many")
    p.add_argument("--method", default=None, help="conic method of the final fit (default fns)")
    p.add_argument("--one-scale", action="store_true",
                   help="no second pass at 2/3 of the edge smoothing (2-3x faster; "
                   "misses ellipses whose edges run 2-4 px from another edge)")
    p.add_argument("--param", action="append", default=None, metavar="NAME=VALUE",
                   help="set any field of geomfit.image.DetectorParams (repeatable; e.g. "
                   "--param pair_bridge=0.5 --param fine=false); the options above are "
                   "shorthands for its fields sigma, noise, min_support, min_axis, max_axis, "
                   "max_ellipses, method and fine")
    p.set_defaults(func=run_detect)

    q = sub.add_parser(
        "epipolar",
        help="fundamental matrix and epipolar lines of an image pair (needs the 'image' extra)",
        description="Match ORB features, estimate F robustly, refine it optimally (EFNS) on the "
        "inliers and optionally draw epipolar lines in both images.",
    )
    q.add_argument("left", help="first image file")
    q.add_argument("right", help="second image file")
    q.add_argument("--out", help="write an overlay PNG (both images, inliers, epipolar lines)")
    q.add_argument("--json", action="store_true", help="print the result as JSON")
    q.add_argument("--threshold", type=float, default=1.0, help="inlier Sampson distance, px (default 1)")
    q.add_argument("--lines", type=int, default=20, help="epipolar lines to draw (default 20)")
    q.add_argument("--seed", type=int, default=0, help="random seed of the robust estimation")
    q.add_argument("--features", choices=("auto", "native", "skimage"), default="auto",
                   help="ORB implementation: geomfit's compiled one (auto, native) or scikit-image's")
    q.set_defaults(func=run_epipolar)


def _image_module():
    try:
        from .. import image
    except ImportError as exc:  # pragma: no cover - geomfit.image imports without extras
        raise CliError(str(exc)) from None
    return image


def _read(path: str):
    gi = _image_module()
    try:
        return gi.load_image(path)
    except gi.MissingExtraError as exc:
        raise CliError(str(exc)) from None
    except gi.ImageError as exc:
        raise CliError(str(exc)) from None


def _param_value(name: str, text: str):
    """The value of ``--param NAME=TEXT`` as the field's type: a bool, None, a number or a
    string."""
    low = text.strip().lower()
    if low in ("none", "null"):
        return None
    from ..image import DetectorParams

    unit = DetectorParams.unit(name)
    if unit == "flag":
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise CliError(f"--param {name} must be true or false, got {text!r}")
    if unit == "name" or (name == "noise" and low == "auto"):
        return text.strip()
    try:
        return int(low) if unit == "count" else float(low)
    except ValueError:
        raise CliError(f"--param {name} must be a number ({unit}), got {text!r}") from None


def detect_kwargs(args) -> dict:
    """The keyword arguments of :func:`geomfit.image.detect_ellipses` (fields of
    :class:`geomfit.image.DetectorParams`) from the options of ``geomfit detect``
    (checked: :class:`CliError` for bad values)."""
    kw = {}
    if getattr(args, "sigma", None) is not None:
        if not args.sigma > 0:
            raise CliError("--sigma must be positive")
        kw["sigma"] = args.sigma
    if getattr(args, "noise", None) is not None:
        text = str(args.noise).strip().lower()
        if text in ("auto", "none"):
            kw["noise"] = None if text == "none" else "auto"
        else:
            try:
                kw["noise"] = float(text)
            except ValueError:
                raise CliError(f"--noise must be a number, 'auto' or 'none', got {args.noise!r}") from None
            if not 0 <= kw["noise"] < float("inf"):
                raise CliError("--noise must be a non-negative number")
    if getattr(args, "min_support", None) is not None:
        if not 0 <= args.min_support <= 1:
            raise CliError("--min-support must be in [0, 1]")
        kw["min_support"] = args.min_support
    for opt in ("min_axis", "max_axis"):  # (not `name`: that was the image's name once)
        v = getattr(args, opt, None)
        if v is not None:
            if not 0 < v < float("inf"):
                raise CliError(f"--{opt.replace('_', '-')} must be a positive number of pixels")
            kw[opt] = v
    if "min_axis" in kw and "max_axis" in kw and kw["min_axis"] > kw["max_axis"]:
        raise CliError("--min-axis must not exceed --max-axis")
    if getattr(args, "max_ellipses", None) is not None:
        kw["max_ellipses"] = args.max_ellipses
    if getattr(args, "one_scale", False):
        kw["fine"] = False
    if getattr(args, "method", None):
        from .. import METHODS

        if args.method not in METHODS:
            raise CliError(f"unknown method {args.method!r}; valid: {', '.join(sorted(METHODS))}")
        kw["method"] = args.method
    for item in getattr(args, "param", None) or ():
        name, sep, text = str(item).partition("=")
        name = name.strip().replace("-", "_")
        if not sep or not name:
            raise CliError(f"--param takes NAME=VALUE, got {item!r}")
        from ..image import DetectorParams

        if name not in DetectorParams.__dataclass_fields__:
            import difflib

            close = difflib.get_close_matches(name, list(DetectorParams.__dataclass_fields__), n=1)
            raise CliError(f"--param: unknown detector parameter {name!r}"
                           + (f" (did you mean {close[0]!r}?)" if close else ""))
        kw[name] = _param_value(name, text)
    from ..errors import InvalidParameterError
    from ..image import DetectorParams

    try:
        DetectorParams(**kw)
    except InvalidParameterError as exc:
        raise CliError(str(exc)) from None
    return kw


def _detect_and_report(img, name: str, args) -> int:
    gi = _image_module()
    kw = detect_kwargs(args)
    t0 = time.perf_counter()
    found = gi.detect_ellipses(img, **kw)
    elapsed = time.perf_counter() - t0
    out = getattr(args, "out", None)
    if out:
        try:
            gi.draw_ellipses(img, found, out)
        except (gi.ImageError, gi.MissingExtraError) as exc:
            raise CliError(str(exc)) from None
    shape = list(getattr(img, "shape", ()))
    if getattr(args, "json", False):
        from .fit_conic import json_safe

        doc = {
            "image": name,
            "shape": shape,
            "n_ellipses": len(found),
            "ellipses": [e.to_dict(points=getattr(args, "points", False)) for e in found],
            "time_s": elapsed,
            "overlay": out,
        }
        print(json.dumps(json_safe(doc), indent=2))
        return 0
    print(f"{name}: {len(found)} ellipse(s) in {elapsed:.2f} s")
    if found:
        print(f"{'#':>3}{'center (x, y)':>22}{'semi-axes':>20}{'angle':>8}{'support':>9}"
              f"{'resid':>7}{'points':>7}   std (cx, cy, a, b)")
    for k, e in enumerate(found):
        import math

        cen = f"({e.center[0]:.2f}, {e.center[1]:.2f})"
        ax = f"({e.semi_axes[0]:.2f}, {e.semi_axes[1]:.2f})"
        sd = ", ".join(f"{v:.2f}" for v in e.std[:4])
        print(f"{k:>3}{cen:>22}{ax:>20}{math.degrees(e.angle):>8.2f}{e.support:>9.2f}"
              f"{e.residual:>7.2f}{e.points.shape[0]:>7}   ({sd})")
    if out:
        print(f"overlay written to {out}")
    return 0


def run_detect(args) -> int:
    """``geomfit detect``: one image (the report and overlay below) or several
    (:mod:`geomfit.cli.detect_many`: a table of the detections, a progress counter)."""
    from . import detect_many

    return detect_many.run(args)


def run_epipolar(args) -> int:
    gi = _image_module()
    a = _read(args.left)
    b = _read(args.right)
    if not args.threshold > 0:
        raise CliError("--threshold must be positive")
    t0 = time.perf_counter()
    try:
        res = gi.epipolar_geometry(a, b, threshold=args.threshold, rng=args.seed, backend=args.features)
    except gi.MissingExtraError as exc:
        raise CliError(str(exc)) from None
    elapsed = time.perf_counter() - t0
    if args.out and res.ok:
        try:
            gi.draw_epipolar(a, b, res.F, res.x1, res.x2, args.out, n_lines=args.lines)
        except (gi.ImageError, gi.MissingExtraError) as exc:
            raise CliError(str(exc)) from None
    if args.json:
        from .fit_conic import json_safe

        doc = res.to_dict()
        doc.update(left=args.left, right=args.right, time_s=elapsed,
                   overlay=args.out if res.ok else None)
        print(json.dumps(json_safe(doc), indent=2))
    else:
        print(f"{len(res.matches)} matches ({res.matches.n_keypoints[0]} / "
              f"{res.matches.n_keypoints[1]} keypoints), {int(res.inliers.sum())} inliers, "
              f"status {res.status.name}, {elapsed:.2f} s")
        if res.ok:
            print("F (OpenCV convention x2^T F x1 = 0, unit norm):")
            for row in res.F:
                print("  " + "  ".join(f"{v: .6e}" for v in row))
            if args.out:
                print(f"overlay written to {args.out}")
    if not res.ok:
        import sys

        print(f"geomfit: could not estimate the epipolar geometry ({res.message})",
              file=sys.stderr)
        return 1
    return 0


def run_demo(args) -> int:
    """``geomfit demo``: ellipses in scikit-image's coffee photograph, or the synthetic demo
    (:func:`geomfit.cli.demo.run`) when the ``image`` extra is missing or ``--synthetic``."""
    from . import demo

    if getattr(args, "synthetic", False):
        return demo.run(args)
    gi = _image_module()
    if not gi.have_skimage():
        import sys

        print(
            f'geomfit demo: the photograph demo needs scikit-image: pip install "geomfit[{gi.EXTRA}]"'
            "; running the synthetic demo instead.",
            file=sys.stderr,
        )
        return demo.run(args)
    import argparse

    import skimage.data

    img = skimage.data.coffee()
    # the demo parser's own options (--sigma = noise level, --points = count, ...) belong
    # to the synthetic demo: the photograph runs with the detector's defaults
    det_args = argparse.Namespace(
        out=getattr(args, "out", None) or DEMO_OUT, json=bool(getattr(args, "json", False)),
        points=False, sigma=None, noise=None, min_support=None, min_axis=None, max_axis=None,
        max_ellipses=None, method=None, one_scale=False, param=None,
    )
    return _detect_and_report(img, "skimage.data.coffee()", det_args)
