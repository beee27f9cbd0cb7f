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
    return gen_eig_max_fast<n>(l, m, un) || gen_eig_max<n>(l, m, un);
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
