// All pairs of points within a distance (geomfit.image._ndi.pairs_within): a grid of
// cells of side r, the 3 x 3 cells around each query searched.  The pairs are those with
// hypot(dx, dy) <= r, as in the NumPy code, sorted by (query, point).  Finite
// coordinates with a bounded number of cells only (the caller checks).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace geomfit::image {

struct Pairs {
  std::vector<std::int64_t> q, p;
};

// xy (n, 2), queries (nq, 2) (the same pointer and self = true: the pairs q < p of xy)
inline Pairs pairs_within(const double* xy, std::int64_t n, const double* qs, std::int64_t nq, double r,
                          bool self) {
  Pairs out;
  if (n == 0 || nq == 0 || !(r > 0)) return out;
  double lox = xy[0], loy = xy[1];
  for (std::int64_t i = 0; i < n; ++i) {
    lox = std::min(lox, xy[2 * i]);
    loy = std::min(loy, xy[2 * i + 1]);
  }
  for (std::int64_t i = 0; i < nq; ++i) {
    lox = std::min(lox, qs[2 * i]);
    loy = std::min(loy, qs[2 * i + 1]);
  }
  struct Cell {
    std::int64_t cx, cy, i;
  };
  auto cell = [&](double x, double y, std::int64_t i) {
    return Cell{static_cast<std::int64_t>(std::floor((x - lox) / r)),
                static_cast<std::int64_t>(std::floor((y - loy) / r)), i};
  };
  std::vector<Cell> cells(static_cast<std::size_t>(n));
  for (std::int64_t i = 0; i < n; ++i) cells[static_cast<std::size_t>(i)] = cell(xy[2 * i], xy[2 * i + 1], i);
  auto less = [](const Cell& a, const Cell& b) {
    return a.cx != b.cx ? a.cx < b.cx : (a.cy != b.cy ? a.cy < b.cy : a.i < b.i);
  };
  std::sort(cells.begin(), cells.end(), less);
  std::vector<std::int64_t> hits;
  for (std::int64_t k = 0; k < nq; ++k) {
    const double x = qs[2 * k], y = qs[2 * k + 1];
    const Cell c = cell(x, y, 0);
    hits.clear();
    for (std::int64_t dx = -1; dx <= 1; ++dx)
      for (std::int64_t dy = -1; dy <= 1; ++dy) {
        const Cell lo{c.cx + dx, c.cy + dy, -1};
        auto it = std::lower_bound(cells.begin(), cells.end(), lo, less);
        for (; it != cells.end() && it->cx == lo.cx && it->cy == lo.cy; ++it) {
          const std::int64_t j = it->i;
          if (self && !(k < j)) continue;
          if (std::hypot(x - xy[2 * j], y - xy[2 * j + 1]) <= r) hits.push_back(j);
        }
      }
    std::sort(hits.begin(), hits.end());
    for (const std::int64_t j : hits) {
      out.q.push_back(k);
      out.p.push_back(j);
    }
  }
  return out;
}

}  // namespace geomfit::image
