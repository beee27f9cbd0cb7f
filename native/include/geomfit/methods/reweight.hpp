// Reweighting schemes (methods/reweight.py): iterative reweight, renormalization and
// hyper-renormalization.  All three update W_a = 1 / (u, V0[xi_a] u) from the current u
// and solve a generalized eigenproblem N u = mu M u (largest |mu|) with the weights fixed,
// M = sum w W xi xi^T, until ||u - u_old|| < tol (sign aligned); from pass ACCEL_START on
// a problem that has not settled is advanced by Anderson acceleration (reweight_loop).
//
// iterative_reweight is not similarity invariant: the reference runs it on the user's raw
// coordinates (unit u there).  Here it is "metric-aware": it runs on the normalized
// points with Problem::metric = G = K^T K (u_user ∝ K u').  Every step solves the weighted
// LS problem of the user's coordinates, G u' = mu M'_W u' (largest mu), and the loop keeps
// the iterate G-normalized ((u', G u') = 1, i.e. a unit vector in the user's coordinates),
// takes the sign, the step length ||d|| and the Anderson least-squares problem in the
// G inner product: in exact arithmetic the iterates are the reference's, mapped by K.
// Stopping rule: the reference's ||d||_G < tol, and also the same test on the unit
// iterates of the normalized coordinates (the rule of every invariant method).  Where the
// user's coordinates are well conditioned the second test is implied (n_iter as the
// reference); for data far from the user's origin the unit vector there is dominated by F
// and ||d||_G < tol leaves the conic itself unsettled (~1e-7 at 1e5 px), which this test
// resolves.  Without a metric (renormalization, hyper-renormalization: invariant) G = I.
//
// Each generalized eigenproblem takes the reference's batch path of _linalg.gen_eig_max
// (K = M^{-1} N, repeated squaring, accepted where the eigen-residual is below 1e-12) and
// falls back to its exact path (linalg.hpp gen_eig_max): about 1.5x faster than two 6x6
// eigen-decompositions per pass, the same vector to rounding.
// Scratch: p.ws->q (the weights W), p.ws->r (hyper-renormalization).
#pragma once

#include <algorithm>

#include "algebraic.hpp"

namespace geomfit {

namespace reweight_detail {

//: pass from which the Anderson acceleration of the loop is used (reweight.ACCEL_START)
constexpr int kAccelStart = 10;
//: number of past differences it combines (reweight.ANDERSON_DEPTH)
constexpr int kAndersonDepth = 4;

// (a, G b), G = I when g is null
template <int n> inline double gdot(const Mat<n>* g, const Vec<n>& a, const Vec<n>& b) {
  if (!g) return dot<n>(a, b);
  const Mat<n>& m = *g;
  double s = 0.0;
  for (int i = 0; i < n; ++i) {
    double t = 0.0;
    for (int j = 0; j < n; ++j) t += m[i * n + j] * b[j];
    s += a[i] * t;
  }
  return s;
}
// sqrt((v, G v)) (the Euclidean norm for G = I; a tiny negative form from rounding: 0)
template <int n> inline double gnorm(const Mat<n>* g, const Vec<n>& v) {
  if (!g) return norm<n>(v);
  const double s = gdot<n>(g, v, v);
  return std::isfinite(s) ? std::sqrt(std::max(s, 0.0)) : kNaN;
}
// v / ||v||_G; false for a zero or non-finite vector
template <int n> inline bool gnormalize(const Mat<n>* g, Vec<n>& v) {
  const double nr = gnorm<n>(g, v);
  if (!(nr > 0.0) || !std::isfinite(nr)) return false;
  for (int i = 0; i < n; ++i) v[i] /= nr;
  return all_finite<n>(v);
}

// W_a = 1 / (u, V0_a u) where that is positive, else 0 (reweight._weights)
template <class Model> inline void weights(const Problem<Model>& p, const Vec<Model::n>& u, double* wt) {
  p.vu(u, wt);
  for (int a = 0; a < p.N; ++a) {
    const double q = wt[a];
    wt[a] = q > 0 ? 1.0 / q : 0.0;
  }
}

// N u = mu M u for the largest |mu|: the fast path, else the exact path of gen_eig_max
// (from M's decomposition `wm, vm` where the caller has it)
template <int n>
inline bool gen_eig_top(const Mat<n>& nmat, const Mat<n>& mmat, const Vec<n>* wm, const Mat<n>* vm,
                        Vec<n>& u) {
  if (gen_eig_max_fast<n>(nmat, mmat, u)) return true;
  if (wm) return gen_eig_max<n>(nmat, *wm, *vm, u);
  return gen_eig_max<n>(nmat, mmat, u);
}

// M = sum w W xi xi^T (W null: W = 1, the cached moment)
template <class Model> inline Mat<Model::n> weighted_moment(const Problem<Model>& p, const double* wt) {
  return wt ? p.moment(wt) : p.moment0();
}

// The hyper-renormalization matrix (reweight.hyper_renormalization_matrix), sum form:
// N = sum w W (V0 + 2 S[xi e^T]) - sum w W^2 ((xi, M^- xi) V0 + 2 S[V0 M^- xi xi^T]),
// M^- = M^-_{n-1}; the two parts combined by count_scaled with p.wscale.  `wt`: the
// weights W (null: W = 1), `wm, vm`: the decomposition of M.  Uses p.ws->r.
template <class Model>
inline Mat<Model::n> hyper_renormalization_matrix(const Problem<Model>& p, const double* wt,
                                                  const Vec<Model::n>& wm, const Mat<Model::n>& vm) {
  constexpr int n = Model::n, d = Model::d;
  Mat<n> mm;  // M^-_{n-1}, non-finite entries zeroed (reweight.hyper_renormalization_matrix)
  pinv_rank_from<n>(wm, vm, n - 1, mm);
  for (auto& x : mm) if (!std::isfinite(x)) x = 0.0;
  p.ensure();
  double* c2 = p.ws->r.data();  // W^2 (xi, M^- xi)
  Mat<n> xe = zeros<n>();     // 2 S[sum w W xi e^T] (upper triangle)
  Mat<n> cross = zeros<n>();  // sum w W^2 V0 M^- xi xi^T (full; 2 S[.] taken below)
  Vec<n> sxi{};               // sum w W xi (identity covariance: e constant)
  sxi.fill(0.0);
  for (int a = 0; a < p.N; ++a) {
    const double wa = p.w[a];
    const double W = wt ? wt[a] : 1.0;
    c2[a] = 0.0;
    if (wa == 0.0) continue;
    const double* z = p.xi + a * n;
    Vec<n> y;  // M^- xi_a (M^- symmetric: sum of its rows)
    y.fill(0.0);
    for (int j = 0; j < n; ++j) {
      const double zj = z[j];
      for (int i = 0; i < n; ++i) y[i] += mm[j * n + i] * zj;
    }
    c2[a] = W * W * dot<n>(z, y);
    const double ww = wa * W;
    if (ww == 0.0) continue;
    double h[n];
    p.vapply(a, y, h);
    const double cw = ww * W;
    for (int i = 0; i < n; ++i) {
      const double hi = cw * h[i];
      for (int j = 0; j < n; ++j) cross[i * n + j] += hi * z[j];
    }
    if (p.cov) {
      const Vec<n> e = Model::second_order(p.cov + a * d * d);
      for (int i = 0; i < n; ++i)
        for (int j = i; j < n; ++j) xe[i * n + j] += ww * (z[i] * e[j] + e[i] * z[j]);
    } else {
      for (int i = 0; i < n; ++i) sxi[i] += ww * z[i];
    }
  }
  if (!p.cov) {
    const Vec<n> e = Model::second_order(nullptr);
    for (int i = 0; i < n; ++i)
      for (int j = i; j < n; ++j) xe[i * n + j] = sxi[i] * e[j] + e[i] * sxi[j];
  }
  mirror_upper<n>(xe);
  for (int i = 0; i < n; ++i)
    for (int j = i; j < n; ++j) {
      const double v = cross[i * n + j] + cross[j * n + i];
      cross[i * n + j] = v; cross[j * n + i] = v;
    }
  Mat<n> main = p.vsum(wt);
  const Mat<n> corr0 = p.vsum(c2);
  Mat<n> corr;
  for (int i = 0; i < n * n; ++i) { main[i] += xe[i]; corr[i] = corr0[i] + cross[i]; }
  Mat<n> nh = count_scaled<n>(main, corr, p.wscale);
  symmetrize<n>(nh);
  return nh;
}

// Anderson mixing (type II) in the G inner product (reweight._anderson): with the
// histories g (G(u)) and d (G(u) - u), oldest first, nh of them valid,
// gamma = argmin ||d_k - sum_j gamma_j (d_{j+1} - d_j)||_G (ridge 1e-10 tr),
// u = N_G[g_k - sum_j gamma_j (g_{j+1} - g_j)] (g_k where that is not finite or zero).
template <int n>
inline Vec<n> anderson(const Mat<n>* g, const Vec<n> (&gh)[kAndersonDepth + 1],
                       const Vec<n> (&dh)[kAndersonDepth + 1], int nh, const Vec<n>& g_new) {
  constexpr int m = kAndersonDepth;
  Vec<n> dd[m], dg[m], gdd[m];
  bool avail[m];
  for (int j = 0; j < m; ++j) {
    avail[j] = j >= m - (nh - 1);
    for (int i = 0; i < n; ++i) {
      dd[j][i] = avail[j] ? dh[j + 1][i] - dh[j][i] : 0.0;
      dg[j][i] = avail[j] ? gh[j + 1][i] - gh[j][i] : 0.0;
    }
    gdd[j] = g ? matvec<n>(*g, dd[j]) : dd[j];
  }
  Mat<m> a;
  Vec<m> gam;
  double tr = 0.0;
  for (int i = 0; i < m; ++i) {
    for (int j = i; j < m; ++j) {
      const double s = dot<n>(dd[i], gdd[j]);
      a[i * m + j] = s; a[j * m + i] = s;
    }
    tr += a[i * m + i];
    gam[i] = dot<n>(gdd[i], dh[m]);
  }
  const double ridge = 1e-10 * (tr > 0 ? tr : 1.0);
  for (int i = 0; i < m; ++i) a[i * m + i] += ridge + (avail[i] ? 0.0 : 1.0);
  if (!solve<m>(a, gam)) gam.fill(0.0);
  Vec<n> x = g_new;
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < n; ++i) x[i] -= gam[j] * dg[j][i];
  const double nrm = gnorm<n>(g, x);
  if (!all_finite<n>(x) || !(nrm > 0) || !std::isfinite(nrm)) return g_new;
  for (int i = 0; i < n; ++i) x[i] /= nrm;
  return x;
}

// reweight.reweight_loop: u = step(W, u_new) with W from the previous u (W = 1 in the first
// pass, or from opt.u0 under Init::Given); sign aligned; stops when ||d|| < tol,
// d = G(u) - u (with a metric: see the header comment); Anderson acceleration from pass kAccelStart on; NUMERICAL where a step
// fails or is not finite (the last good u kept), else MAX_ITER.  The iterate is kept
// G-normalized (g = metric, or null for G = I); the result is returned Euclidean-unit.
// step(wt, u) -> ok, wt null for W = 1.
template <class Model, class Step>
inline Output<Model::n> reweight_loop(const Problem<Model>& p, const Options& opt, const Mat<Model::n>* g,
                                      Step&& step) {
  constexpr int n = Model::n;
  constexpr int m1 = kAndersonDepth + 1;
  Output<n> out;
  double* wt = p.ws->q.data();
  const bool given = opt.init == Init::Given && opt.u0;
  Vec<n> u0;
  if (given) {
    for (int i = 0; i < n; ++i) u0[i] = opt.u0[i];
    weights(p, u0, wt);
  }
  Vec<n> u;
  u.fill(kNaN);
  bool ok = step(given ? wt : nullptr, u);  // (unit: G-normalized where there is a metric)
  if (g) ok = ok && gnormalize<n>(g, u);
  out.n_iter = 1;
  out.status = ok ? MAX_ITER : NUMERICAL;
  if (given && ok) {
    const double s = gdot<n>(g, u, u0);
    if (s < 0) for (auto& v : u) v = -v;
  }
  if (ok) {
    Vec<n> gh[m1], dh[m1];
    for (int k = 0; k < m1; ++k) { gh[k].fill(0.0); dh[k].fill(0.0); }
    int nh = 0;
    for (int it = 1; it < opt.max_iter; ++it) {
      weights(p, u, wt);
      Vec<n> un;
      un.fill(kNaN);
      bool oka = step(wt, un);
      if (g) oka = oka && gnormalize<n>(g, un);
      const double s = gdot<n>(g, un, u);
      if (s < 0) for (auto& v : un) v = -v;
      const bool bad = !oka || !all_finite<n>(un);
      Vec<n> dv;
      for (int i = 0; i < n; ++i) dv[i] = bad ? 0.0 : un[i] - u[i];
      double delta = gnorm<n>(g, dv);
      if (g && !bad) {  // and settled in the coordinates it runs in (see the header comment)
        Vec<n> e1 = un, e0 = u;
        normalize<n>(e1);
        normalize<n>(e0);
        double s2 = 0.0;
        for (int i = 0; i < n; ++i) s2 += (e1[i] - e0[i]) * (e1[i] - e0[i]);
        delta = std::max(delta, std::sqrt(s2));
      }
      for (int k = 0; k + 1 < m1; ++k) { gh[k] = gh[k + 1]; dh[k] = dh[k + 1]; }
      gh[m1 - 1] = un;
      dh[m1 - 1] = dv;
      nh = std::min(nh + 1, m1);
      ++out.n_iter;
      if (bad) { out.status = NUMERICAL; break; }
      u = it >= kAccelStart ? anderson<n>(g, gh, dh, nh, un) : un;
      if (delta < opt.tol) { out.status = OK; break; }
    }
  }
  if (!ok) { out.u.fill(kNaN); return out; }
  out.u = u;
  if (g) normalize<n>(out.u);
  return out;
}

}  // namespace reweight_detail

// Iterative reweight: u = eigenvector of M_W = sum w W xi xi^T for its smallest eigenvalue
// in the user's metric (G u = mu M_W u, largest mu; the LS problem of the user's
// coordinates, as ls does), W = 1 / (u, V0 u) from the previous u; W = 1 first (LS).
template <class Model> Output<Model::n> iterative_reweight(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n;
  const Mat<n> id = eye<n>();
  const Mat<n>& metric = p.metric ? *p.metric : id;
  return reweight_detail::reweight_loop(p, opt, p.metric, [&](const double* wt, Vec<n>& u) {
    return reweight_detail::gen_eig_top<n>(metric, reweight_detail::weighted_moment(p, wt), nullptr,
                                           nullptr, u);
  });
}

// Renormalization: N = sum w W V0[xi], N u = mu M_W u for the largest mu (W = 1 first:
// Taubin).
template <class Model> Output<Model::n> renormalization(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n;
  return reweight_detail::reweight_loop(p, opt, nullptr, [&](const double* wt, Vec<n>& u) {
    return reweight_detail::gen_eig_top<n>(p.vsum(wt), reweight_detail::weighted_moment(p, wt),
                                           nullptr, nullptr, u);
  });
}

// Hyper-renormalization: N the hyper-renormalization matrix, N u = mu M_W u for the
// largest |mu| (Kanatani, Al-Sharadqah, Chernov, Sugaya 2012/2014).
template <class Model> Output<Model::n> hyper_renormalization(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n;
  return reweight_detail::reweight_loop(p, opt, nullptr, [&](const double* wt, Vec<n>& u) {
    Vec<n> wm; Mat<n> vm;
    const Mat<n> m = reweight_detail::weighted_moment(p, wt);
    const bool ok = wt ? (eigh<n>(m, wm, vm) || all_finite<n>(wm)) : p.eig_moment(wm, vm);
    if (!ok) { u.fill(kNaN); return false; }
    const Mat<n> nh = reweight_detail::hyper_renormalization_matrix(p, wt, wm, vm);
    return reweight_detail::gen_eig_top<n>(nh, m, &wm, &vm, u);
  });
}

}  // namespace geomfit
