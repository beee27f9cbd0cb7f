"""The compiled core's speed targets against OpenCV and scikit-image, in one run.

Run:  python benchmarks/bench_targets.py [--points 100] [--batch 10000] [--repeat 5]

One problem: an arc (240 degrees) of a 120 x 60 ellipse with sigma = 1 px noise, fitted
in a Python loop of single calls (how a contour loop uses it); the time per call is the
best of ``--repeat`` loops of ``--calls`` calls.  Batched: ``--batch`` such problems in
one call (geomfit, all cores) against a Python loop of ``cv2.fitEllipseAMS`` (float32
input, as OpenCV takes it).  The machines are shared and noisy: read the ratios, which
are measured in the same run, not the absolute times.  Also: ``import geomfit`` against
``import numpy`` (fresh interpreters, best of 5).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

import geomfit


def per_call(fn, calls: int, repeat: int) -> float:
    fn()
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def import_time(stmt: str, repeat: int = 5) -> float:
    best = np.inf
    for _ in range(repeat):
        out = subprocess.run(
            [sys.executable, "-c", f"import time; t = time.perf_counter(); {stmt}; print(time.perf_counter() - t)"],
            capture_output=True, text=True, check=True,
        )
        best = min(best, float(out.stdout))
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100)
    ap.add_argument("--batch", type=int, default=10000)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    import cv2

    rng = np.random.default_rng(0)
    truth = geomfit.synth.ellipse_points((300.0, 250.0), (120.0, 60.0), 0.5, args.points,
                                         (0.0, np.radians(240)))
    one = truth + rng.standard_normal(truth.shape)
    one32 = one.astype(np.float32)
    batch = truth + rng.standard_normal((args.batch,) + truth.shape)
    batch32 = batch.astype(np.float32)

    t_ams = per_call(lambda: cv2.fitEllipseAMS(one32), args.calls, args.repeat)
    rows = [("cv2.fitEllipseAMS (float32)", t_ams, None)]
    try:
        from skimage.measure import EllipseModel

        def sk():
            m = EllipseModel()
            m.estimate(one)

        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows.append(("skimage EllipseModel.estimate", per_call(sk, max(args.calls // 10, 20), args.repeat), None))
    except ImportError:  # pragma: no cover
        pass
    targets = {"hyper_ls": 1.0, "fns": 2.0, "fit_ellipse": 2.5, "ml": 10.0}
    cases = [
        ("fit_conic(method='hyper_ls')", lambda: geomfit.fit_conic(one, "hyper_ls"), targets["hyper_ls"]),
        ("fit_conic() (fns)", lambda: geomfit.fit_conic(one), targets["fns"]),
        ("fit_ellipse()", lambda: geomfit.fit_ellipse(one), targets["fit_ellipse"]),
        ("fit_conic(method='ml')", lambda: geomfit.fit_conic(one, "ml"), targets["ml"]),
        ("fit_conic() (fns), backend='numpy'", lambda: geomfit.fit_conic(one, backend="numpy"), None),
    ]
    for name, fn, target in cases:
        calls = args.calls if "numpy" not in name else max(args.calls // 50, 10)
        rows.append((name, per_call(fn, calls, args.repeat), target))
    print(f"One problem, N = {args.points} (time per call; ratio to cv2.fitEllipseAMS)\n")
    print("| call | time (us) | ratio | target |")
    print("|---|---|---|---|")
    for name, t, target in rows:
        tgt = "" if target is None else f"<= {target:g}x"
        print(f"| {name} | {t * 1e6:.1f} | {t / t_ams:.2f}x | {tgt} |")

    def ams_loop():
        for p in batch32:
            cv2.fitEllipseAMS(p)

    t_loop = min(per_call(ams_loop, 1, 1) for _ in range(max(1, args.repeat // 2)))
    print(f"\nBatched, {args.batch} x {args.points} (throughput relative to a cv2.fitEllipseAMS loop)\n")
    print("| call | time per fit (us) | throughput ratio | target |")
    print("|---|---|---|---|")
    print(f"| cv2.fitEllipseAMS loop | {t_loop / args.batch * 1e6:.2f} | 1.00x | |")
    for method, target in (("hyper_ls", 4.0), ("fns", 2.0), ("ml", None)):
        t = min(per_call(lambda m=method: geomfit.fit_conic(batch, m, errors="nan"), 1, 1)
                for _ in range(max(1, args.repeat // 2)))
        tgt = "" if target is None else f">= {target:g}x"
        print(f"| fit_conic(batch, '{method}') | {t / args.batch * 1e6:.2f} | {t_loop / t:.2f}x | {tgt} |")

    t_np = import_time("import numpy")
    t_gf = import_time("import geomfit")
    print(f"\nimport numpy {t_np * 1e3:.0f} ms, import geomfit {t_gf * 1e3:.0f} ms: "
          f"+{(t_gf - t_np) * 1e3:.0f} ms (target <= +150 ms)")


if __name__ == "__main__":
    main()
