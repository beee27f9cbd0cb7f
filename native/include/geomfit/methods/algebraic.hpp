// Non-iterative methods: LS, Taubin, HyperLS (methods/algebraic.py).  All three solve
// N u = mu M u with M = sum_a w_a xi_a xi_a^T for the largest |mu|.
#pragma once

#include <type_traits>

#include "../model_conic.hpp"
#include "common.hpp"

namespace geomfit {

// LS: min sum w (u, xi)^2 over unit u in the user's coordinates; on normalized data
// (u ∝ K u', metric = K^T K) it solves K^T K u' = mu M' u' for the largest mu.
template <class Model> Output<Model::n> ls(const Problem<Model>& p) {
  constexpr int n = Model::n;
  Output<n> out;
  const Mat<n> metric = p.metric ? *p.metric : eye<n>();
  Vec<n> wm; Mat<n> vm;
  const bool ok = p.eig_moment(wm, vm) && gen_eig_max<n>(metric, wm, vm, out.u);
  out.status = ok ? OK : NUMERICAL;
  return out;
}

// Taubin: N_T = sum w V0[xi_a]
template <class Model> Output<Model::n> taubin(const Problem<Model>& p) {
  constexpr int n = Model::n;
  Output<n> out;
  Vec<n> wm; Mat<n> vm;
  const bool ok = p.eig_moment(wm, vm) && gen_eig_max<n>(p.vsum(), wm, vm, out.u);
  out.status = ok ? OK : NUMERICAL;
  return out;
}

// main - corr up to a positive factor for weights rescaled by wscale (algebraic.count_scaled)
template <int n> inline Mat<n> count_scaled(const Mat<n>& main, const Mat<n>& corr, double f) {
  Mat<n> out;
  const double a = std::min(f, 1.0), b = 1.0 / std::max(f, 1.0);
  for (int i = 0; i < n * n; ++i) out[i] = main[i] * a - corr[i] * b;
  return out;
}

// The HyperLS matrix N_H (Kanatani's HyperLS, Iwamoto-Rangarajan-Kanatani; sum form):
// N_T + 2 S[sum w xi e^T] - (sum w tr[M^- V0] xi xi^T + sum w (xi, M^- xi) V0
// + 2 S[sum w V0 M^- xi xi^T]), M^- = M^-_{n-1}.  `wm, vm`: the decomposition of M.
template <class Model>
bool hyper_ls_matrix(const Problem<Model>& p, const Vec<Model::n>& wm, const Mat<Model::n>& vm,
                     Mat<Model::n>& nh) {
  constexpr int n = Model::n, d = Model::d;
  Mat<n> mm;
  bool ok = pinv_drop_smallest<n>(wm, vm, mm);
  if (!ok) mm = zeros<n>();
  if constexpr (std::is_same_v<Model, Conic>) {
    if (!p.cov && p.model.f0 == 1.0) {  // the power-sum form (model_conic.hpp)
      const ConicPowerSums& ps = p.power_sums();
      Mat<n> main = ps.vsum();
      const Vec<n> xw = ps.xsum();
      const Vec<n> e = Model::second_order(nullptr);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) main[i * n + j] += xw[i] * e[j] + xw[j] * e[i];
      nh = count_scaled<n>(main, ps.hyper_correction(mm), p.wscale);
      symmetrize<n>(nh);
      return ok;
    }
  }
  p.ensure();
  Mat<n> nt = p.vsum();
  Mat<n> xe = zeros<n>(), cross = zeros<n>();
  double* tr = p.ws->r.data();  // tr[M^- V0_a]
  double* qa = p.ws->s.data();  // (xi_a, M^- xi_a)
  p.trace_v0_all(mm, tr);
  Vec<n> xw{};  // sum_a w_a xi_a (for the constant e of identity covariances)
  xw.fill(0.0);
  for (int a = 0; a < p.N; ++a) {
    const double wa = p.w[a];
    const double* z = p.xi + a * n;
    Vec<n> y;  // M^- xi_a
    for (int i = 0; i < n; ++i) {
      double s = 0.0;
      for (int j = 0; j < n; ++j) s += mm[i * n + j] * z[j];
      y[i] = s;
    }
    qa[a] = dot<n>(z, y);
    if (wa == 0.0) continue;
    double h[n];
    p.vapply(a, y, h);
    for (int i = 0; i < n; ++i) {
      const double wh = wa * h[i];
      for (int j = 0; j < n; ++j) cross[i * n + j] += wh * z[j];
    }
    if (p.cov) {
      const Vec<n> e = Model::second_order(p.cov + a * d * d);
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) xe[i * n + j] += wa * z[i] * e[j];
    } else {
      for (int i = 0; i < n; ++i) xw[i] += wa * z[i];
    }
  }
  if (!p.cov) {
    const Vec<n> e = Model::second_order(nullptr);
    for (int i = 0; i < n; ++i)
      for (int j = 0; j < n; ++j) xe[i * n + j] = xw[i] * e[j];
  }
  Mat<n> main = nt, corr;
  const Mat<n> m_t = p.moment(tr), v_q = p.vsum(qa);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) {
      main[i * n + j] += xe[i * n + j] + xe[j * n + i];
      corr[i * n + j] = m_t[i * n + j] + v_q[i * n + j] + cross[i * n + j] + cross[j * n + i];
    }
  nh = count_scaled<n>(main, corr, p.wscale);
  symmetrize<n>(nh);
  return ok;
}

template <class Model> Output<Model::n> hyper_ls(const Problem<Model>& p) {
  constexpr int n = Model::n;
  Output<n> out;
  if constexpr (std::is_same_v<Model, Conic>) {
    if (!p.cov && p.model.f0 == 1.0) p.power_sums();  // (M from the same pass)
  }
  Vec<n> wm; Mat<n> vm;
  if (!p.eig_moment(wm, vm)) { out.u.fill(kNaN); out.status = NUMERICAL; return out; }
  Mat<n> nh;
  const bool ok1 = hyper_ls_matrix(p, wm, vm, nh);
  const bool ok2 = gen_eig_max<n>(nh, wm, vm, out.u);
  out.status = (ok1 && ok2) ? OK : NUMERICAL;
  if (!(ok1 && ok2)) out.u.fill(kNaN);
  return out;
}

// Starting value of an iterative method (fns.initial_estimate)
template <class Model> Vec<Model::n> initial_estimate(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n;
  if (opt.init == Init::Given && opt.u0) {
    Vec<n> u;
    for (int i = 0; i < n; ++i) u[i] = opt.u0[i];
    return u;
  }
  return opt.init == Init::HyperLS ? hyper_ls(p).u : taubin(p).u;
}

}  // namespace geomfit
