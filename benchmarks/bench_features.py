"""Feature matching and two-view geometry on the Middlebury motorcycle pair: geomfit's compiled
ORB against scikit-image's ORB (the reference path) and OpenCV, in the same run.

Run:  python benchmarks/bench_features.py [--repeat 7] [--no-variants]

Rows (the pair ``skimage.data.stereo_motorcycle()``, two 500 x 741 RGB images, warm: best of
``--repeat`` calls, the three pipelines interleaved so that each repeat sees the same load):

* ``geomfit native``: ``epipolar_geometry(left, right, backend="native")``
* ``geomfit skimage``: ``epipolar_geometry(left, right, backend="skimage")``
* ``OpenCV``: ``cv2.ORB_create(2000, 1.2, 5)`` on both images, ``BFMatcher(NORM_HAMMING)``
  two nearest neighbours with the same ratio test (0.8) and mutual-best check as geomfit,
  ``findFundamentalMat(USAC_MAGSAC, 1.0 px, 0.999, 10000)``.

For each: the whole call and the matching alone (features of both images + Hamming matching),
the ratio of the whole call to OpenCV's and to scikit-image's in the same run, the number of
matches and inliers, and the accuracy against the pair's ground truth: the pair is rectified,
so every true correspondence is ``(x, y) <-> (x - d(x, y), y)`` with the data set's disparity
``d``; the *validation error* is the RMS Sampson distance of those correspondences (every
4th pixel each way where ``d`` is finite) to the estimated F.  One pair is one sample of F's
error, so (unless ``--no-variants``) the same is reported over seven views of the pair that
keep its geometry rectified: the full pair, the top / bottom / left / right two-thirds (the
same crop of both images) and both images rescaled by 0.8 and 0.6 (median and mean).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _validation(F: np.ndarray, disp: np.ndarray) -> float:
    from geomfit.image import rectified_validation_error

    return rectified_validation_error(F, disp)


def variants(left, right, disp):
    """Seven views of the pair whose epipolar geometry stays rectified (name, left, right, disp)."""
    from skimage.transform import rescale

    from geomfit.image import as_gray

    a, b = as_gray(left), as_gray(right)
    h, w = a.shape
    out = [("full", a, b, disp)]
    for name, sl in (("top", np.s_[: 2 * h // 3]), ("bottom", np.s_[h // 3:]),
                     ("left", np.s_[:, : 2 * w // 3]), ("right", np.s_[:, w // 3:])):
        out.append((name, a[sl], b[sl], disp[sl]))
    finite = np.isfinite(disp)
    for f in (0.8, 0.6):
        d = rescale(np.where(finite, disp, 0.0), f, order=0) * f
        keep = rescale(finite.astype(float), f, order=0) > 0.5
        out.append((f"scale {f}", rescale(a, f, anti_aliasing=True), rescale(b, f, anti_aliasing=True),
                    np.where(keep, d, np.nan)))
    return [(n, np.ascontiguousarray(x), np.ascontiguousarray(y), d) for n, x, y, d in out]


# ----------------------------------------------------------------------------- OpenCV
def _cv_gray(img):
    import cv2

    img = np.asarray(img)
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.dtype != np.uint8:
        return np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)
    return img


def cv_matches(left, right, ratio: float = 0.8):
    import cv2

    orb = cv2.ORB_create(2000, 1.2, 5)
    k1, d1 = orb.detectAndCompute(_cv_gray(left), None)
    k2, d2 = orb.detectAndCompute(_cv_gray(right), None)
    if d1 is None or d2 is None or len(k1) < 2 or len(k2) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    fwd = bf.knnMatch(d1, d2, k=2)
    back = {m.queryIdx: m.trainIdx for m in bf.match(d2, d1)}
    pairs = [(m.queryIdx, m.trainIdx) for m, n in (p for p in fwd if len(p) == 2)
             if m.distance < ratio * n.distance and back.get(m.trainIdx) == m.queryIdx]
    p1 = np.float64([k1[i].pt for i, _ in pairs]).reshape(-1, 2)
    p2 = np.float64([k2[j].pt for _, j in pairs]).reshape(-1, 2)
    return p1, p2


def cv_epipolar(left, right):
    import cv2

    p1, p2 = cv_matches(left, right)
    if len(p1) < 8:
        return np.full((3, 3), np.nan), len(p1), 0
    cv2.setRNGSeed(0)  # MAGSAC samples with OpenCV's generator: the same F every call
    F, mask = cv2.findFundamentalMat(p1, p2, cv2.USAC_MAGSAC, 1.0, 0.999, 10000)
    if F is None or F.shape != (3, 3):
        return np.full((3, 3), np.nan), len(p1), 0
    return F, len(p1), int(mask.sum())


# ----------------------------------------------------------------------------- runs
def pipelines():
    from geomfit.image import epipolar_geometry, match_features

    def geo(backend):
        def full(a, b):
            r = epipolar_geometry(a, b, backend=backend)
            return r.F, len(r.matches), int(r.inliers.sum())

        return full, lambda a, b: match_features(a, b, backend=backend)

    return {"geomfit native": geo("native"), "geomfit skimage": geo("skimage"),
            "OpenCV": (cv_epipolar, cv_matches)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--no-variants", action="store_true", help="only the full pair's accuracy")
    args = ap.parse_args(argv)
    import os

    import skimage.data

    left, right, disp = skimage.data.stereo_motorcycle()
    runs = pipelines()
    for full, match in runs.values():  # warm up (imports, first-call costs)
        full(left, right)
        match(left, right)
    t_full = dict.fromkeys(runs, np.inf)
    t_match = dict.fromkeys(runs, np.inf)
    for _ in range(args.repeat):  # interleaved
        for name, (full, match) in runs.items():
            t0 = time.perf_counter()
            full(left, right)
            t_full[name] = min(t_full[name], time.perf_counter() - t0)
            t0 = time.perf_counter()
            match(left, right)
            t_match[name] = min(t_match[name], time.perf_counter() - t0)
    print(f"motorcycle pair, warm, best of {args.repeat} (interleaved); load average "
          f"{os.getloadavg()[0]:.1f}")
    print(f"{'pipeline':<17}{'call (s)':>9}{'matching (s)':>13}{'x OpenCV':>9}{'x skimage':>10}"
          f"{'matches':>8}{'inliers':>8}{'val RMS (px)':>13}")
    for name, (full, _) in runs.items():
        F, nm, ni = full(left, right)
        print(f"{name:<17}{t_full[name]:>9.3f}{t_match[name]:>13.3f}{t_full[name] / t_full['OpenCV']:>9.2f}"
              f"{t_full[name] / t_full['geomfit skimage']:>10.2f}{nm:>8}{ni:>8}{_validation(F, disp):>13.3f}")
    if args.no_variants:
        return 0
    print("\nvalidation RMS (px) over seven rectified views of the pair (inliers in brackets)")
    views = variants(left, right, disp)
    print(f"{'view':<10}" + "".join(f"{n:>22}" for n in runs))
    vals = {n: [] for n in runs}
    for vname, a, b, d in views:
        row = f"{vname:<10}"
        for name, (full, _) in runs.items():
            F, _, ni = full(a, b)
            v = _validation(F, d)
            vals[name].append(v)
            row += f"{f'{v:.3f} ({ni})':>22}"
        print(row)
    print(f"{'median':<10}" + "".join(f"{np.nanmedian(vals[n]):>22.3f}" for n in runs))
    print(f"{'mean':<10}" + "".join(f"{np.nanmean(vals[n]):>22.3f}" for n in runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
