"""Speed of geomfit.image on the issue-7 examples (and its accuracy on synthetic scenes).

Run:  python benchmarks/bench_image.py [--repeat 3] [--scenes 50] [--first-seed 0]
                                       [--jobs 1] [--list] [--no-timing] [--variant V]
                                       [--dots R] [--min-axis M]

* ``detect_ellipses(skimage.data.coffee())`` (400 x 600 RGB) and
  ``epipolar_geometry(*skimage.data.stereo_motorcycle()[:2])`` (two 500 x 741 RGB):
  warm (best of ``--repeat`` calls in this process) and cold (a fresh Python process:
  imports of numpy / scipy / scikit-image included, as for one CLI call).
* Synthetic 240 x 320 scenes (``geomfit.image.synthetic.random_scene``, seeds 0..N-1):
  time per image, precision, recall of ellipses with >= 90 degrees of visible boundary,
  and the errors on full ellipses (``geomfit.image.synthetic.score_detections``, the
  scoring of the tests).  ``--first-seed 200 --scenes 200`` scores held-out scenes;
  ``--list`` names every miss, false detection and full ellipse outside the issue's
  tolerances (centre or semi-axes 0.5 px, angle 1 degree); ``--jobs`` runs scenes in
  parallel processes (the time per image is then per process).  ``--variant`` degrades
  each scene first, as photographs are: ``blur1.5`` / ``blur2.5`` (Gaussian blur of that
  many px, out of focus), ``dim0.3`` (gray levels and noise times 0.3 about 0.5:
  underexposed), ``jpeg50`` (JPEG at quality 50), ``shading`` (illumination 0.6-1.4x
  across the image), ``grass`` / ``gravel`` (the shapes over a crop of that scikit-image
  texture at 0.3 contrast: a textured low-contrast background).  ``--dots R`` scores
  calibration-like grids of 63 dots of radius R px under random affine views instead
  (``geomfit.image.synthetic.dot_grid``); ``--min-axis`` is passed to ``detect_ellipses``
  (dots of R = 6 px have semi-minor axes of 3.6-6 px, under its default of 6).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np


def best_time(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


COLD = {
    # (as ``geomfit detect coffee.png``: the file read by geomfit, not skimage.data, whose
    # skimage.io imports SciPy)
    "detect coffee": (
        "import time; t=time.perf_counter(); import importlib.util, os; from geomfit.image import "
        "detect_ellipses, load_image; f=os.path.join(importlib.util.find_spec('skimage').submodule_"
        "search_locations[0], 'data', 'coffee.png'); e=detect_ellipses(load_image(f)); "
        "print(time.perf_counter()-t)"
    ),
    "detect coffee, one scale": (
        "import time; t=time.perf_counter(); import importlib.util, os; from geomfit.image import "
        "detect_ellipses, load_image; f=os.path.join(importlib.util.find_spec('skimage').submodule_"
        "search_locations[0], 'data', 'coffee.png'); e=detect_ellipses(load_image(f), fine=False); "
        "print(time.perf_counter()-t)"
    ),
    "epipolar motorcycle": (
        "import time; t=time.perf_counter(); import skimage.data; from geomfit.image import "
        "epipolar_geometry; l,r,_=skimage.data.stereo_motorcycle(); "
        "e=epipolar_geometry(l,r); print(time.perf_counter()-t)"
    ),
}


VARIANTS = ("none", "blur1.5", "blur2.5", "dim0.3", "jpeg50", "shading", "grass", "gravel")


def on_texture(sc, name: str, seed: int):
    """The scene's shapes over a crop of a scikit-image texture photograph (``grass``,
    ``gravel``) at 0.3 of its contrast about 0.5, noise 0.02."""
    from skimage import data

    from geomfit.image.synthetic import over_background

    h, w = sc.image.shape
    src = getattr(data, name)().astype(float)
    src = (src - src.min()) / np.ptp(src)
    r0, c0 = (seed * 37) % (src.shape[0] - h), (seed * 53) % (src.shape[1] - w)
    return over_background(sc, 0.5 + 0.3 * (src[r0:r0 + h, c0:c0 + w] - 0.5), 0.02, seed)


def degrade(img: np.ndarray, variant: str) -> np.ndarray:
    """The scene image as a photograph might have it (see ``--variant``)."""
    if variant == "none":
        return img
    if variant.startswith("blur"):
        from geomfit.image._ndi import gaussian_filter

        return gaussian_filter(img, float(variant[4:]), (0, 0))
    if variant == "dim0.3":
        return 0.5 + 0.3 * (img - 0.5)
    if variant == "jpeg50":
        import io

        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray((np.clip(img, 0, 1) * 255).round().astype(np.uint8)).save(buf, "JPEG", quality=50)
        return np.asarray(Image.open(buf), dtype=float) / 255.0
    if variant == "shading":
        h, w = img.shape
        yy, xx = np.mgrid[:h, :w]
        return img * (0.6 + 0.8 * (xx / w) * (0.5 + yy / h) / 1.5)
    raise ValueError(f"unknown variant {variant!r}")


def _scene(seed: int, variant: str = "none", dots: float = 0.0, min_axis: float | None = None):
    from geomfit.image import detect_ellipses
    from geomfit.image.synthetic import dot_grid, random_scene, score_detections

    sc = dot_grid(seed, radius=dots) if dots > 0 else random_scene(seed)
    if variant in ("grass", "gravel"):
        sc = on_texture(sc, variant, seed)
        img = sc.image
    else:
        img = degrade(sc.image, variant)
    t0 = time.perf_counter()
    det = detect_ellipses(img) if min_axis is None else detect_ellipses(img, min_axis=min_axis)
    dt = time.perf_counter() - t0
    score = score_detections(sc, det)
    n90 = sum(t.visible_deg >= 90 for t in sc.ellipses)
    info = {
        "missed": [(i, sc.ellipses[i].semi_axes, sc.ellipses[i].visible_deg) for i in score.missed],
        "false": [(tuple(np.round(det[k].center, 1).tolist()), tuple(np.round(det[k].semi_axes, 1).tolist()))
                  for k in score.false],
    }
    return seed, dt, score, n90, info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--list", action="store_true", help="name each miss, false detection, accuracy failure")
    ap.add_argument("--no-timing", action="store_true", help="skip the coffee / motorcycle timings")
    ap.add_argument("--variant", choices=VARIANTS, default="none", help="degrade the synthetic scenes")
    ap.add_argument("--dots", type=float, default=0.0, metavar="R",
                    help="score grids of dots of radius R px instead (synthetic.dot_grid, 400 x 300)")
    ap.add_argument("--min-axis", type=float, default=None, help="detect_ellipses(min_axis=...)")
    args = ap.parse_args(argv)

    if not args.no_timing:
        timings(args.repeat)
    if args.scenes <= 0:
        return 0
    seeds = range(args.first_seed, args.first_seed + args.scenes)
    if args.jobs > 1:
        from multiprocessing import Pool

        with Pool(args.jobs) as pool:
            results = pool.starmap(_scene, [(s, args.variant, args.dots, args.min_axis) for s in seeds])
    else:
        results = [_scene(s, args.variant, args.dots, args.min_axis) for s in seeds]
    tp = fp = n90 = found90 = 0
    errs, total = [], 0.0
    for seed, dt, score, n, info in results:
        total += dt
        tp, fp = tp + score.true_positives, fp + score.false_positives
        n90, found90 = n90 + n, found90 + n - len(score.missed)
        errs += [e[1:] for e in score.errors]
        if args.list:
            for i, ax, vis in info["missed"]:
                print(f"seed {seed}: missed #{i} {ax[0]:.1f} x {ax[1]:.1f}, {vis:.0f} deg visible")
            for c, ax in info["false"]:
                print(f"seed {seed}: false detection at {c}, {ax[0]} x {ax[1]}")
            for i, ce, ae, ang, ratio in score.errors:
                if ce > 0.5 or ae > 0.5 or ang > 1.0:
                    print(f"seed {seed}: full #{i} off: centre {ce:.2f} px, semi-axes {ae:.2f} px, "
                          f"angle {ang:.2f} deg (b/a {ratio:.2f})")
    errs = np.array(errs).reshape(-1, 4)
    kind = f"dot grids (radius {args.dots:g})" if args.dots > 0 else "synthetic 240x320 scenes"
    print(f"\n{kind} {seeds.start}..{seeds.stop - 1}"
          f"{'' if args.variant == 'none' else ' (' + args.variant + ')'}: "
          f"{total / args.scenes * 1000:.0f} ms per image")
    print(f"precision {tp}/{tp + fp} = {tp / max(tp + fp, 1):.3f}; recall (>= 90 deg visible) "
          f"{found90}/{n90}")
    if len(errs):
        ok = (errs[:, 0] <= 0.5) & (errs[:, 1] <= 0.5) & (errs[:, 2] <= 1.0)
        print(f"full ellipses {len(errs)}: centre error median {np.median(errs[:, 0]):.3f} "
              f"max {errs[:, 0].max():.3f} px, semi-axis error median {np.median(errs[:, 1]):.3f} "
              f"max {errs[:, 1].max():.3f} px, angle error median {np.median(errs[:, 2]):.3f} "
              f"max {errs[:, 2].max():.3f} deg; within tolerance {int(ok.sum())}/{len(errs)}")
    return 0


def timings(repeat: int) -> None:
    import skimage.data

    from geomfit.image import detect_ellipses, epipolar_geometry

    coffee = skimage.data.coffee()
    left, right, _ = skimage.data.stereo_motorcycle()
    found = detect_ellipses(coffee)
    found1 = detect_ellipses(coffee, fine=False)
    res = epipolar_geometry(left, right)
    t_det = best_time(lambda: detect_ellipses(coffee), repeat)
    t_det1 = best_time(lambda: detect_ellipses(coffee, fine=False), repeat)
    t_epi = best_time(lambda: epipolar_geometry(left, right), repeat)
    print(f"{'task':<26}{'warm (s)':>10}{'cold (s)':>10}  result")
    for name, warm, note in (
        ("detect coffee", t_det, f"{len(found)} ellipses"),
        ("detect coffee, one scale", t_det1, f"{len(found1)} ellipses (fine=False)"),
        ("epipolar motorcycle", t_epi, f"{len(res.matches)} matches, {int(res.inliers.sum())} inliers"),
    ):
        out = subprocess.run([sys.executable, "-c", COLD[name]], capture_output=True, text=True)
        cold = float(out.stdout.strip().splitlines()[-1]) if out.returncode == 0 else float("nan")
        print(f"{name:<26}{warm:>10.2f}{cold:>10.2f}  {note}")


if __name__ == "__main__":
    sys.exit(main())
