// The conic model (docs/mathematics.md, "Models"): xi = (x^2, 2xy, y^2, 2 f0 x, 2 f0 y, f0^2),
// u = (A, B, C, D, E, F).  The C++ mirror of src/geomfit/models/conic.py.
#pragma once

#include <cmath>

#include "linalg.hpp"

namespace geomfit {

struct Conic {
  static constexpr int n = 6;           // parameters
  static constexpr int d = 2;           // point dimension
  static constexpr int dof = 5;         // n - 1 - constraints
  static constexpr int min_points = 5;
  static constexpr int K = 6;           // V0[xi] = sum_k phi_k B_k for identity point covariance
  double f0 = 1.0;

  void embed(const double* x, double* xi) const {
    const double px = x[0], py = x[1];
    xi[0] = px * px; xi[1] = 2 * px * py; xi[2] = py * py;
    xi[3] = 2 * f0 * px; xi[4] = 2 * f0 * py; xi[5] = f0 * f0;
  }
  // rows of T^T: d xi / dx and d xi / dy
  void jac_rows(const double* x, double* t) const {
    const double px = x[0], py = x[1];
    t[0] = 2 * px; t[1] = 2 * py; t[2] = 0; t[3] = 2 * f0; t[4] = 0; t[5] = 0;
    t[6] = 0; t[7] = 2 * px; t[8] = 2 * py; t[9] = 0; t[10] = 2 * f0; t[11] = 0;
  }
  // (T^T u) without forming T
  void jac_rows_dot(const double* x, const Vec<n>& u, double* tu) const {
    tu[0] = 2 * (x[0] * u[0] + x[1] * u[1] + f0 * u[3]);
    tu[1] = 2 * (x[0] * u[1] + x[1] * u[2] + f0 * u[4]);
  }
  void phi(const double* x, double* ph) const {
    ph[0] = x[0] * x[0]; ph[1] = x[0] * x[1]; ph[2] = x[1] * x[1];
    ph[3] = f0 * x[0]; ph[4] = f0 * x[1]; ph[5] = f0 * f0;
  }
  // sum_k s_k B_k with V0 = 4 (t1 t1^T + t2 t2^T), t1 = (x, y, 0, f0, 0, 0), t2 = (0, x, y, 0, f0, 0)
  static Mat<n> basis_sum(const double* s) {
    Mat<n> v = zeros<n>();
    auto set = [&](int i, int j, double val) { v[i * n + j] = val; v[j * n + i] = val; };
    set(0, 0, 4 * s[0]); set(0, 1, 4 * s[1]); set(0, 3, 4 * s[3]);
    set(1, 1, 4 * (s[0] + s[2])); set(1, 2, 4 * s[1]); set(1, 3, 4 * s[4]); set(1, 4, 4 * s[3]);
    set(2, 2, 4 * s[2]); set(2, 4, 4 * s[4]); set(3, 3, 4 * s[5]); set(4, 4, 4 * s[5]);
    return v;
  }
  // second-order term e with E[D2 xi] = sigma^2 e: (V11, 2 V12, V22, 0, 0, 0)
  static Vec<n> second_order(const double* cov) {
    if (!cov) return Vec<n>{1.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    return Vec<n>{cov[0], cov[1] + cov[2], cov[3], 0.0, 0.0, 0.0};
  }
  // make A + C > 0 (else the entry of largest magnitude positive): models/conic.py
  static void canonical_sign(Vec<n>& u) {
    const double tr = u[0] + u[2];
    if (std::fabs(tr) > 1e-9 * norm<n>(u)) {
      if (tr < 0) for (auto& v : u) v = -v;
      return;
    }
    int big = 0;
    for (int i = 1; i < n; ++i) if (std::fabs(u[i]) > std::fabs(u[big])) big = i;
    if (u[big] < 0) for (auto& v : u) v = -v;
  }
};

// u in the user's coordinates from u' fitted to x' = (x - c) / s (f0 of the user's model:
// f0u; the normalized model has f0 = 1 and s = rms radius): the conic matrix C = H^T C' H,
// H = [[a, 0, p], [0, a, q], [0, 0, 1]] scaled by its largest entry so that nothing
// overflows (models/conic.py similarity_matrix).
inline Vec<6> conic_to_user(const Vec<6>& un, double cx, double cy, double rms, double f0u) {
  const double s = rms / f0u;  // the NumPy path's scale (normalized radius f0u)
  double big = std::max(1.0, 1.0 / s);
  big = std::max(big, std::max(std::fabs(cx), std::fabs(cy)) / (s * f0u));
  if (!std::isfinite(big)) big = 1.0;
  const double a = 1.0 / (s * big), p = -(cx / f0u) / (s * big), q = -(cy / f0u) / (s * big),
               one = 1.0 / big;
  const double A = un[0], B = un[1], C = un[2], D = un[3], E = un[4], F = un[5];
  Vec<6> u;
  u[0] = a * a * A;
  u[1] = a * a * B;
  u[2] = a * a * C;
  u[3] = a * p * A + a * q * B + a * one * D;
  u[4] = a * p * B + a * q * C + a * one * E;
  u[5] = p * p * A + 2 * p * q * B + q * q * C + 2 * p * one * D + 2 * q * one * E + one * one * F;
  return u;
}

// the linear map K (row-major) with u ∝ K u' (for the covariance's Jacobian)
inline Mat<6> conic_similarity_matrix(double cx, double cy, double rms, double f0u) {
  Mat<6> k;
  for (int j = 0; j < 6; ++j) {
    Vec<6> e{}; e.fill(0.0); e[j] = 1.0;
    const Vec<6> col = conic_to_user(e, cx, cy, rms, f0u);
    for (int i = 0; i < 6; ++i) k[i * 6 + j] = col[i];
  }
  return k;
}

}  // namespace geomfit
