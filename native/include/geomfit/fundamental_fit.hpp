// The whole fit of one fundamental-matrix problem, as geomfit.fit_fundamental does it on the
// NumPy path (src/geomfit/two_view.py, fit.py): input checks -> weights rescaled by a power
// of two where needed -> the similarity normalization (each image to its centroid, one
// common scale: RMS distance 1, f0 = 1) -> the method -> the degeneracy test -> the rank-2
// post-step of unconstrained methods (SVD or optimal correction, in the frame the method
// ran in) -> u in the user's coordinates, Sampson residuals, J, sigma -> a self-check that
// the returned u reproduces the residuals in the user's coordinates -> the planar test
// (a homography explains the correspondences as well as any F: DEGENERATE).
#pragma once

#include <cmath>
#include <cstdint>

#include "conic_fit.hpp"
#include "methods/efns.hpp"
#include "methods/registry.hpp"
#include "model_fundamental.hpp"

namespace geomfit {

// Method identifiers of the fundamental kernel (src/geomfit/_native.py, _FUND_METHOD_IDS)
enum FundMethodId : int {
  FM_LS = 0, FM_TAUBIN = 1, FM_HYPER_LS = 2, FM_FNS = 3, FM_HEIV = 4, FM_PGN = 5,
  FM_RENORMALIZATION = 6, FM_HYPER_RENORMALIZATION = 7, FM_EFNS = 8, FM_DIRECT = 9,
  FM_COUNT = 10
};
// the rank-2 post-step (two_view._enforce_rank)
enum RankMode : int { RK_NONE = 0, RK_SVD = 1, RK_OPTIMAL = 2 };

//: two_view.PLANAR_RATIO
constexpr double kPlanarRatio = 2.0;
//: fit.SELF_CHECK_RTOL_F: F in the user's coordinates must reproduce the residuals to this
//: fraction of (RMS distance to the centroids + |residual|), the median over the points
//: (the error of x2_h^T F x1_h in pixels grows as the square of the offset)
constexpr double kSelfCheckRtolF = 1e-5;
//: two_view.ZERO_DISPARITY_RTOL: every used correspondence with |x - x'| at most this
//: times the extent of the points: the two images are the same, F is undetermined
constexpr double kZeroDisparityRtol = 1e-9;

struct FundInput {
  const double* x;              // T * 4 (x, y, x', y')
  const std::int64_t* offsets;  // P + 1
  const double* w;              // T or nullptr
  const double* cov;            // T * 16 or nullptr
  const double* u0;             // P * 9 (user coordinates) or nullptr
  double f0;
};

// Per-problem outputs:
//   rec (P, kFRec): u (user coordinates, canonical sign) | u' (normalized, f0 = 1, signed
//       like u) | centroids c1x, c1y, c2x, c2y and the scale | J (pixels^2, user weight
//       units) | sigma | wfac | J_H, the Sampson error of the best homography (pixels^2,
//       user weight units; NaN where the planar test did not run)
//   ints (P, kFInts): status | n_iter | flags (FundFlags) | EFNS iterations
//   resid (T,) signed Sampson distances in pixels (NaN at non-finite points)
constexpr int kFRec = 28, kFInts = 4;
enum FundRecCol : int { FR_U = 0, FR_UN = 9, FR_NORM = 18, FR_COST = 23, FR_SIGMA = 24,
                        FR_WFAC = 25, FR_JH = 26 };
enum FundIntCol : int { FI_STATUS = 0, FI_NITER = 1, FI_FLAGS = 2, FI_EFNS_ITER = 3 };
enum FundFlags : int { FF_UNREPRESENTABLE = 1, FF_WEIGHTS_RESCALED = 2, FF_PLANAR = 4,
                       FF_EFNS_CONVERGED = 8, FF_RECOVERED = 16, FF_EFNS = 32,
                       FF_ZERO_DISPARITY = 64 };

struct FundOptions {
  Options base;          // tol, max_iter, init (generic methods), stabilized, safeguard
  int init = -1;         // efns: 0 ls, 1 taubin, 2 fns; direct: 0 ls, 1 taubin, 2 fns, 3 ls_svd
  double efns_tol = -1;  // efns: < 0 for max(tol, 1e-4)
  bool correct = true;   // efns without safeguards
  int rank = RK_NONE;
  bool planar = true;    // the planar test of fit_fundamental
};

struct FundOutput {
  double* rec;
  std::int64_t* ints;
  double* resid;
};

// (keep_un: u' stays, as the NumPy path keeps u_norm of the problems its planar and
// zero-disparity tests reject)
inline void fund_fill_failed(std::int64_t i, std::int64_t a0, std::int64_t a1, const FundOutput& o,
                             int status, bool keep_un = false) {
  double* r = o.rec + kFRec * i;
  for (int k = 0; k < 9; ++k) { r[FR_U + k] = kNaN; if (!keep_un) r[FR_UN + k] = kNaN; }
  o.ints[kFInts * i + FI_STATUS] = status;
  r[FR_COST] = kNaN;
  r[FR_SIGMA] = kNaN;
  for (std::int64_t a = a0; a < a1; ++a) o.resid[a] = kNaN;
}

// J_H of the best-fitting homography x' ~ H x (two_view.homography_sampson_cost, no
// reweighting) in the problem's coordinates (f0 = 1): H from the DLT (the eigenvector of
// the smallest eigenvalue of sum w (r1 r1^T + r2 r2^T)), then sum_a w_a e_a^T (T_a V0_a
// T_a^T)^-1 e_a with e_a the two DLT residuals and T_a their Jacobian in (x, y, x', y').
// NaN where the decomposition fails.
inline double homography_cost(const Problem<Fundamental>& p) {
  const int N = p.N;
  const double* x = p.x;
  const double* w = p.w;
  // S_c = sum w c p p^T for c = 1, x', y', x'^2 + y'^2 (unique entries of p p^T)
  double s[4][6] = {};
  for (int a = 0; a < N; ++a) {
    const double wa = w[a];
    if (wa == 0.0) continue;
    const double X = x[4 * a], Y = x[4 * a + 1], Xp = x[4 * a + 2], Yp = x[4 * a + 3];
    const double pp[6] = {X * X, X * Y, X, Y * Y, Y, 1.0};
    const double cf[4] = {wa, wa * Xp, wa * Yp, wa * (Xp * Xp + Yp * Yp)};
    for (int c = 0; c < 4; ++c)
      for (int k = 0; k < 6; ++k) s[c][k] += cf[c] * pp[k];
  }
  static constexpr int idx[3][3] = {{0, 1, 2}, {1, 3, 4}, {2, 4, 5}};
  Mat<9> m = zeros<9>();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      const double s1 = s[0][idx[i][j]], sx = s[1][idx[i][j]], sy = s[2][idx[i][j]],
                   sr = s[3][idx[i][j]];
      m[(0 + i) * 9 + 0 + j] = s1;
      m[(3 + i) * 9 + 3 + j] = s1;
      m[(0 + i) * 9 + 6 + j] = -sx;
      m[(6 + i) * 9 + 0 + j] = -sx;
      m[(3 + i) * 9 + 6 + j] = -sy;
      m[(6 + i) * 9 + 3 + j] = -sy;
      m[(6 + i) * 9 + 6 + j] = sr;
    }
  Vec<9> ev; Mat<9> vm;
  if (!eigh<9>(m, ev, vm)) return kNaN;
  double h[9];
  for (int k = 0; k < 9; ++k) h[k] = vm[k * 9 + 0];
  double jh = 0.0;
  for (int a = 0; a < N; ++a) {
    const double wa = w[a];
    if (!(wa > 0)) continue;
    const double X = x[4 * a], Y = x[4 * a + 1], Xp = x[4 * a + 2], Yp = x[4 * a + 3];
    const double hp0 = h[0] * X + h[1] * Y + h[2];
    const double hp1 = h[3] * X + h[4] * Y + h[5];
    const double hp2 = h[6] * X + h[7] * Y + h[8];
    const double e1 = -hp1 + Yp * hp2, e2 = hp0 - Xp * hp2;
    const double t[2][4] = {{-h[3] + Yp * h[6], -h[4] + Yp * h[7], 0.0, hp2},
                            {h[0] - Xp * h[6], h[1] - Xp * h[7], -hp2, 0.0}};
    double s00, s01, s10, s11;
    if (!p.cov) {
      s00 = t[0][0] * t[0][0] + t[0][1] * t[0][1] + hp2 * hp2;
      s11 = t[1][0] * t[1][0] + t[1][1] * t[1][1] + hp2 * hp2;
      s01 = s10 = t[0][0] * t[1][0] + t[0][1] * t[1][1];
    } else {
      const double* c = p.cov + 16 * a;
      double ct[2][4];
      for (int r = 0; r < 2; ++r)
        for (int j = 0; j < 4; ++j) {
          double acc = 0.0;
          for (int k = 0; k < 4; ++k) acc += c[4 * j + k] * t[r][k];
          ct[r][j] = acc;
        }
      double sm[2][2];
      for (int r = 0; r < 2; ++r)
        for (int q = 0; q < 2; ++q) {
          double acc = 0.0;
          for (int j = 0; j < 4; ++j) acc += t[r][j] * ct[q][j];
          sm[r][q] = acc;
        }
      s00 = sm[0][0]; s01 = sm[0][1]; s10 = sm[1][0]; s11 = sm[1][1];
    }
    const double det = s00 * s11 - s01 * s10;
    const double i00 = s11 / det, i01 = -s01 / det, i10 = -s10 / det, i11 = s00 / det;
    if (!(std::isfinite(i00) && std::isfinite(i01) && std::isfinite(i10) && std::isfinite(i11))) continue;
    jh += wa * (e1 * (i00 * e1 + i01 * e2) + e2 * (i10 * e1 + i11 * e2));
  }
  return jh;
}

inline bool fund_invariant(int method) { return method != FM_LS; }

template <class Model>
Output<9> run_fund_method(int method, const Problem<Model>& p, const FundOptions& fo, EfnsExtra& ex,
                          bool& has_extra) {
  has_extra = false;
  switch (method) {
    case FM_LS: return ls(p);
    case FM_TAUBIN: return taubin(p);
    case FM_HYPER_LS: return hyper_ls(p);
    case FM_FNS: return fns(p, fo.base);
    case FM_HEIV: return heiv(p, fo.base);
    case FM_PGN: return pgn(p, fo.base);
    case FM_RENORMALIZATION: return renormalization(p, fo.base);
    case FM_HYPER_RENORMALIZATION: return hyper_renormalization(p, fo.base);
    case FM_EFNS: {
      EfnsOptions eo;
      eo.init = fo.init;
      eo.efns_tol = fo.efns_tol;
      eo.correct = fo.correct;
      has_extra = true;
      return efns(p, fo.base, eo, ex);
    }
    case FM_DIRECT: return direct(p, fo.base, fo.init);
    default: {
      Output<9> out;
      out.u.fill(kNaN);
      out.status = NUMERICAL;
      return out;
    }
  }
}

inline void fit_one_fundamental(std::int64_t i, const FundInput& in, const FundOutput& o, int method,
                                const FundOptions& fo_in, Workspace& ws) {
  const std::int64_t a0 = in.offsets[i], a1 = in.offsets[i + 1];
  const int N = static_cast<int>(a1 - a0);
  const double* x = in.x + 4 * a0;
  const double* w = in.w ? in.w + a0 : nullptr;
  const double* cov = in.cov ? in.cov + 16 * a0 : nullptr;
  double* rec = o.rec + kFRec * i;
  std::int64_t* ints = o.ints + kFInts * i;
  ints[FI_NITER] = 0;
  ints[FI_FLAGS] = 0;
  ints[FI_EFNS_ITER] = 0;
  rec[FR_WFAC] = 1.0;
  rec[FR_JH] = kNaN;
  rec[kFRec - 1] = kNaN;
  for (int k = 0; k < 5; ++k) rec[FR_NORM + k] = kNaN;
  // --- checks fused with the copy into the workspace (xu: the user's coordinates)
  ws.reserve<Fundamental>(N);
  double* xu = ws.xu.data();
  double* xw = ws.x.data();
  double* ww = ws.w.data();
  int used = 0;
  bool nonfin = false;
  double wmax = 0.0;
  double disp = 0.0, lo[4] = {kInf, kInf, kInf, kInf}, hi[4] = {-kInf, -kInf, -kInf, -kInf};
  for (int a = 0; a < N; ++a) {
    bool fin = true;
    for (int k = 0; k < 4; ++k) fin = fin && std::isfinite(x[4 * a + k]);
    double wa = w ? w[a] : 1.0;
    if (!std::isfinite(wa)) { nonfin = true; wa = 0.0; }
    const bool use = wa > 0;
    used += use;
    if (use && !fin) nonfin = true;
    if (use && fin) {  // (the zero-disparity test: disparity and extent of the used points)
      disp = std::max(disp, std::max(std::fabs(x[4 * a] - x[4 * a + 2]), std::fabs(x[4 * a + 1] - x[4 * a + 3])));
      for (int k = 0; k < 4; ++k) { lo[k] = std::min(lo[k], x[4 * a + k]); hi[k] = std::max(hi[k], x[4 * a + k]); }
    }
    if (use && cov) for (int k = 0; k < 16; ++k) if (!std::isfinite(cov[16 * a + k])) nonfin = true;
    ww[a] = wa;
    wmax = std::max(wmax, wa);
    for (int k = 0; k < 4; ++k) xu[4 * a + k] = fin ? x[4 * a + k] : 0.0;
  }
  if (nonfin) return fund_fill_failed(i, a0, a1, o, NON_FINITE);
  if (used < Fundamental::min_points) return fund_fill_failed(i, a0, a1, o, TOO_FEW_POINTS);
  double ext = 0.0;
  for (int k = 0; k < 4; ++k) if (std::isfinite(hi[k] - lo[k])) ext = std::max(ext, hi[k] - lo[k]);
  const bool zero_disparity = disp <= kZeroDisparityRtol * ext;
  double wfac = 1.0;
  if (wmax > 0) {
    int e = 0;
    std::frexp(wmax, &e);
    e -= 1;  // wmax = m 2^e, m in [1, 2)
    if (std::abs(e) > kWeightExp) {
      wfac = std::ldexp(1.0, e);
      for (int a = 0; a < N; ++a) ww[a] = std::ldexp(ww[a], -e);
      ints[FI_FLAGS] |= FF_WEIGHTS_RESCALED;
    }
  }
  rec[FR_WFAC] = wfac;
  const double* covw = nullptr;
  if (cov) {  // (non-finite entries of unused points: those of the identity)
    std::vector<double>& cw = ws.c;
    for (int a = 0; a < N; ++a)
      for (int k = 0; k < 16; ++k)
        cw[16 * a + k] = std::isfinite(cov[16 * a + k]) ? cov[16 * a + k] : (k % 5 == 0 ? 1.0 : 0.0);
    covw = cw.data();
  }
  // --- normalization: x' = (x - c) / rms, f0 = 1
  double c[4], rms;
  fundamental_normalization(xu, ww, N, c, rms);
  const double f0u = in.f0;
  const double r_eff = rms > 0 ? rms : f0u;
  const double ir = 1.0 / r_eff;
  for (int a = 0; a < N; ++a)
    for (int k = 0; k < 4; ++k) xw[4 * a + k] = (xu[4 * a + k] - c[k]) * ir;
  for (int k = 0; k < 4; ++k) rec[FR_NORM + k] = c[k];
  rec[FR_NORM + 4] = r_eff;
  Problem<Fundamental> p;
  p.model.f0 = 1.0;
  p.N = N; p.x = xw; p.w = ww; p.cov = covw; p.wscale = wfac;
  p.prepare_lazy(ws);
  const Mat<9> kmat = fundamental_similarity_matrix(c, r_eff, f0u);
  Mat<9> metric;
  if (method == FM_LS) {
    metric = matmul<9>(transpose<9>(kmat), kmat);
    p.metric = &metric;
  }
  FundOptions fo = fo_in;
  Vec<9> u0n;
  if (in.u0) {  // the start value in normalized coordinates: u' ∝ K^{-1} u0
    Vec<9> u0u;
    for (int q = 0; q < 9; ++q) u0u[q] = in.u0[9 * i + q];
    u0n = fundamental_from_user(u0u, c, r_eff, f0u);  // (H1^-T F H2^-1: exact at any scale)
    if (!normalize<9>(u0n) || !all_finite<9>(u0n)) {
      u0n = u0u;
      if (!solve<9>(kmat, u0n)) u0n.fill(kNaN);
      normalize<9>(u0n);
    }
    fo.base.u0 = u0n.data();
    fo.base.init = Init::Given;
  }
  // --- the method
  EfnsExtra ex;
  bool has_ex = false;
  Output<9> res = run_fund_method(method, p, fo, ex, has_ex);
  ints[FI_NITER] = res.n_iter;
  if (has_ex) {
    ints[FI_FLAGS] |= FF_EFNS | (ex.converged ? FF_EFNS_CONVERGED : 0) | (ex.recovered ? FF_RECOVERED : 0);
    ints[FI_EFNS_ITER] = ex.efns_iter;
  }
  int st = res.status;
  if (!all_finite<9>(res.u) && st < TOO_FEW_POINTS) st = NUMERICAL;
  {  // --- degeneracy: the data must fix u up to scale (second-smallest eigenvalue of M)
    Vec<9> wm; Mat<9> vm;
    if (p.eig_moment(wm, vm)) {
      double lmax = 0.0;
      for (int k = 0; k < 9; ++k) lmax = std::max(lmax, std::fabs(wm[k]));
      if (wm[1] <= kDegeneracyRtol * lmax) st = DEGENERATE;
    }
  }
  if (st >= TOO_FEW_POINTS) {
    if (st == DEGENERATE && zero_disparity) ints[FI_FLAGS] |= FF_ZERO_DISPARITY;
    return fund_fill_failed(i, a0, a1, o, st);
  }
  // --- the rank-2 post-step, in the frame the method ran in; then u, u', residuals, J
  double* s = ws.s.data();
  Vec<9> un = res.u;
  normalize<9>(un);
  Vec<9> uu;  // u in the user's coordinates, canonical sign
  double jn;  // J in pixels^2 (rescaled weight units)
  bool user_frame = fo.rank != RK_NONE && !fund_invariant(method);
  if (!user_frame) {
    if (fo.rank == RK_SVD) un = svd_correction(un);
    else if (fo.rank == RK_OPTIMAL) un = svd_correction(optimal_correction(p, un));
    Vec<9> uraw = fundamental_to_user(un, c, r_eff, f0u);
    normalize<9>(uraw);
    uu = uraw;
    Fundamental::canonical_sign(uu);
    if (dot<9>(uu, uraw) < 0) for (auto& v : un) v = -v;  // u' signed like u
    jn = p.sampson(un, s) * r_eff * r_eff;
    for (int a = 0; a < N; ++a) s[a] *= r_eff;
  } else {  // (ls: the correction in the user's coordinates, with f0, as the NumPy path)
    Vec<9> uraw = fundamental_to_user(un, c, r_eff, f0u);
    normalize<9>(uraw);
    Fundamental::canonical_sign(uraw);
    Problem<Fundamental> pu;
    pu.model.f0 = f0u;
    pu.N = N; pu.x = xu; pu.w = ww; pu.cov = covw; pu.wscale = wfac;
    pu.prepare_lazy(ws);
    Vec<9> uc = fo.rank == RK_SVD ? svd_correction(uraw) : svd_correction(optimal_correction(pu, uraw));
    jn = pu.sampson(uc, s);
    uu = uc;
    Fundamental::canonical_sign(uu);
    if (dot<9>(uu, uc) < 0) for (int a = 0; a < N; ++a) s[a] = -s[a];
    un = uu;  // u' ∝ K^{-1} u
    if (!solve<9>(kmat, un)) un.fill(kNaN);
    normalize<9>(un);
    p.prepare_lazy(ws);  // (pu used the workspace's embedding arrays)
  }
  for (int k = 0; k < 9; ++k) { rec[FR_U + k] = uu[k]; rec[FR_UN + k] = un[k]; }
  double wsum = 0.0;
  for (int a = 0; a < N; ++a) wsum += ww[a];
  rec[FR_COST] = jn * wfac;
  const double dof_n = wsum - Fundamental::dof / wfac;
  rec[FR_SIGMA] = dof_n > 0 ? std::sqrt(std::max(jn, 0.0) / dof_n) : kNaN;
  // --- residuals (NaN at non-finite points) and the self-check in the user's coordinates
  Fundamental user;
  user.f0 = f0u;
  bool rep = all_finite<9>(uu);
  double* rel = ws.tmp.data();
  int nrel = 0;
  const int stride = std::max(1, used / kSelfCheckPoints);
  int seen = 0;
  for (int a = 0; a < N; ++a) {
    bool fin = true;
    for (int k = 0; k < 4; ++k) fin = fin && std::isfinite(x[4 * a + k]);
    double ra = fin ? s[a] : kNaN;  // (s is signed like u)
    if (fin && std::isnan(ra)) ra = kInf;  // (a distance that overflows: inf / inf)
    o.resid[a0 + a] = ra;
    if (!fin || !(ww[a] > 0) || !rep) continue;
    if (seen++ % stride) continue;
    double xi[9], tu[4];
    user.embed(x + 4 * a, xi);
    user.jac_rows_dot(x + 4 * a, uu, tu);
    double q = 0.0;
    if (covw) {
      const double* cv = covw + 16 * a;
      for (int j = 0; j < 4; ++j)
        for (int k = 0; k < 4; ++k) q += tu[j] * cv[4 * j + k] * tu[k];
    } else {
      q = tu[0] * tu[0] + tu[1] * tu[1] + tu[2] * tu[2] + tu[3] * tu[3];
    }
    double r_user = 0.0;
    for (int k = 0; k < 9; ++k) r_user += xi[k] * uu[k];
    r_user /= std::sqrt(q);
    const double e = std::fabs(r_user - ra) / (r_eff + std::fabs(ra));
    rel[nrel++] = std::isnan(e) ? kInf : e;
  }
  if (rep && nrel > 0) {
    std::nth_element(rel, rel + nrel / 2, rel + nrel);
    if (!(rel[nrel / 2] <= kSelfCheckRtolF)) rep = false;
  }
  if (!rep) {
    fund_fill_failed(i, a0, a1, o, NUMERICAL);
    ints[FI_FLAGS] |= FF_UNREPRESENTABLE;
    return;
  }
  // --- the zero-disparity test (two_view._zero_disparity): the two images are the same
  if (zero_disparity) {
    fund_fill_failed(i, a0, a1, o, DEGENERATE, true);
    ints[FI_FLAGS] |= FF_ZERO_DISPARITY;
    return;
  }
  // --- the planar test (two_view._planar_check): J_H < 2 (2N - 8) / (N - 7) J_F, re-tested
  // against the unconstrained FNS minimum of J (the data, not the method, must be at fault)
  if (fo.planar) {
    const double jh = homography_cost(p) * r_eff * r_eff;
    rec[FR_JH] = jh * wfac;
    const double thr = kPlanarRatio * (2 * wsum - 8.0 / wfac) / (wsum - 7.0 / wfac);
    bool bad = jh < thr * jn;
    if (bad) {
      Options ref;  // (fit(model, x, "fns"): its defaults)
      const Output<9> rf = fns(p, ref);
      double jref = kNaN;
      if (rf.status < TOO_FEW_POINTS && all_finite<9>(rf.u)) jref = p.cost(rf.u) * r_eff * r_eff;
      const double jmin = std::isnan(jref) ? jn : (std::isnan(jn) ? jref : std::min(jref, jn));
      bad = jh < thr * jmin;
    }
    if (bad) {
      fund_fill_failed(i, a0, a1, o, DEGENERATE, true);
      ints[FI_FLAGS] |= FF_PLANAR;
      return;
    }
  }
  ints[FI_STATUS] = st;
}

}  // namespace geomfit
