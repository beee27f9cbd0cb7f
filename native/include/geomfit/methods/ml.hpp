// Exact maximum likelihood in the observation space (methods/geometric.py ml): minimizes
// the reprojection error E = sum_a w_a (x_a - x_hat_a)^T V0[x_a]^-1 (x_a - x_hat_a) over u
// and the corrected points x_hat_a on the curve, by iterating the low-noise method (the
// inner minimizer of J: FNS, HEIV or projective Gauss-Newton) on the modified embedding
//   xi*_a = xi(x_hat_a) + T(x_hat_a) (x_a - x_hat_a),  V0_a = T(x_hat_a) V0[x_a] T(x_hat_a)^T
// (Nakagawa, Kanatani & Sugaya 2008, sec. 4, eqs. 37-43; docs/math.md §6), with the
// corrected points updated to the foot points of the data on each new u.
// Also: the hyperaccurate correction D_c u of an ML estimate (corrections.py).
#pragma once

#include <algorithm>
#include <type_traits>
#include <utility>
#include <vector>

#include "fns.hpp"
#include "heiv.hpp"

namespace geomfit {

namespace ml_detail {

//: relative slack when comparing reprojection errors (geometric.py: 1 + 1e-12)
constexpr double kERtol = 1e-12;
//: foot points: at most this many Gauss-Newton projections, stop when no coordinate moves
//: more than kFootTol * (max|x| + 1)
constexpr int kFootMaxIter = 50;
constexpr double kFootTol = 1e-13;
//: safeguard: step halvings tried before the step is abandoned
constexpr int kHalvings = 30;

// Model::n_constraints where the model declares it, else 0 (geometric.py: model.n_constraints)
template <class M, class = void> struct n_constraints { static constexpr int value = 0; };
template <class M>
struct n_constraints<M, std::void_t<decltype(M::n_constraints)>> {
  static constexpr int value = M::n_constraints;
};

// E = sum_{w_a > 0} w_a (x_a - x_hat_a)^T V0[x_a]^-1 (x_a - x_hat_a) (geometric.reprojection;
// NaN where a covariance is singular, as safe_solve)
template <class Model> double reprojection(const Problem<Model>& p, const double* xh) {
  constexpr int d = Model::d;
  double e = 0.0;
  for (int a = 0; a < p.N; ++a) {
    const double wa = p.w[a];
    if (!(wa > 0)) continue;
    Vec<d> dv;
    for (int j = 0; j < d; ++j) dv[j] = p.x[a * d + j] - xh[a * d + j];
    double q;
    if (!p.cov) {
      q = 0.0;
      for (int j = 0; j < d; ++j) q += dv[j] * dv[j];
    } else {
      Mat<d> c;
      for (int k = 0; k < d * d; ++k) c[static_cast<std::size_t>(k)] = p.cov[a * d * d + k];
      Vec<d> y = dv;
      q = solve<d>(c, y) ? dot<d>(dv, y) : kNaN;
    }
    e += wa * q;
  }
  return e;
}

// detection of Model::jac_rows_dot (T^T u without forming T)
template <class M, class = void> struct has_jac_rows_dot : std::false_type {};
template <class M>
struct has_jac_rows_dot<M, std::void_t<decltype(std::declval<const M&>().jac_rows_dot(
                               std::declval<const double*>(), std::declval<const Vec<M::n>&>(),
                               std::declval<double*>()))>> : std::true_type {};

// s* = (u, xi(x_hat)) + (T(x_hat)^T u, x - x_hat) and tu = T(x_hat)^T u of one point
template <class Model>
inline double foot_residual(const Model& model, const double* xa, const double* ha,
                            const Vec<Model::n>& u, double* tu) {
  constexpr int n = Model::n, d = Model::d;
  double z[n];
  model.embed(ha, z);
  if constexpr (has_jac_rows_dot<Model>::value) {
    model.jac_rows_dot(ha, u, tu);
  } else {
    double t[d * n];
    model.jac_rows(ha, t);
    for (int j = 0; j < d; ++j) {
      double v = 0.0;
      for (int i = 0; i < n; ++i) v += t[j * n + i] * u[static_cast<std::size_t>(i)];
      tu[j] = v;
    }
  }
  double s = 0.0;
  for (int i = 0; i < n; ++i) s += z[i] * u[static_cast<std::size_t>(i)];
  for (int j = 0; j < d; ++j) s += (xa[j] - ha[j]) * tu[j];
  return s;
}

// One step of foot_points below for a conic with identity covariances, four points at a
// time (simd.hpp), the arithmetic of foot_residual and of the step per point: the points
// [0, returned index) of `nxt`, their `chk` and `change` folded in
inline int foot_step_conic_lanes(double f0, const double* x, const double* cur, int N,
                                 const Vec<6>& u, double* nxt, double& chk, double& change) {
  const double u0 = u[0], u1 = u[1], u2 = u[2], u3 = u[3], u4 = u[4], u5 = u[5];
  const double f2 = 2 * f0, ff = f0 * f0;
  V4 ck = v4(0.0), ch = v4(0.0);
  const V4 zero = v4(0.0);
  int a = 0;
  for (; a + 4 <= N; a += 4) {
    const V4 X = load_x4(cur, a), Y = load_y4(cur, a);
    const V4 px = load_x4(x, a), py = load_y4(x, a);
    // s* = (u, xi(x_hat)) + (T^T u, x - x_hat) (foot_residual's order of the sums)
    const V4 t0 = 2 * (X * u0 + Y * u1 + f0 * u3), t1 = 2 * (X * u1 + Y * u2 + f0 * u4);
    V4 sv = zero;
    sv += (X * X) * u0; sv += (2 * X * Y) * u1; sv += (Y * Y) * u2;
    sv += (f2 * X) * u3; sv += (f2 * Y) * u4; sv += v4(ff) * u5;
    sv += (px - X) * t0; sv += (py - Y) * t1;
    V4 q = zero;
    q += t0 * t0; q += t1 * t1;
    const V4 c = select(q > 0.0, sv / q, zero);
    const V4 nx = px - c * t0, ny = py - c * t1;
    for (int k = 0; k < 4; ++k) { nxt[2 * (a + k)] = nx[k]; nxt[2 * (a + k) + 1] = ny[k]; }
    ck += (nx - nx) + (ny - ny);
    ch = vmax(ch, vmax(vabs(nx - X), vabs(ny - Y)));
  }
  for (int k = 0; k < 4; ++k) { chk += ck[k]; change = std::max(change, ch[k]); }
  return a;
}

// Foot points of the data on the curve u (geometric.foot_points): from `start` (nullptr:
// the data) iterate x_hat <- x - s* V0[x] T^T u / (T^T u, V0[x] T^T u),
// s* = (u, xi(x_hat)) + (T^T u, x - x_hat), on all points together until no coordinate
// moves more than 1e-13 (max|x| + 1), at most 50 times; a step with a non-finite point is
// not taken (and ends the iteration).  Result in `xh` (N d), `tmp` (N d) scratch.
// Returns E at the result.
template <class Model>
double foot_points(const Problem<Model>& p, const Vec<Model::n>& u, const double* start,
                   double* xh, double* tmp) {
  constexpr int d = Model::d;
  const int N = p.N;
  const std::size_t nd = static_cast<std::size_t>(N) * d;
  const double* src = start ? start : p.x;
  std::copy(src, src + nd, xh);
  double span = 0.0;
  for (std::size_t k = 0; k < nd; ++k) span = std::max(span, std::fabs(p.x[k]));
  span += 1.0;
  const double thr = kFootTol * span;
  double* cur = xh;
  double* nxt = tmp;
  for (int it = 0; it < kFootMaxIter; ++it) {
    double chk = 0.0;  // NaN once any new coordinate is not finite (v - v)
    double change = 0.0;
    int a = 0;
    if constexpr (std::is_same_v<Model, Conic>) {
      if (!p.cov) a = foot_step_conic_lanes(p.model.f0, p.x, cur, N, u, nxt, chk, change);
    }
    for (; a < N; ++a) {
      const double* xa = p.x + a * d;
      const double* ha = cur + a * d;
      double tu[d], vtu[d];
      const double s = foot_residual(p.model, xa, ha, u, tu);
      if (p.cov) {
        const double* ca = p.cov + a * d * d;
        for (int j = 0; j < d; ++j) {
          double v = 0.0;
          for (int k = 0; k < d; ++k) v += ca[j * d + k] * tu[k];
          vtu[j] = v;
        }
      } else {
        for (int j = 0; j < d; ++j) vtu[j] = tu[j];
      }
      double q = 0.0;
      for (int j = 0; j < d; ++j) q += tu[j] * vtu[j];
      const double c = q > 0 ? s / q : 0.0;
      double* na = nxt + a * d;
      for (int j = 0; j < d; ++j) {
        const double v = xa[j] - c * vtu[j];
        na[j] = v;
        chk += v - v;
        change = std::max(change, std::fabs(v - ha[j]));
      }
    }
    if (chk != 0.0) break;  // a non-finite point: the step is not taken
    std::swap(cur, nxt);
    if (change <= thr) break;
  }
  if (cur != xh) std::copy(cur, cur + nd, xh);
  return reprojection(p, cur);
}

// the inner minimizer of J (Options::inner: 0 fns, 1 heiv, 2 pgn)
template <class Model>
Output<Model::n> run_inner(const Problem<Model>& p, const Options& o) {
  switch (o.inner) {
    case 0: return fns(p, o);
    case 1: return heiv(p, o);
    case 2: return pgn(p, o);
    default: {
      Output<Model::n> out;
      out.u.fill(kNaN);
      out.status = NUMERICAL;
      return out;
    }
  }
}

inline bool worse_than(double e, double e_ref) {
  return e > e_ref * (1 + kERtol) || !std::isfinite(e);
}

// The model of the xi* problem: the same model under another type.  Problem<Conic> (and
// the methods) may take sums from the points' power sums, i.e. from xi(x); the xi*
// problem's xi is not xi(x), so it runs on a type that no such shortcut recognizes and
// every sum is taken from xi, T and the covariances (problem.hpp's generic paths).
template <class Model> struct Star : Model {
  Star() = default;
  explicit Star(const Model& m) : Model(m) {}
};

// per-thread scratch of ml: the star problem's workspace and the corrected-point buffers
struct Scratch {
  Workspace star;
  std::vector<double> buf;
};

}  // namespace ml_detail

// Exact ML (geometric.py ml).  u: the inner minimizer on the data (opt.init / opt.u0),
// x_hat its foot points; then repeatedly: the inner minimizer on the xi* problem at x_hat
// warm-started at u, the foot points of the new u; safeguard (opt.safeguard): a step that
// raises E is replaced by LM on J* from the old u and, if E still rises, halved (at most
// 30 times; none decreasing E: stay, which ends the iteration).  OK when
// ||u - u_old|| < tol, MAX_ITER after max_iter outer iterations, NUMERICAL when the first
// inner solve is not finite.  n_iter counts outer iterations.  The corrected points
// (problem coordinates) go to p.ws->xh.
template <class Model> Output<Model::n> ml(const Problem<Model>& p, const Options& opt) {
  constexpr int n = Model::n, d = Model::d;
  using namespace ml_detail;
  const int N = p.N;
  const std::size_t nd = static_cast<std::size_t>(N) * d;
  static thread_local Scratch scr;
  if (scr.buf.size() < 4 * nd) scr.buf.resize(4 * nd);
  double* cur = scr.buf.data();
  double* cand = cur + nd;
  double* aux = cand + nd;
  double* tmp = aux + nd;
  double* xh_out = p.ws->xh.data();

  Output<n> out;
  out.has_xhat = true;
  const Output<n> first = run_inner(p, opt);
  out.u = first.u;
  out.n_iter = 0;
  if (!all_finite<n>(out.u)) {
    out.status = NUMERICAL;
    std::copy(p.x, p.x + nd, xh_out);
    return out;
  }
  out.status = MAX_ITER;
  double e_cur = foot_points(p, out.u, nullptr, cur, tmp);

  Workspace& sw = scr.star;
  sw.reserve<Model>(N);
  // Nakagawa et al. (2008) eq. 37 at x_hat (geometric.star_problem): x = x_hat (T rows and, for identity
  // covariances, the structured V0 from x_hat), xi = xi*, w and V0[x] of the data
  Problem<Star<Model>> star;
  star.model = Star<Model>(p.model);
  star.N = N;
  star.w = p.w;
  star.cov = p.cov;
  Options o = opt;
  o.init = Init::Given;
  for (int it = 0; it < opt.max_iter; ++it) {
    const Vec<n> ua = out.u;
    // xi* = xi(x_hat) + T(x_hat) (x - x_hat); T rows, the structured V0 from x_hat
    star.x = cur;
    star.prepare(sw);
    {
      double* xs = sw.xi.data();
      const double* tr = sw.t.data();
      for (int a = 0; a < N; ++a) {
        double dx[d];
        for (int j = 0; j < d; ++j) dx[j] = p.x[a * d + j] - cur[a * d + j];
        double* z = xs + a * n;
        const double* ta = tr + a * d * n;
        for (int i = 0; i < n; ++i) {
          double s = 0.0;
          for (int j = 0; j < d; ++j) s += dx[j] * ta[j * n + i];
          z[i] += s;
        }
      }
    }
    o.u0 = ua.data();
    Vec<n> un = run_inner(star, o).u;
    align_sign<n>(un, ua);
    if (!all_finite<n>(un)) un = ua;
    double en = foot_points(p, un, cur, cand, tmp);
    bool stay = false;
    if (opt.safeguard) {
      bool worse = worse_than(en, e_cur);
      if (worse && n_constraints<Model>::value == 0) {
        // the inner solver jumped to another basin of J*: the local minimizer next to u
        Vec<n> ul = lm_sphere(star, ua, opt.tol, opt.max_iter).u;
        align_sign<n>(ul, ua);
        if (!all_finite<n>(ul)) ul = ua;
        un = ul;
        en = foot_points(p, un, cur, cand, tmp);
        worse = worse_than(en, e_cur);
      }
      double t = 1.0;
      for (int ls = 0; ls < kHalvings && worse; ++ls) {
        t *= 0.5;
        Vec<n> ut;
        for (int i = 0; i < n; ++i) {
          const std::size_t k = static_cast<std::size_t>(i);
          ut[k] = ua[k] + t * (un[k] - ua[k]);
        }
        normalize<n>(ut);
        const double et = foot_points(p, ut, cur, aux, tmp);
        if (std::isfinite(et) && et <= e_cur * (1 + kERtol)) {
          un = ut;
          en = et;
          std::swap(cand, aux);
          worse = false;
        }
      }
      if (worse) { un = ua; en = e_cur; stay = true; }  // no decrease: a minimum
    }
    double delta = 0.0;
    for (int i = 0; i < n; ++i) {
      const std::size_t k = static_cast<std::size_t>(i);
      delta += (un[k] - ua[k]) * (un[k] - ua[k]);
    }
    delta = std::sqrt(delta);
    out.u = un;
    if (!stay) std::swap(cur, cand);
    e_cur = en;
    ++out.n_iter;
    if (delta < opt.tol) { out.status = OK; break; }
  }
  std::copy(cur, cur + nd, xh_out);
  return out;
}

// The hyperaccurate correction D_c u of an ML estimate (corrections.hyperaccurate_delta;
// docs/math.md §7; Yamada & Kanatani 2005, eq. 37 with the e term, the misprinted term of
// eq. 38 not used):
//   D_c u = s2 M^-_{n-1} sum_a w_a (W_a^2 (xi_a, M^-_{n-1} V0_a u) - W_a (e_a, u)) xi_a,
// M = sum w_a W_a xi_a xi_a^T, W_a = 1/(u, V0_a u), s2 = (u, M u) / (sum w - (n-1)/wscale)
// (NaN for no degrees of freedom); the first term divided by max(wscale, 1).  The
// corrected estimate is N[u - du].  False where du is not finite.
template <class Model>
bool hyperaccurate_delta(const Problem<Model>& p, const Vec<Model::n>& u, Vec<Model::n>& du) {
  constexpr int n = Model::n, d = Model::d;
  p.ensure();
  Mat<n> m, l;
  p.fns_matrices(u, m, l);
  symmetrize<n>(m);
  Mat<n> mm;
  if (!pinv_rank<n>(m, n - 1, mm)) mm = zeros<n>();
  for (auto& v : mm) if (!std::isfinite(v)) v = 0.0;
  const Vec<n> mu = matvec<n>(m, u);
  const double jcost = dot<n>(u, mu);
  const double dof = p.wsum() - (n - 1) / p.wscale;
  const double s2 = dof > 0 ? jcost / dof : kNaN;
  const double c1s = 1.0 / std::max(p.wscale, 1.0);
  Vec<n> vec;
  vec.fill(0.0);
  for (int a = 0; a < p.N; ++a) {
    const double wa = p.w[a];
    if (wa == 0.0) continue;
    Vec<n> v;
    p.vapply(a, u, v.data());  // V0_a u
    const double q = dot<n>(v, u);
    const double W = q > 0 ? 1.0 / q : 0.0;
    const Vec<n> y = matvec<n>(mm, v);  // M^- V0_a u
    const double* z = p.xi + a * n;
    const double c1 = dot<n>(z, y) * c1s;
    const Vec<n> e = Model::second_order(p.cov ? p.cov + a * d * d : nullptr);
    const double eu = dot<n>(e, u);
    const double coef = wa * (W * W * c1 - W * eu);
    for (int i = 0; i < n; ++i) vec[static_cast<std::size_t>(i)] += coef * z[i];
  }
  du = matvec<n>(mm, vec);
  for (auto& v : du) v *= s2;
  return all_finite<n>(du);
}

}  // namespace geomfit
