// ORB keypoints and descriptors (Rublee, Rabaud, Konolige and Bradski 2011, "ORB: an
// efficient alternative to SIFT or SURF"): a Gaussian image pyramid, FAST-9 corners
// (Rosten and Drummond 2006, "Machine learning for high-speed corner detection") with 3 x 3
// non-maximum suppression of their sum-of-absolute-differences score, ranked by the Harris measure (Harris and Stephens 1988, "A
// combined corner and edge detector"), oriented by the intensity centroid (Rosin 1999,
// "Measuring corner properties"), described by steered BRIEF tests (Calonder, Lepetit,
// Strecha and Fua 2010, "BRIEF: binary robust independent elementary features") on 5 x 5
// box means with the learned, decorrelated test pattern of brief_pattern.hpp.
//
// Plain C++17, no Python: the binding (native/feature_bindings.cpp) runs it with the GIL
// released.  Every buffer is float32; non-finite pixels are read as 0 and magnitudes above
// kMaxPixel as kMaxPixel (the Python layer refuses non-finite images before they get here;
// the kernel only stays memory-safe and NaN-free).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "geomfit/features/brief_pattern.hpp"

namespace geomfit::features {

struct OrbParams {
  int n_keypoints = 2000;
  int n_scales = 5;          // pyramid levels
  double downscale = 1.2;    // size ratio of consecutive levels
  double fast_threshold = 0.08;  // FAST: |I(circle) - I(centre)| above this (intensities 0..1)
  double harris_k = 0.04;
};

// One pyramid level: pixels row-major, and the affine map of its pixel centres to those of
// the input image (x0 = ax * x + bx, y0 = ay * y + by).
struct Level {
  int w = 0, h = 0;
  std::vector<float> px;
  double ax = 1, bx = 0, ay = 1, by = 0;
  float at(int x, int y) const { return px[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)]; }
};

struct Keypoint {
  int x, y, level;     // integer position in its level
  float response;      // Harris measure
  float angle;         // intensity-centroid orientation (radians)
};

// distance from the border below which no keypoint is kept: the orientation disc (radius
// 15) and the steered tests (radius kPatternRadius + 2 for the 5 x 5 box) fit inside
inline constexpr int kBorder = 16;
static_assert(kPatternRadius + 2 < kBorder, "the steered tests must stay inside the image");

// ------------------------------------------------------------------------------- pyramid
// Gaussian smoothing (sigma = 2 * downscale / 6, truncated at 4 sigma, mirrored borders: the
// scikit-image / SciPy "reflect" convention) followed by bilinear resampling to
// ceil(size / downscale), pixel centres aligned.
inline int reflect_index(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) {
    if (i < 0) i = -i - 1;
    if (i >= n) i = 2 * n - i - 1;
  }
  return i;
}

inline void gaussian_blur(const Level& in, double sigma, std::vector<float>& out) {
  const int r = std::max(1, static_cast<int>(4.0 * sigma + 0.5));
  std::vector<float> k(static_cast<std::size_t>(2 * r + 1));
  double s = 0;
  for (int i = -r; i <= r; ++i) s += std::exp(-0.5 * i * i / (sigma * sigma));
  for (int i = -r; i <= r; ++i)
    k[static_cast<std::size_t>(i + r)] = static_cast<float>(std::exp(-0.5 * i * i / (sigma * sigma)) / s);
  const int w = in.w, h = in.h;
  const std::size_t W = static_cast<std::size_t>(w);
  std::vector<float> tmp(in.px.size());
  std::vector<int> ix(static_cast<std::size_t>(w + 2 * r));
  for (int x = -r; x < w + r; ++x) ix[static_cast<std::size_t>(x + r)] = reflect_index(x, w);
  // columns whose taps all lie inside the row read it directly (the same sums, in the same
  // order, as through the mirrored index)
  const int lo = std::min(r, w), hi = std::max(lo, w - r);
  const float* kk = k.data();
  for (int y = 0; y < h; ++y) {
    const float* row = &in.px[static_cast<std::size_t>(y) * W];
    float* o = &tmp[static_cast<std::size_t>(y) * W];
    auto mirrored = [&](int x) {
      float a = 0;
      for (int i = 0; i <= 2 * r; ++i) a += kk[i] * row[ix[static_cast<std::size_t>(x + i)]];
      o[x] = a;
    };
    for (int x = 0; x < lo; ++x) mirrored(x);
    // tap by tap over the row (vectorizable), each column's sum in the same order
    for (int x = lo; x < hi; ++x) o[x] = 0.0f;
    for (int i = 0; i <= 2 * r; ++i) {
      const float kv = kk[i];
      const float* src = row + (i - r);
      for (int x = lo; x < hi; ++x) o[x] += kv * src[x];
    }
    for (int x = hi; x < w; ++x) mirrored(x);
  }
  out.assign(in.px.size(), 0.0f);
  for (int y = 0; y < h; ++y) {
    float* o = &out[static_cast<std::size_t>(y) * W];
    for (int i = -r; i <= r; ++i) {
      const float kv = k[static_cast<std::size_t>(i + r)];
      const float* src = &tmp[static_cast<std::size_t>(reflect_index(y + i, h)) * W];
      for (int x = 0; x < w; ++x) o[x] += kv * src[x];
    }
  }
}

inline Level downsample(const Level& in, double downscale) {
  Level out;
  out.w = std::max(1, static_cast<int>(std::ceil(in.w / downscale)));
  out.h = std::max(1, static_cast<int>(std::ceil(in.h / downscale)));
  const double rx = static_cast<double>(in.w) / out.w, ry = static_cast<double>(in.h) / out.h;
  std::vector<float> sm;
  gaussian_blur(in, 2.0 * downscale / 6.0, sm);
  out.px.resize(static_cast<std::size_t>(out.w) * static_cast<std::size_t>(out.h));
  std::vector<int> x0(static_cast<std::size_t>(out.w)), x1(x0.size());
  std::vector<float> fx(x0.size());
  for (int x = 0; x < out.w; ++x) {
    const double sx = std::clamp((x + 0.5) * rx - 0.5, 0.0, static_cast<double>(in.w - 1));
    const int i0 = std::min(static_cast<int>(sx), in.w - 1);
    x0[static_cast<std::size_t>(x)] = i0;
    x1[static_cast<std::size_t>(x)] = std::min(i0 + 1, in.w - 1);
    fx[static_cast<std::size_t>(x)] = static_cast<float>(sx - i0);
  }
  const std::size_t W = static_cast<std::size_t>(in.w);
  for (int y = 0; y < out.h; ++y) {
    const double sy = std::clamp((y + 0.5) * ry - 0.5, 0.0, static_cast<double>(in.h - 1));
    const int j0 = std::min(static_cast<int>(sy), in.h - 1), j1 = std::min(j0 + 1, in.h - 1);
    const float fy = static_cast<float>(sy - j0);
    const float* r0 = &sm[static_cast<std::size_t>(j0) * W];
    const float* r1 = &sm[static_cast<std::size_t>(j1) * W];
    float* o = &out.px[static_cast<std::size_t>(y) * static_cast<std::size_t>(out.w)];
    for (int x = 0; x < out.w; ++x) {
      const std::size_t a = static_cast<std::size_t>(x0[static_cast<std::size_t>(x)]);
      const std::size_t b = static_cast<std::size_t>(x1[static_cast<std::size_t>(x)]);
      const float f = fx[static_cast<std::size_t>(x)];
      const float top = r0[a] + f * (r0[b] - r0[a]);
      const float bot = r1[a] + f * (r1[b] - r1[a]);
      o[x] = top + fy * (bot - top);
    }
  }
  // pixel centres: x_in = rx * (x_out + 0.5) - 0.5, composed with the input's own map
  out.ax = in.ax * rx;
  out.bx = in.ax * (0.5 * rx - 0.5) + in.bx;
  out.ay = in.ay * ry;
  out.by = in.ay * (0.5 * ry - 0.5) + in.by;
  return out;
}

// the largest pixel magnitude the kernel reads: larger ones are clamped, so that the float
// sums of the filters, the descriptor's boxes and the Harris products stay finite
inline constexpr double kMaxPixel = 1e15;

// levels while they can hold a keypoint (at least 2 * kBorder + 1 pixels each way)
inline std::vector<Level> build_pyramid(const double* img, int w, int h, const OrbParams& p) {
  std::vector<Level> pyr;
  Level l0;
  l0.w = w;
  l0.h = h;
  l0.px.resize(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  for (std::size_t i = 0; i < l0.px.size(); ++i) {
    const double v = img[i];
    l0.px[i] = std::isfinite(v) ? static_cast<float>(std::clamp(v, -kMaxPixel, kMaxPixel)) : 0.0f;
  }
  pyr.push_back(std::move(l0));
  for (int s = 1; s < p.n_scales; ++s) {
    const Level& prev = pyr.back();
    if (std::min(prev.w, prev.h) / p.downscale < 2 * kBorder + 1) break;
    pyr.push_back(downsample(prev, p.downscale));
  }
  return pyr;
}

// ------------------------------------------------------------------------------- FAST-9
// the Bresenham circle of radius 3, clockwise from the top
inline constexpr int kCircleX[16] = {0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3, -3, -3, -2, -1};
inline constexpr int kCircleY[16] = {-3, -3, -2, -1, 0, 1, 2, 3, 3, 3, 2, 1, 0, -1, -2, -3};

// 9 contiguous bits of a circular 16-bit mask: the AND of 9 shifted copies
inline std::uint32_t arc9(std::uint32_t m) {
  const std::uint32_t a = m | (m << 16);
  std::uint32_t r = a;
  for (int i = 1; i < 9; ++i) r &= a >> i;
  return static_cast<std::uint32_t>((r & 0xffffu) != 0);
}

// the FAST-9 segment test of pixels x0 .. x1 - 1 of a row (c: the row; sw: the row stride):
// is[x] = 1 when 9 contiguous circle pixels i have d_i = I_i - I > thr, or all d_i < -thr.
// Branch-free, so the compiler vectorizes it across x.
inline void fast_test_row(const float* c, std::ptrdiff_t sw, int x0, int x1, float thr, std::uint32_t* is) {
  const float* ring[16];
  for (int i = 0; i < 16; ++i) ring[i] = c + kCircleY[i] * sw + kCircleX[i];
  for (int x = x0; x < x1; ++x) {
    const float p = c[x];
    std::uint32_t bright = 0, dark = 0;
    for (int i = 0; i < 16; ++i) {
      const float d = ring[i][x] - p;
      bright |= static_cast<std::uint32_t>(d > thr) << i;
      dark |= static_cast<std::uint32_t>(d < -thr) << i;
    }
    is[x] = arc9(bright) | arc9(dark);
  }
}

// FAST score of a pixel that passed the segment test (c: the pixel): the sum of absolute
// differences beyond the threshold of the brighter circle pixels, or of the darker ones,
// whichever is larger (Rosten and Drummond 2006, sec. 2.3)
inline float fast_score(const float* c, std::ptrdiff_t sw, float thr) {
  const float p = *c;
  float sb = 0, sd = 0;
  for (int i = 0; i < 16; ++i) {
    const float d = c[kCircleY[i] * sw + kCircleX[i]] - p;
    sb += d > thr ? d - thr : 0.0f;
    sd += d < -thr ? -d - thr : 0.0f;
  }
  return std::max(sb, sd);
}

// FAST corners of one level, their scores 3 x 3 non-maximum suppressed (a plateau keeps its
// first pixel in raster order), at least kBorder pixels from the border.  Design decisions
// and their measurements: docs/features.md
inline void fast_corners(const Level& L, float thr, std::vector<Keypoint>& out, int level) {
  const int w = L.w, h = L.h;
  if (w < 2 * kBorder + 1 || h < 2 * kBorder + 1) return;
  const std::size_t W = static_cast<std::size_t>(w);
  std::vector<float> score(W * static_cast<std::size_t>(h), 0.0f);
  const int x0 = kBorder - 1, x1 = w - kBorder + 1;
  const std::ptrdiff_t sw = static_cast<std::ptrdiff_t>(W);
  std::vector<std::uint32_t> is(W);
  for (int y = kBorder - 1; y < h - kBorder + 1; ++y) {
    const float* c = &L.px[static_cast<std::size_t>(y) * W];
    fast_test_row(c, sw, x0, x1, thr, is.data());
    float* srow = &score[static_cast<std::size_t>(y) * W];
    for (int x = x0; x < x1; ++x)
      if (is[static_cast<std::size_t>(x)]) srow[x] = fast_score(c + x, sw, thr);
  }
  for (int y = kBorder; y < h - kBorder; ++y) {
    const float* s = &score[static_cast<std::size_t>(y) * W];
    for (int x = kBorder; x < w - kBorder; ++x) {
      const float v = s[x];
      if (!(v > 0.0f)) continue;
      const float* up = s - W;
      const float* dn = s + W;
      // earlier neighbours (in raster order) must be strictly smaller, later ones not larger
      if (!(v > up[x - 1] && v > up[x] && v > up[x + 1] && v > s[x - 1])) continue;
      if (!(v >= s[x + 1] && v >= dn[x - 1] && v >= dn[x] && v >= dn[x + 1])) continue;
      out.push_back(Keypoint{x, y, level, 0.0f, 0.0f});
    }
  }
}

// ------------------------------------------------------------------------------- Harris
// Sobel derivatives of a level (unnormalized, as SciPy's sobel), rows and columns 1 .. n - 2
// (0 on the outermost ones, which no Harris window reads)
struct Gradients {
  std::vector<float> gx, gy;
};

inline Gradients sobel(const Level& L) {
  const int w = L.w, h = L.h;
  const std::size_t W = static_cast<std::size_t>(w);
  Gradients g;
  g.gx.assign(L.px.size(), 0.0f);
  g.gy.assign(L.px.size(), 0.0f);
  for (int y = 1; y + 1 < h; ++y) {
    const float* a = &L.px[static_cast<std::size_t>(y - 1) * W];
    const float* c = a + W;
    const float* e = c + W;
    float* ox = &g.gx[static_cast<std::size_t>(y) * W];
    float* oy = &g.gy[static_cast<std::size_t>(y) * W];
    for (int x = 1; x + 1 < w; ++x) {
      ox[x] = (a[x + 1] - a[x - 1]) + 2.0f * (c[x + 1] - c[x - 1]) + (e[x + 1] - e[x - 1]);
      oy[x] = (e[x - 1] - a[x - 1]) + 2.0f * (e[x] - a[x]) + (e[x + 1] - a[x + 1]);
    }
  }
  return g;
}

// det(M) - k tr(M)^2 of the structure tensor M at (x, y): the gradients' products weighted
// by a Gaussian of sigma 1 truncated at 4 (the window fits inside the level: keypoints lie
// kBorder from its border)
inline float harris_response(const Gradients& g, int w, int x, int y, double k) {
  static const auto weights = [] {  // products of float weights: exact in double
    std::array<float, 9> g1{};
    double s = 0;
    for (int i = -4; i <= 4; ++i) s += std::exp(-0.5 * i * i);
    for (int i = -4; i <= 4; ++i) g1[static_cast<std::size_t>(i + 4)] = static_cast<float>(std::exp(-0.5 * i * i) / s);
    std::array<double, 81> g2{};
    for (std::size_t i = 0; i < 9; ++i)
      for (std::size_t j = 0; j < 9; ++j) g2[9 * i + j] = static_cast<double>(g1[j]) * g1[i];
    return g2;
  }();
  const std::size_t W = static_cast<std::size_t>(w);
  double sxx = 0, sxy = 0, syy = 0;
  for (int dy = -4; dy <= 4; ++dy) {
    const std::size_t row = static_cast<std::size_t>(y + dy) * W + static_cast<std::size_t>(x - 4);
    const float* gx = &g.gx[row];
    const float* gy = &g.gy[row];
    const double* wr = &weights[static_cast<std::size_t>(9 * (dy + 4))];
    for (int i = 0; i < 9; ++i) {
      sxx += wr[i] * gx[i] * gx[i];
      sxy += wr[i] * gx[i] * gy[i];
      syy += wr[i] * gy[i] * gy[i];
    }
  }
  const double tr = sxx + syy;
  return static_cast<float>(sxx * syy - sxy * sxy - k * tr * tr);
}

// ------------------------------------------------------------------------------- orientation
// the angle of the intensity centroid of the disc of radius 15 (x^2 + y^2 <= 15.5^2)
inline float centroid_angle(const Level& L, int x, int y) {
  double m10 = 0, m01 = 0;
  for (int dy = -15; dy <= 15; ++dy) {
    const int half = static_cast<int>(std::sqrt(240.25 - dy * dy));
    const float* row = &L.px[static_cast<std::size_t>(y + dy) * static_cast<std::size_t>(L.w)];
    double s = 0;
    for (int dx = -half; dx <= half; ++dx) {
      const double v = row[x + dx];
      m10 += dx * v;
      s += v;
    }
    m01 += dy * s;
  }
  return static_cast<float>(std::atan2(m01, m10));
}

// ------------------------------------------------------------------------------- rBRIEF
// 5 x 5 box sums of a level (borders clamped; only the interior is read)
inline std::vector<float> box5(const Level& L) {
  const int w = L.w, h = L.h;
  const std::size_t W = static_cast<std::size_t>(w);
  std::vector<float> tmp(L.px.size()), out(L.px.size());
  const int lo = std::min(2, w), hi = std::max(lo, w - 2);
  for (int y = 0; y < h; ++y) {
    const float* r = &L.px[static_cast<std::size_t>(y) * W];
    float* o = &tmp[static_cast<std::size_t>(y) * W];
    auto clamped = [&](int x) {
      float a = 0;
      for (int i = -2; i <= 2; ++i) a += r[std::clamp(x + i, 0, w - 1)];
      o[x] = a;
    };
    for (int x = 0; x < lo; ++x) clamped(x);
    for (int x = lo; x < hi; ++x) o[x] = (((r[x - 2] + r[x - 1]) + r[x]) + r[x + 1]) + r[x + 2];
    for (int x = hi; x < w; ++x) clamped(x);
  }
  for (int y = 0; y < h; ++y) {
    float* o = &out[static_cast<std::size_t>(y) * W];
    for (int i = -2; i <= 2; ++i) {
      const float* r = &tmp[static_cast<std::size_t>(std::clamp(y + i, 0, h - 1)) * W];
      for (int x = 0; x < w; ++x) o[x] += r[x];
    }
  }
  return out;
}

// the 256 tests of the pattern rotated by `angle` about (x, y): bit i set when the box at
// the first point of test i is darker than the box at the second (32 bytes, bit i of byte i/8)
inline void steered_brief(const std::vector<float>& box, int w, int x, int y, float angle,
                          std::uint8_t* desc) {
  const double c = std::cos(static_cast<double>(angle)), s = std::sin(static_cast<double>(angle));
  const std::ptrdiff_t W = w;
  const float* centre = &box[static_cast<std::size_t>(y) * static_cast<std::size_t>(w) + static_cast<std::size_t>(x)];
  // nearest pixel (halves rounded up), without a library call
  auto nearest = [](double v) {
    const double u = v + 0.5;
    const std::ptrdiff_t t = static_cast<std::ptrdiff_t>(u);
    return t - (u < static_cast<double>(t));
  };
  auto sample = [&](int px, int py) { return centre[nearest(s * px + c * py) * W + nearest(c * px - s * py)]; };
  for (int b = 0; b < 32; ++b) {
    unsigned byte = 0;
    for (int j = 0; j < 8; ++j) {
      const int i = 8 * b + j;
      const std::int8_t* t = kPattern[i];
      if (sample(t[0], t[1]) < sample(t[2], t[3])) byte |= 1u << j;
    }
    desc[b] = static_cast<std::uint8_t>(byte);
  }
}

// ------------------------------------------------------------------------------- ORB
struct OrbResult {
  std::vector<Keypoint> kp;          // the kept keypoints, strongest first
  std::vector<double> xy;            // (N, 2) positions in the input image
  std::vector<std::uint8_t> desc;    // (N, 32)
};

inline OrbResult orb(const double* img, int w, int h, const OrbParams& p) {
  OrbResult r;
  if (w < 2 * kBorder + 1 || h < 2 * kBorder + 1 || p.n_keypoints <= 0) return r;
  const std::vector<Level> pyr = build_pyramid(img, w, h, p);
  std::vector<Keypoint> cand;
  for (std::size_t l = 0; l < pyr.size(); ++l) {
    const std::size_t first = cand.size();
    fast_corners(pyr[l], static_cast<float>(p.fast_threshold), cand, static_cast<int>(l));
    if (cand.size() == first) continue;
    const Gradients g = sobel(pyr[l]);
    for (std::size_t i = first; i < cand.size(); ++i)
      cand[i].response = harris_response(g, pyr[l].w, cand[i].x, cand[i].y, p.harris_k);
  }
  // the strongest n by the Harris measure (NaN-free: pixels are finite); ties by level and
  // position, so the order is the same on every platform
  auto stronger = [](const Keypoint& a, const Keypoint& b) {
    if (a.response != b.response) return a.response > b.response;
    if (a.level != b.level) return a.level < b.level;
    if (a.y != b.y) return a.y < b.y;
    return a.x < b.x;
  };
  const std::size_t n = std::min(cand.size(), static_cast<std::size_t>(p.n_keypoints));
  std::partial_sort(cand.begin(), cand.begin() + static_cast<std::ptrdiff_t>(n), cand.end(), stronger);
  cand.resize(n);
  r.kp = std::move(cand);
  r.xy.resize(2 * n);
  r.desc.resize(32 * n);
  std::vector<std::vector<float>> boxes(pyr.size());
  for (std::size_t i = 0; i < n; ++i) {
    Keypoint& k = r.kp[i];
    const std::size_t l = static_cast<std::size_t>(k.level);
    const Level& L = pyr[l];
    if (boxes[l].empty()) boxes[l] = box5(L);
    k.angle = centroid_angle(L, k.x, k.y);
    steered_brief(boxes[l], L.w, k.x, k.y, k.angle, &r.desc[32 * i]);
    r.xy[2 * i] = L.ax * k.x + L.bx;
    r.xy[2 * i + 1] = L.ay * k.y + L.by;
  }
  return r;
}

}  // namespace geomfit::features
