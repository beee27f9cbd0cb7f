// Ellipse-specific fitting (methods/ellipse_specific.py): the direct ellipse fit
// (Fitzgibbon-Pilu-Fisher 1999 in the Halir-Flusser 1998 form) and the guaranteed-ellipse
// Sampson fit (Levenberg-Marquardt on J over the Cholesky parametrization of the ellipses,
// in the spirit of Szpak-Chojnacki-van den Hengel 2015).  Conic model only.  Both run on
// the driver's normalized coordinates (f0 = 1; they are similarity-equivariant).
#pragma once

#include <type_traits>

#include "../model_conic.hpp"
#include "algebraic.hpp"
#include "fns.hpp"

namespace geomfit {
namespace ellipse_detail {

// models/conic.py conic_type(u) == ELLIPSE (rtol 1e-10, scale free; u normalized first),
// for finite u (ellipse_specific.is_real_ellipse)
inline bool is_real_ellipse(const Vec<6>& u) { return conic_type(u) == CT_ELLIPSE; }

// ellipse_specific.direct_ellipse_u: min sum w (u, xi)^2 s.t. AC - B^2 = 1 (Halir-Flusser
// eq. 19-21), the 3x3 problem C1 u1 = mu M_r u1 in the symmetric form M_r^{-1/2} C1 M_r^{-1/2}.
// Returns whether the result is good (else u is NaN).
inline bool direct_ellipse_u(const Mat<6>& m, Vec<6>& u) {
  Mat<3> s1, s2, s3;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      s1[i * 3 + j] = 0.5 * (m[i * 6 + j] + m[j * 6 + i]);
      s2[i * 3 + j] = 0.5 * (m[i * 6 + 3 + j] + m[(3 + j) * 6 + i]);
      s3[i * 3 + j] = 0.5 * (m[(3 + i) * 6 + 3 + j] + m[(3 + j) * 6 + 3 + i]);
    }
  // T = -S3^{-1} S2^T
  Mat<3> t;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) t[i * 3 + j] = -s2[j * 3 + i];
  const bool ok = solve_mat<3>(s3, t);
  if (!ok) t.fill(0.0);
  // reduced scatter matrix M_r = S1 + S2 T
  Mat<3> mr = matmul<3>(s2, t);
  for (int i = 0; i < 9; ++i) mr[i] += s1[i];
  symmetrize<3>(mr);
  Vec<3> w; Mat<3> v;
  const bool okw = eigh<3>(mr, w, v);
  double wmax = 0.0;
  if (okw) for (int i = 0; i < 3; ++i) wmax = std::max(wmax, std::fabs(w[i]));
  const double floor = std::max(wmax * 1e-15, std::numeric_limits<double>::min());
  Mat<3> s;  // V diag(w^{-1/2})
  for (int j = 0; j < 3; ++j) {
    const double wc = std::max(okw ? w[j] : 1.0, floor);
    const double r = std::sqrt(wc);
    for (int k = 0; k < 3; ++k) s[k * 3 + j] = (okw ? v[k * 3 + j] : (k == j ? 1.0 : 0.0)) / r;
  }
  // K = S^T C1 S, C1 = [[0, 0, 1/2], [0, -1, 0], [1/2, 0, 0]]
  Mat<3> c1s;  // C1 S
  for (int j = 0; j < 3; ++j) {
    c1s[0 * 3 + j] = 0.5 * s[2 * 3 + j];
    c1s[1 * 3 + j] = -s[1 * 3 + j];
    c1s[2 * 3 + j] = 0.5 * s[0 * 3 + j];
  }
  Mat<3> k = matmul<3>(transpose<3>(s), c1s);
  symmetrize<3>(k);
  Vec<3> kw; Mat<3> kv;
  const bool okk = eigh<3>(k, kw, kv);
  Vec<3> z;
  for (int i = 0; i < 3; ++i) z[i] = okk ? kv[i * 3 + 2] : 0.0;
  Vec<3> u1 = matvec<3>(s, z);
  normalize<3>(u1);
  const Vec<3> u2 = matvec<3>(t, u1);
  for (int i = 0; i < 3; ++i) { u[i] = u1[i]; u[3 + i] = u2[i]; }
  normalize<6>(u);
  const bool good = ok && okw && okk && all_finite<6>(u) && kw[2] > 0;
  if (!good) u.fill(kNaN);
  return good;
}

// ellipse_params_to_u: p = (l1, l2, l3, D, E, F) -> (l1^2, l1 l2, l2^2 + l3^2, D, E, F)
inline Vec<6> params_to_u(const Vec<6>& p) {
  return Vec<6>{p[0] * p[0], p[0] * p[1], p[1] * p[1] + p[2] * p[2], p[3], p[4], p[5]};
}

// u_to_ellipse_params: false (p NaN) unless u is a real ellipse
inline bool u_to_params(const Vec<6>& u, Vec<6>& p) {
  if (!is_real_ellipse(u)) { p.fill(kNaN); return false; }
  Vec<6> uu = u;
  normalize<6>(uu);
  const double tr = uu[0] + uu[2];
  const double sg = tr > 0 ? 1.0 : (tr < 0 ? -1.0 : 0.0);
  for (auto& x : uu) x *= sg;
  const double l1 = std::sqrt(uu[0]);
  const double l2 = uu[1] / l1;
  const double l3 = std::sqrt(uu[2] - l2 * l2);
  p = Vec<6>{l1, l2, l3, uu[3], uu[4], uu[5]};
  if (!all_finite<6>(p)) { p.fill(kNaN); return false; }
  return true;
}

// _renormalize: ||u(p)|| = 1
inline Vec<6> renormalize(const Vec<6>& p) {
  const double s = 1.0 / norm<6>(params_to_u(p));
  const double rs = std::sqrt(s);
  return Vec<6>{rs * p[0], rs * p[1], rs * p[2], s * p[3], s * p[4], s * p[5]};
}

// T_a^T u (the two rows of d xi / dx for the conic) and (u, V0_a u); `c` receives
// V0[x_a] T_a^T u (the point covariance times T^T u; T^T u itself for identity covariance)
inline double conic_vq(const Problem<Conic>& pr, int a, const Vec<6>& u, double* c) {
  const double f0 = pr.model.f0, x = pr.x[2 * a], y = pr.x[2 * a + 1];
  const double t0 = 2 * (x * u[0] + y * u[1] + f0 * u[3]);
  const double t1 = 2 * (x * u[1] + y * u[2] + f0 * u[4]);
  if (!pr.cov) { c[0] = t0; c[1] = t1; return t0 * t0 + t1 * t1; }
  const double* cv = pr.cov + 4 * a;
  c[0] = cv[0] * t0 + cv[1] * t1;
  c[1] = cv[2] * t0 + cv[3] * t1;
  return t0 * c[0] + t1 * c[1];
}

// _sampson_terms(jac=False): J = sum r_a^2, r_a = sqrt(w_a) (u, xi_a) / sqrt((u, V0_a u))
// over the used points, a non-finite r_a counting as inf (also 0 / 0)
inline double sampson_j(const Problem<Conic>& pr, const Vec<6>& u) {
  double j = 0.0;
  double c[2];
  for (int a = 0; a < pr.N; ++a) {
    const double wa = pr.w[a];
    if (!(wa > 0)) continue;
    const double alg = pr.residual(a, u);
    const double q = conic_vq(pr, a, u, c);
    double r = std::sqrt(wa) * alg / std::sqrt(q);
    if (!std::isfinite(r)) r = kInf;
    j += r * r;
  }
  return j;
}

// _scatter_start: Q = (2 Cov)^{-1} about the weighted mean (a last-resort start)
inline Vec<6> scatter_start(const Problem<Conic>& pr) {
  const double f0 = pr.model.f0;
  double ws = 0.0, sx = 0.0, sy = 0.0;
  for (int a = 0; a < pr.N; ++a) {
    const double wa = pr.w[a];
    ws += wa;
    sx += wa * (pr.x[2 * a] / f0);
    sy += wa * (pr.x[2 * a + 1] / f0);
  }
  ws = std::max(ws, 1e-300);
  const double cx = sx / ws, cy = sy / ws;
  double c00 = 0.0, c01 = 0.0, c11 = 0.0;
  for (int a = 0; a < pr.N; ++a) {
    const double wa = pr.w[a];
    const double dx = pr.x[2 * a] / f0 - cx, dy = pr.x[2 * a + 1] / f0 - cy;
    c00 += wa * dx * dx;
    c01 += wa * dx * dy;
    c11 += wa * dy * dy;
  }
  c00 /= ws; c01 /= ws; c11 /= ws;
  const double reg = 1e-9 * (c00 + c11) + 1e-300;
  c00 += reg; c11 += reg;
  const Mat<2> a2{2 * c00, 2 * c01, 2 * c01, 2 * c11};
  Vec<2> e0{1.0, 0.0}, e1{0.0, 1.0};
  const bool ok0 = solve<2>(a2, e0), ok1 = solve<2>(a2, e1);
  if (!(ok0 && ok1)) { Vec<6> u; u.fill(kNaN); return u; }
  // qm = [e0 e1] (columns)
  const double q00 = e0[0], q01 = e1[0], q10 = e0[1], q11 = e1[1];
  const double qc0 = q00 * cx + q01 * cy, qc1 = q10 * cx + q11 * cy;
  const double f = (cx * qc0 + cy * qc1) - 1.0;
  return Vec<6>{q00, q01, q11, -qc0, -qc1, f};
}

//: (AC - B^2) / (A^2 + 2B^2 + C^2) below which an iterate is at the parabola boundary
//: (ellipse_specific.BOUNDARY_RTOL): l3 / l1 is then held fixed
constexpr double kBoundaryRtol = 1e-7;

struct LmResult {
  Vec<6> p;
  double cost;
  int n_iter;
  int status;
  bool frozen;
};

// _lm_ellipse: Levenberg-Marquardt on J(u(p)); only descent steps into the real ellipses.
// (After a rejected step p is unchanged, so the next iteration's J, gradient and J^T J
// are those of the previous one: they are reused, not recomputed.)
inline LmResult lm_ellipse(const Problem<Conic>& pr, const Vec<6>& p0, const Options& opt) {
  LmResult res;
  res.p = p0;
  res.cost = sampson_j(pr, params_to_u(p0));
  res.n_iter = 0;
  res.status = MAX_ITER;
  res.frozen = false;
  if (!all_finite<6>(p0) || !std::isfinite(res.cost)) { res.status = NUMERICAL; return res; }
  double lam = 1e-3, rho = 0.0;
  constexpr double ftol = 1e-15;
  const int max_iter = std::max(opt.max_iter, 1);
  const double tol = opt.tol;
  const double f0 = pr.model.f0;
  Vec<6> grad;
  Mat<6> h;
  double ca = 0.0, dmax = 0.0, dsum = 0.0, gnorm = 0.0, pa_norm = 0.0;
  bool stale = true;  // the system must be (re)computed at res.p
  for (int it = 0; it < max_iter; ++it) {
    const Vec<6> pa = res.p;
    if (stale) {
      const Vec<6> ua = params_to_u(pa);
      const double qn = ua[0] * ua[0] + 2 * ua[1] * ua[1] + ua[2] * ua[2];
      if (!res.frozen && (pa[0] * pa[2]) * (pa[0] * pa[2]) <= kBoundaryRtol * qn) {
        rho = pa[2] / pa[0];
        res.frozen = true;
      }
      const bool fr = res.frozen;
      // weighted Sampson residuals r_a and their gradients (rows of the Jacobian, never
      // stored) -> grad = J^T r, h = J^T J (upper triangle), ca = J(pa)
      pr.ensure();
      grad.fill(0.0);
      h = zeros<6>();
      ca = 0.0;
      for (int a = 0; a < pr.N; ++a) {
        const double wa = pr.w[a];
        if (!(wa > 0)) continue;
        const double* z = pr.xi + a * 6;
        const double alg = dot<6>(z, ua);
        double c[2];
        const double q = conic_vq(pr, a, ua, c);
        const double sw = std::sqrt(wa), sq = std::sqrt(q);
        double r = sw * alg / sq;
        if (!std::isfinite(r)) r = kInf;
        ca += r * r;
        // V0_a u = T_a V0[x_a] T_a^T u
        const double x = pr.x[2 * a], y = pr.x[2 * a + 1];
        const double v0u[6] = {2 * x * c[0], 2 * y * c[0] + 2 * x * c[1], 2 * y * c[1],
                               2 * f0 * c[0], 2 * f0 * c[1], 0.0};
        // d r_a / du = sqrt(w_a) (xi_a / sq - (alg / (q sq)) V0_a u), non-finite entries 0
        const double isq = 1.0 / sq;
        const double cf = alg * isq / q;
        double gr[6];
        double gs = 0.0;
        for (int i = 0; i < 6; ++i) { gr[i] = sw * (z[i] * isq - cf * v0u[i]); gs += gr[i]; }
        if (!std::isfinite(gs))
          for (int i = 0; i < 6; ++i) if (!std::isfinite(gr[i])) gr[i] = 0.0;
        // du/dp: columns (2 l1, l2, 0), (0, l1, 2 l2), (0, 0, 2 l3), identity for D, E, F
        double jr[6];
        jr[0] = gr[0] * (2 * pa[0]) + gr[1] * pa[1];
        jr[1] = gr[1] * pa[0] + gr[2] * (2 * pa[1]);
        jr[2] = gr[2] * (2 * pa[2]);
        jr[3] = gr[3]; jr[4] = gr[4]; jr[5] = gr[5];
        if (fr) { jr[0] += rho * jr[2]; jr[2] = 0.0; }  // l3 = rho l1
        for (int i = 0; i < 6; ++i) {
          grad[i] += jr[i] * r;
          for (int j = i; j < 6; ++j) h[i * 6 + j] += jr[i] * jr[j];
        }
      }
      mirror_upper<6>(h);
      dmax = h[0];
      dsum = 0.0;
      bool nan_d = false;
      for (int i = 0; i < 6; ++i) {
        const double di = h[i * 6 + i];
        nan_d = nan_d || std::isnan(di);
        dmax = std::max(dmax, di);
        dsum += di;
      }
      if (nan_d) dmax = kNaN;
      gnorm = 0.0;
      bool nan_g = false;
      for (int i = 0; i < 6; ++i) {
        nan_g = nan_g || std::isnan(grad[i]);
        gnorm = std::max(gnorm, std::fabs(grad[i]));
      }
      if (nan_g) gnorm = kNaN;
      pa_norm = norm<6>(pa);
      stale = false;
    }
    const bool fr = res.frozen;
    // (H + lam diag(damp)) step = -grad, damp = diag(H) + 1e-12 max diag(H) + 1e-300
    Mat<6> a = h;
    for (int i = 0; i < 6; ++i) a[i * 6 + i] += lam * (h[i * 6 + i] + 1e-12 * dmax + 1e-300);
    Vec<6> step;
    for (int i = 0; i < 6; ++i) step[i] = -grad[i];
    const bool oks = solve<6>(a, step);
    if (!oks) step.fill(0.0);
    Vec<6> pn;
    for (int i = 0; i < 6; ++i) pn[i] = pa[i] + step[i];
    if (fr) pn[2] = rho * pn[0];
    const Vec<6> un = params_to_u(pn);
    const double cn = sampson_j(pr, un);
    const bool feasible = all_finite<6>(pn) && is_real_ellipse(un);
    const bool acc = oks && feasible && std::isfinite(cn) && cn < ca;
    if (acc) { res.p = renormalize(pn); stale = true; }
    res.cost = acc ? cn : ca;
    const double la = lam;
    lam = acc ? std::max(la / 10, 1e-12) : la * 10;
    ++res.n_iter;
    const bool small_step = norm<6>(step) <= tol * (pa_norm + tol);
    const bool small_dec = (ca - cn) <= ftol * ca;
    const bool stationary = gnorm <= 1e-14 * std::max(std::sqrt(dsum * ca), 1e-300);
    const bool done = (acc && (small_step || small_dec)) || stationary || ca == 0 || la > 1e12;
    if (done) { res.status = OK; return res; }
  }
  return res;
}

// direct_ellipse (methods/ellipse_specific.py): NUMERICAL (u NaN) where direct_ellipse_u
// fails, NOT_ELLIPSE where its solution is not a real ellipse
inline Output<6> direct_ellipse_conic(const Problem<Conic>& p) {
  Output<6> out;
  const bool ok = direct_ellipse_u(p.moment0(), out.u);
  out.status = ok ? OK : NUMERICAL;
  if (ok && !is_real_ellipse(out.u)) out.status = NOT_ELLIPSE;
  out.n_iter = 0;
  return out;
}

// guaranteed_ellipse: the start values (direct fit, HyperLS, u0 when given, scatter
// ellipse; each counted where it is a real ellipse with finite J), then LM from the
// lowest-J one ("best", opt.starts != 1) or from each, keeping the lowest final J ("all",
// opt.starts == 1; n_iter summed over the runs).  NOT_ELLIPSE (u NaN) without a start.
inline Output<6> guaranteed_ellipse_conic(const Problem<Conic>& p, const Options& opt) {
  Output<6> out;
  Vec<6> cand[4];
  int nc = 0;
  direct_ellipse_u(p.moment0(), cand[nc++]);
  cand[nc++] = hyper_ls(p).u;
  if (opt.u0) { for (int i = 0; i < 6; ++i) cand[nc][i] = opt.u0[i]; ++nc; }
  cand[nc++] = scatter_start(p);
  Vec<6> params[4];
  double jstart[4];
  for (int c = 0; c < nc; ++c) {
    const bool okc = u_to_params(cand[c], params[c]);
    const double jc = okc ? sampson_j(p, params_to_u(params[c])) : kInf;
    jstart[c] = (okc && std::isfinite(jc)) ? jc : kInf;
  }
  Vec<6> pf;
  bool no_start = true;
  if (opt.starts != 1) {
    Vec<6> best_p;
    best_p.fill(kNaN);
    double best_j = kInf;
    for (int c = 0; c < nc; ++c)
      if (jstart[c] < best_j) { best_p = params[c]; best_j = jstart[c]; }
    const LmResult lm = lm_ellipse(p, best_p, opt);
    pf = lm.p;
    out.n_iter = lm.n_iter;
    out.status = lm.status;
    no_start = !std::isfinite(best_j);
  } else {
    pf.fill(kNaN);
    double cost = kInf;
    out.n_iter = 0;
    out.status = NUMERICAL;
    for (int c = 0; c < nc; ++c) {
      if (!std::isfinite(jstart[c])) continue;
      const LmResult lm = lm_ellipse(p, params[c], opt);
      out.n_iter += lm.n_iter;
      if (std::isfinite(lm.cost) && lm.cost < cost) { pf = lm.p; cost = lm.cost; out.status = lm.status; }
      no_start = false;
    }
  }
  for (auto& x : pf) if (!std::isfinite(x)) x = 0.0;
  out.u = params_to_u(pf);
  normalize<6>(out.u);
  if (no_start) { out.status = NOT_ELLIPSE; out.u.fill(kNaN); }
  return out;
}

}  // namespace ellipse_detail

// Direct least-squares ellipse fit (Fitzgibbon-Pilu-Fisher 1999, Halir-Flusser 1998 form).
// Conic model only (any other model: NUMERICAL).
template <class Model> Output<Model::n> direct_ellipse(const Problem<Model>& p, const Options&) {
  if constexpr (std::is_same<Model, Conic>::value) {
    return ellipse_detail::direct_ellipse_conic(p);
  } else {
    (void)p;
    Output<Model::n> out;
    out.u.fill(kNaN);
    out.status = NUMERICAL;
    return out;
  }
}

// Guaranteed-ellipse Sampson fit (LM on J over the real ellipses; opt.starts: 0 "best",
// 1 "all").  Conic model only (any other model: NUMERICAL).
template <class Model> Output<Model::n> guaranteed_ellipse(const Problem<Model>& p, const Options& opt) {
  if constexpr (std::is_same<Model, Conic>::value) {
    return ellipse_detail::guaranteed_ellipse_conic(p, opt);
  } else {
    (void)p; (void)opt;
    Output<Model::n> out;
    out.u.fill(kNaN);
    out.status = NUMERICAL;
    return out;
  }
}

}  // namespace geomfit
