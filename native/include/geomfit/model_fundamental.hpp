// The fundamental-matrix model (docs/math.md §2; Kanatani & Sugaya 2007, "Extended FNS for
// constrained parameter estimation", sec. 5.1): a correspondence x = (x, y, x', y') gives
// xi = p ⊗ p' with p = (x, y, f0), p' = (x', y', f0) (row-major u = F11 .. F33), one
// internal constraint det F = 0 whose gradient is the cofactor vector.  The C++ mirror of
// src/geomfit/models/fundamental.py.
#pragma once

#include <algorithm>
#include <cmath>

#include "linalg.hpp"

namespace geomfit {

struct Fundamental {
  static constexpr int n = 9;           // parameters
  static constexpr int d = 4;           // point dimension (x, y, x', y')
  static constexpr int dof = 7;         // n - 1 - constraints
  static constexpr int min_points = 8;
  static constexpr int K = 11;          // V0[xi] = sum_k phi_k B_k for identity point covariance
  double f0 = 1.0;

  void embed(const double* x, double* xi) const {
    const double p[3] = {x[0], x[1], f0}, q[3] = {x[2], x[3], f0};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) xi[3 * i + j] = p[i] * q[j];
  }
  // rows of T^T: d xi / dx = e_0 ⊗ p', d xi / dy = e_1 ⊗ p', d xi / dx' = p ⊗ e_0,
  // d xi / dy' = p ⊗ e_1
  void jac_rows(const double* x, double* t) const {
    for (int k = 0; k < 4 * 9; ++k) t[k] = 0.0;
    const double p[3] = {x[0], x[1], f0}, q[3] = {x[2], x[3], f0};
    for (int j = 0; j < 3; ++j) { t[0 * 9 + j] = q[j]; t[1 * 9 + 3 + j] = q[j]; }
    for (int i = 0; i < 3; ++i) { t[2 * 9 + 3 * i] = p[i]; t[3 * 9 + 3 * i + 1] = p[i]; }
  }
  // T^T u = (a1, a2, b1, b2) with a = F p', b = F^T p (without forming T)
  void jac_rows_dot(const double* x, const Vec<n>& u, double* tu) const {
    const double X = x[0], Y = x[1], Xp = x[2], Yp = x[3];
    tu[0] = u[0] * Xp + u[1] * Yp + f0 * u[2];
    tu[1] = u[3] * Xp + u[4] * Yp + f0 * u[5];
    tu[2] = u[0] * X + u[3] * Y + f0 * u[6];
    tu[3] = u[1] * X + u[4] * Y + f0 * u[7];
  }
  // phi = (x^2, xy, y^2, f0 x, f0 y, f0^2, x'^2, x'y', y'^2, f0 x', f0 y')
  void phi(const double* x, double* ph) const {
    const double a = x[0], b = x[1], c = x[2], e = x[3];
    ph[0] = a * a; ph[1] = a * b; ph[2] = b * b; ph[3] = f0 * a; ph[4] = f0 * b;
    ph[5] = f0 * f0; ph[6] = c * c; ph[7] = c * e; ph[8] = e * e; ph[9] = f0 * c;
    ph[10] = f0 * e;
  }
  // sum_k s_k B_k = E ⊗ S' + S ⊗ E (E = diag(1, 1, 0)) with S = sum c p p^T from s[0..5]
  // and S' = sum c p' p'^T from s[6..10] and s[5] (models/fundamental.py v0_sum)
  static Mat<n> basis_sum(const double* s) {
    const double S[9] = {s[0], s[1], s[3], s[1], s[2], s[4], s[3], s[4], s[5]};
    const double Sp[9] = {s[6], s[7], s[9], s[7], s[8], s[10], s[9], s[10], s[5]};
    Mat<n> v = zeros<n>();
    for (int i = 0; i < 2; ++i)  // E ⊗ S': block (i, i) = S'
      for (int k = 0; k < 3; ++k)
        for (int l = 0; l < 3; ++l) v[(3 * i + k) * n + 3 * i + l] += Sp[3 * k + l];
    for (int k = 0; k < 2; ++k)  // S ⊗ E: entries (3i + k, 3j + k) = S_ij
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) v[(3 * i + k) * n + 3 * j + k] += S[3 * i + j];
    return v;
  }
  // e = 0: xi is bilinear in the independently perturbed x and x'
  static Vec<n> second_order(const double*) { Vec<n> e; e.fill(0.0); return e; }
  // entry of largest magnitude positive (the first of equal magnitudes, as np.argmax)
  static void canonical_sign(Vec<n>& u) {
    int big = 0;
    for (int i = 1; i < n; ++i) if (std::fabs(u[i]) > std::fabs(u[big])) big = i;
    if (u[big] < 0) for (auto& v : u) v = -v;
  }
};

// Cofactor vector grad det F (Kanatani & Sugaya 2007, eq. 35): entry k is
// u[A_k] u[B_k] - u[C_k] u[D_k] (models/fundamental.py cofactor); (cof, u) = 3 det F
inline Vec<9> cofactor(const Vec<9>& u) {
  static constexpr int A[9] = {4, 5, 3, 7, 8, 6, 1, 2, 0};
  static constexpr int B[9] = {8, 6, 7, 2, 0, 1, 5, 3, 4};
  static constexpr int C[9] = {7, 8, 6, 1, 2, 0, 4, 5, 3};
  static constexpr int D[9] = {5, 3, 4, 8, 6, 7, 2, 0, 1};
  Vec<9> c;
  for (int k = 0; k < 9; ++k) c[k] = u[A[k]] * u[B[k]] - u[C[k]] * u[D[k]];
  return c;
}
// det F from the cofactors of its first row
inline double det_from_cofactor(const Vec<9>& u, const Vec<9>& cof) {
  return cof[0] * u[0] + cof[1] * u[1] + cof[2] * u[2];
}

// The similarity normalization of a correspondence set (FundamentalModel.similarity_normalize):
// each image translated to its weighted centroid, both scaled by one factor so that the RMS
// distance to the centroids over both images is 1 (f0 = 1; the NumPy path uses RMS f0 with
// f0, the same u).  One common scale keeps an isotropic noise model isotropic, so the
// Sampson error transforms exactly: J = r^2 J'.  `c` (4): the centroids; `rms`: the scale.
// The squares are summed directly when the spread is moderate, else on d / max|d|.
inline void fundamental_normalization(const double* x, const double* w, int N, double c[4],
                                      double& rms) {
  double sw = 0.0, s[4] = {0, 0, 0, 0};
  for (int a = 0; a < N; ++a) {
    if (!(w[a] > 0)) continue;
    sw += w[a];
    for (int k = 0; k < 4; ++k) s[k] += w[a] * x[4 * a + k];
  }
  const double sws = sw > 0 ? sw : 1.0;
  for (int k = 0; k < 4; ++k) c[k] = s[k] / sws;
  double dmax = 0.0, r2 = 0.0;
  for (int a = 0; a < N; ++a) {
    if (!(w[a] > 0)) continue;
    double q = 0.0;
    for (int k = 0; k < 4; ++k) {
      const double dk = x[4 * a + k] - c[k];
      dmax = std::max(dmax, std::fabs(dk));
      q += dk * dk;
    }
    r2 += w[a] * q;
  }
  if (dmax > 1e-140 && dmax < 1e140 && std::isfinite(r2)) { rms = std::sqrt(r2 / (2 * sws)); return; }
  const double dm = dmax > 0 ? dmax : 1.0;
  r2 = 0.0;
  for (int a = 0; a < N; ++a) {
    if (!(w[a] > 0)) continue;
    double q = 0.0;
    for (int k = 0; k < 4; ++k) { const double dk = (x[4 * a + k] - c[k]) / dm; q += dk * dk; }
    r2 += w[a] * q;
  }
  rms = dmax * std::sqrt(r2 / (2 * sws));
}

// u in the user's coordinates (f0 = f0u) from u' fitted to x' = (x - c) / rms (f0 = 1):
// F = H1^T F' H2 with H_i p_user ∝ p'_i, H_i ∝ [[1, 0, -cx_i/f0u], [0, 1, -cy_i/f0u],
// [0, 0, rms/f0u]], each scaled by its largest entry so that nothing overflows.  Not
// normalized.
inline Vec<9> fundamental_to_user(const Vec<9>& un, const double c[4], double rms, double f0u) {
  double d[2], a[2], b[2], g[2];  // H_i = [[d, 0, a], [0, d, b], [0, 0, g]]
  for (int im = 0; im < 2; ++im) {
    const double ai = -c[2 * im] / f0u, bi = -c[2 * im + 1] / f0u, gi = rms / f0u;
    double big = std::max({1.0, std::fabs(ai), std::fabs(bi), std::fabs(gi)});
    if (!std::isfinite(big)) big = 1.0;
    d[im] = 1.0 / big; a[im] = ai / big; b[im] = bi / big; g[im] = gi / big;
  }
  // G = F' H2
  double gm[9];
  for (int i = 0; i < 3; ++i) {
    gm[3 * i] = d[1] * un[3 * i];
    gm[3 * i + 1] = d[1] * un[3 * i + 1];
    gm[3 * i + 2] = a[1] * un[3 * i] + b[1] * un[3 * i + 1] + g[1] * un[3 * i + 2];
  }
  // F = H1^T G
  Vec<9> u;
  for (int j = 0; j < 3; ++j) {
    u[j] = d[0] * gm[j];
    u[3 + j] = d[0] * gm[3 + j];
    u[6 + j] = a[0] * gm[j] + b[0] * gm[3 + j] + g[0] * gm[6 + j];
  }
  return u;
}

// The inverse map of fundamental_to_user: u' ∝ H1^-T F H2^-1 (not normalized) from the user's
// u, formed from the inverses H_i^-1 = [[1/d, 0, -a/(d g)], [0, 1/d, -b/(d g)], [0, 0, 1/g]]
// directly: at extreme scales (entries of K spanning 1e-100 .. 1) Gaussian elimination on
// K loses the small entries of u (an EFNS start at data scale 1e50 then converged elsewhere)
inline Vec<9> fundamental_from_user(const Vec<9>& u, const double c[4], double rms, double f0u) {
  double hi[2][9];
  for (int im = 0; im < 2; ++im) {
    const double ai = -c[2 * im] / f0u, bi = -c[2 * im + 1] / f0u, gi = rms / f0u;
    double big = std::max({1.0, std::fabs(ai), std::fabs(bi), std::fabs(gi)});
    if (!std::isfinite(big)) big = 1.0;
    const double d = 1.0 / big, a = ai / big, b = bi / big, g = gi / big;
    const double h[9] = {1.0 / d, 0.0, -a / (d * g), 0.0, 1.0 / d, -b / (d * g), 0.0, 0.0, 1.0 / g};
    for (int k = 0; k < 9; ++k) hi[im][k] = h[k];
  }
  // G = F Hinv2, then u' = Hinv1^T G
  double gm[9];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double acc = 0.0;
      for (int k = 0; k < 3; ++k) acc += u[3 * i + k] * hi[1][3 * k + j];
      gm[3 * i + j] = acc;
    }
  Vec<9> out;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double acc = 0.0;
      for (int k = 0; k < 3; ++k) acc += hi[0][3 * k + i] * gm[3 * k + j];
      out[3 * i + j] = acc;
    }
  return out;
}

// the linear map K (row-major) with u ∝ K u'
inline Mat<9> fundamental_similarity_matrix(const double c[4], double rms, double f0u) {
  Mat<9> k;
  for (int j = 0; j < 9; ++j) {
    Vec<9> e; e.fill(0.0); e[j] = 1.0;
    const Vec<9> col = fundamental_to_user(e, c, rms, f0u);
    for (int i = 0; i < 9; ++i) k[i * 9 + j] = col[i];
  }
  return k;
}

// Singular value decomposition of a 3 x 3 matrix (row-major) by one-sided Jacobi
// rotations (Hestenes): A V has orthogonal columns, s their norms (descending), U their
// directions (a zero singular value: the third column of U is u1 x u2).  Relative
// accuracy, no squaring of A.  False for non-finite input.
inline bool svd3(const double* a_in, double* U, double* s, double* V) {
  double a[9], v[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  for (int k = 0; k < 9; ++k) { a[k] = a_in[k]; if (!std::isfinite(a[k])) return false; }
  for (int sweep = 0; sweep < 40; ++sweep) {
    bool rotated = false;
    for (int p = 0; p < 2; ++p)
      for (int q = p + 1; q < 3; ++q) {
        double al = 0, be = 0, ga = 0;
        for (int i = 0; i < 3; ++i) {
          al += a[3 * i + p] * a[3 * i + p];
          be += a[3 * i + q] * a[3 * i + q];
          ga += a[3 * i + p] * a[3 * i + q];
        }
        if (ga == 0.0 || std::fabs(ga) <= 1e-17 * std::sqrt(al * be)) continue;
        rotated = true;
        const double zeta = (be - al) / (2.0 * ga);
        const double t = (zeta >= 0 ? 1.0 : -1.0) / (std::fabs(zeta) + std::sqrt(1.0 + zeta * zeta));
        const double cs = 1.0 / std::sqrt(1.0 + t * t), sn = cs * t;
        for (int i = 0; i < 3; ++i) {
          const double ap = a[3 * i + p], aq = a[3 * i + q];
          a[3 * i + p] = cs * ap - sn * aq;
          a[3 * i + q] = sn * ap + cs * aq;
          const double vp = v[3 * i + p], vq = v[3 * i + q];
          v[3 * i + p] = cs * vp - sn * vq;
          v[3 * i + q] = sn * vp + cs * vq;
        }
      }
    if (!rotated) break;
  }
  double sv[3];
  for (int j = 0; j < 3; ++j)
    sv[j] = std::sqrt(a[j] * a[j] + a[3 + j] * a[3 + j] + a[6 + j] * a[6 + j]);
  int idx[3] = {0, 1, 2};
  std::sort(idx, idx + 3, [&](int x, int y) { return sv[x] > sv[y]; });
  for (int jj = 0; jj < 3; ++jj) {
    const int j = idx[jj];
    s[jj] = sv[j];
    for (int i = 0; i < 3; ++i) {
      V[3 * i + jj] = v[3 * i + j];
      U[3 * i + jj] = sv[j] > 0 ? a[3 * i + j] / sv[j] : 0.0;
    }
  }
  for (int jj = 1; jj < 3; ++jj) {
    if (s[jj] > 0) continue;  // complete U: a zero singular value
    if (jj == 1) {  // rank <= 1: any unit vector orthogonal to u1
      const double x0 = U[0], x1 = U[3], x2 = U[6];
      double e[3] = {0, 0, 0};
      e[std::fabs(x0) < std::fabs(x1) ? (std::fabs(x0) < std::fabs(x2) ? 0 : 2) : (std::fabs(x1) < std::fabs(x2) ? 1 : 2)] = 1.0;
      double c0 = x1 * e[2] - x2 * e[1], c1 = x2 * e[0] - x0 * e[2], c2 = x0 * e[1] - x1 * e[0];
      const double nr = std::sqrt(c0 * c0 + c1 * c1 + c2 * c2);
      U[1] = nr > 0 ? c0 / nr : 0; U[4] = nr > 0 ? c1 / nr : 0; U[7] = nr > 0 ? c2 / nr : 0;
    } else {
      U[2] = U[3] * U[7] - U[6] * U[4];
      U[5] = U[6] * U[1] - U[0] * U[7];
      U[8] = U[0] * U[4] - U[3] * U[1];
    }
  }
  return true;
}

// The nearest rank-2 F in the Frobenius norm: its smallest singular value zeroed, unit,
// signed like u (corrections_fundamental.svd_correction); NaN in, NaN out.
inline Vec<9> svd_correction(const Vec<9>& u) {
  Vec<9> out;
  if (!all_finite<9>(u)) { out.fill(kNaN); return out; }
  double U[9], s[3], V[9];
  if (!svd3(u.data(), U, s, V)) { out.fill(kNaN); return out; }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      out[3 * i + j] = s[0] * U[3 * i] * V[3 * j] + s[1] * U[3 * i + 1] * V[3 * j + 1];
  normalize<9>(out);
  const double sg = dot<9>(out, u);
  if (sg < 0) for (auto& v : out) v = -v;
  return out;
}

}  // namespace geomfit
