// The whole fit of one conic problem, as geomfit.fit does it on the NumPy path
// (src/geomfit/fit.py): input checks -> weights rescaled by a power of two where needed ->
// similarity normalization (centroid, RMS radius 1, f0 = 1) -> the method -> the
// degeneracy test -> u in the user's coordinates, Sampson residuals, J, sigma -> a
// self-check that the returned u reproduces the residuals in the user's coordinates.
#pragma once

#include <cmath>
#include <cstdint>

#include "methods/registry.hpp"
#include "model_conic.hpp"

namespace geomfit {

//: relative size of M's second-smallest eigenvalue below which the data are degenerate
constexpr double kDegeneracyRtol = 1e-11;
//: the returned u must reproduce the Sampson residuals in the user's coordinates to
//: kSelfCheckRtol * (RMS radius of the data + |residual|) (the median over the points: a
//: point at a singular point of the conic, where the distance is 0/0, does not count),
//: else NUMERICAL with the flag F_UNREPRESENTABLE
constexpr double kSelfCheckRtol = 1e-6;
//: weights with the largest value outside [2^-64, 2^64] are rescaled by a power of two
constexpr int kWeightExp = 64;
//: points the self-check evaluates at most
constexpr int kSelfCheckPoints = 32;

// (F_FLIPPED: u' is the method's estimate negated, for the residuals' recomputation)
enum ResultFlags : int { F_UNREPRESENTABLE = 1, F_WEIGHTS_RESCALED = 2, F_FLIPPED = 4 };

struct ConicInput {
  const double* x;        // T * 2
  const std::int64_t* offsets;  // P + 1
  const double* w;        // T or nullptr
  const double* cov;      // T * 4 or nullptr
  const double* u0;       // P * 6 (user coordinates) or nullptr
  double f0;
};

// Per-problem outputs, packed so that the binding returns three arrays (the per-call cost
// of a single fit is dominated by array creation otherwise):
//   rec (P, kRec) float64: u (user coordinates, canonical sign) | u' (normalized, f0 = 1,
//       signed like u) | centroid cx, cy and RMS radius | J (pixels^2, user weight units) |
//       sigma | wfac (the power of two the weights were divided by, 1 if none) |
//       the ellipse: centre cx, cy, semi-axes a >= b, angle, ConicType code (computed from
//       u' and the similarity, accurate far from the origin)
//       [kRecHyper columns with the hyperaccurate correction: | u and u' before it]
//   ints (P, kInts) int64: status | n_iter | flags (ResultFlags)
//   resid (T,) signed Sampson distances in pixels (NaN at non-finite points), or none:
//       conic_residuals_one computes the same numbers later from rec
constexpr int kRec = 24, kRecHyper = 36, kInts = 3;
enum RecCol : int { R_U = 0, R_UN = 6, R_NORM = 12, R_COST = 15, R_SIGMA = 16, R_WFAC = 17,
                    R_ELL = 18, R_TYPE = 23, R_U0 = 24, R_UN0 = 30 };
enum IntCol : int { I_STATUS = 0, I_NITER = 1, I_FLAGS = 2 };

struct ConicOutput {
  double* rec;     // P * rec_stride
  std::int64_t* ints;
  double* resid;   // T, or nullptr (not kept)
  double* xhat;    // T * 2 corrected points (ml) or nullptr
  int rec_stride;  // kRec, or kRecHyper with the hyperaccurate correction
};

inline void fill_failed(std::int64_t i, std::int64_t a0, std::int64_t a1, const ConicOutput& o,
                        int status) {
  double* r = o.rec + o.rec_stride * i;
  for (int k = 0; k < 6; ++k) { r[R_U + k] = kNaN; r[R_UN + k] = kNaN; }
  if (o.rec_stride == kRecHyper)
    for (int k = 0; k < 6; ++k) { r[R_U0 + k] = kNaN; r[R_UN0 + k] = kNaN; }
  o.ints[kInts * i + I_STATUS] = status;
  r[R_COST] = kNaN;
  r[R_SIGMA] = kNaN;
  for (int k = 0; k < 5; ++k) r[R_ELL + k] = kNaN;
  r[R_TYPE] = CT_INVALID;
  if (o.resid) for (std::int64_t a = a0; a < a1; ++a) o.resid[a] = kNaN;
  if (o.xhat) for (std::int64_t a = a0; a < a1; ++a) { o.xhat[2 * a] = kNaN; o.xhat[2 * a + 1] = kNaN; }
}

// similarity normalization: weighted centroid and RMS radius (models/conic.py
// similarity_normalize); `sw, sx, sy`: the sums of w, w x, w y (the centroid is the same
// with weights rescaled by a power of two).  The squares are summed directly when the
// spread is moderate, else on d / max|d| so that they neither overflow nor underflow
// (`unit`: every weight is 1; summed in four lanes).
inline void conic_normalization(const double* x, const double* w, int N, double sw, double sx,
                                double sy, double& cx, double& cy, double& rms, bool unit) {
  const double sws = sw > 0 ? sw : 1.0;
  cx = sx / sws; cy = sy / sws;
  double dmax = 0.0, r2 = 0.0, wsum = 0.0;
  int a0 = 0;
  if (unit) {  // every weight 1 (four lanes, simd.hpp)
    V4 dm = v4(0.0), rr = v4(0.0);
    for (; a0 + 4 <= N; a0 += 4) {
      const V4 dx = load_x4(x, a0) - cx, dy = load_y4(x, a0) - cy;
      dm = vmax(dm, vmax(vabs(dx), vabs(dy)));
      rr += dx * dx + dy * dy;
    }
    dmax = std::max(std::max(dm[0], dm[1]), std::max(dm[2], dm[3]));
    r2 = lane_sum(rr);
    wsum = a0;
  }
  for (int a = a0; a < N; ++a) {
    if (!(w[a] > 0)) continue;
    const double dx = x[2 * a] - cx, dy = x[2 * a + 1] - cy;
    dmax = std::max(dmax, std::max(std::fabs(dx), std::fabs(dy)));
    r2 += w[a] * (dx * dx + dy * dy);
    wsum += w[a];
  }
  const double wss = wsum > 0 ? wsum : 1.0;
  if (dmax > 1e-140 && dmax < 1e140 && std::isfinite(r2)) { rms = std::sqrt(r2 / wss); return; }
  const double dm = dmax > 0 ? dmax : 1.0;
  r2 = 0.0;
  for (int a = 0; a < N; ++a) {
    if (!(w[a] > 0)) continue;
    const double dx = (x[2 * a] - cx) / dm, dy = (x[2 * a + 1] - cy) / dm;
    r2 += w[a] * (dx * dx + dy * dy);
  }
  rms = dmax * std::sqrt(r2 / wss);
}

// The self-check of a fit to unit-weight points: the relative differences, at the points
// 0, stride, 2 stride, ..., between the residual r_a of the fit and the Sampson distance
// (xi_a, u) / |T_a^T u| of the returned user-coordinate u (+inf where NaN), four points
// at a time; their count
inline int self_check_unit(const double* x, const double* r, int N, int stride,
                           const Vec<6>& uu, double f0, double r_eff, double* rel) {
  const double u0 = uu[0], u1 = uu[1], u2 = uu[2], u3 = uu[3], u4 = uu[4], u5 = uu[5];
  const double f2 = 2 * f0, ff = f0 * f0;
  int n = 0, a = 0;
  for (; a + 3 * stride < N; a += 4 * stride, n += 4) {
    V4 X, Y, R;
    for (int k = 0; k < 4; ++k) {
      const int b = a + k * stride;
      X[k] = x[2 * b]; Y[k] = x[2 * b + 1]; R[k] = r[b];
    }
    const V4 num = X * X * u0 + 2 * X * Y * u1 + Y * Y * u2 + f2 * X * u3 + f2 * Y * u4 + ff * u5;
    const V4 t0 = 2 * (X * u0 + Y * u1 + f0 * u3), t1 = 2 * (X * u1 + Y * u2 + f0 * u4);
    const V4 ru = num / vsqrt(t0 * t0 + t1 * t1);
    const V4 e = vabs(ru - R) / (r_eff + vabs(R));
    for (int k = 0; k < 4; ++k) rel[n + k] = std::isnan(e[k]) ? kInf : e[k];
  }
  for (; a < N; a += stride, ++n) {
    const double X = x[2 * a], Y = x[2 * a + 1], R = r[a];
    const double num = X * X * u0 + 2 * X * Y * u1 + Y * Y * u2 + f2 * X * u3 + f2 * Y * u4 + ff * u5;
    const double t0 = 2 * (X * u0 + Y * u1 + f0 * u3), t1 = 2 * (X * u1 + Y * u2 + f0 * u4);
    const double e = std::fabs(num / std::sqrt(t0 * t0 + t1 * t1) - R) / (r_eff + std::fabs(R));
    rel[n] = std::isnan(e) ? kInf : e;
  }
  return n;
}

// The residuals r_a in pixels from the Sampson distances s_a of the normalized fit (RMS
// radius r_eff, orientation flip): NaN at non-finite points; +inf at a finite point so far
// from the curve that its distance overflows (inf / inf in the Sampson quotient), as on
// the NumPy path.  (The one formula of fit_one_conic and conic_residuals_one.)
inline void store_residuals(const double* x, int N, const double* s, double r_eff, double flip,
                            bool unit, double* out) {
  if (unit) {  // (every point finite)
    const double sc = r_eff * flip;
    for (int a = 0; a < N; ++a) {
      const double ra = s[a] * sc;
      out[a] = std::isnan(ra) ? kInf : ra;
    }
    return;
  }
  for (int a = 0; a < N; ++a) {
    const bool fin = std::isfinite(x[2 * a]) && std::isfinite(x[2 * a + 1]);
    double ra = fin ? s[a] * r_eff * flip : kNaN;
    if (fin && std::isnan(ra)) ra = kInf;
    out[a] = ra;
  }
}

inline void fit_one_conic(std::int64_t i, const ConicInput& in, const ConicOutput& o, int method,
                          const Options& opt_in, Workspace& ws) {
  const std::int64_t a0 = in.offsets[i], a1 = in.offsets[i + 1];
  const int N = static_cast<int>(a1 - a0);
  const double* x = in.x + 2 * a0;
  const double* w = in.w ? in.w + a0 : nullptr;
  const double* cov = in.cov ? in.cov + 4 * a0 : nullptr;
  double* rec = o.rec + o.rec_stride * i;
  std::int64_t* ints = o.ints + kInts * i;
  ints[I_NITER] = 0;
  ints[I_FLAGS] = 0;
  rec[R_WFAC] = 1.0;
  rec[R_NORM] = kNaN; rec[R_NORM + 1] = kNaN; rec[R_NORM + 2] = kNaN;
  // --- checks (non-finite used points / weights / covariances, too few points) fused
  // with the copy into the workspace and the sums of the centroid
  ws.reserve<Conic>(N);
  double* xw = ws.x.data();
  double* ww = ws.w.data();
  int used = 0;
  bool nonfin = false;
  double wmax = 0.0, sw = 0.0, sx = 0.0, sy = 0.0;
  const bool unit = !w && !cov;
  if (unit) {  // (the common case: every point used, weight 1; the points are read in
    // place until they are normalized; x - x is 0 for a finite x and NaN otherwise)
    V4 s4x = v4(0.0), s4y = v4(0.0), nf = v4(0.0);
    int a = 0;
    for (; a + 4 <= N; a += 4) {
      const V4 X = load_x4(x, a), Y = load_y4(x, a);
      s4x += X; s4y += Y; nf += (X - X) + (Y - Y);
    }
    sx = lane_sum(s4x); sy = lane_sum(s4y);
    double f = lane_sum(nf);
    for (; a < N; ++a) {
      const double xa = x[2 * a], ya = x[2 * a + 1];
      sx += xa; sy += ya; f += (xa - xa) + (ya - ya);
    }
    nonfin = !(f == 0.0);
    std::fill(ww, ww + N, 1.0);
    sw = N;
    used = N;
    wmax = N > 0 ? 1.0 : 0.0;
  }
  for (int a = 0; a < N && !unit; ++a) {
    const double xa = x[2 * a], ya = x[2 * a + 1];
    const bool fin = std::isfinite(xa) && std::isfinite(ya);
    double wa = w ? w[a] : 1.0;
    if (!std::isfinite(wa)) { nonfin = true; wa = 0.0; }
    const bool use = wa > 0;
    used += use;
    if (use && !fin) nonfin = true;
    if (use && cov) for (int k = 0; k < 4; ++k) if (!std::isfinite(cov[4 * a + k])) nonfin = true;
    ww[a] = wa;
    wmax = std::max(wmax, wa);
    xw[2 * a] = fin ? xa : 0.0;
    xw[2 * a + 1] = fin ? ya : 0.0;
    if (use && fin) { sw += wa; sx += wa * xa; sy += wa * ya; }
  }
  if (nonfin) return fill_failed(i, a0, a1, o, NON_FINITE);
  if (used < Conic::min_points) return fill_failed(i, a0, a1, o, TOO_FEW_POINTS);
  double wfac = 1.0;
  if (wmax > 0) {
    int e = 0;
    std::frexp(wmax, &e);
    e -= 1;  // wmax = m 2^e, m in [1, 2)
    if (std::abs(e) > kWeightExp) {
      wfac = std::ldexp(1.0, e);
      sw = sx = sy = 0.0;
      for (int a = 0; a < N; ++a) {
        ww[a] = std::ldexp(ww[a], -e);
        sw += ww[a]; sx += ww[a] * xw[2 * a]; sy += ww[a] * xw[2 * a + 1];
      }
      ints[I_FLAGS] |= F_WEIGHTS_RESCALED;
    }
  }
  rec[R_WFAC] = wfac;
  // covariances of unused points may hold anything: non-finite entries become those of
  // the identity (as on the NumPy path)
  std::vector<double>& cw = ws.c;
  const double* covw = nullptr;
  if (cov) {
    for (int a = 0; a < N; ++a)
      for (int k = 0; k < 4; ++k)
        cw[4 * a + k] = std::isfinite(cov[4 * a + k]) ? cov[4 * a + k] : (k == 0 || k == 3 ? 1.0 : 0.0);
    covw = cw.data();
  }
  // --- normalization: x' = (x - c) / rms, f0 = 1
  double cx, cy, rms;
  const double* xs = unit ? x : xw;  // (the points so far)
  conic_normalization(xs, ww, N, sw, sx, sy, cx, cy, rms, unit);
  const double r_eff = rms > 0 ? rms : in.f0;
  const double ir = 1.0 / r_eff;
  for (int a = 0; a < N; ++a) { xw[2 * a] = (xs[2 * a] - cx) * ir; xw[2 * a + 1] = (xs[2 * a + 1] - cy) * ir; }
  rec[R_NORM] = cx; rec[R_NORM + 1] = cy; rec[R_NORM + 2] = r_eff;
  Problem<Conic> p;
  p.model.f0 = 1.0;
  p.N = N; p.x = xw; p.w = ww; p.cov = covw; p.wscale = wfac;
  p.prepare_lazy(ws);
  Mat<6> metric;
  if (metric_aware(method)) {
    const Mat<6> k = conic_similarity_matrix(cx, cy, r_eff, in.f0);
    metric = matmul<6>(transpose<6>(k), k);
    p.metric = &metric;
  }
  Options opt = opt_in;
  Vec<6> u0n;
  if (in.u0) {  // the start value in normalized coordinates: u' ∝ K^{-1} u0
    const Mat<6> k = conic_similarity_matrix(cx, cy, r_eff, in.f0);
    for (int q = 0; q < 6; ++q) u0n[q] = in.u0[6 * i + q];
    if (!solve<6>(k, u0n)) u0n.fill(kNaN);
    normalize<6>(u0n);
    opt.u0 = u0n.data();
    opt.init = Init::Given;
  }
  // --- the method
  Output<6> res = run_method<Conic>(method, p, opt);
  ints[I_NITER] = res.n_iter;
  int st = res.status;
  if (!all_finite<6>(res.u) && st < TOO_FEW_POINTS) st = NUMERICAL;
  // --- degeneracy: the data must fix u up to scale (second-smallest eigenvalue of M)
  {  // (whatever the method's status, as on the NumPy path; eigenvalues of M / tr M
     // have the same ratio as those of M)
    Vec<6> wm; Mat<6> vm;
    if (p.eig_moment(wm, vm)) {
      double lmax = 0.0;
      for (int k = 0; k < 6; ++k) lmax = std::max(lmax, std::fabs(wm[k]));
      if (wm[1] <= kDegeneracyRtol * lmax) st = DEGENERATE;
    }
  }
  if (st >= TOO_FEW_POINTS) {
    fill_failed(i, a0, a1, o, st);
    return;
  }
  // --- the hyperaccurate correction of an ML estimate (corrections.py): u <- N[u - D_c u];
  // ml's corrected points become the foot points of the corrected curve
  const Vec<6> u_ml = res.u;
  if (opt.hyperaccurate) {
    Vec<6> du;
    if (hyperaccurate_delta(p, res.u, du)) {
      Vec<6> ut;
      for (int k = 0; k < 6; ++k) ut[k] = res.u[k] - du[k];
      if (normalize<6>(ut) && all_finite<6>(ut)) res.u = ut;
    }
    if (res.has_xhat) ml_detail::foot_points(p, res.u, nullptr, ws.xh.data(), ws.tmp.data());
  }
  // --- outputs in the user's coordinates
  double* s = ws.s.data();
  const double jn = p.sampson(res.u, s);
  Vec<6> uraw = conic_to_user(res.u, cx, cy, r_eff, in.f0);
  normalize<6>(uraw);
  Vec<6> uu = uraw;
  Conic::canonical_sign(uu);
  const double flip = dot<6>(uu, uraw) < 0 ? -1.0 : 1.0;
  Vec<6> un = res.u;
  if (flip < 0) {  // u' with the same orientation as u
    for (auto& v : un) v = -v;
    ints[I_FLAGS] |= F_FLIPPED;
  }
  for (int k = 0; k < 6; ++k) { rec[R_U + k] = uu[k]; rec[R_UN + k] = un[k]; }
  if (o.rec_stride == kRecHyper) {  // the estimate before the correction, signed like u
    Vec<6> u0r = conic_to_user(u_ml, cx, cy, r_eff, in.f0);
    normalize<6>(u0r);
    Vec<6> u0c = u0r;
    Conic::canonical_sign(u0c);
    const double f2 = dot<6>(u0c, u0r) < 0 ? -1.0 : 1.0;
    for (int k = 0; k < 6; ++k) { rec[R_U0 + k] = u0c[k]; rec[R_UN0 + k] = f2 * u_ml[k]; }
  }
  {
    double ell[5];
    rec[R_TYPE] = conic_to_ellipse(un, ell);
    rec[R_ELL] = cx + r_eff * ell[0];
    rec[R_ELL + 1] = cy + r_eff * ell[1];
    rec[R_ELL + 2] = r_eff * ell[2];
    rec[R_ELL + 3] = r_eff * ell[3];
    rec[R_ELL + 4] = ell[4];
  }
  double wsum = 0.0;
  if (!w && !cov) wsum = N;  // (every weight 1: the same sum, exactly)
  else for (int a = 0; a < N; ++a) wsum += ww[a];
  const double cost = jn * r_eff * r_eff;
  rec[R_COST] = cost * wfac;
  const double dof_n = wsum - Conic::dof / wfac;
  rec[R_SIGMA] = dof_n > 0 ? std::sqrt(std::max(cost, 0.0) / dof_n) : kNaN;
  // residuals (NaN at non-finite points) and the self-check in user coordinates
  Conic user;
  user.f0 = in.f0;
  bool rep = all_finite<6>(uu);
  double* rel = ws.tmp.data();
  int nrel = 0;
  // (the check runs on at most kSelfCheckPoints points spread over the problem: the loss
  // of precision it detects is the same at every point)
  const int stride = std::max(1, used / kSelfCheckPoints);
  auto check = [&](int a, double ra) {
    double xi[6], tu[2];
    user.embed(x + 2 * a, xi);
    user.jac_rows_dot(x + 2 * a, uu, tu);
    double q;
    if (covw) {
      const double* c = covw + 4 * a;
      q = tu[0] * (c[0] * tu[0] + c[1] * tu[1]) + tu[1] * (c[2] * tu[0] + c[3] * tu[1]);
    } else {
      q = tu[0] * tu[0] + tu[1] * tu[1];
    }
    const double r_user = dot<6>(xi, uu) / std::sqrt(q);
    const double e = std::fabs(r_user - ra) / (r_eff + std::fabs(ra));
    rel[nrel++] = std::isnan(e) ? kInf : e;
  };
  double* rr = o.resid ? o.resid + a0 : ws.r.data();  // (the residuals, kept or not)
  store_residuals(x, N, s, r_eff, flip, unit, rr);
  if (unit) {  // (every point finite and used)
    if (rep) nrel = self_check_unit(x, rr, N, stride, uu, in.f0, r_eff, rel);
  } else {
    int seen = 0;
    for (int a = 0; a < N; ++a) {
      const double ra = rr[a];
      const bool fin = std::isfinite(x[2 * a]) && std::isfinite(x[2 * a + 1]);
      if (!fin || !(ww[a] > 0) || !rep) continue;
      if (seen++ % stride) continue;
      check(a, ra);
    }
  }
  if (rep && nrel > 0) {
    std::nth_element(rel, rel + nrel / 2, rel + nrel);
    if (!(rel[nrel / 2] <= kSelfCheckRtol)) rep = false;
  }
  if (!rep) {
    fill_failed(i, a0, a1, o, NUMERICAL);
    ints[I_FLAGS] |= F_UNREPRESENTABLE;
    return;
  }
  if (o.xhat) {
    for (int a = 0; a < N; ++a) {
      if (res.has_xhat) {
        o.xhat[2 * (a0 + a)] = ws.xh[2 * a] * r_eff + cx;
        o.xhat[2 * (a0 + a) + 1] = ws.xh[2 * a + 1] * r_eff + cy;
      } else {
        o.xhat[2 * (a0 + a)] = kNaN; o.xhat[2 * (a0 + a) + 1] = kNaN;
      }
    }
  }
  ints[I_STATUS] = st;
}

// The normalized covariance (sum_a w W_a (P xi_a)(P xi_a)^T)^-_{dof} of u' at the
// estimate, mapped to the user's u = N[K u'] (fit._normalized_cov and cov_fn).
inline void conic_cov_one(std::int64_t i, const ConicInput& in, const double* rec_all,
                          int rec_stride, const std::int64_t* ints_all, double* out,
                          Workspace& ws) {
  double* co = out + 36 * i;
  for (int k = 0; k < 36; ++k) co[k] = kNaN;
  const double* rec = rec_all + rec_stride * i;
  if (ints_all[kInts * i + I_STATUS] >= TOO_FEW_POINTS) return;
  const std::int64_t a0 = in.offsets[i], a1 = in.offsets[i + 1];
  const int N = static_cast<int>(a1 - a0);
  const double* x = in.x + 2 * a0;
  const double cx = rec[R_NORM], cy = rec[R_NORM + 1], r = rec[R_NORM + 2];
  const double wfac = rec[R_WFAC];
  ws.reserve<Conic>(N);
  double* xw = ws.x.data();
  double* ww = ws.w.data();
  for (int a = 0; a < N; ++a) {
    double wa = in.w ? in.w[a0 + a] : 1.0;
    wa = std::isfinite(wa) ? wa / wfac : 0.0;
    const bool fin = std::isfinite(x[2 * a]) && std::isfinite(x[2 * a + 1]);
    ww[a] = fin ? wa : 0.0;
    xw[2 * a] = fin ? (x[2 * a] - cx) / r : 0.0;
    xw[2 * a + 1] = fin ? (x[2 * a + 1] - cy) / r : 0.0;
  }
  std::vector<double>& cw = ws.c;
  const double* covw = nullptr;
  if (in.cov) {
    std::copy(in.cov + 4 * a0, in.cov + 4 * a1, cw.begin());
    for (int k = 0; k < 4 * N; ++k)
      if (!std::isfinite(cw[k])) cw[k] = (k % 4 == 0 || k % 4 == 3) ? 1.0 : 0.0;
    covw = cw.data();
  }
  Problem<Conic> p;
  p.model.f0 = 1.0;
  p.N = N; p.x = xw; p.w = ww; p.cov = covw;
  p.prepare(ws);
  Vec<6> u;
  // (the covariance of the estimate itself: before the hyperaccurate correction)
  const int col = rec_stride == kRecHyper ? R_UN0 : R_UN;
  for (int k = 0; k < 6; ++k) u[k] = rec[col + k];
  double* q = ws.q.data();
  p.vu(u, q);
  for (int a = 0; a < N; ++a) q[a] = q[a] > 0 ? 1.0 / q[a] : 0.0;
  const Mat<6> proj = tangent_projector<6>(u);
  Mat<6> m = matmul<6>(proj, matmul<6>(p.moment(q), proj));
  symmetrize<6>(m);
  Mat<6> c;
  if (!pinv_rank<6>(m, Conic::dof, c)) return;
  const Mat<6> k = conic_similarity_matrix(cx, cy, r, in.f0);
  Vec<6> ku = matvec<6>(k, u);
  const double nku = norm<6>(ku);
  for (auto& v : ku) v /= nku;
  Mat<6> jac = matmul<6>(tangent_projector<6>(ku), k);
  for (auto& v : jac) v /= nku;
  Mat<6> res = matmul<6>(jac, matmul<6>(c, transpose<6>(jac)));
  // (u' is in radius-1 coordinates: the NumPy path's scale^2 and f0^2 factors cancel to 1/rms^2)
  for (int t = 0; t < 36; ++t) co[t] = res[t] / (r * r) / wfac;
}


// The residuals of problem i as fit_one_conic computes them (bitwise: the same points in
// normalized coordinates, the same u' and orientation, store_residuals), from its outputs
// rec and ints, for fits run without keeping them (ConicOutput::resid = nullptr)
inline void conic_residuals_one(std::int64_t i, const ConicInput& in, const double* rec_all,
                                int rec_stride, const std::int64_t* ints_all, double* out,
                                Workspace& ws) {
  const std::int64_t a0 = in.offsets[i], a1 = in.offsets[i + 1];
  const int N = static_cast<int>(a1 - a0);
  double* r_out = out + a0;
  const std::int64_t* ints = ints_all + kInts * i;
  if (ints[I_STATUS] >= TOO_FEW_POINTS) {
    for (int a = 0; a < N; ++a) r_out[a] = kNaN;
    return;
  }
  const double* rec = rec_all + rec_stride * i;
  const double* x = in.x + 2 * a0;
  const double* w = in.w ? in.w + a0 : nullptr;
  const double* cov = in.cov ? in.cov + 4 * a0 : nullptr;
  const bool unit = !w && !cov;
  const double cx = rec[R_NORM], cy = rec[R_NORM + 1], r_eff = rec[R_NORM + 2];
  const double wfac = rec[R_WFAC];
  ws.reserve<Conic>(N);
  double* xw = ws.x.data();
  double* ww = ws.w.data();
  const double ir = 1.0 / r_eff;
  if (unit) {
    std::fill(ww, ww + N, 1.0);
    for (int a = 0; a < N; ++a) { xw[2 * a] = (x[2 * a] - cx) * ir; xw[2 * a + 1] = (x[2 * a + 1] - cy) * ir; }
  } else {
    const int e = wfac != 1.0 ? std::ilogb(wfac) : 0;
    for (int a = 0; a < N; ++a) {
      const double xa = x[2 * a], ya = x[2 * a + 1];
      const bool fin = std::isfinite(xa) && std::isfinite(ya);
      const double wa = w ? w[a] : 1.0;
      ww[a] = e != 0 ? std::ldexp(wa, -e) : wa;
      xw[2 * a] = ((fin ? xa : 0.0) - cx) * ir;
      xw[2 * a + 1] = ((fin ? ya : 0.0) - cy) * ir;
    }
  }
  const double* covw = nullptr;
  if (cov) {
    std::vector<double>& cw = ws.c;
    for (int a = 0; a < N; ++a)
      for (int k = 0; k < 4; ++k)
        cw[4 * a + k] = std::isfinite(cov[4 * a + k]) ? cov[4 * a + k] : (k == 0 || k == 3 ? 1.0 : 0.0);
    covw = cw.data();
  }
  Problem<Conic> p;
  p.model.f0 = 1.0;
  p.N = N; p.x = xw; p.w = ww; p.cov = covw; p.wscale = wfac;
  p.prepare_lazy(ws);
  const double flip = (ints[I_FLAGS] & F_FLIPPED) ? -1.0 : 1.0;
  Vec<6> u;  // the method's estimate
  for (int k = 0; k < 6; ++k) u[k] = rec[R_UN + k] * flip;
  double* s = ws.s.data();
  p.sampson(u, s);
  store_residuals(x, N, s, r_eff, flip, unit, r_out);
}

}  // namespace geomfit
