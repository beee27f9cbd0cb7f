// The detector's merge test after its batched fit (geomfit.image.detect.fits.check_groups):
// per group, from the fit's conic u, its Sampson residuals and the padded weights of one
// (G, lmax) batch, the RMS residual (non-finite residuals as 0), the fraction of points
// within tol, the limit merge_limit(pooled, loc) and the conic's validity (finite, not a
// hyperbola-like kind, an ellipse within the axis bounds).  The same operations in the
// same order as the NumPy code (numpy's pairwise sums over each padded row, no FMA), so
// the same booleans and ratios.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "bridge.hpp"          // np_sum
#include "conic_geometry.hpp"  // conic_geometry, kinds

namespace geomfit::image {

struct MergeParams {
  double tol;           // p.tol
  double group_within;  // p.group_within
  double min_axis, max_axis;
  double merge_ratio, merge_floor, loc_pool, loc_residual, max_residual;
};

// np.maximum / np.minimum of two doubles (a NaN propagates)
inline double np_max(double a, double b) { return (std::isnan(a) || std::isnan(b)) ? a + b : (a >= b ? a : b); }
inline double np_min(double a, double b) { return (std::isnan(a) || std::isnan(b)) ? a + b : (a <= b ? a : b); }

// u (g, 6) with stride ustride doubles between rows; group k's residuals and weights at
// resid[off[k] .. off[k + 1]), w likewise (at most lmax of them: the row of the padded
// (g, lmax) batch, the rest of which is weight 0); pooled, loc (g,) -> ok (g,), ratio (g,)
// = rms / limit.  Returns false when conic_geometry overflows (the caller runs the NumPy
// code).
inline bool merge_test(const double* u, std::int64_t ustride, const double* resid, const double* w,
                       const std::int64_t* off, std::int64_t g, std::int64_t lmax, const double* pooled,
                       const double* loc, double f0, const MergeParams& p, bool* ok, double* ratio) {
  std::vector<double> uu(static_cast<std::size_t>(6 * g)), center(static_cast<std::size_t>(2 * g)),
      semi(static_cast<std::size_t>(2 * g)), y2(static_cast<std::size_t>(g)), x2(static_cast<std::size_t>(g));
  std::vector<std::int64_t> kind(static_cast<std::size_t>(g));
  for (std::int64_t k = 0; k < g; ++k)
    for (int j = 0; j < 6; ++j) uu[static_cast<std::size_t>(6 * k + j)] = u[ustride * k + j];
  if (!conic_geometry(uu.data(), g, f0, kind.data(), center.data(), semi.data(), y2.data(), x2.data()))
    return false;
  const std::size_t L = static_cast<std::size_t>(lmax);
  std::vector<double> sq(L, 0.0), in(L, 0.0), wr(L, 0.0);  // (the padded row: 0 past the group)
  const double floor2 = p.merge_floor * p.merge_floor;
  for (std::int64_t k = 0; k < g; ++k) {
    const double* r = resid + off[k];
    const std::size_t nk = static_cast<std::size_t>(off[k + 1] - off[k]);
    for (std::size_t i = 0; i < L; ++i) {
      if (i >= nk) { sq[i] = in[i] = wr[i] = 0.0; continue; }
      wr[i] = w[static_cast<std::size_t>(off[k]) + i];
      const double ri = (wr[i] > 0 && std::isfinite(r[i])) ? r[i] : 0.0;
      sq[i] = wr[i] * ri * ri;
      in[i] = (std::fabs(r[i]) <= p.tol) ? wr[i] : 0.0;  // (a NaN is not within tol)
    }
    const double sw = np_max(np_sum(wr.data(), L), 1.0);
    const double rms = std::sqrt(np_sum(sq.data(), L) / sw);
    const double within = np_sum(in.data(), L) / sw;
    const double pl = np_max(pooled[k], p.loc_pool * loc[k]);
    const double a = p.merge_ratio * pl;
    const double limit = np_min(std::sqrt(a * a + floor2), np_max(p.max_residual, p.loc_residual * loc[k]));
    bool fin = true;
    for (int j = 0; j < 6; ++j) fin = fin && std::isfinite(u[ustride * k + j]);
    const std::int64_t kd = kind[static_cast<std::size_t>(k)];
    bool good = fin && kd <= kParabola;
    if (kd == kEllipse) {
      const double s0 = semi[static_cast<std::size_t>(2 * k)], s1 = semi[static_cast<std::size_t>(2 * k + 1)];
      if (s1 < p.min_axis || s0 > p.max_axis) good = false;
    }
    ok[k] = good && rms <= limit && within >= p.group_within;
    ratio[k] = rms / limit;
  }
  return true;
}

}  // namespace geomfit::image
