// The detector's test of points against conics (geomfit.image.detect.conics.on_conic):
// each point within Sampson distance tol of its conic, with its edge normal within
// arccos(cosmin) of the conic's normal.  The same operations in the same order as the
// NumPy code (compiled without FMA), so the same booleans.
#pragma once

#include <cmath>
#include <cstdint>

namespace geomfit::image {

// Points (k, p) given by a base pointer and element strides (sr, sc) (0 broadcasts);
// u: (6, p), one conic per column, element strides (us0, us1); tol: (p,); out: (k, p)
// row-major.
struct Strided {
  const double* data;
  std::int64_t sr, sc;
  double at(std::int64_t r, std::int64_t c) const { return data[r * sr + c * sc]; }
};

inline void on_conic(const double* u, std::int64_t us0, std::int64_t us1, std::int64_t k, std::int64_t p,
                     Strided px, Strided py, Strided nx, Strided ny, const double* tol, double cosmin,
                     double f0, bool* out) {
  for (std::int64_t r = 0; r < k; ++r) {
    for (std::int64_t c = 0; c < p; ++c) {
      const double* uc = u + c * us1;
      const double a = uc[0], b = uc[us0], cc = uc[2 * us0];
      const double fd = f0 * uc[3 * us0], fe = f0 * uc[4 * us0], f = uc[5 * us0];
      const double x = px.at(r, c), y = py.at(r, c);
      const double gx = a * x + b * y + fd;
      const double gy = b * x + cc * y + fe;
      const double q = x * (gx + fd) + y * (gy + fe) + f0 * f0 * f;
      const double gn = std::sqrt(gx * gx + gy * gy);
      out[r * p + c] = std::fabs(q) <= (2.0 * tol[c]) * gn &&
                       std::fabs(gx * nx.at(r, c) + gy * ny.at(r, c)) >= cosmin * gn && gn > 0;
    }
  }
}

}  // namespace geomfit::image
