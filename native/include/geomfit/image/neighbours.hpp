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

namespace geomfit::image {

// The grid of geomfit.image.detect.conics.RingQuery: the non-empty cells' centres (cx,
// cy), their index into start (cell ids), start (n_cells_total + 1) and order (the
// points sorted by cell).
struct RingGrid {
  const double *cx, *cy;
  const std::int64_t *cells, *start, *order;
  std::int64_t n_cells;
  double half;  // half-diagonal of a cell (with its margin)
};

// For each ellipse k (centre, semi-axes a along (ct, st) and c across, tolerance tol):
// the points of the cells that meet its ring (RingQuery.__call__), ascending; appended
// to (which, idx) ellipse by ellipse.
inline void ring_many(const RingGrid& g, std::int64_t ne, const double* center, const double* semi, const double* ct,
                      const double* st, const double* tol, std::vector<std::int64_t>& which,
                      std::vector<std::int64_t>& idx) {
  std::vector<std::int64_t> got;
  for (std::int64_t k = 0; k < ne; ++k) {
    const double a = semi[2 * k], c = semi[2 * k + 1];
    const double b = std::min(a, c);
    const double t = tol[k] * (1 + 1e-6) / b;  // ring_bounds
    const double r_lo = std::sqrt(1 + t * t) - t, r_hi = std::sqrt(1 + t * t) + t;
    const double slack = g.half / b;
    got.clear();
    for (std::int64_t j = 0; j < g.n_cells; ++j) {
      const double dx = g.cx[j] - center[2 * k], dy = g.cy[j] - center[2 * k + 1];
      const double r = std::hypot((ct[k] * dx + st[k] * dy) / a, (ct[k] * dy - st[k] * dx) / c);
      if (!(r - slack <= r_hi && r + slack >= r_lo)) continue;
      const std::int64_t cell = g.cells[j];
      for (std::int64_t q = g.start[cell]; q < g.start[cell + 1]; ++q) got.push_back(g.order[q]);
    }
    std::sort(got.begin(), got.end());
    for (const std::int64_t i : got) {
      which.push_back(k);
      idx.push_back(i);
    }
  }
}

}  // namespace geomfit::image
