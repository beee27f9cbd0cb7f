// What the native consensus loop (robust/consensus.hpp) needs of a model, for the two
// built-in ones: the fundamental matrix and the conic.  Everything runs in the loop's
// coordinates (the problem's finite points similarity-normalized once: centroid, RMS
// distance 1, f0 = 1; distances there are pixels / scale):
//   sample_size(), degenerate(sample), solve(sample, out) -> count (Kmax at most),
//   dist2(u, out): squared Sampson distances of all points (inf where undefined),
//   refit(weights, method, u0, tol, max_iter, u, d2): a registered method's native kernel
//       (fit_one_fundamental / fit_one_conic with the loop's points as their input),
//   projector(u): the tangent projector (leverages), to_user(u): the caller's coordinates.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "../conic_fit.hpp"
#include "../fundamental_fit.hpp"
#include "minimal.hpp"

namespace geomfit {
namespace robust {

// the points of one problem in the loop's coordinates: x (N * d, for the kernels) and the
// coordinates as separate arrays (cols[k][a], for the scoring loops)
template <int D> struct Points {
  int N = 0;
  std::vector<double> x;
  std::vector<double> cols[D];
  void set_cols() {
    for (int k = 0; k < D; ++k) {
      cols[k].resize(static_cast<std::size_t>(N));
      for (int a = 0; a < N; ++a) cols[k][a] = x[static_cast<std::size_t>(D * a + k)];
    }
  }
};

struct FundRobust {
  static constexpr int n = 9, d = 4, dof = 7, Kmax = 3;
  int s = 7;            // 7 or 8 (the solver)
  double c[4] = {0, 0, 0, 0}, scale = 1.0, f0u = 600.0;  // the normalization and the user's f0
  const Points<4>* pts = nullptr;
  // kernel outputs of one refit
  std::vector<double> resid;
  double rec[kFRec];
  std::int64_t ints[kFInts];

  int sample_size() const { return s; }
  bool degenerate(const double* p) const { return repeated(p, s, 4, 0, 2) || repeated(p, s, 4, 2, 2); }
  int solve(const double* p, Vec<9>* out) const { return solve_fundamental(p, s, out); }

  // squared Sampson distances |p^T F p'|^2 / (|(F p')_12|^2 + |(F^T p)_12|^2) on the points
  // [0, m) of the columns `cl` (inf where undefined or not finite)
  static void dist2_cols(const Vec<9>& u, const double* const* cl, int m, double* out) {
    const double* X = cl[0];
    const double* Y = cl[1];
    const double* Xp = cl[2];
    const double* Yp = cl[3];
    for (int a = 0; a < m; ++a) {
      const double l0 = u[0] * Xp[a] + u[1] * Yp[a] + u[2];
      const double l1 = u[3] * Xp[a] + u[4] * Yp[a] + u[5];
      const double l2 = u[6] * Xp[a] + u[7] * Yp[a] + u[8];
      const double m0 = u[0] * X[a] + u[3] * Y[a] + u[6];
      const double m1 = u[1] * X[a] + u[4] * Y[a] + u[7];
      const double r = X[a] * l0 + Y[a] * l1 + l2;
      const double q = l0 * l0 + l1 * l1 + m0 * m0 + m1 * m1;
      const double v = r * r / q;
      out[a] = q > 0 ? (v == v ? v : kInf) : (r == 0 ? 0.0 : kInf);
    }
  }

  // the refit of the points with weights w > 0 by the fundamental kernel `method` (FundMethodId):
  // unconstrained methods followed by the SVD rank-2 correction in the frame they ran in, no
  // planar test, no LM safeguard; false where it failed
  bool refit(const double* w, int method, const Vec<9>* u0, double tol, int max_iter, Workspace& ws,
             Vec<9>& u, double* d2) {
    const int N = pts->N;
    int used = 0;
    for (int a = 0; a < N; ++a) used += w[a] > 0;
    if (used <= s) return false;
    resid.resize(static_cast<std::size_t>(N));
    const std::int64_t off[2] = {0, N};
    double u0buf[9];
    if (u0) for (int k = 0; k < 9; ++k) u0buf[k] = (*u0)[k];
    const FundInput in{pts->x.data(), off, w, nullptr, u0 ? u0buf : nullptr, 1.0};
    const FundOutput out{rec, ints, resid.data()};
    FundOptions fo;
    fo.base.tol = tol;
    fo.base.max_iter = max_iter;
    fo.base.safeguard = false;
    fo.rank = (method == FM_EFNS || method == FM_DIRECT) ? RK_NONE : RK_SVD;
    fo.planar = false;
    fit_one_fundamental(0, in, out, method, fo, ws);
    if (ints[FI_STATUS] >= TOO_FEW_POINTS) return false;
    for (int k = 0; k < 9; ++k) u[k] = rec[FR_U + k];
    if (!all_finite<9>(u)) return false;
    for (int a = 0; a < N; ++a) {
      const double r = resid[static_cast<std::size_t>(a)];
      d2[a] = r == r ? r * r : kInf;
    }
    return true;
  }

  // P = I - u u^T - n n^T, n the unit part of grad det F orthogonal to u
  static Mat<9> projector(const Vec<9>& u) {
    Mat<9> p = tangent_projector<9>(u);
    Vec<9> g = cofactor(u);
    const double gu = dot<9>(g, u);
    for (int k = 0; k < 9; ++k) g[k] -= gu * u[k];
    if (normalize<9>(g))
      for (int i = 0; i < 9; ++i) for (int j = 0; j < 9; ++j) p[i * 9 + j] -= g[i] * g[j];
    return p;
  }
  // xi_a and T_a^T u (the leverages)
  void xi_tu(int a, const Vec<9>& u, double* xi, double* tu) const {
    Fundamental m;
    m.f0 = 1.0;
    const double* xa = pts->x.data() + 4 * a;
    m.embed(xa, xi);
    m.jac_rows_dot(xa, u, tu);
  }
  static constexpr int tu_dim = 4;

  // unit, the canonical sign, in the caller's coordinates (NaN where not representable)
  Vec<9> to_user(const Vec<9>& un) const {
    Vec<9> u = fundamental_to_user(un, c, scale, f0u);
    if (!normalize<9>(u) || !all_finite<9>(u)) { u.fill(kNaN); return u; }
    Fundamental::canonical_sign(u);
    return u;
  }
};

struct ConicRobust {
  static constexpr int n = 6, d = 2, dof = 5, Kmax = 1;
  double cx = 0.0, cy = 0.0, scale = 1.0, f0u = 600.0;
  const Points<2>* pts = nullptr;
  std::vector<double> resid;
  double rec[kRec];
  std::int64_t ints[kInts];

  int sample_size() const { return 5; }
  bool degenerate(const double* p) const { return repeated(p, 5, 2, 0, 2) || collinear(p, 5); }
  int solve(const double* p, Vec<6>* out) const { return solve_conic(p, out); }

  static void dist2_cols(const Vec<6>& u, const double* const* cl, int m, double* out) {
    const double* X = cl[0];
    const double* Y = cl[1];
    for (int a = 0; a < m; ++a) {
      const double g0 = X[a] * u[0] + Y[a] * u[1] + u[3], g1 = X[a] * u[1] + Y[a] * u[2] + u[4];
      const double q = 4 * (g0 * g0 + g1 * g1);
      const double r = X[a] * (g0 + u[3]) + Y[a] * (g1 + u[4]) + u[5];
      const double v = r * r / q;
      out[a] = q > 0 ? (v == v ? v : kInf) : (r == 0 ? 0.0 : kInf);
    }
  }

  bool refit(const double* w, int method, const Vec<6>* u0, double tol, int max_iter, Workspace& ws,
             Vec<6>& u, double* d2) {
    const int N = pts->N;
    int used = 0;
    for (int a = 0; a < N; ++a) used += w[a] > 0;
    if (used <= 5) return false;
    resid.resize(static_cast<std::size_t>(N));
    const std::int64_t off[2] = {0, N};
    double u0buf[6];
    if (u0) for (int k = 0; k < 6; ++k) u0buf[k] = (*u0)[k];
    const ConicInput in{pts->x.data(), off, w, nullptr, u0 ? u0buf : nullptr, 1.0};
    const ConicOutput out{rec, ints, resid.data(), nullptr};
    Options opt;
    opt.tol = tol;
    opt.max_iter = max_iter;
    opt.safeguard = false;
    fit_one_conic(0, in, out, method, opt, ws);
    if (ints[I_STATUS] >= TOO_FEW_POINTS) return false;
    for (int k = 0; k < 6; ++k) u[k] = rec[R_U + k];
    if (!all_finite<6>(u)) return false;
    for (int a = 0; a < N; ++a) {
      const double r = resid[static_cast<std::size_t>(a)];
      d2[a] = r == r ? r * r : kInf;
    }
    return true;
  }

  static Mat<6> projector(const Vec<6>& u) { return tangent_projector<6>(u); }
  void xi_tu(int a, const Vec<6>& u, double* xi, double* tu) const {
    Conic m;
    m.f0 = 1.0;
    const double* xa = pts->x.data() + 2 * a;
    m.embed(xa, xi);
    m.jac_rows_dot(xa, u, tu);
  }
  static constexpr int tu_dim = 2;

  Vec<6> to_user(const Vec<6>& un) const {
    Vec<6> u = conic_to_user(un, cx, cy, scale, f0u);
    if (!normalize<6>(u) || !all_finite<6>(u)) { u.fill(kNaN); return u; }
    Conic::canonical_sign(u);
    return u;
  }
};

}  // namespace robust
}  // namespace geomfit
