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


def interleaved(cases, calls, repeat):
    """Best time per call of each case, the cases taking turns in every round (so that a
    slow spell of the shared machine hits all of them alike)."""
    best = {name: np.inf for name, *_ in cases}
    for _name, fn, *_ in cases:
        fn()
    for _ in range(repeat):
        for name, fn, *rest in cases:
            n = rest[1] if len(rest) > 1 else calls
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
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

    import warnings

    from skimage.measure import EllipseModel

    def sk():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            EllipseModel().estimate(one)

    few = max(args.calls // 50, 10)
    # (name, function, target ratio, calls per round)
    cases = [
        ("cv2.fitEllipseAMS (float32)", lambda: cv2.fitEllipseAMS(one32), None, args.calls),
        ("skimage EllipseModel.estimate", sk, None, few),
        ("fit_conic(method='hyper_ls')", lambda: geomfit.fit_conic(one, "hyper_ls"), 1.0, args.calls),
        ("fit_conic() (fns)", lambda: geomfit.fit_conic(one), 2.0, args.calls),
        ("fit_ellipse()", lambda: geomfit.fit_ellipse(one), 2.5, args.calls),
        ("fit_conic(method='ml')", lambda: geomfit.fit_conic(one, "ml"), 10.0, args.calls // 5),
        ("fit_conic() (fns), backend='numpy'", lambda: geomfit.fit_conic(one, backend="numpy"), None, few),
    ]
    best = interleaved(cases, args.calls, args.repeat)
    t_ams = best[cases[0][0]]
    rows = [(name, best[name], target) for name, _, target, _ in cases]
    print(f"One problem, N = {args.points} (time per call; ratio to cv2.fitEllipseAMS)\n")
    print("| call | time (us) | ratio | target |")
    print("|---|---|---|---|")
    for name, t, target in rows:
        tgt = "" if target is None else f"<= {target:g}x"
        print(f"| {name} | {t * 1e6:.1f} | {t / t_ams:.2f}x | {tgt} |")

    def ams_loop():
        for p in batch32:
            cv2.fitEllipseAMS(p)

    bcases = [("cv2.fitEllipseAMS loop", ams_loop, None, 1)]
    for method, target in (("hyper_ls", 4.0), ("fns", 2.0), ("ml", None)):
        bcases.append((f"fit_conic(batch, '{method}')",
                       lambda m=method: geomfit.fit_conic(batch, m, errors="nan"), target, 1))
    bbest = interleaved(bcases, 1, max(2, args.repeat // 2))
    t_loop = bbest[bcases[0][0]]
    print(f"\nBatched, {args.batch} x {args.points} (throughput relative to a cv2.fitEllipseAMS loop)\n")
    print("| call | time per fit (us) | throughput ratio | target |")
    print("|---|---|---|---|")
    for name, _, target, _ in bcases:
        t = bbest[name]
        tgt = "" if target is None else f">= {target:g}x"
        print(f"| {name} | {t / args.batch * 1e6:.2f} | {t_loop / t:.2f}x | {tgt} |")

    t_np = import_time("import numpy")
    t_gf = import_time("import geomfit")
    print(f"\nimport numpy {t_np * 1e3:.0f} ms, import geomfit {t_gf * 1e3:.0f} ms: "
          f"+{(t_gf - t_np) * 1e3:.0f} ms (target <= +150 ms)")


if __name__ == "__main__":
    main()
