"""Learn the 256 binary tests of geomfit's steered BRIEF (native/include/geomfit/features/
brief_pattern.hpp), as Rublee, Rabaud, Konolige and Bradski (2011, "ORB: an efficient
alternative to SIFT or SURF", sec. 4.3) learned theirs.

Training keypoints: geomfit's own native ORB detector (``geomfit._core.orb_detect``, the
best 1000 of each image) on scikit-image's bundled photographs, the Middlebury motorcycle
pair excluded (it is the evaluation pair of the tests and benchmarks).  Each keypoint's patch
is read steered by its intensity-centroid angle, as the descriptor reads it.

The tests compare the 5 x 5 box means centred at two points of the disc of radius
``RADIUS`` (13: rotated and with the box they stay within the 31 x 31 patch, so no keypoint
kBorder = 16 from the border loses its descriptor); pairs whose boxes overlap are left out.
The greedy search of the paper: the tests ordered by the distance of their mean from 0.5,
each kept when its correlation with every test kept so far is below a threshold (raised by
0.02 from 0.2 until 256 are kept).

Run (needs scikit-image; writes the header):  python tools/learn_brief_pattern.py [--out PATH]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

RADIUS = 13
N_TESTS = 256
IMAGES = ("astronaut", "camera", "coffee", "chelsea", "rocket", "coins", "immunohistochemistry",
          "brick", "gravel", "grass", "moon", "page", "hubble_deep_field", "cell", "text", "clock",
          "retina")
N_TRAIN = 6000
ORB = (1000, 5, 1.2, 0.08, 0.04)  # n_keypoints, n_scales, downscale, fast_threshold, harris_k


def nearest(v: np.ndarray) -> np.ndarray:
    """Round halves up, as the kernel does (floor(v + 0.5))."""
    return np.floor(v + 0.5).astype(np.intp)


def patches(core, gray: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(K, P) box sums at the candidate points ``pts`` (P, 2) of every keypoint, steered."""
    from scipy.ndimage import uniform_filter

    xy, _, lxy, angle, _ = core.orb_detect(gray, *ORB)
    levels = [np.asarray(lv, dtype=np.float64) for lv, _ in core.orb_pyramid(gray, ORB[1], ORB[2])]
    boxes = [uniform_filter(lv, 5, mode="nearest") for lv in levels]
    out = np.empty((len(xy), len(pts)), np.float32)
    c, s = np.cos(angle.astype(float))[:, None], np.sin(angle.astype(float))[:, None]
    px, py = pts[:, 0][None, :], pts[:, 1][None, :]
    rx = nearest(c * px - s * py) + lxy[:, 0:1]
    ry = nearest(s * px + c * py) + lxy[:, 1:2]
    for lev, box in enumerate(boxes):
        k = lxy[:, 2] == lev
        out[k] = box[ry[k], rx[k]]
    return out


def learn(values: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, float]:
    """Greedy decorrelated selection; returns (N_TESTS, 4) tests and the threshold used."""
    P = len(pts)
    ii, jj = np.triu_indices(P, 1)
    apart = (np.abs(pts[ii, 0] - pts[jj, 0]) >= 5) | (np.abs(pts[ii, 1] - pts[jj, 1]) >= 5)
    ii, jj = ii[apart], jj[apart]
    mean = np.empty(len(ii))
    for a in range(P):  # the mean of every test, one first point at a time
        k = ii == a
        if k.any():
            mean[k] = (values[:, a:a + 1] < values[:, jj[k]]).mean(0)
    print("test means computed", file=sys.stderr)
    order = np.argsort(np.abs(mean - 0.5), kind="stable")
    ii, jj, mean = ii[order], jj[order], mean[order]
    K = values.shape[0]

    def unit(idx):  # centred, unit-variance test outcomes (K, len(idx))
        b = (values[:, ii[idx]] < values[:, jj[idx]]).astype(np.float32)
        b -= mean[idx].astype(np.float32)
        sd = np.sqrt((b * b).mean(0))
        return b / np.where(sd > 0, sd, 1.0)

    thr = 0.2
    while True:
        kept: list[int] = []
        S = np.zeros((K, 0), np.float32)
        for start in range(0, len(ii), 1024):
            idx = np.arange(start, min(start + 1024, len(ii)))
            B = unit(idx)
            if S.shape[1]:
                idx_ok = (np.abs(S.T @ B) / K).max(0) < thr
                idx, B = idx[idx_ok], B[:, idx_ok]
            if not len(idx):
                continue
            cb = np.abs(B.T @ B) / K
            acc: list[int] = []
            for t in range(len(idx)):
                if acc and cb[acc, t].max() >= thr:
                    continue
                acc.append(t)
                if len(kept) + len(acc) == N_TESTS:
                    break
            kept += [int(idx[t]) for t in acc]
            S = np.concatenate([S, B[:, acc]], 1)
            if len(kept) == N_TESTS:
                break
        print(f"threshold {thr:.2f}: {len(kept)} tests", file=sys.stderr)
        if len(kept) == N_TESTS:
            break
        thr += 0.02
    sel = np.array(kept)
    tests = np.concatenate([pts[ii[sel]], pts[jj[sel]]], 1)
    print(f"{K} keypoints, {len(ii)} candidate tests, threshold {thr:.2f}; means "
          f"{mean[sel].min():.3f}..{mean[sel].max():.3f}", file=sys.stderr)
    return tests, thr


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="native/include/geomfit/features/brief_pattern.hpp")
    args = ap.parse_args(argv)
    import skimage.data

    from geomfit import _native
    from geomfit.image import as_gray

    core = _native.core()
    g = np.arange(-RADIUS, RADIUS + 1)
    X, Y = np.meshgrid(g, g)
    inside = X**2 + Y**2 <= RADIUS**2
    pts = np.stack([X[inside], Y[inside]], 1)
    values = np.concatenate([patches(core, np.ascontiguousarray(as_gray(getattr(skimage.data, n)())), pts)
                             for n in IMAGES])
    # a fixed random subset of the keypoints (the correlations need a few thousand)
    keep = np.random.default_rng(0).permutation(len(values))[:N_TRAIN]
    values = values[np.sort(keep)]
    print(f"{len(values)} training keypoints", file=sys.stderr)
    tests, thr = learn(values, pts)
    rows = ",\n".join("    {{{}, {}, {}, {}}}".format(*(int(v) for v in t)) for t in tests)
    text = f"""// The 256 tests of geomfit's steered BRIEF: (x1, y1, x2, y2), bit i of a descriptor set
// when the 5 x 5 box mean about (x1, y1), rotated by the keypoint's angle, is below the one
// about (x2, y2).  Generated by tools/learn_brief_pattern.py (the greedy decorrelated
// selection of Rublee et al. 2011, "ORB: an efficient alternative to SIFT or SURF", on
// {len(values)} keypoints of scikit-image's photographs; correlation threshold {thr:.2f}).
// Do not edit by hand.
#pragma once

#include <cstdint>

namespace geomfit::features {{

// every point lies in the disc of this radius
inline constexpr int kPatternRadius = {RADIUS};

inline constexpr std::int8_t kPattern[{N_TESTS}][4] = {{
{rows}}};

}}  // namespace geomfit::features
"""
    with open(args.out, "w") as f:
        f.write(text)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
