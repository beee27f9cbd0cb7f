// Edge stage of the ellipse detector: non-maximum suppression along the gradient with
// bilinear sampling, and hysteresis by 8-connected groups (geomfit.image.edges).
//
// The arithmetic is that of the NumPy code it replaces, operation by operation (the
// same products and sums in the same order, no contraction to FMA: this file is
// compiled without -mfma), so the outputs are bitwise equal.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

namespace geomfit::image {

// mag sampled at (row, col) by bilinear interpolation, the border replicated outside
// (as geomfit.image._ndi.bilinear_nearest / scipy.ndimage.map_coordinates(order=1,
// mode="nearest")).  A non-finite coordinate gives NaN, as the NumPy code does.
inline double bilinear_nearest(const double* img, std::int64_t h, std::int64_t w, double row,
                               double col) {
  if (!std::isfinite(row) || !std::isfinite(col)) return std::nan("");
  const double r0f = std::floor(row), c0f = std::floor(col);
  const double tr = row - r0f, tc = col - c0f;
  // (|row|, |col| are small here: within a pixel of the image; clamp before the cast)
  const double rlo = -1.0, rhi = static_cast<double>(h), clo = -1.0, chi = static_cast<double>(w);
  const std::int64_t r0 = static_cast<std::int64_t>(r0f < rlo ? rlo : (r0f > rhi ? rhi : r0f));
  const std::int64_t c0 = static_cast<std::int64_t>(c0f < clo ? clo : (c0f > chi ? chi : c0f));
  auto clip = [](std::int64_t v, std::int64_t n) { return v < 0 ? 0 : (v > n - 1 ? n - 1 : v); };
  const std::int64_t ra = clip(r0, h) * w, rb = clip(r0 + 1, h) * w;
  const std::int64_t ca = clip(c0, w), cb = clip(c0 + 1, w);
  const double wr0 = 1 - tr, wc0 = 1 - tc;
  return img[ra + ca] * wr0 * wc0 + img[ra + cb] * wr0 * tc + img[rb + ca] * tr * wc0 +
         img[rb + cb] * tr * tc;
}

// The surviving edge pixels, in raster order.
struct EdgePixels {
  std::vector<std::int64_t> r, c;
  std::vector<double> m0, nx, ny, mp, mm;
};

// Pixels at least `border` from the image's edges with mag >= low that are local maxima
// of mag along the gradient (m0 >= mag one pixel forward, m0 > mag one pixel back,
// bilinear), kept when their 8-connected group of such pixels reaches `high`.
// mag, gx, gy: (h, w) row-major.
inline EdgePixels nms_hysteresis(const double* mag, const double* gx, const double* gy,
                                 std::int64_t h, std::int64_t w, double low, double high,
                                 std::int64_t border) {
  EdgePixels all;
  if (border < 0) border = 0;
  for (std::int64_t r = border; r < h - border; ++r) {
    for (std::int64_t c = border; c < w - border; ++c) {
      const std::int64_t k = r * w + c;
      const double m0 = mag[k];
      if (!(m0 >= low)) continue;
      const double nx = gx[k] / m0, ny = gy[k] / m0;
      const double rf = static_cast<double>(r), cf = static_cast<double>(c);
      const double mp = bilinear_nearest(mag, h, w, rf + ny, cf + nx);
      const double mm = bilinear_nearest(mag, h, w, rf - ny, cf - nx);
      if (!(m0 >= mp && m0 > mm)) continue;
      all.r.push_back(r);
      all.c.push_back(c);
      all.m0.push_back(m0);
      all.nx.push_back(nx);
      all.ny.push_back(ny);
      all.mp.push_back(mp);
      all.mm.push_back(mm);
    }
  }
  const std::size_t n = all.r.size();
  if (n == 0) return all;
  // 8-connected groups: union-find over the raster-ordered pixels (each pixel's index in
  // an index image of the row above and its own row)
  std::vector<std::int64_t> parent(n);
  for (std::size_t i = 0; i < n; ++i) parent[i] = static_cast<std::int64_t>(i);
  auto find = [&parent](std::int64_t a) {
    while (parent[a] != a) {
      parent[a] = parent[parent[a]];
      a = parent[a];
    }
    return a;
  };
  auto unite = [&](std::int64_t a, std::int64_t b) {
    a = find(a);
    b = find(b);
    if (a != b) parent[a > b ? a : b] = a < b ? a : b;
  };
  std::vector<std::int64_t> prev(static_cast<std::size_t>(w), -1), cur(static_cast<std::size_t>(w), -1);
  std::int64_t row = -2;
  for (std::size_t i = 0; i < n; ++i) {
    const std::int64_t r = all.r[i], c = all.c[i];
    if (r != row) {
      if (r == row + 1) {
        prev.swap(cur);
      } else {
        std::fill(prev.begin(), prev.end(), -1);
      }
      std::fill(cur.begin(), cur.end(), -1);
      row = r;
    }
    const std::int64_t me = static_cast<std::int64_t>(i);
    cur[static_cast<std::size_t>(c)] = me;
    if (c > 0 && cur[static_cast<std::size_t>(c - 1)] >= 0) unite(me, cur[static_cast<std::size_t>(c - 1)]);
    for (std::int64_t dc = -1; dc <= 1; ++dc) {
      const std::int64_t cc = c + dc;
      if (cc >= 0 && cc < w && prev[static_cast<std::size_t>(cc)] >= 0)
        unite(me, prev[static_cast<std::size_t>(cc)]);
    }
  }
  std::vector<char> strong(n, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (all.m0[i] >= high) strong[static_cast<std::size_t>(find(static_cast<std::int64_t>(i)))] = 1;
  EdgePixels out;
  for (std::size_t i = 0; i < n; ++i) {
    if (!strong[static_cast<std::size_t>(find(static_cast<std::int64_t>(i)))]) continue;
    out.r.push_back(all.r[i]);
    out.c.push_back(all.c[i]);
    out.m0.push_back(all.m0[i]);
    out.nx.push_back(all.nx[i]);
    out.ny.push_back(all.ny[i]);
    out.mp.push_back(all.mp[i]);
    out.mm.push_back(all.mm[i]);
  }
  return out;
}

}  // namespace geomfit::image
