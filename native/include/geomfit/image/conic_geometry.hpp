// Centre, semi-axes and kind of conics, as geomfit.models.conic.conic_to_ellipse
// computes them (with geomfit.models.conic.conic_type and geomfit._linalg.normalize):
// the same operations in the same order, no FMA, so the same values.  The axis angle's
// arctangent is left to the caller (NumPy's), which gets its two arguments.
#pragma once

#include <cmath>
#include <cstdint>

#include "../model_conic.hpp"  // conic_type_unit

namespace geomfit::image {

enum : std::int64_t { kEllipse = 0, kHyperbola = 1, kParabola = 2, kImaginary = 3, kDegenerate = 4, kInvalid = 5 };

// u: (g, 6), non-finite entries read as 0; out: kind (g,), center (g, 2), semi (g, 2)
// (NaN where the NumPy code gives NaN), atan2's arguments y2, x2 (g,).  Returns false
// when a norm overflows (the NumPy code rescales those: the caller runs it).
inline bool conic_geometry(const double* u, std::int64_t g, double f0, std::int64_t* kind, double* center,
                           double* semi, double* y2, double* x2) {
  const double nan = std::nan("");
  for (std::int64_t k = 0; k < g; ++k) {
    double v[6];
    for (int j = 0; j < 6; ++j) {
      const double x = u[6 * k + j];
      v[j] = std::isfinite(x) ? x : 0.0;
    }
    // conic_type: on the unit vector (numpy's add.reduce: the first square, plus the sum
    // of the others from the second on)
    double rest = 0.0;
    for (int j = 1; j < 6; ++j) rest += v[j] * v[j];
    const double nrm = std::sqrt(v[0] * v[0] + rest);
    if (!std::isfinite(nrm)) return false;
    double n[6];
    bool fin = true;
    for (int j = 0; j < 6; ++j) {
      n[j] = v[j] / nrm;
      fin = fin && std::isfinite(n[j]);
    }
    kind[k] = fin ? std::int64_t{conic_type_unit(n[0], n[1], n[2], n[3], n[4], n[5])}
                  : std::int64_t{kInvalid};
    const double a = v[0], b = v[1], c = v[2], d = v[3], e = v[4], f = v[5];
    const double detq = a * c - b * b;
    const double bx = f0 * d, by = f0 * e;
    const double cx = (-c * bx + b * by) / detq;
    const double cy = (b * bx - a * by) / detq;
    double cprime = f0 * f0 * f + bx * cx + by * cy;
    const double half_tr = 0.5 * (a + c);
    const double h = 0.5 * (a - c);
    const double rad = std::sqrt(h * h + b * b);
    const double big = half_tr + rad, small = half_tr - rad;
    const double sgn = half_tr < 0 ? -1.0 : 1.0;
    const double lam_big = sgn > 0 ? big : -small, lam_small = sgn > 0 ? small : -big;
    cprime = cprime * sgn;
    y2[k] = 2 * b * sgn;
    x2[k] = (a - c) * sgn;
    const bool is_ell = kind[k] == kEllipse, has_center = is_ell || kind[k] == kHyperbola;
    center[2 * k] = has_center ? cx : nan;
    center[2 * k + 1] = has_center ? cy : nan;
    semi[2 * k] = is_ell ? std::sqrt(-cprime / lam_small) : nan;
    semi[2 * k + 1] = is_ell ? std::sqrt(-cprime / lam_big) : nan;
  }
  return true;
}

}  // namespace geomfit::image
