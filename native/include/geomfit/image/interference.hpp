// Which points of an ellipse have a foreign edge near enough to have pulled them
// (geomfit.image.detect.evidence.interfered): an edge point within radius r of the point
// (hypot(dx, dy) <= r) whose Sampson distance to the conic is not within foreign_dist.
// The edge points considered are those in the points' bounding box grown by r (as the
// NumPy code); their Sampson distances are those of conics.conic_terms (the same
// operations in the same order); the foreign ones go into a grid of cells a little wider
// than r, so that every foreign point within r of a query lies in the 3 x 3 cells around
// it (every pair tested where the box spans more than 1e12 cells).  Finite points and
// 0 < r < inf only (the caller checks).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace geomfit::image {

// u (6,), pts (k, 2), xy (m, 2) -> out (k,)
inline void interfered(const double* u, const double* pts, std::int64_t k, const double* xy, std::int64_t m,
                       double r, double foreign_dist, double f0, bool* out) {
  for (std::int64_t i = 0; i < k; ++i) out[i] = false;
  if (k == 0 || !(r > 0)) return;
  double lox = pts[0], loy = pts[1], hix = pts[0], hiy = pts[1];
  for (std::int64_t i = 1; i < k; ++i) {
    lox = std::min(lox, pts[2 * i]); hix = std::max(hix, pts[2 * i]);
    loy = std::min(loy, pts[2 * i + 1]); hiy = std::max(hiy, pts[2 * i + 1]);
  }
  lox -= r; loy -= r; hix += r; hiy += r;
  const double a = u[0], b = u[1], c = u[2], fd = f0 * u[3], fe = f0 * u[4], f = u[5];
  std::vector<double> fx, fy;  // the foreign edge points in the box
  for (std::int64_t j = 0; j < m; ++j) {
    const double x = xy[2 * j], y = xy[2 * j + 1];
    if (!(x >= lox && x <= hix && y >= loy && y <= hiy)) continue;
    const double gx = a * x + b * y + fd;
    const double gy = b * x + c * y + fe;
    const double q = x * (gx + fd) + y * (gy + fe) + f0 * f0 * f;
    const double gn = std::sqrt(gx * gx + gy * gy);
    const double d = q / (2 * gn);
    if (!(std::fabs(d) <= foreign_dist)) {
      fx.push_back(x);
      fy.push_back(y);
    }
  }
  if (fx.empty()) return;
  const double cs = r * (1 + 1e-9);
  if (!((hix - lox) / cs < 1e12 && (hiy - loy) / cs < 1e12)) {  // (too many cells for int64 ids: every pair)
    for (std::int64_t i = 0; i < k; ++i) {
      const double x = pts[2 * i], y = pts[2 * i + 1];
      for (std::size_t j = 0; j < fx.size() && !out[i]; ++j) out[i] = std::hypot(x - fx[j], y - fy[j]) <= r;
    }
    return;
  }
  struct Cell {
    std::int64_t cx, cy, i;
  };
  auto less = [](const Cell& p, const Cell& q) { return p.cx != q.cx ? p.cx < q.cx : p.cy < q.cy; };
  auto cell_of = [&](double x, double y, std::int64_t i) {
    return Cell{static_cast<std::int64_t>(std::floor((x - lox) / cs)),
                static_cast<std::int64_t>(std::floor((y - loy) / cs)), i};
  };
  std::vector<Cell> cells(fx.size());
  for (std::size_t j = 0; j < fx.size(); ++j) cells[j] = cell_of(fx[j], fy[j], static_cast<std::int64_t>(j));
  std::sort(cells.begin(), cells.end(), less);
  for (std::int64_t i = 0; i < k; ++i) {
    const double x = pts[2 * i], y = pts[2 * i + 1];
    const Cell c0 = cell_of(x, y, 0);
    bool hit = false;
    for (std::int64_t dx = -1; dx <= 1 && !hit; ++dx)
      for (std::int64_t dy = -1; dy <= 1 && !hit; ++dy) {
        const Cell lo{c0.cx + dx, c0.cy + dy, 0};
        for (auto it = std::lower_bound(cells.begin(), cells.end(), lo, less);
             it != cells.end() && it->cx == lo.cx && it->cy == lo.cy; ++it) {
          const std::size_t j = static_cast<std::size_t>(it->i);
          if (std::hypot(x - fx[j], y - fy[j]) <= r) { hit = true; break; }
        }
      }
    out[i] = hit;
  }
}

}  // namespace geomfit::image
