"""Speed of geomfit.image on the issue-7 examples (and its accuracy on synthetic scenes).

Run:  python benchmarks/bench_image.py [--repeat 3] [--scenes 50] [--first-seed 0]
                                       [--jobs 1] [--list] [--no-timing] [--variant V]
                                       [--dots R] [--min-axis M] [--texture N]
                                       [--photos] [--big-scene N] [--many N]
                                       [--references]

* ``detect_ellipses(skimage.data.coffee())`` (400 x 600 RGB) and
  ``epipolar_geometry(*skimage.data.stereo_motorcycle()[:2])`` (two 500 x 741 RGB):
  warm (best of ``--repeat`` calls in this process) and cold (a fresh Python process, its
  whole wall time: interpreter start-up and imports included, as for one CLI call; best of
  3 after one run that writes the bytecode cache, as ``pip install`` does); and
  ``geomfit detect coffee.png`` itself, the same way.  Each detection
  time is also given as a ratio to ``skimage.feature.canny`` on the same image in the
  same run (coffee: ``canny(gray, sigma=2)``; the synthetic scenes: ``canny(image,
  sigma=1.5)``), the issue's targets being 8x (coffee, warm) and 3x (synthetic).
* Synthetic 240 x 320 scenes (``geomfit.image.synthetic.random_scene``, seeds 0..N-1):
  time per image (and its ratio to canny), precision, recall of ellipses with >= 90
  degrees of visible boundary,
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
* ``--texture N``: the hostile battery, a smooth random texture of N x N px
  (``gaussian_filter(noise, 3)`` rescaled to 0.25 contrast), detected in a fresh process:
  wall and CPU time, peak memory (RSS) and the budget warnings (``DetectorParams``'s
  ``max_pair_tests``, ``max_pair_fits``).
* ``--big-scene N``: a realistic N x N scene (:func:`big_scene`: 20-30 ellipses of
  semi-major axes 20-400 px among 40-80 clutter polygons and 5-10 occluders, noise 0.02),
  rendered here and detected in a fresh process: wall and CPU time, peak memory (RSS of
  the detecting process, which loads the image from a file) and the budget warnings.
* ``--many N``: ``detect_ellipses_many`` on N synthetic scenes in a list, one worker
  (``n_jobs=1``, in this process) against every core (``n_jobs=None``), alternated, best
  of ``--repeat``; and ``geomfit detect`` on a folder of the same scenes as 8-bit PNGs
  with ``--jobs 1`` and ``--jobs 0`` (every core), as fresh processes.
* ``--references``: the detector with its native kernels against their NumPy references
  (``geomfit.image._kernels.set_native``), CPU time of this process (best of 2-3), on
  coffee and 20 synthetic scenes, each as a ratio to canny's CPU time.
* ``--photos``: the scikit-image photographs as PNG and saved as JPEG at quality 90 and
  75 (Pillow): detections per image in each form, and how many of the JPEG detections
  match none of the PNG ones (centre within 2 px and semi-axes within 5%); as a control,
  the same for the PNG with Gaussian noise of 0.5 gray levels (of 255) added.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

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
    from skimage.feature import canny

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
    t_canny = best_time(lambda: canny(img, sigma=1.5), 3)
    score = score_detections(sc, det)
    n90 = sum(t.visible_deg >= 90 for t in sc.ellipses)
    info = {
        "missed": [(i, sc.ellipses[i].semi_axes, sc.ellipses[i].visible_deg) for i in score.missed],
        "false": [(tuple(np.round(det[k].center, 1).tolist()), tuple(np.round(det[k].semi_axes, 1).tolist()))
                  for k in score.false],
    }
    info["canny"] = t_canny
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
    ap.add_argument("--texture", type=int, default=0, metavar="N",
                    help="time and peak memory on an N x N smooth random texture (fresh process)")
    ap.add_argument("--big-scene", type=int, default=0, metavar="N",
                    help="time and peak memory on a realistic N x N synthetic scene (fresh process)")
    ap.add_argument("--many", type=int, default=0, metavar="N",
                    help="detect_ellipses_many / geomfit detect on N scenes: one worker against every core")
    ap.add_argument("--references", action="store_true",
                    help="native kernels against their NumPy references (CPU time)")
    ap.add_argument("--photos", action="store_true", help="the skimage.data photographs: PNG vs JPEG 90 / 75")
    args = ap.parse_args(argv)

    if args.texture:
        texture(args.texture)
        return 0
    if args.big_scene:
        big_scene(args.big_scene)
        return 0
    if args.many:
        many(args.many, args.repeat)
        return 0
    if args.references:
        references()
        return 0
    if args.photos:
        photos()
        return 0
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
    errs, total, total_canny = [], 0.0, 0.0
    for seed, dt, score, n, info in results:
        total += dt
        total_canny += info["canny"]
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
          f"{total / args.scenes * 1000:.0f} ms per image = {total / total_canny:.1f} x canny(image, "
          f"sigma=1.5) ({total_canny / args.scenes * 1000:.1f} ms; target <= 3 x)")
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
    from skimage.feature import canny

    from geomfit.image import as_gray, detect_ellipses, epipolar_geometry

    coffee = skimage.data.coffee()
    gray = as_gray(coffee)
    left, right, _ = skimage.data.stereo_motorcycle()
    found = detect_ellipses(coffee)
    found1 = detect_ellipses(coffee, fine=False)
    res = epipolar_geometry(left, right)
    t_canny = best_time(lambda: canny(gray, sigma=2), max(repeat, 5))
    t_det = best_time(lambda: detect_ellipses(coffee), repeat)
    t_det1 = best_time(lambda: detect_ellipses(coffee, fine=False), repeat)
    t_epi = best_time(lambda: epipolar_geometry(left, right), repeat)
    print(f"canny(gray coffee, sigma=2): {t_canny * 1000:.1f} ms (the unit of the ratios; "
          f"target: detect coffee warm <= 8 x)")
    print(f"{'task':<26}{'warm (s)':>10}{'x canny':>9}{'cold (s)':>10}  result")
    for name, warm, note, ratio in (
        ("detect coffee", t_det, f"{len(found)} ellipses", t_det / t_canny),
        ("detect coffee, one scale", t_det1, f"{len(found1)} ellipses (fine=False)", t_det1 / t_canny),
        ("epipolar motorcycle", t_epi, f"{len(res.matches)} matches, {int(res.inliers.sum())} inliers", None),
    ):
        cold = cold_time([sys.executable, "-c", COLD[name]])
        rtxt = f"{ratio:>9.0f}" if ratio is not None else f"{'':>9}"
        print(f"{name:<26}{warm:>10.2f}{rtxt}{cold:>10.2f}  {note}")
    cli = cold_time([sys.executable, "-m", "geomfit.cli", "detect", str(_coffee_png())])
    print(f"{'geomfit detect coffee.png':<26}{'':>10}{'':>9}{cli:>10.2f}  the CLI, the whole process")


def _coffee_png():
    import importlib.util

    return Path(importlib.util.find_spec("skimage").submodule_search_locations[0]) / "data" / "coffee.png"


def cold_time(cmd: list, repeat: int = 3) -> float:
    """Wall time (s) of ``cmd`` as a fresh process, interpreter start-up included: best of
    ``repeat`` runs after one untimed run that writes Python's bytecode cache (as ``pip
    install`` does; ``PYTHONDONTWRITEBYTECODE`` is dropped from the environment for these
    runs, else every run compiles geomfit's modules again: ~0.04-0.1 s); NaN if it fails."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if subprocess.run(cmd, capture_output=True, env=env).returncode != 0:
        return float("nan")
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run(cmd, capture_output=True, env=env)
        best = min(best, time.perf_counter() - t)
    return best


# the end of the fresh-process scripts below: detect in `img`, print the count, wall and CPU
# time, peak RSS (GB), the number of warnings, then the warnings
DETECT_AND_REPORT = """
from geomfit.image import detect_ellipses
t, c = time.perf_counter(), time.process_time()
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    found = detect_ellipses(img)
print(len(found), time.perf_counter() - t, time.process_time() - c,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, len(w))
for x in w:
    print(str(x.message))
"""


TEXTURE = """
import resource, sys, time, warnings
import numpy as np
from geomfit.image._ndi import gaussian_filter
n = {n}
img = gaussian_filter(np.random.default_rng(0).standard_normal((n, n)), 3.0, (0, 0))
img = 0.5 + 0.25 * (img - img.min()) / np.ptp(img) - 0.125
""" + DETECT_AND_REPORT


def texture(n: int) -> None:
    """The hostile battery: an n x n smooth random texture, detected in a fresh process."""
    out = subprocess.run([sys.executable, "-c", TEXTURE.format(n=n)], capture_output=True, text=True)
    if out.returncode != 0:
        print(f"texture {n} x {n}: failed (exit {out.returncode}): {out.stderr.strip()[-500:]}")
        return
    lines = out.stdout.strip().splitlines()
    k, wall, cpu, rss, nw = lines[0].split()
    print(f"texture {n} x {n}: {k} ellipses, wall {float(wall):.1f} s, CPU {float(cpu):.1f} s, peak RSS "
          f"{float(rss):.2f} GB (targets at 2000 x 2000: <= 10 s, <= 1.5 GB); {nw} budget warning(s)")
    for line in lines[1:]:
        print("  warning:", line)


BIG = """
import resource, sys, time, warnings
import numpy as np
img = np.load(sys.argv[1])
""" + DETECT_AND_REPORT


def big_scene(n: int, seed: int = 0) -> None:
    """A realistic n x n scene (many ellipses, clutter, occluders), detected in a fresh
    process."""
    import os
    import tempfile

    from geomfit.image.synthetic import random_scene

    sc = random_scene(seed, shape=(n, n), n_ellipses=(20, 30), n_clutter=(40, 80), n_occluders=(5, 10),
                      axis_range=(20.0, 400.0), supersample=2)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.npy")
        np.save(path, sc.image)
        out = subprocess.run([sys.executable, "-c", BIG, path], capture_output=True, text=True)
    if out.returncode != 0:
        print(f"scene {n} x {n}: failed (exit {out.returncode}): {out.stderr.strip()[-500:]}")
        return
    lines = out.stdout.strip().splitlines()
    k, wall, cpu, rss, nw = lines[0].split()
    n90 = sum(t.visible_deg >= 90 for t in sc.ellipses)
    print(f"scene {n} x {n} ({len(sc.ellipses)} ellipses, {n90} with >= 90 deg visible): {k} detections, "
          f"wall {float(wall):.1f} s, CPU {float(cpu):.1f} s, peak RSS {float(rss):.2f} GB (target at "
          f"4000 x 4000: <= 2 GB); {nw} budget warning(s)")
    for line in lines[1:]:
        print("  warning:", line)


def references(rounds: int = 2) -> None:
    """The detector with the native kernels and with their NumPy references, CPU time."""
    import skimage.data
    from skimage.feature import canny

    from geomfit.image import _kernels, as_gray, detect_ellipses
    from geomfit.image.synthetic import random_scene

    coffee = skimage.data.coffee()
    gray = as_gray(coffee)
    scenes = [random_scene(s).image for s in range(20)]

    def cpu(fn, repeat):
        best = np.inf
        for _ in range(repeat):
            t = time.process_time()
            fn()
            best = min(best, time.process_time() - t)
        return best

    for _ in range(rounds):
        tc = cpu(lambda: canny(gray, sigma=2), 5)
        ts = cpu(lambda: [canny(s, sigma=1.5) for s in scenes], 3) / 20
        res = {}
        for on in (True, False):
            was = _kernels.set_native(on)
            try:
                res[on] = (cpu(lambda: detect_ellipses(coffee), 2),
                           cpu(lambda: [detect_ellipses(s) for s in scenes], 1) / 20)
            finally:
                _kernels.set_native(was)
        print(f"CPU: coffee native {res[True][0]:.2f} s ({res[True][0] / tc:.0f} x canny {tc * 1e3:.1f} ms), "
              f"NumPy references {res[False][0]:.2f} s ({res[False][0] / tc:.0f} x); scenes native "
              f"{res[True][1] * 1e3:.0f} ms ({res[True][1] / ts:.1f} x canny {ts * 1e3:.1f} ms), NumPy "
              f"{res[False][1] * 1e3:.0f} ms ({res[False][1] / ts:.1f} x)")


def many(n: int, repeat: int) -> None:
    """detect_ellipses_many and ``geomfit detect FOLDER`` on n synthetic scenes: one
    worker against every core, in the same run."""
    import os
    import tempfile

    from PIL import Image

    from geomfit.image import detect_ellipses_many
    from geomfit.image.many import resolve_jobs
    from geomfit.image.synthetic import random_scene

    imgs = [random_scene(s).image for s in range(n)]
    cores = resolve_jobs(None, n)
    one = all_ = np.inf
    for _ in range(repeat):
        one = min(one, best_time(lambda: detect_ellipses_many(imgs, n_jobs=1), 1))
        all_ = min(all_, best_time(lambda: detect_ellipses_many(imgs, n_jobs=None), 1))
    print(f"detect_ellipses_many, {n} scenes: n_jobs=1 {one:.2f} s, n_jobs=None ({cores} workers) "
          f"{all_:.2f} s: {one / all_:.2f} x")
    with tempfile.TemporaryDirectory() as tmp:
        for k, im in enumerate(imgs):
            Image.fromarray((np.clip(im, 0, 1) * 255).round().astype(np.uint8)).save(os.path.join(tmp, f"s{k:03d}.png"))
        cli = [sys.executable, "-m", "geomfit", "detect", tmp, "--out", os.path.join(tmp, "out.csv")]
        t1 = t0 = np.inf
        for _ in range(repeat):
            for jobs in ("1", "0"):
                t = time.perf_counter()
                subprocess.run(cli + ["--jobs", jobs], capture_output=True, check=True)
                dt = time.perf_counter() - t
                t1, t0 = (min(t1, dt), t0) if jobs == "1" else (t1, min(t0, dt))
    print(f"geomfit detect FOLDER ({n} PNGs), fresh process: --jobs 1 {t1:.2f} s, --jobs 0 {t0:.2f} s: "
          f"{t1 / t0:.2f} x")


#: the 20 scikit-image photographs of ``--photos`` (those bundled with it)
PHOTOS = ("astronaut", "brick", "camera", "cat", "cell", "chelsea", "clock", "coffee", "coins", "colorwheel",
          "grass", "gravel", "hubble_deep_field", "immunohistochemistry", "moon", "motorcycle_left", "page",
          "retina", "rocket", "text")


def _photo(name: str) -> np.ndarray:
    import skimage.data

    if name == "motorcycle_left":
        return skimage.data.stereo_motorcycle()[0]
    return getattr(skimage.data, name)()


def _jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    import io

    from PIL import Image

    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = (np.clip(a.astype(float) / (255.0 if a.max() > 1 else 1.0), 0, 1) * 255).round().astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, "JPEG", quality=quality)
    return np.asarray(Image.open(buf))


def _matches(e, ref) -> bool:
    return any(np.hypot(*(e.center - r.center)) <= 2.0 and np.all(np.abs(e.semi_axes - r.semi_axes)
                                                                 <= 0.05 * r.semi_axes) for r in ref)


def photos(names=PHOTOS, qualities=(90, 75)) -> None:
    """Detections on each photograph as PNG (lossless) and as JPEG at each quality."""
    from geomfit.image import as_gray, detect_ellipses

    heads = [f"JPEG {q}" for q in qualities] + ["noise 0.5"]
    print(f"{'image':<22}{'PNG':>5}" + "".join(f"{h:>11}{'new':>5}" for h in heads))
    tot = np.zeros(1 + 2 * len(heads), dtype=int)
    rng = np.random.default_rng(0)
    for name in names:
        img = _photo(name)
        ref = detect_ellipses(img)
        row = [len(ref)]
        gray = as_gray(img)
        for version in [_jpeg(img, q) for q in qualities] + [gray + rng.normal(0, 0.5 / 255, gray.shape)]:
            det = detect_ellipses(version)
            row += [len(det), sum(not _matches(e, ref) for e in det)]
        tot += row
        print(f"{name:<22}{row[0]:>5}" + "".join(f"{row[1 + 2 * i]:>11}{row[2 + 2 * i]:>5}"
                                                  for i in range(len(heads))))
    print(f"{'total':<22}{tot[0]:>5}" + "".join(f"{tot[1 + 2 * i]:>11}{tot[2 + 2 * i]:>5}"
                                                 for i in range(len(heads))))


if __name__ == "__main__":
    sys.exit(main())
