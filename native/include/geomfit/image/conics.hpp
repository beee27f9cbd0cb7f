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

// one point (x, y) with edge normal (nx, ny) against the conic uc[0], uc[s], ..., uc[5 s]
inline bool on_conic_one(const double* uc, std::int64_t s, double x, double y, double nx, double ny, double tol,
                         double cosmin, double f0) {
  const double a = uc[0], b = uc[s], cc = uc[2 * s];
  const double fd = f0 * uc[3 * s], fe = f0 * uc[4 * s], f = uc[5 * s];
  const double gx = a * x + b * y + fd;
  const double gy = b * x + cc * y + fe;
  const double q = x * (gx + fd) + y * (gy + fe) + f0 * f0 * f;
  const double gn = std::sqrt(gx * gx + gy * gy);
  return std::fabs(q) <= (2.0 * tol) * gn && std::fabs(gx * nx + gy * ny) >= cosmin * gn && gn > 0;
}

inline void on_conic(const double* u, std::int64_t us0, std::int64_t us1, std::int64_t k, std::int64_t p,
                     Strided px, Strided py, Strided nx, Strided ny, const double* tol, double cosmin,
                     double f0, bool* out) {
  for (std::int64_t r = 0; r < k; ++r)
    for (std::int64_t c = 0; c < p; ++c)
      out[r * p + c] = on_conic_one(u + c * us1, us0, px.at(r, c), py.at(r, c), nx.at(r, c), ny.at(r, c),
                                    tol[c], cosmin, f0);
}

// Pairs of (conic, point) given by index: out[i] tests the point idx[i] of xy, normal
// (m, 2) row-major against the conic which[i] of u (g, 6) row-major, within tol[which[i]]
// (the indices checked by the caller)
inline void on_conic_at(const double* u, const double* tol, const std::int64_t* which, const std::int64_t* idx,
                        std::int64_t k, const double* xy, const double* normal, double cosmin, double f0,
                        bool* out) {
  for (std::int64_t i = 0; i < k; ++i) {
    const std::int64_t c = which[i], a = idx[i];
    out[i] = on_conic_one(u + 6 * c, 1, xy[2 * a], xy[2 * a + 1], normal[2 * a], normal[2 * a + 1], tol[c], cosmin,
                          f0);
  }
}

// Whether a radius r = hypot(x, y) can pass `r - slack <= r_hi && r + slack >= r_lo`:
// false only where x^2 + y^2 puts it surely outside (margins of 1e-9, far above the
// few ulps by which x^2 + y^2 and hypot differ from the exact values), so that the
// callers compute hypot and make the exact test only for the others: the same decisions
// as the exact test alone.
inline bool radius_may_pass(double x, double y, double slack, double r_lo, double r_hi) {
  const double r2 = x * x + y * y;
  const double hi = (r_hi + slack) * (1 + 1e-9);
  if (r2 > hi * hi) return false;
  const double lo = (r_lo - slack) * (1 - 1e-9);
  return !(lo > 0 && r2 < lo * lo);
}

// The per-conic and per-arc data of the agreement test
// (geomfit.image.detect.hypotheses.agreement_near), each computed by the NumPy code.
struct ConicSide {
  const double *cx, *cy, *half, *ca, *sa, *ea, *ec, *bs, *r_lo, *r_hi;  // (s,)
  const bool* ell;                                                      // (s,)
  const double* ut;                                                     // (6, s) row-major
};
struct ArcSide {
  const double *lo, *hi, *m, *rho;    // (a, 2), (a, 2), (a, 2), (a,)
  const double *sxx, *sxy, *snx, *sny;  // samples (k, a) row-major
};

// out (s, a), zeroed by the caller: the fraction of each arc's k samples on each conic,
// for the pairs whose boxes meet and (for ellipses) whose ring bounds meet; 0 elsewhere
inline void agreement_near(const ConicSide& C, std::int64_t s, const ArcSide& A, std::int64_t na, std::int64_t k,
                           double tol, double cosmin, double f0, double* out) {
  for (std::int64_t i = 0; i < s; ++i) {
    const double cx = C.cx[i], cy = C.cy[i], half = C.half[i];
    for (std::int64_t j = 0; j < na; ++j) {
      const bool near = cx - half <= A.hi[2 * j] && cx + half >= A.lo[2 * j] && cy - half <= A.hi[2 * j + 1] &&
                        cy + half >= A.lo[2 * j + 1];
      if (!near) continue;
      if (C.ell[i]) {
        const double dx = A.m[2 * j] - cx, dy = A.m[2 * j + 1] - cy;
        const double ct = C.ca[i], st = C.sa[i];
        const double rx = (ct * dx + st * dy) / C.ea[i], ry = (ct * dy - st * dx) / C.ec[i];
        const double slack = A.rho[j] / C.bs[i];
        if (!radius_may_pass(rx, ry, slack, C.r_lo[i], C.r_hi[i])) continue;
        const double r = std::hypot(rx, ry);
        if (!(r - slack <= C.r_hi[i] && r + slack >= C.r_lo[i])) continue;
      }
      std::int64_t hits = 0;
      for (std::int64_t t = 0; t < k; ++t) {
        const std::int64_t at = t * na + j;
        hits += on_conic_one(C.ut + i, s, A.sxx[at], A.sxy[at], A.snx[at], A.sny[at], tol, cosmin, f0);
      }
      out[i * na + j] = static_cast<double>(hits) / static_cast<double>(k);
    }
  }
}

}  // namespace geomfit::image
