// The convexity test of the detector's arc pairs (geomfit.image.detect.hypotheses.seed_pairs,
// step 1): arcs i and j can lie on one convex curve when every sample of j lies on the
// inner side of every tangent line of i, within tol plus 10% of the distance, and the
// other way round.  The same operations as the NumPy code (d = dx nx + dy ny, dist =
// sqrt(dx^2 + dy^2), compiled without FMA), so the same booleans; a pair stops at its
// first sample outside (the NumPy code tests every sample of every pair).
#pragma once

#include <cmath>
#include <cstdint>

namespace geomfit::image {

// x: (s, k, 2) samples of the s arcs; nin: (s, k - 2, 2) inner normals at the interior
// samples x[:, 1:-1]; one tangent line per interior sample
inline bool all_inside(const double* x, const double* nin, std::int64_t k, std::int64_t i, std::int64_t j,
                       double tol) {
  const double* ti = x + 2 * i * k + 2;  // arc i's interior samples
  const double* ni = nin + 2 * i * (k - 2);
  const double* sj = x + 2 * j * k;
  for (std::int64_t t = 0; t < k - 2; ++t) {
    const double tx = ti[2 * t], ty = ti[2 * t + 1], nx = ni[2 * t], ny = ni[2 * t + 1];
    for (std::int64_t m = 0; m < k; ++m) {
      const double dx = sj[2 * m] - tx, dy = sj[2 * m + 1] - ty;
      const double d = dx * nx + dy * ny;
      const double dist = std::sqrt(dx * dx + dy * dy);
      if (!(d >= -(tol + 0.1 * dist))) return false;
    }
  }
  return true;
}

// out (p,): pairs (ii[q], jj[q]) that pass both ways (indices checked by the caller)
inline void convex_pairs(const double* x, const double* nin, std::int64_t k, const std::int64_t* ii,
                         const std::int64_t* jj, std::int64_t p, double tol, bool* out) {
  for (std::int64_t q = 0; q < p; ++q)
    out[q] = all_inside(x, nin, k, ii[q], jj[q], tol) && all_inside(x, nin, k, jj[q], ii[q], tol);
}

}  // namespace geomfit::image
