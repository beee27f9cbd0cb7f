// Minimal solvers and the cheap sample tests of the native consensus loop (the C++ mirror
// of src/geomfit/solvers): the fundamental matrix through 7 correspondences (up to three
// real roots of the cubic det(s F1 + t F2) = 0) or 8 (linear, SVD rank-2 correction), the
// conic through 5 points; repeated / collinear sample points.  Every solver works on its
// sample similarity-normalized (centroid, RMS distance 1) and maps the candidates back to
// the coordinates the sample was given in.
#pragma once

#include <algorithm>
#include <cmath>

#include "../conic_fit.hpp"
#include "../linalg.hpp"
#include "../model_conic.hpp"
#include "../model_fundamental.hpp"

namespace geomfit {
namespace robust {

//: solvers/checks.py REPEAT_RTOL, COLLINEAR_SIN; solvers/conic5.py DEGENERATE_CONIC_RTOL
constexpr double kRepeatRtol = 1e-9;
constexpr double kCollinearSin = 1e-6;
constexpr double kDegenerateConicRtol = 1e-9;
//: a pivot of the elimination below this times the first: the rows are not independent
constexpr double kPivotRtol = 1e-10;

// Null space of an R x C system (R < C) by Gauss-Jordan elimination with full pivoting
// (solvers/fundamental7.py _null_space_7x9): the C - R null vectors (rows of `z`,
// unit-free), false where a pivot falls below kPivotRtol times the first.  Rows are swapped,
// columns only renamed (piv[k]: the pivot column of row k).
template <int R, int C> inline bool null_space(double (&a)[R][C], double (&z)[C - R][C]) {
  bool used[C] = {};
  int piv[R];
  double piv0 = 0.0;
  for (int k = 0; k < R; ++k) {
    int bi = k, bj = 0;
    double big = -1.0;
    for (int i = k; i < R; ++i)
      for (int j = 0; j < C; ++j) {
        const double v = std::fabs(a[i][j]);
        if (!used[j] && v > big) { big = v; bi = i; bj = j; }
      }
    if (bi != k) for (int j = 0; j < C; ++j) std::swap(a[k][j], a[bi][j]);
    const double pv = a[k][bj];
    if (k == 0) piv0 = std::fabs(pv);
    if (!(std::fabs(pv) > kPivotRtol * piv0) || !(piv0 > 0) || !std::isfinite(pv)) return false;
    used[bj] = true;
    piv[k] = bj;
    const double ip = 1.0 / pv;
    for (int j = 0; j < C; ++j) a[k][j] *= ip;
    for (int i = 0; i < R; ++i) {
      if (i == k) continue;
      const double f = a[i][bj];
      for (int j = 0; j < C; ++j) a[i][j] -= f * a[k][j];
    }
  }
  // the free columns, in increasing order: null vector f has 1 there, -a[k][free] at piv[k]
  int f = 0;
  for (int j = 0; j < C; ++j) {
    if (used[j]) continue;
    for (int q = 0; q < C; ++q) z[f][q] = 0.0;
    z[f][j] = 1.0;
    for (int k = 0; k < R; ++k) z[f][piv[k]] = -a[k][j];
    ++f;
  }
  return true;
}

// Real roots of the monic cubic x^3 + c0 x^2 + c1 x + c2 (solvers/fundamental7.py
// _cubic_real_roots: Cardano for one real root, the trigonometric form for three, then two
// Newton steps); returns their number (1 or 3; 0 for non-finite coefficients)
inline int cubic_real_roots(double a, double b, double d, double* x) {
  if (!(std::isfinite(a) && std::isfinite(b) && std::isfinite(d))) return 0;
  const double shift = a / 3.0;
  const double pp = b - a * a / 3.0;
  const double qq = 2.0 * a * a * a / 27.0 - a * b / 3.0 + d;
  const double disc = (qq / 2.0) * (qq / 2.0) + (pp / 3.0) * (pp / 3.0) * (pp / 3.0);
  int m;
  if (disc > 0) {
    const double sq = std::sqrt(disc);
    x[0] = std::cbrt(-qq / 2.0 + sq) + std::cbrt(-qq / 2.0 - sq) - shift;
    m = 1;
  } else {
    const double rad = std::sqrt(std::max(-pp / 3.0, 0.0));
    const double arg = rad > 0 ? std::clamp(-qq / (2.0 * rad * rad * rad), -1.0, 1.0) : 0.0;
    const double phi = std::acos(arg) / 3.0;
    for (int k = 0; k < 3; ++k) x[k] = 2.0 * rad * std::cos(phi - k * (2.0 * M_PI / 3.0)) - shift;
    m = 3;
  }
  int out = 0;
  for (int k = 0; k < m; ++k) {
    double r = x[k];
    for (int it = 0; it < 2; ++it) {
      const double f = ((r + a) * r + b) * r + d;
      const double g = (3.0 * r + 2.0 * a) * r + b;
      if (g != 0) {
        const double st = f / g;
        if (std::isfinite(st)) r -= st;
      }
    }
    if (std::isfinite(r)) x[out++] = r;
  }
  return out;
}

inline double det3(const double* f) {
  return f[0] * (f[4] * f[8] - f[5] * f[7]) - f[1] * (f[3] * f[8] - f[5] * f[6]) +
         f[2] * (f[3] * f[7] - f[4] * f[6]);
}

// extent of k-dimensional points (s of them, stride `stride`, first coordinate at `off`):
// the largest coordinate range (1e-300 where it is 0 or not finite)
inline double sample_extent(const double* p, int s, int stride, int off, int k) {
  double ext = 0.0;
  for (int c = 0; c < k; ++c) {
    double lo = p[off + c], hi = lo;
    for (int i = 1; i < s; ++i) { lo = std::min(lo, p[stride * i + off + c]); hi = std::max(hi, p[stride * i + off + c]); }
    ext = std::max(ext, hi - lo);
  }
  return std::isfinite(ext) && ext > 0 ? ext : 1e-300;
}

// two of the s points coincide (closer than kRepeatRtol times the sample's extent;
// solvers.repeated_points)
inline bool repeated(const double* p, int s, int stride, int off, int k) {
  const double tol = kRepeatRtol * sample_extent(p, s, stride, off, k);
  for (int i = 0; i < s; ++i)
    for (int j = i + 1; j < s; ++j) {
      double dist = 0.0;
      for (int c = 0; c < k; ++c) dist = std::max(dist, std::fabs(p[stride * i + off + c] - p[stride * j + off + c]));
      if (dist <= tol) return true;
    }
  return false;
}

// some three of the s planar points are collinear (solvers.collinear_triples)
inline bool collinear(const double* p, int s) {
  const double ie = 1.0 / sample_extent(p, s, 2, 0, 2);
  for (int i = 0; i < s; ++i)
    for (int j = i + 1; j < s; ++j)
      for (int k = j + 1; k < s; ++k) {
        const double abx = (p[2 * j] - p[2 * i]) * ie, aby = (p[2 * j + 1] - p[2 * i + 1]) * ie;
        const double acx = (p[2 * k] - p[2 * i]) * ie, acy = (p[2 * k + 1] - p[2 * i + 1]) * ie;
        const double bcx = acx - abx, bcy = acy - aby;
        const double cross = abx * acy - aby * acx;
        // |cross| <= sin * max(|ab||ac|, |ab||bc|, |ac||bc|), squared (no square roots;
        // coordinates divided by the extent: the fourth powers neither overflow nor underflow)
        const double lab = abx * abx + aby * aby, lac = acx * acx + acy * acy, lbc = bcx * bcx + bcy * bcy;
        const double longest2 = std::max(std::max(lab * lac, lab * lbc), lac * lbc);
        if (cross * cross <= kCollinearSin * kCollinearSin * longest2) return true;
      }
  return false;
}

// Fundamental matrices through s = 7 (up to 3) or 8 (one) correspondences p (s x 4) in the
// loop's coordinates (f0 = 1; the problem's points similarity-normalized as a whole, so the
// system's entries are O(1) and the sample is not normalized again, unlike
// solvers.fundamental_seven_point); returns the number of candidates written to `out` (unit)
inline int solve_fundamental(const double* p, int s, Vec<9>* out) {
  auto row = [&](int i, double* r) {
    const double X = p[4 * i], Y = p[4 * i + 1], Xp = p[4 * i + 2], Yp = p[4 * i + 3];
    r[0] = X * Xp; r[1] = X * Yp; r[2] = X;
    r[3] = Y * Xp; r[4] = Y * Yp; r[5] = Y;
    r[6] = Xp; r[7] = Yp; r[8] = 1.0;
  };
  int m = 0;
  Vec<9> un[3];
  if (s == 7) {
    double a[7][9], z[2][9];
    for (int i = 0; i < 7; ++i) row(i, a[i]);
    if (!null_space<7, 9>(a, z)) return 0;
    Vec<9> f1, f2;
    for (int k = 0; k < 9; ++k) { f1[k] = z[0][k]; f2[k] = z[1][k]; }
    if (!normalize<9>(f1) || !normalize<9>(f2)) return 0;
    // det(s F1 + t F2) = c3 s^3 + c2 s^2 t + c1 s t^2 + c0 t^3 from (s, t) = (1, 0), (0, 1),
    // (1, 1), (1, -1)
    double fs[9], fd[9];
    for (int k = 0; k < 9; ++k) { fs[k] = f1[k] + f2[k]; fd[k] = f1[k] - f2[k]; }
    const double c3 = det3(f1.data()), c0 = det3(f2.data()), v2 = det3(fs), v3 = det3(fd);
    const double c1 = 0.5 * (v2 + v3) - c3, c2 = 0.5 * (v2 - v3) - c0;
    const bool use_s = std::fabs(c3) >= std::fabs(c0);  // lam = s / t, else t / s
    const double poly[4] = {use_s ? c3 : c0, use_s ? c2 : c1, use_s ? c1 : c2, use_s ? c0 : c3};
    const double lead = poly[0] != 0 ? poly[0] : 1.0;
    double lam[3];
    const int nr = cubic_real_roots(poly[1] / lead, poly[2] / lead, poly[3] / lead, lam);
    for (int r = 0; r < nr; ++r) {
      Vec<9> f;
      for (int k = 0; k < 9; ++k) f[k] = use_s ? lam[r] * f1[k] + f2[k] : f1[k] + lam[r] * f2[k];
      if (normalize<9>(f) && all_finite<9>(f)) un[m++] = f;
    }
  } else {
    double a[8][9], z[1][9];
    for (int i = 0; i < 8; ++i) row(i, a[i]);
    if (!null_space<8, 9>(a, z)) return 0;
    Vec<9> f;
    for (int k = 0; k < 9; ++k) f[k] = z[0][k];
    if (!normalize<9>(f)) return 0;
    f = svd_correction(f);
    if (all_finite<9>(f)) un[m++] = f;
  }
  for (int r = 0; r < m; ++r) out[r] = un[r];
  return m;
}

// The conic through 5 points p (5 x 2) in the loop's coordinates (f0 = 1): 0 or 1
// candidates (none for a rank-deficient system or a line pair, |det C| <= 1e-9 in the
// sample's normalized coordinates; solvers/conic5.py)
inline int solve_conic(const double* p, Vec<6>* out) {
  double sx = 0.0, sy = 0.0, w[5] = {1, 1, 1, 1, 1};
  for (int i = 0; i < 5; ++i) { sx += p[2 * i]; sy += p[2 * i + 1]; }
  double cx, cy, rms;
  conic_normalization(p, w, 5, 5.0, sx, sy, cx, cy, rms, false);
  if (!(rms > 0) || !std::isfinite(rms)) return 0;
  const double ir = 1.0 / rms;
  double a[5][6], z[1][6];
  for (int i = 0; i < 5; ++i) {
    const double X = (p[2 * i] - cx) * ir, Y = (p[2 * i + 1] - cy) * ir;
    a[i][0] = X * X; a[i][1] = 2 * X * Y; a[i][2] = Y * Y; a[i][3] = 2 * X; a[i][4] = 2 * Y; a[i][5] = 1.0;
  }
  if (!null_space<5, 6>(a, z)) return 0;
  Vec<6> un;
  for (int k = 0; k < 6; ++k) un[k] = z[0][k];
  if (!normalize<6>(un)) return 0;
  const double cm[9] = {un[0], un[1], un[3], un[1], un[2], un[4], un[3], un[4], un[5]};
  if (!(std::fabs(det3(cm)) > kDegenerateConicRtol)) return 0;
  Vec<6> u = conic_to_user(un, cx, cy, rms, 1.0);
  if (!normalize<6>(u) || !all_finite<6>(u)) return 0;
  out[0] = u;
  return 1;
}

}  // namespace robust
}  // namespace geomfit
