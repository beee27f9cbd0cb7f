// HEIV (Leedan-Meer) and projective Gauss-Newton: two more iterations to the minimum of
// the Sampson error J = sum_a w_a (u, xi_a)^2 / (u, V0[xi_a] u) (methods/heiv.py).
// Both start at initial_estimate (Taubin / HyperLS / opt.u0), iterate with
// fixed_point_loop (stop when ||u_new - u|| < tol, NUMERICAL where an update fails) and,
// with opt.safeguard, finish with fns.finish_minimizer (LM on J from the better of start
// and result wherever the result did not converge or ends above its start).
// Pure functions of (Problem, Options): ml calls them as its inner minimizer.
#pragma once

#include "fns.hpp"

namespace geomfit {

namespace heiv_detail {

// K = M^{-1} N by LU with partial pivoting (all n right-hand sides at once); false on an
// exactly zero pivot or non-finite data / result (_linalg.safe_solve).
template <int n> inline bool solve_mat(Mat<n> a, const Mat<n>& b, Mat<n>& x) {
  x = b;
  for (int k = 0; k < n; ++k) {
    int piv = k;
    double best = std::fabs(a[k * n + k]);
    for (int i = k + 1; i < n; ++i)
      if (std::fabs(a[i * n + k]) > best) { best = std::fabs(a[i * n + k]); piv = i; }
    if (!(best > 0.0) || !std::isfinite(best)) return false;
    if (piv != k)
      for (int j = 0; j < n; ++j) {
        std::swap(a[k * n + j], a[piv * n + j]);
        std::swap(x[k * n + j], x[piv * n + j]);
      }
    const double inv = 1.0 / a[k * n + k];
    for (int i = k + 1; i < n; ++i) {
      const double f = a[i * n + k] * inv;
      if (f == 0.0) continue;
      for (int j = k + 1; j < n; ++j) a[i * n + j] -= f * a[k * n + j];
      for (int j = 0; j < n; ++j) x[i * n + j] -= f * x[k * n + j];
    }
  }
  for (int i = n - 1; i >= 0; --i) {
    const double inv = 1.0 / a[i * n + i];
    for (int c = 0; c < n; ++c) {
      double s = x[i * n + c];
      for (int j = i + 1; j < n; ++j) s -= a[i * n + j] * x[j * n + c];
      x[i * n + c] = s * inv;
    }
  }
  return all_finite_m<n>(x);
}

template <int n> inline void scale_by_max(Mat<n>& p) {
  const double mx = max_abs<n>(p);
  for (auto& v : p) v /= mx;  // mx = 0 or non-finite: NaN, caught by the residual test
}

// Dominant eigenvector of K (real spectrum) by five squarings, the column of largest norm
// of the (near rank-one) power, two power steps; returns the relative residual
// ||K v - mu v|| / |mu| (NaN where unknown) (_linalg._top_by_squaring).
template <int n> inline double top_by_squaring(const Mat<n>& k, Vec<n>& v) {
  Mat<n> p = k;
  scale_by_max<n>(p);
  for (int s = 0; s < 5; ++s) {
    p = matmul<n>(p, p);
    scale_by_max<n>(p);
  }
  int col = 0;
  double best = -1.0;
  for (int j = 0; j < n; ++j) {
    double c = 0.0;
    for (int i = 0; i < n; ++i) c += p[i * n + j] * p[i * n + j];
    if (c > best) { best = c; col = j; }  // first maximum (np.argmax); NaN never wins
  }
  v = column<n>(p, col);
  normalize<n>(v);
  for (int it = 0; it < 2; ++it) {
    Vec<n> kv = matvec<n>(k, v);
    normalize<n>(kv);
    const double sd = dot<n>(kv, v);
    const double sg = sd > 0 ? 1.0 : (sd < 0 ? -1.0 : (sd == 0.0 ? 0.0 : kNaN));
    for (int i = 0; i < n; ++i) v[i] = kv[i] * sg;
  }
  const Vec<n> kv = matvec<n>(k, v);
  const double mu = dot<n>(v, kv);
  Vec<n> r;
  for (int i = 0; i < n; ++i) r[i] = kv[i] - mu * v[i];
  return norm<n>(r) / std::fabs(mu);
}

// N u = mu M u for the largest |mu| (_linalg.gen_eig_max): the fast path K = M^{-1} N and
// repeated squaring, accepted where the residual is below 1e-12; else (M singular, K not
// settled) the exact path through the eigen-decompositions.
template <int n> inline bool gen_eig_max_fast(const Mat<n>& nmat, const Mat<n>& mmat, Vec<n>& u) {
  Mat<n> k;
  if (solve_mat<n>(mmat, nmat, k)) {
    const double resid = top_by_squaring<n>(k, u);
    if (resid < 1e-12 && all_finite<n>(u)) return true;
  }
  return gen_eig_max<n>(nmat, mmat, u);
}

}  // namespace heiv_detail

// HEIV: with M = sum W xi xi^T, L = sum W^2 (u, xi)^2 V0 at the current u, the new u
// solves L u = mu M u for the largest |mu| (= M u = lambda L u for the smallest lambda);
// at the fixed point mu = 1, (M - L) u = 0.  Solved as _linalg.gen_eig_max does for a
// batch (squaring of M^{-1} L, the exact path where that does not settle); where M is
// singular (noise-free data) the answer is its null vector.
template <class Model> Output<Model::n> heiv(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n;
  const Vec<n> u0 = initial_estimate(p, opt);
  Output<n> out = fixed_point_loop<n>(u0, opt, [&](const Vec<n>& u, Vec<n>& un) {
    Mat<n> m, l;
    p.fns_matrices(u, m, l);
    symmetrize<n>(m);
    symmetrize<n>(l);
    return heiv_detail::gen_eig_max_fast<n>(l, m, un);
  });
  if (opt.safeguard) finish_minimizer(p, u0, out, opt);
  return out;
}

// Projective Gauss-Newton: u <- N[u + du], (P M P + c u u^T) du = -P (M - L) u,
// P = I - u u^T, c = tr(P M P) (the rank n-1 inverse of P M P applied to a tangent vector).
template <class Model> Output<Model::n> pgn(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n;
  const Vec<n> u0 = initial_estimate(p, opt);
  Output<n> out = fixed_point_loop<n>(u0, opt, [&](const Vec<n>& u, Vec<n>& un) {
    Mat<n> m, l;
    p.fns_matrices(u, m, l);
    // g = M u, h = (M - L) u, alpha = (u, M u), beta = (u, h)
    Vec<n> g, h;
    for (int i = 0; i < n; ++i) {
      double gi = 0.0, li = 0.0;
      for (int j = 0; j < n; ++j) { gi += m[i * n + j] * u[j]; li += l[i * n + j] * u[j]; }
      g[i] = gi;
      h[i] = gi - li;
    }
    const double alpha = dot<n>(u, g), beta = dot<n>(u, h);
    // P M P = M - u g^T - g u^T + alpha u u^T (upper triangle, then mirrored)
    Mat<n> a;
    double c = 0.0;
    for (int i = 0; i < n; ++i)
      for (int j = i; j < n; ++j) {
        const double s = 0.5 * (m[i * n + j] + m[j * n + i]);
        a[i * n + j] = s - u[i] * g[j] - g[i] * u[j] + alpha * u[i] * u[j];
        if (j == i) c += a[i * n + i];
      }
    for (int i = 0; i < n; ++i)
      for (int j = i; j < n; ++j) a[i * n + j] += c * u[i] * u[j];
    mirror_upper<n>(a);
    Vec<n> du;
    for (int i = 0; i < n; ++i) du[i] = -(h[i] - u[i] * beta);  // -P (M - L) u
    const bool ok = all_finite_m<n>(a) && all_finite<n>(du) && solve<n>(a, du);
    if (!ok) { un.fill(kNaN); return false; }
    for (int i = 0; i < n; ++i) un[i] = u[i] + du[i];
    normalize<n>(un);
    return true;
  });
  if (opt.safeguard) finish_minimizer(p, u0, out, opt);
  return out;
}

}  // namespace geomfit
