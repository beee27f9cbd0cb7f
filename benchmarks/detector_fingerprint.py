"""Fingerprint of the ellipse detector's output, to check that a change keeps its finds.

Run:  python benchmarks/detector_fingerprint.py OUT.json [--seeds 200] [--jobs 2]
                                                [--variant V ...]
      python benchmarks/detector_fingerprint.py --compare A.json B.json

For every ``--variant`` of ``bench_image.py`` (all of them by default) and the
``random_scene`` seeds ``0 .. seeds - 1``, and for ``skimage.data.coffee()``: the
detections' centre, semi-axes, angle (full precision) and point counts, and the scene's
found / false / missed counts (``synthetic.score_detections``).  ``--compare`` prints, per
variant, found / false / missed before -> after and how many scenes are bitwise
identical, and names the scenes that differ.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_image import VARIANTS, degrade, on_texture  # noqa: E402


def _rows(found) -> list:
    return [[*map(float, e.center), *map(float, e.semi_axes), float(e.angle), int(e.points.shape[0])]
            for e in found]


def one(variant: str, seed: int):
    from geomfit.image import detect_ellipses
    from geomfit.image.synthetic import random_scene, score_detections

    sc = random_scene(seed)
    if variant in ("grass", "gravel"):
        sc = on_texture(sc, variant, seed)
        img = sc.image
    else:
        img = degrade(sc.image, variant)
    det = detect_ellipses(img)
    s = score_detections(sc, det)
    return variant, seed, _rows(det), [s.true_positives, s.false_positives, len(s.missed)]


def coffee():
    import skimage.data

    from geomfit.image import detect_ellipses

    return _rows(detect_ellipses(skimage.data.coffee()))


def compare(a_path: str, b_path: str) -> int:
    a, b = json.loads(Path(a_path).read_text()), json.loads(Path(b_path).read_text())
    print(f"{'variant':<10}{'found':>12}{'false':>12}{'missed':>12}{'identical':>14}")
    worst = 0
    for v in a["scenes"]:
        if v not in b["scenes"]:
            continue
        sa, sb = a["scenes"][v], b["scenes"][v]
        seeds = sorted(set(sa) & set(sb), key=int)
        tot_a = np.sum([sa[s]["score"] for s in seeds], axis=0)
        tot_b = np.sum([sb[s]["score"] for s in seeds], axis=0)
        same = [s for s in seeds if sa[s]["rows"] == sb[s]["rows"]]
        diff = [s for s in seeds if s not in same]
        worst = max(worst, int(np.max(np.abs(tot_a[:2] - tot_b[:2]))))
        print(f"{v:<10}" + "".join(f"{f'{x} -> {y}':>12}" for x, y in zip(tot_a, tot_b))
              + f"{f'{len(same)} / {len(seeds)}':>14}" + (f"  differ: {', '.join(diff[:12])}" if diff else ""))
    if "coffee" in a and "coffee" in b:
        same = a["coffee"] == b["coffee"]
        print(f"coffee: {len(a['coffee'])} -> {len(b['coffee'])} ellipses, "
              f"{'identical' if same else 'DIFFERENT'}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", nargs="?")
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--variant", action="append", choices=VARIANTS)
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"))
    args = ap.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    if not args.out:
        ap.error("OUT.json or --compare A B")
    ref_coffee = coffee()  # (first: the code as it is when the run starts)
    tasks = [(v, s) for v in (args.variant or VARIANTS) for s in range(args.seeds)]
    if args.jobs > 1:
        from multiprocessing import Pool

        with Pool(args.jobs) as pool:
            res = pool.starmap(one, tasks, chunksize=8)
    else:
        res = [one(v, s) for v, s in tasks]
    scenes: dict = {}
    for v, s, rows, score in res:
        scenes.setdefault(v, {})[str(s)] = {"rows": rows, "score": score}
    Path(args.out).write_text(json.dumps({"scenes": scenes, "coffee": ref_coffee}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
