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

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "../conic_fit.hpp"
#include "../fundamental_fit.hpp"
#include "../simd.hpp"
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

// One point's MSAC term min(r^2 / q, ts2), without the division where the point is outside
// (q = 0: r = 0 gives 0, else ts2; NaN: ts2, as inf would); four points in the lanes of V4
inline double msac_term(double r, double q, double ts2) {
  const double r2 = r * r, lim = ts2 * q;
  return r2 < lim ? r2 / q : (q > 0 || r2 != 0 ? ts2 : 0.0);
}
inline V4 msac_term(V4 r, V4 q, double ts2) {
  const V4 r2 = r * r, lim = ts2 * q;
  return select(r2 < lim, r2 / q, select((q > 0.0) | (r2 != 0.0), v4(ts2), v4(0.0)));
}

// The MSAC sum over the points [0, m): blocks of 32 points, four at a time (`quad(a)`: the
// terms of points a .. a + 3, each lane summed on its own, the lanes then in a fixed order),
// the last m mod 4 one at a time (`one(a)`); stopped once the sum exceeds `bound` after a
// block (the candidate cannot win: the value returned is then >= bound)
template <class Q, class O> inline double msac_blocks(int m, double bound, Q quad, O one) {
  double acc = 0.0;
  const int m4 = m - m % 4;
  for (int a0 = 0; a0 < m4; a0 += 32) {
    const int a1 = std::min(m4, a0 + 32);
    V4 part = v4(0.0);
    for (int a = a0; a < a1; a += 4) part += quad(a);
    acc += lane_sum(part);
    if (acc > bound) return acc;
  }
  for (int a = m4; a < m; ++a) acc += one(a);
  return acc;
}

// xi_a and T_a^T u of point a of the normalized points x (N, Model::d), at f0 = 1 (the
// leverages of the bounded-influence step)
template <class Model>
inline void xi_tu_of(const double* x, int a, const Vec<Model::n>& u, double* xi, double* tu) {
  Model m;
  m.f0 = 1.0;
  const double* xa = x + Model::d * a;
  m.embed(xa, xi);
  m.jac_rows_dot(xa, u, tu);
}

struct FundRobust {
  static constexpr int n = 9, d = 4, dof = 7, Kmax = 3;
  int s = 7;            // 7 or 8 (the solver)
  double c[4] = {0, 0, 0, 0}, scale = 1.0, f0u = 600.0;  // the normalization and the user's f0
  const Points<4>* pts = nullptr;

  int sample_size() const { return s; }
  bool degenerate(const double* p) const { return repeated(p, s, 4, 0, 2) || repeated(p, s, 4, 2, 2); }
  double efficiency(const Vec<9>&, const double*, double, double eta, double) const { return eta; }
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

  // MSAC loss sum_a min(d2_a, ts2) on the points [0, m) of the columns, stopped (returning
  // a value >= bound) once the partial sum exceeds `bound`: the candidate cannot win
  static double msac_cols(const Vec<9>& u, const double* const* cl, int m, double ts2, double bound) {
    const double* X = cl[0];
    const double* Y = cl[1];
    const double* Xp = cl[2];
    const double* Yp = cl[3];
    auto term = [&](auto x, auto y, auto xp, auto yp) {
      const auto l0 = u[0] * xp + u[1] * yp + u[2];
      const auto l1 = u[3] * xp + u[4] * yp + u[5];
      const auto l2 = u[6] * xp + u[7] * yp + u[8];
      const auto m0 = u[0] * x + u[3] * y + u[6];
      const auto m1 = u[1] * x + u[4] * y + u[7];
      return msac_term(x * l0 + y * l1 + l2, l0 * l0 + l1 * l1 + m0 * m0 + m1 * m1, ts2);
    };
    return msac_blocks(m, bound, [&](int a) { return term(load4(X, a), load4(Y, a), load4(Xp, a), load4(Yp, a)); },
                       [&](int a) { return term(X[a], Y[a], Xp[a], Yp[a]); });
  }


  // the refit of the points with weights w > 0 by the fundamental method `method`
  // (FundMethodId) from u0, as MinimalSolverEstimator.refit_u does it: those points packed and
  // similarity-normalized, the method, unconstrained methods followed by the SVD rank-2
  // correction in that frame, u mapped back (no checks, self-check, planar test or LM
  // safeguard: the refits are only scored).  d2: the squared distances of all points.
  bool refit(const double* w, int method, const Vec<9>* u0, double tol, int max_iter, Workspace& ws,
             Vec<9>& u, double* d2) {
    const int N = pts->N;
    int M = 0;
    for (int a = 0; a < N; ++a) M += w[a] > 0;
    if (M <= s) return false;
    ws.reserve<Fundamental>(M);
    double* xc = ws.xu.data();
    double* wc = ws.w.data();
    for (int a = 0, k = 0; a < N; ++a) {
      if (!(w[a] > 0)) continue;
      for (int c2 = 0; c2 < 4; ++c2) xc[4 * k + c2] = pts->x[static_cast<std::size_t>(4 * a + c2)];
      wc[k++] = w[a];
    }
    double cc[4], rms;
    fundamental_normalization(xc, wc, M, cc, rms);
    if (!(rms > 0) || !std::isfinite(rms)) return false;
    double* xn = ws.x.data();
    const double ir = 1.0 / rms;
    for (int k = 0; k < 4 * M; ++k) xn[k] = (xc[k] - cc[k % 4]) * ir;
    Problem<Fundamental> p;
    p.model.f0 = 1.0;
    p.N = M; p.x = xn; p.w = wc;
    p.prepare_lazy(ws);
    FundOptions fo;
    fo.base.tol = tol;
    fo.base.max_iter = max_iter;
    fo.base.safeguard = false;
    Vec<9> u0n;
    if (u0) {
      u0n = fundamental_from_user(*u0, cc, rms, 1.0);
      if (!normalize<9>(u0n) || !all_finite<9>(u0n)) return false;
      fo.base.u0 = u0n.data();
      fo.base.init = Init::Given;
    }
    EfnsExtra ex;
    bool has_ex = false;
    const Output<9> res = run_fund_method(method, p, fo, ex, has_ex);
    if (res.status >= TOO_FEW_POINTS || !all_finite<9>(res.u)) return false;
    const Vec<9> un = (method == FM_EFNS || method == FM_DIRECT) ? res.u : svd_correction(res.u);
    u = fundamental_to_user(un, cc, rms, 1.0);
    if (!normalize<9>(u) || !all_finite<9>(u)) return false;
    const double* cl[4] = {pts->cols[0].data(), pts->cols[1].data(), pts->cols[2].data(), pts->cols[3].data()};
    dist2_cols(u, cl, N, d2);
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
    xi_tu_of<Fundamental>(pts->x.data(), a, u, xi, tu);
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

  int sample_size() const { return 5; }
  bool degenerate(const double* p) const { return repeated(p, 5, 2, 0, 2) || collinear(p, 5); }
  int solve(const double* p, Vec<6>* out) const { return solve_conic(p, out); }

  // The sample efficiency of the adaptive count for the best model u (squared distances
  // d2 of every point, inliers d2 <= t2): eta_closed where u is an ellipse whose inliers
  // occupy all kSectors sectors of its parametric angle (a closed curve: any 5 of them are
  // spread around it), else eta (an arc: 5 inliers bunched on it are often far off).
  // robust/estimators.py ConicEstimator.efficiency
  static constexpr int kSectors = 12;
  double efficiency(const Vec<6>& u, const double* d2, double t2, double eta, double eta_closed) const {
    if (!(eta_closed > eta)) return eta;
    const double A = u[0], B = u[1], C = u[2], D = u[3], E = u[4];
    const double det = A * C - B * B;
    if (!(det > 0)) return eta;  // not an ellipse
    const double x0 = (B * E - C * D) / det, y0 = (B * D - A * E) / det;
    const double th = 0.5 * std::atan2(2 * B, A - C), c = std::cos(th), s = std::sin(th);
    const double l1 = A * c * c + 2 * B * c * s + C * s * s, l2 = A * s * s - 2 * B * c * s + C * c * c;
    const double r1 = std::sqrt(std::fabs(l1)), r2 = std::sqrt(std::fabs(l2));
    unsigned seen = 0;
    const unsigned all = (1u << kSectors) - 1u;
    const int N = pts->N;
    for (int a = 0; a < N && seen != all; ++a) {
      if (!(d2[a] <= t2)) continue;
      const std::size_t i = static_cast<std::size_t>(a);
      const double dx = pts->cols[0][i] - x0, dy = pts->cols[1][i] - y0;
      const double phi = std::atan2(r2 * (-s * dx + c * dy), r1 * (c * dx + s * dy));  // (-pi, pi]
      int k = static_cast<int>((phi + M_PI) * (kSectors / (2 * M_PI)));
      k = k < 0 ? 0 : (k >= kSectors ? kSectors - 1 : k);
      seen |= 1u << k;
    }
    return seen == all ? eta_closed : eta;
  }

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

  static double msac_cols(const Vec<6>& u, const double* const* cl, int m, double ts2, double bound) {
    const double* X = cl[0];
    const double* Y = cl[1];
    auto term = [&](auto x, auto y) {
      const auto g0 = x * u[0] + y * u[1] + u[3], g1 = x * u[1] + y * u[2] + u[4];
      return msac_term(x * (g0 + u[3]) + y * (g1 + u[4]) + u[5], 4 * (g0 * g0 + g1 * g1), ts2);
    };
    return msac_blocks(m, bound, [&](int a) { return term(load4(X, a), load4(Y, a)); },
                       [&](int a) { return term(X[a], Y[a]); });
  }


  // the refit of the points with weights w > 0 by the conic method `method` (MethodId), as
  // FundRobust::refit
  bool refit(const double* w, int method, const Vec<6>* u0, double tol, int max_iter, Workspace& ws,
             Vec<6>& u, double* d2) {
    const int N = pts->N;
    int M = 0;
    for (int a = 0; a < N; ++a) M += w[a] > 0;
    if (M <= 5) return false;
    ws.reserve<Conic>(M);
    double* xn = ws.x.data();
    double* wc = ws.w.data();
    double sw = 0.0, sx = 0.0, sy = 0.0;
    for (int a = 0, k = 0; a < N; ++a) {
      if (!(w[a] > 0)) continue;
      const double X = pts->x[static_cast<std::size_t>(2 * a)], Y = pts->x[static_cast<std::size_t>(2 * a + 1)];
      xn[2 * k] = X; xn[2 * k + 1] = Y; wc[k++] = w[a];
      sw += w[a]; sx += w[a] * X; sy += w[a] * Y;
    }
    double ccx, ccy, rms;
    conic_normalization(xn, wc, M, sw, sx, sy, ccx, ccy, rms, false);
    if (!(rms > 0) || !std::isfinite(rms)) return false;
    const double ir = 1.0 / rms;
    for (int k = 0; k < M; ++k) { xn[2 * k] = (xn[2 * k] - ccx) * ir; xn[2 * k + 1] = (xn[2 * k + 1] - ccy) * ir; }
    Problem<Conic> p;
    p.model.f0 = 1.0;
    p.N = M; p.x = xn; p.w = wc;
    p.prepare_lazy(ws);
    const Mat<6> kmat = conic_similarity_matrix(ccx, ccy, rms, 1.0);
    Mat<6> metric;
    if (metric_aware(method)) {
      metric = matmul<6>(transpose<6>(kmat), kmat);
      p.metric = &metric;
    }
    Options opt;
    opt.tol = tol;
    opt.max_iter = max_iter;
    opt.safeguard = false;
    Vec<6> u0n;
    if (u0) {
      u0n = *u0;
      if (!geomfit::solve<6>(kmat, u0n) || !normalize<6>(u0n)) return false;
      opt.u0 = u0n.data();
      opt.init = Init::Given;
    }
    const Output<6> res = run_method<Conic>(method, p, opt);
    if (res.status >= TOO_FEW_POINTS || !all_finite<6>(res.u)) return false;
    u = conic_to_user(res.u, ccx, ccy, rms, 1.0);
    if (!normalize<6>(u) || !all_finite<6>(u)) return false;
    const double* cl[2] = {pts->cols[0].data(), pts->cols[1].data()};
    dist2_cols(u, cl, N, d2);
    return true;
  }

  static Mat<6> projector(const Vec<6>& u) { return tangent_projector<6>(u); }
  void xi_tu(int a, const Vec<6>& u, double* xi, double* tu) const {
    xi_tu_of<Conic>(pts->x.data(), a, u, xi, tu);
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
