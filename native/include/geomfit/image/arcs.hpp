// The arc splitter of the ellipse detector (geomfit.image.detect.arcs._split_one): each
// ordered chain (unwrapped normal angle phi, arclength s) cut at corners (the normal
// turning faster than 1 / min_radius over +-window points), at reversals (a drop of more
// than the reversal limit below the running extreme) and after more than a full turn.
// The same comparisons of the same values as the NumPy code, so the same pieces.
// Finite phi and s only (the caller runs the NumPy code otherwise).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

namespace geomfit::image {

// the [start, stop) pieces of one chain, sorted
inline std::vector<std::pair<std::int64_t, std::int64_t>> split_one(const double* phi, const double* s,
                                                                    std::int64_t n, double inv_radius,
                                                                    double rev, std::int64_t window,
                                                                    std::int64_t min_points) {
  using Piece = std::pair<std::int64_t, std::int64_t>;
  std::vector<Piece> pieces, stack;
  std::vector<char> fast(static_cast<std::size_t>(n > 0 ? n : 0), 0);
  const std::int64_t k = window;
  if (n > 2 * k) {
    for (std::int64_t i = k; i < n - k; ++i) {
      const double dphi = std::fabs(phi[i + k] - phi[i - k]);
      const double ds = std::max(s[i + k] - s[i - k], 1e-9);
      fast[static_cast<std::size_t>(i)] = dphi / ds > inv_radius;
    }
  }
  for (std::int64_t i = 0; i < n;) {  // runs of non-corner points
    if (fast[static_cast<std::size_t>(i)]) {
      ++i;
      continue;
    }
    std::int64_t j = i;
    while (j < n && !fast[static_cast<std::size_t>(j)]) ++j;
    if (j - i >= min_points) stack.emplace_back(i, j);
    i = j;
  }
  constexpr double kPi = 3.141592653589793;  // (numpy.pi)
  const double full_turn = 2 * kPi + 0.3;
  std::vector<double> q;
  while (!stack.empty()) {
    const auto [a, b] = stack.back();
    stack.pop_back();
    const std::int64_t m = b - a;
    const double* p = phi + a;
    const double sgn = p[m - 1] >= p[0] ? 1.0 : -1.0;
    q.resize(static_cast<std::size_t>(m));
    double qmin = 0.0;
    for (std::int64_t i = 0; i < m; ++i) {
      q[static_cast<std::size_t>(i)] = sgn * (p[i] - p[0]);
      qmin = i == 0 ? q[0] : std::min(qmin, q[static_cast<std::size_t>(i)]);
    }
    std::int64_t bad = -1, over = -1;
    double run = q[0];
    for (std::int64_t i = 0; i < m; ++i) {
      const double qi = q[static_cast<std::size_t>(i)];
      run = std::max(run, qi);
      if (bad < 0 && run - qi > rev) bad = i;
      if (over < 0 && qi - qmin > full_turn) over = i;
      if (bad >= 0 && over >= 0) break;
    }
    if (bad < 0 && over < 0) {
      pieces.emplace_back(a, b);
      continue;
    }
    if (bad >= 0 && (over < 0 || bad < over)) {
      std::int64_t cutp = 0;  // the extreme before the reversal (its first position)
      for (std::int64_t i = 1; i <= bad; ++i)
        if (q[static_cast<std::size_t>(i)] > q[static_cast<std::size_t>(cutp)]) cutp = i;
      if (cutp + 1 >= min_points) stack.emplace_back(a, a + cutp + 1);
      if (b - (a + cutp + 1) >= min_points) stack.emplace_back(a + cutp + 1, b);
    } else {
      const std::int64_t c = std::max<std::int64_t>(over, 1);  // (as the NumPy code: never a cut at 0)
      if (c >= min_points) stack.emplace_back(a, a + c);
      if (b - (a + c) >= min_points) stack.emplace_back(a + c, b);
    }
  }
  std::sort(pieces.begin(), pieces.end());
  return pieces;
}

}  // namespace geomfit::image
