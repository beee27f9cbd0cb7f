// Padded batches of index groups for the detector's batched fits
// (geomfit.image.detect.fits.padded): group g's points, strided down to max_points (the
// points at round(linspace(0, n - 1, max_points)), the last one exact), zero-padded to the
// longest, with weight 1 on the real points.  The same index arithmetic as the NumPy code
// (col * ((n - 1) / (m - 1)) rounded half to even), so the same arrays.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace geomfit::image {

// flat: the groups' indices into xy (n_xy, 2), one group after the other; sizes (g,);
// max_points < 0: all points.  pts (g, lmax, 2) and w (g, lmax) are zeroed by the caller.
inline void padded(const std::int64_t* flat, const std::int64_t* sizes, std::int64_t g, const double* xy,
                   std::int64_t max_points, std::int64_t lmax, double* pts, double* w) {
  std::int64_t base = 0;
  for (std::int64_t k = 0; k < g; ++k) {
    const std::int64_t n = sizes[k];
    const std::int64_t m = max_points < 0 ? n : std::min(n, max_points);
    const bool big = n > m;
    const double step = big ? static_cast<double>(n - 1) / static_cast<double>(std::max<std::int64_t>(m - 1, 1))
                            : 1.0;
    double* prow = pts + 2 * k * lmax;
    double* wrow = w + k * lmax;
    for (std::int64_t col = 0; col < m; ++col) {
      std::int64_t local = col;
      if (big) {
        local = (col == m - 1 && m > 1) ? n - 1
                                        : static_cast<std::int64_t>(std::nearbyint(static_cast<double>(col) * step));
      }
      const std::int64_t i = flat[base + local];
      prow[2 * col] = xy[2 * i];
      prow[2 * col + 1] = xy[2 * i + 1];
      wrow[col] = 1.0;
    }
    base += n;
  }
}

}  // namespace geomfit::image
