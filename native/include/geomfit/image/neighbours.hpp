// All pairs of points within a distance (geomfit.image._ndi.pairs_within): a grid of
// cells of side r, the 3 x 3 cells around each query searched.  The pairs are those with
// hypot(dx, dy) <= r, as in the NumPy code, sorted by (query, point).  Finite
// coordinates with a bounded number of cells only (the caller checks).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "geomfit/image/conics.hpp"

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
// points sorted by cell); the grid's nx columns, its origin (lox, loy) and cell side, and
// `dense` (n_cells_total: the index j of each cell id among the non-empty ones, -1 for
// an empty one; nullptr: every query scans every non-empty cell).
struct RingGrid {
  const double *cx, *cy;
  const std::int64_t *cells, *start, *order;
  std::int64_t n_cells;
  double half;  // half-diagonal of a cell (with its margin)
  std::int64_t nx, ny;
  double lox, loy, cell;
  const std::int64_t* dense;
};

// The range [lo, hi] of the grid columns (or rows) whose cell centres lie within R of x,
// with a cell of margin, clamped to [0, n - 1] (lo > hi: none)
inline void cell_span(double x, double R, double lo0, double cell, std::int64_t n, std::int64_t& lo,
                      std::int64_t& hi) {
  const double a = std::floor((x - R - lo0) / cell - 0.5) - 1.0;
  const double b = std::ceil((x + R - lo0) / cell - 0.5) + 1.0;
  const double top = static_cast<double>(n - 1);
  lo = static_cast<std::int64_t>(std::max(0.0, std::min(a, top + 1.0)));
  hi = static_cast<std::int64_t>(std::min(top, std::max(b, -1.0)));
}

// The test a point of a ring query must also pass (geomfit.image.detect.conics.on_conic):
// within Sampson distance tol[k] of the conic u[k] (E, 6) row-major, its normal (of
// `normal`, (M, 2) like the grid's points `xy`) within arccos(cosmin) of the conic's.
struct OnConicFilter {
  const double *u, *tol, *xy, *normal;
  double cosmin, f0;
};

// For each ellipse k (centre, semi-axes a along (ct, st) and c across, tolerance tol):
// the points of the cells that meet its ring (RingQuery.__call__), ascending; appended
// to (which, idx) ellipse by ellipse.  The elliptical radius of a point at distance D from
// the centre is at least D / max(a, c), so only the cells within max(a, c) (r_hi + slack)
// of the centre (a relative 1e-6 and a cell of margin added) can meet the ring: with
// `dense`, only the cells of that square are tested (where it has fewer cells than the
// non-empty ones), each by the same test.
// With `on` (not null), only the points that pass its test for ellipse k.
inline void ring_many(const RingGrid& g, std::int64_t ne, const double* center, const double* semi, const double* ct,
                      const double* st, const double* tol, std::vector<std::int64_t>& which,
                      std::vector<std::int64_t>& idx, const OnConicFilter* on = nullptr) {
  std::vector<std::int64_t> got;
  for (std::int64_t k = 0; k < ne; ++k) {
    const double a = semi[2 * k], c = semi[2 * k + 1];
    const double b = std::min(a, c);
    const double t = tol[k] * (1 + 1e-6) / b;  // ring_bounds
    const double r_lo = std::sqrt(1 + t * t) - t, r_hi = std::sqrt(1 + t * t) + t;
    const double slack = g.half / b;
    const double x0 = center[2 * k], y0 = center[2 * k + 1];
    got.clear();
    auto test = [&](std::int64_t j) {
      const double dx = g.cx[j] - x0, dy = g.cy[j] - y0;
      const double rx = (ct[k] * dx + st[k] * dy) / a, ry = (ct[k] * dy - st[k] * dx) / c;
      if (!radius_may_pass(rx, ry, slack, r_lo, r_hi)) return;  // (surely outside: no hypot)
      const double r = std::hypot(rx, ry);
      if (!(r - slack <= r_hi && r + slack >= r_lo)) return;
      const std::int64_t cell = g.cells[j];
      if (!on) {
        for (std::int64_t q = g.start[cell]; q < g.start[cell + 1]; ++q) got.push_back(g.order[q]);
        return;
      }
      const double* uk = on->u + 6 * k;
      for (std::int64_t q = g.start[cell]; q < g.start[cell + 1]; ++q) {
        const std::int64_t i = g.order[q];
        if (on_conic_one(uk, 1, on->xy[2 * i], on->xy[2 * i + 1], on->normal[2 * i], on->normal[2 * i + 1], on->tol[k],
                         on->cosmin, on->f0))
          got.push_back(i);
      }
    };
    const double R = std::max(a, c) * (r_hi + slack) * (1 + 1e-6) + g.cell;
    bool boxed = false;
    if (g.dense && b > 0 && std::isfinite(R) && std::isfinite(x0) && std::isfinite(y0) && g.cell > 0) {
      std::int64_t c0, c1, r0, r1;
      cell_span(x0, R, g.lox, g.cell, g.nx, c0, c1);
      cell_span(y0, R, g.loy, g.cell, g.ny, r0, r1);
      const double n_box = c1 < c0 || r1 < r0 ? 0.0 : static_cast<double>(c1 - c0 + 1) * static_cast<double>(r1 - r0 + 1);
      if (n_box < static_cast<double>(g.n_cells)) {
        boxed = true;
        for (std::int64_t row = r0; row <= r1 && c0 <= c1; ++row)
          for (std::int64_t col = c0; col <= c1; ++col) {
            const std::int64_t j = g.dense[row * g.nx + col];
            if (j >= 0) test(j);
          }
      }
    }
    if (!boxed)
      for (std::int64_t j = 0; j < g.n_cells; ++j) test(j);
    std::sort(got.begin(), got.end());
    for (const std::int64_t i : got) {
      which.push_back(k);
      idx.push_back(i);
    }
  }
}

}  // namespace geomfit::image
