"""Robust fundamental matrix: geomfit beside OpenCV and PoseLib (issue 6).

Run:  python benchmarks/bench_robust.py [--trials 10] [--sizes 300 1000] [--outliers 0.3 0.5]
                                        [--threshold 3] [--numpy-loop] [--repeats 3]
                                        [--no-synthetic] [--no-real] [--no-conic] [--oracle]

1. Synthetic: the two-planes scene of Kanatani & Sugaya (2007) (geomfit.synth.two_planes_scene, grid chosen
   to give N correspondences, 600 x 600 images, f = 1200 px), Gaussian noise sigma = 1 px on
   every coordinate; a fixed random subset (fraction ``eps``) of the correspondences is
   replaced by clutter (both points uniform over the image).  For each method: median time
   per call and the RMS error D (docs/math.md §9, tangent space at the true F) over
   ``--trials`` trials, divided by the KCR bound computed on the inliers.
   Thresholds: geomfit and PoseLib threshold the Sampson distance (t = 3 sigma);
   OpenCV FM_RANSAC thresholds the larger of the two point-to-epipolar-line distances,
   about sqrt(2) times the Sampson distance, so it gets sqrt(2) t; the USAC variants get t.
   Every estimator: confidence 0.99, at most 10,000 iterations.  geomfit runs its native
   consensus loop (the default, ``backend="auto"``); ``--numpy-loop`` adds the Python loop
   (``backend="numpy"``).  The estimators are called in turn on each data set (``--repeats``
   calls each, the fastest kept), so a load change on a shared machine hits all alike; the
   table gives the median over the data sets and the ratio to USAC_MAGSAC's.
2. Real: the kusvod2 pairs (../shared/data/kusvod2) whose tentative matches agree with the
   clicked validation points (see its README).  Each estimator runs on the tentative
   matches; the score is the RMS symmetric epipolar distance of the clicked validation
   correspondences, sqrt(mean_a (d(x2_a, F x1_a)^2 + d(x1_a, F^T x2_a)^2) / 2) (pixels).
   Thresholds t = 1 and 2 px (Sampson) for geomfit, PoseLib and USAC, sqrt(2) t for FM_RANSAC.
   ``--seeds k``: geomfit's error per pair is the median over the seeds 0 .. k-1 (one seed
   decides a pair's result more than the estimator does on some pairs: ``plant`` at 1 px).
   ``--oracle`` adds, per threshold, what the matches admit (:func:`real_oracle`).
3. Conic: ``ransac_conic`` on 200 points (80 on an ellipse of semi-axes 200 x 100 px,
   sigma 0.5 px, 120 uniform clutter points: 60%), threshold 1.5 px; the time per call of
   the native and the Python loop (median over the data sets) and the recall / precision.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import geomfit
from geomfit import FundamentalModel, fundamental_from_opencv

#: kusvod2 pairs with validation points whose tentative matches are consistent with them
#: (README: not Brussels, Dresden, Leuven1/2, temple1/2, dino1/2)
KUSVOD_CONSISTENT = (
    "Kyoto", "booksh", "box", "castle", "corr", "graff", "head", "kampa", "leafs",
    "plant", "rotunda", "shout", "valbonne", "wall", "wash", "zoom",
)
DEFAULT_KUSVOD = Path(__file__).resolve().parents[2] / "shared" / "data" / "kusvod2"
GRIDS = {300: (10, 15), 1000: (20, 25)}


def kusvod_pair(root: Path, name: str):
    """``(x1, x2, v1, v2)``: tentative matches and validation points (N, 2) of one pair,
    or None when its files are missing."""
    pts = root / f"{name}_pts.txt"
    vp = root / f"{name}_vpts.mat"
    if not (pts.exists() and vp.exists()):
        return None
    import scipy.io as sio

    a = np.loadtxt(pts)
    x1, x2 = a[:, 0:2] / a[:, 2:3], a[:, 3:5] / a[:, 5:6]
    m = sio.loadmat(vp, squeeze_me=True, struct_as_record=False)
    v = np.asarray(m["validation"].pts, dtype=float)
    v1 = (v[0:2] / v[2]).T
    v2 = (v[3:5] / v[5]).T
    return np.ascontiguousarray(x1), np.ascontiguousarray(x2), v1, v2


def sym_epipolar_rms(fcv, v1: np.ndarray, v2: np.ndarray) -> float:
    """RMS symmetric epipolar distance (pixels) of correspondences ``v1 <-> v2`` under an
    OpenCV-convention ``F`` (``x2_h^T F x1_h = 0``); NaN for a missing ``F``."""
    if fcv is None or not np.all(np.isfinite(fcv)):
        return float("nan")
    f = np.asarray(fcv, dtype=float).reshape(3, 3)
    h1 = np.c_[v1, np.ones(len(v1))]
    h2 = np.c_[v2, np.ones(len(v2))]
    l2 = h1 @ f.T  # epipolar lines in image 2
    l1 = h2 @ f  # in image 1
    c = np.sum(h2 * l2, axis=1)
    d2 = c**2 / (l2[:, 0] ** 2 + l2[:, 1] ** 2)
    d1 = c**2 / (l1[:, 0] ** 2 + l1[:, 1] ** 2)
    return float(np.sqrt(np.mean((d1 + d2) / 2)))


# --- peers ---------------------------------------------------------------------------------------


def peers(threshold: float):
    """``name -> fn(x1, x2) -> F_cv or None`` for the available peer libraries."""
    out = {}
    try:
        import cv2

        def cv(method, thr):
            def run(x1, x2):
                f, _ = cv2.findFundamentalMat(x1, x2, method, thr, 0.99, 10000)
                return None if f is None else f[:3]

            return run

        out["opencv FM_RANSAC"] = cv(cv2.FM_RANSAC, np.sqrt(2) * threshold)
        out["opencv USAC_DEFAULT"] = cv(cv2.USAC_DEFAULT, threshold)
        out["opencv USAC_MAGSAC"] = cv(cv2.USAC_MAGSAC, threshold)
    except ImportError:  # pragma: no cover
        pass
    try:
        import poselib

        def pl(x1, x2):
            f, _ = poselib.estimate_fundamental(
                x1, x2, {"max_epipolar_error": threshold, "max_iterations": 10000,
                         "success_prob": 0.99}, {})
            return f

        out["poselib estimate_fundamental"] = pl
    except ImportError:  # pragma: no cover
        pass
    return out


def geomfit_runner(threshold: float, method: str | None = None, backend: str = "auto"):
    def run(x1, x2, seed=0):
        r = geomfit.ransac_fundamental(x1, x2, threshold=threshold, rng=seed, method=method,
                                       backend=backend)
        return r

    return run


def _timed(fn, repeats: int, *args, **kwargs):
    """``(result, seconds)``: the fastest of ``repeats`` calls ``fn(*args, **kwargs)``."""
    best, out = np.inf, None
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return out, best


# --- synthetic -------------------------------------------------------------------------------------


def _truth_and_kcr(model, sc, n: int, eps: float):
    """The indices of the points of the two-planes scene ``sc`` (n points) that a fraction
    ``eps`` of clutter replaces (the same fixed choice for every estimator and trial), the
    true inliers' mask, and the KCR bound (RMS, sigma 1) of F on them."""
    n_out = int(round(eps * n))
    out = np.sort(np.random.default_rng(12345).choice(n, n_out, replace=False))
    truth = np.ones(n, bool)
    truth[out] = False
    return out, truth, float(geomfit.kcr_rms(model, sc.data[truth], sc.u, 1.0))


def synthetic(sizes, outliers, trials: int, threshold: float, numpy_loop: bool = False,
              repeats: int = 3) -> list[str]:
    from geomfit.synth.scenes import two_planes_scene

    model = FundamentalModel()
    lines = [
        "## Synthetic: two-planes scene, sigma = 1 px, "
        f"threshold {threshold:g} px (Sampson), {trials} trials",
        "",
        "| N | outliers | method | time / call (ms, median) | time / USAC_MAGSAC | RMS D | D / KCR "
        "| recall | precision |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    ours = {"geomfit ransac_fundamental (efns)": geomfit_runner(threshold),
            "geomfit ransac_fundamental (direct)": geomfit_runner(threshold, "direct")}
    if numpy_loop:
        ours["geomfit ransac_fundamental (efns, numpy loop)"] = geomfit_runner(threshold, backend="numpy")
    others = peers(threshold)
    for n in sizes:
        sc = two_planes_scene(GRIDS[n])
        for eps in outliers:
            out, truth, kcr = _truth_and_kcr(model, sc, n, eps)
            datas = []
            for k in range(trials):
                rng = np.random.default_rng(1000 + k)
                d = sc.data + rng.standard_normal(sc.data.shape)
                d[out] = rng.uniform(0, 600, (out.size, 4))
                datas.append(d)
            names = list(ours) + list(others)
            us = {m: [] for m in names}
            ts = {m: [] for m in names}
            tp = {m: 0 for m in ours}
            fp = {m: 0 for m in ours}
            fn_ = {m: 0 for m in ours}
            w1, w2 = np.ascontiguousarray(datas[0][:, :2]), np.ascontiguousarray(datas[0][:, 2:])
            for fn in ours.values():  # (warm-up: imports, first-call costs)
                fn(w1, w2, seed=0)
            for fn in others.values():
                fn(w1, w2)
            for k, d in enumerate(datas):  # (every estimator in turn on each data set)
                x1, x2 = np.ascontiguousarray(d[:, :2]), np.ascontiguousarray(d[:, 2:])
                for name, fn in ours.items():
                    r, t = _timed(fn, repeats, x1, x2, seed=k)
                    ts[name].append(t)
                    us[name].append(r.u)
                    tp[name] += np.sum(r.inliers & truth)
                    fp[name] += np.sum(r.inliers & ~truth)
                    fn_[name] += np.sum(~r.inliers & truth)
                for name, fn in others.items():
                    f, t = _timed(fn, repeats, x1, x2)
                    ts[name].append(t)
                    us[name].append(np.full(9, np.nan) if f is None else fundamental_from_opencv(f, model.f0))
            ref = np.median(ts["opencv USAC_MAGSAC"]) if "opencv USAC_MAGSAC" in ts else np.nan
            for name in names:
                dd, _ = geomfit.rms_bias(np.array(us[name]), sc.u, model)
                t = np.median(ts[name])
                rs = f"{tp[name] / (tp[name] + fn_[name]):.4f}" if name in ours else ""
                ps = f"{tp[name] / max(tp[name] + fp[name], 1):.4f}" if name in ours else ""
                lines.append(
                    f"| {n} | {eps:.0%} | {name} | {1e3 * t:.2f} | {t / ref:.2f} | {dd:.5f} "
                    f"| {dd / kcr:.3f} | {rs} | {ps} |"
                )
            lines.append(f"| {n} | {eps:.0%} | KCR bound (inliers) | | | {kcr:.5f} | 1.000 | | |")
    return lines


# --- oracle ----------------------------------------------------------------------------------------


def oracle(sizes, outliers, trials: int, threshold: float) -> list[str]:
    """EFNS on sets chosen with the truth known (the data and seeds of :func:`synthetic`):
    the true inliers; the points within ``threshold`` of the true F (the band: what a
    consensus at this threshold can at best select); the band through ``ransac_fundamental``
    (its bounded-influence weighting on the best selectable set); ``ransac_fundamental``."""
    from geomfit.robust.estimators import prepare_sampson, sampson_distances
    from geomfit.synth.scenes import two_planes_scene

    model = FundamentalModel()
    lines = ["## Oracle: EFNS on sets chosen with the truth known, two-planes scene, sigma = 1 px, "
             f"threshold {threshold:g} px, {trials} trials", "",
             "| N | outliers | clutter in the band (mean) | true inliers | band of the true F "
             "| ransac_fundamental on the band | ransac_fundamental |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for n in sizes:
        sc = two_planes_scene(GRIDS[n])
        for eps in outliers:
            out, truth, kcr = _truth_and_kcr(model, sc, n, eps)
            us = [[], [], [], []]
            clutter = []
            for k in range(trials):
                rng = np.random.default_rng(1000 + k)
                d = sc.data + rng.standard_normal(sc.data.shape)
                d[out] = rng.uniform(0, 600, (out.size, 4))
                band = np.abs(sampson_distances(sc.u[None], prepare_sampson(model, d))[0]) <= threshold
                clutter.append(int(np.sum(band & ~truth)))
                x1, x2 = np.ascontiguousarray(d[:, :2]), np.ascontiguousarray(d[:, 2:])
                for j, m in enumerate((truth, band)):
                    us[j].append(geomfit.fit_fundamental(x1, x2, "efns", weights=m.astype(float), errors="nan").u)
                us[2].append(geomfit.ransac_fundamental(x1[band], x2[band], threshold=threshold, rng=k).u)
                us[3].append(geomfit.ransac_fundamental(x1, x2, threshold=threshold, rng=k).u)
            ds = [float(geomfit.rms_bias(np.array(v), sc.u, model)[0]) / kcr for v in us]
            lines.append(f"| {n} | {eps:.0%} | {np.mean(clutter):.1f} | " + " | ".join(f"{v:.3f}" for v in ds) + " |")
    return lines


# --- conic -----------------------------------------------------------------------------------------


def conic(trials: int, repeats: int = 3) -> list[str]:
    """The oracle: ``ml`` fitted to the true inliers; the points within the threshold of
    that conic (its band) are what a consensus at this threshold can at best select, so
    its precision is the one to compare with (clutter points in the band are not
    separable from inliers by any threshold test)."""
    from geomfit import ConicModel

    lines = [
        "## ransac_conic: 200 points, 60% clutter, sigma 0.5 px, threshold 1.5 px, "
        f"{trials} data sets",
        "",
        "| loop | time / call (ms, median) | trials (median) | recall | precision | oracle precision "
        "(band of the ML fit to the true inliers) | precision - oracle |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    # (the third row: the native loop at the count of an arc everywhere, closed_efficiency
    # 0.3, as before the closed-consensus rule)
    loops = {"native": {"backend": "native"}, "numpy": {"backend": "numpy"},
             "native, closed_efficiency 0.3": {"backend": "native", "closed_efficiency": 0.3}}
    ts = {b: [] for b in loops}
    tp = {b: 0 for b in loops}
    fp = {b: 0 for b in loops}
    nt = {b: [] for b in loops}
    n_in = 0
    o_tp = o_fp = 0
    geomfit.ransac_conic(np.random.default_rng(0).uniform(0, 600, (200, 2)), threshold=1.5, rng=0)
    for k in range(trials):
        rng = np.random.default_rng(2000 + k)
        t = rng.uniform(0, 2 * np.pi, 80)
        arc = np.stack([300 + 200 * np.cos(t), 250 + 100 * np.sin(t)], -1)
        pts = np.concatenate([arc + 0.5 * rng.standard_normal(arc.shape),
                              rng.uniform([50, 100], [550, 400], (120, 2))])
        truth = np.r_[np.ones(80, bool), np.zeros(120, bool)]
        n_in += 80
        oracle = geomfit.fit(ConicModel(), pts, "ml", weights=truth.astype(float))
        band = np.abs(np.asarray(oracle.residuals)) <= 1.5
        o_tp += int(np.sum(band & truth))
        o_fp += int(np.sum(band & ~truth))
        for b in ts:
            r, dt = _timed(geomfit.ransac_conic, repeats, pts, threshold=1.5, rng=k, **loops[b])
            ts[b].append(dt)
            nt[b].append(int(r.n_trials))
            tp[b] += int(np.sum(r.inliers & truth))
            fp[b] += int(np.sum(r.inliers & ~truth))
    po = o_tp / max(o_tp + o_fp, 1)
    for b in ts:
        pb = tp[b] / max(tp[b] + fp[b], 1)
        lines.append(f"| {b} | {1e3 * np.median(ts[b]):.2f} | {np.median(nt[b]):.0f} | {tp[b] / n_in:.4f} "
                     f"| {pb:.4f} | {po:.4f} | {pb - po:+.4f} |")
    return lines


# --- real data -----------------------------------------------------------------------------------


def _seed_median(run, x1, x2, v1, v2, seeds: int) -> float:
    """The median over the seeds 0 .. seeds-1 of the validation error of ``run``'s F."""
    out = []
    for sd in range(max(seeds, 1)):
        rr = run(x1, x2, seed=sd)
        out.append(sym_epipolar_rms(rr.fit.F if bool(rr.ok) else None, v1, v2))
    return float(np.median(out))


def real(root: Path, threshold: float = 1.0, numpy_loop: bool = False, seeds: int = 1) -> list[str]:
    lines = [
        "## kusvod2: RMS symmetric epipolar distance of the clicked validation points (px), "
        f"threshold {threshold:g} px" + (f"; geomfit: the median over seeds 0-{seeds - 1}" if seeds > 1 else ""),
        "",
    ]
    if not root.is_dir():
        return lines + [f"(data absent: {root})"]
    others = peers(threshold)
    names = ["geomfit (efns)"] + (["geomfit (efns, numpy loop)"] if numpy_loop else []) + list(others)
    lines += [
        "| pair | matches | geomfit inliers | " + " | ".join(names) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in names) + " |",
    ]
    ours = geomfit_runner(threshold)
    allv = {k: [] for k in names}
    for name in KUSVOD_CONSISTENT:
        pair = kusvod_pair(root, name)
        if pair is None:
            continue
        x1, x2, v1, v2 = pair
        r = ours(x1, x2, seed=0)
        vals = [_seed_median(ours, x1, x2, v1, v2, seeds)]
        if numpy_loop:
            vals.append(_seed_median(geomfit_runner(threshold, backend="numpy"), x1, x2, v1, v2, seeds))
        for fn in others.values():
            try:
                vals.append(sym_epipolar_rms(fn(x1, x2), v1, v2))
            except Exception:  # a peer failing on one pair is reported, not fatal
                vals.append(float("nan"))
        for k, v in zip(names, vals):
            allv[k].append(v)
        lines.append(
            f"| {name} | {len(x1)} | {int(r.n_inliers)} | " + " | ".join(f"{v:.3f}" for v in vals) + " |"
        )
    lines.append(
        "| **median** | | | " + " | ".join(f"**{np.nanmedian(allv[k]):.3f}**" for k in names) + " |"
    )
    return lines


def _sampson_cv(fcv: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Sampson distances (pixels) of matches under an OpenCV-convention ``F``."""
    h1 = np.c_[x1, np.ones(len(x1))]
    h2 = np.c_[x2, np.ones(len(x2))]
    l2, l1 = h1 @ fcv.T, h2 @ fcv
    e = np.sum(h2 * l2, axis=1)
    return np.abs(e) / np.sqrt(l2[:, 0] ** 2 + l2[:, 1] ** 2 + l1[:, 0] ** 2 + l1[:, 1] ** 2)


def real_oracle(root: Path, threshold: float) -> list[str]:
    """What the tentative matches of each kusvod2 pair admit at ``threshold``: EFNS on
    the clicked validation points themselves (a floor no estimator from the matches
    reaches), and the oracle inlier set: the matches within ``threshold`` (Sampson) of
    that F, EFNS refitted and the set re-chosen to a fixed point (5 rounds): the best a
    hard-threshold consensus followed by the optimal fit can do.  Beside them geomfit
    (seed 0), USAC_MAGSAC, and the share of geomfit's inliers on one homography
    (``RobustFit.plane_inliers``)."""
    lines = [
        f"## kusvod2 oracle, threshold {threshold:g} px: validation error (px) of F fitted to "
        "the validation points, to the oracle inliers, by geomfit and by USAC_MAGSAC",
        "",
        "| pair | validation-point fit | oracle inliers (n) | geomfit (n) | USAC_MAGSAC | on one plane |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    if not root.is_dir():
        return lines + [f"(data absent: {root})"]
    magsac = peers(threshold).get("opencv USAC_MAGSAC")
    rows = []
    for name in KUSVOD_CONSISTENT:
        pair = kusvod_pair(root, name)
        if pair is None:
            continue
        x1, x2, v1, v2 = pair
        fv = np.asarray(geomfit.fit_fundamental(v1, v2, method="efns").F)
        f = fv
        m = _sampson_cv(fv, x1, x2) <= threshold
        for _ in range(5):
            f = np.asarray(geomfit.fit_fundamental(x1[m], x2[m], method="efns").F)
            m = _sampson_cv(f, x1, x2) <= threshold
        r = geomfit.ransac_fundamental(x1, x2, threshold=threshold, rng=0)
        ours = sym_epipolar_rms(r.fit.F if bool(r.ok) else None, v1, v2)
        mag = sym_epipolar_rms(magsac(x1, x2), v1, v2) if magsac is not None else float("nan")
        plane = float(r.plane_inliers.sum() / max(int(r.n_inliers), 1))
        row = (sym_epipolar_rms(fv, v1, v2), sym_epipolar_rms(f, v1, v2), ours, mag)
        rows.append(row)
        lines.append(f"| {name} | {row[0]:.3f} | {row[1]:.3f} ({int(m.sum())}) | {ours:.3f} "
                     f"({int(r.n_inliers)}) | {mag:.3f} | {100 * plane:.0f}% |")
    med = np.nanmedian(np.array(rows), axis=0)
    lines.append(f"| **median** | **{med[0]:.3f}** | **{med[1]:.3f}** | **{med[2]:.3f}** | "
                 f"**{med[3]:.3f}** | |")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--sizes", type=int, nargs="+", default=[300, 1000], choices=sorted(GRIDS))
    ap.add_argument("--outliers", type=float, nargs="+", default=[0.3, 0.5])
    ap.add_argument("--threshold", type=float, default=3.0, help="synthetic threshold (px, Sampson)")
    ap.add_argument("--real-threshold", type=float, nargs="+", default=[1.0, 2.0])
    ap.add_argument("--data", type=Path, default=DEFAULT_KUSVOD)
    ap.add_argument("--numpy-loop", action="store_true", help="add geomfit's Python consensus loop")
    ap.add_argument("--repeats", type=int, default=3, help="calls per estimator and data set (fastest kept)")
    ap.add_argument("--seeds", type=int, default=1, help="kusvod2: geomfit's error as the median over seeds")
    ap.add_argument("--no-synthetic", action="store_true")
    ap.add_argument("--no-real", action="store_true")
    ap.add_argument("--no-conic", action="store_true")
    ap.add_argument("--oracle", action="store_true",
                    help="add the oracle tables (D / KCR of EFNS on chosen sets; kusvod2: oracle inliers)")
    args = ap.parse_args(argv)
    out = []
    if not args.no_synthetic:
        out += synthetic(args.sizes, args.outliers, args.trials, args.threshold, args.numpy_loop,
                         args.repeats) + [""]
    if args.oracle:
        out += oracle(args.sizes, args.outliers, args.trials, args.threshold) + [""]
    if not args.no_conic:
        out += conic(args.trials, args.repeats) + [""]
    if not args.no_real:
        for t in args.real_threshold:
            out += real(args.data, t, args.numpy_loop, args.seeds) + [""]
            if args.oracle:
                out += real_oracle(args.data, t) + [""]
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
