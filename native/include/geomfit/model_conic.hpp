// The conic model (docs/math.md §2.1): xi = (x^2, 2xy, y^2, 2 f0 x, 2 f0 y, f0^2),
// u = (A, B, C, D, E, F).  The C++ mirror of src/geomfit/models/conic.py.
#pragma once

#include <cmath>

#include "linalg.hpp"
#include "simd.hpp"

namespace geomfit {

struct Conic {
  static constexpr int n = 6;           // parameters
  static constexpr int d = 2;           // point dimension
  static constexpr int dof = 5;         // n - 1 - constraints
  static constexpr int min_points = 5;
  static constexpr int K = 6;           // V0[xi] = sum_k phi_k B_k for identity point covariance
  double f0 = 1.0;

  void embed(const double* x, double* xi) const {
    const double px = x[0], py = x[1];
    xi[0] = px * px; xi[1] = 2 * px * py; xi[2] = py * py;
    xi[3] = 2 * f0 * px; xi[4] = 2 * f0 * py; xi[5] = f0 * f0;
  }
  // rows of T^T: d xi / dx and d xi / dy
  void jac_rows(const double* x, double* t) const {
    const double px = x[0], py = x[1];
    t[0] = 2 * px; t[1] = 2 * py; t[2] = 0; t[3] = 2 * f0; t[4] = 0; t[5] = 0;
    t[6] = 0; t[7] = 2 * px; t[8] = 2 * py; t[9] = 0; t[10] = 2 * f0; t[11] = 0;
  }
  // (T^T u) without forming T
  void jac_rows_dot(const double* x, const Vec<n>& u, double* tu) const {
    tu[0] = 2 * (x[0] * u[0] + x[1] * u[1] + f0 * u[3]);
    tu[1] = 2 * (x[0] * u[1] + x[1] * u[2] + f0 * u[4]);
  }
  void phi(const double* x, double* ph) const {
    ph[0] = x[0] * x[0]; ph[1] = x[0] * x[1]; ph[2] = x[1] * x[1];
    ph[3] = f0 * x[0]; ph[4] = f0 * x[1]; ph[5] = f0 * f0;
  }
  // sum_k s_k B_k with V0 = 4 (t1 t1^T + t2 t2^T), t1 = (x, y, 0, f0, 0, 0), t2 = (0, x, y, 0, f0, 0)
  static Mat<n> basis_sum(const double* s) {
    Mat<n> v = zeros<n>();
    auto set = [&](int i, int j, double val) { v[i * n + j] = val; v[j * n + i] = val; };
    set(0, 0, 4 * s[0]); set(0, 1, 4 * s[1]); set(0, 3, 4 * s[3]);
    set(1, 1, 4 * (s[0] + s[2])); set(1, 2, 4 * s[1]); set(1, 3, 4 * s[4]); set(1, 4, 4 * s[3]);
    set(2, 2, 4 * s[2]); set(2, 4, 4 * s[4]); set(3, 3, 4 * s[5]); set(4, 4, 4 * s[5]);
    return v;
  }
  // second-order term e with E[D2 xi] = sigma^2 e: (V11, 2 V12, V22, 0, 0, 0)
  static Vec<n> second_order(const double* cov) {
    if (!cov) return Vec<n>{1.0, 0.0, 1.0, 0.0, 0.0, 0.0};
    return Vec<n>{cov[0], cov[1] + cov[2], cov[3], 0.0, 0.0, 0.0};
  }
  // make A + C > 0 (else the entry of largest magnitude positive): models/conic.py
  static void canonical_sign(Vec<n>& u) {
    const double tr = u[0] + u[2];
    if (std::fabs(tr) > 1e-9 * norm<n>(u)) {
      if (tr < 0) for (auto& v : u) v = -v;
      return;
    }
    int big = 0;
    for (int i = 1; i < n; ++i) if (std::fabs(u[i]) > std::fabs(u[big])) big = i;
    if (u[big] < 0) for (auto& v : u) v = -v;
  }
};

// u in the user's coordinates from u' fitted to x' = (x - c) / s (f0 of the user's model:
// f0u; the normalized model has f0 = 1 and s = rms radius): the conic matrix C = H^T C' H,
// H = [[a, 0, p], [0, a, q], [0, 0, 1]] scaled by its largest entry so that nothing
// overflows (models/conic.py similarity_matrix).
inline Vec<6> conic_to_user(const Vec<6>& un, double cx, double cy, double rms, double f0u) {
  const double s = rms / f0u;  // the NumPy path's scale (normalized radius f0u)
  double big = std::max(1.0, 1.0 / s);
  big = std::max(big, std::max(std::fabs(cx), std::fabs(cy)) / (s * f0u));
  if (!std::isfinite(big)) big = 1.0;
  const double a = 1.0 / (s * big), p = -(cx / f0u) / (s * big), q = -(cy / f0u) / (s * big),
               one = 1.0 / big;
  const double A = un[0], B = un[1], C = un[2], D = un[3], E = un[4], F = un[5];
  Vec<6> u;
  u[0] = a * a * A;
  u[1] = a * a * B;
  u[2] = a * a * C;
  u[3] = a * p * A + a * q * B + a * one * D;
  u[4] = a * p * B + a * q * C + a * one * E;
  u[5] = p * p * A + 2 * p * q * B + q * q * C + 2 * p * one * D + 2 * q * one * E + one * one * F;
  return u;
}

// the linear map K (row-major) with u ∝ K u' (for the covariance's Jacobian)
inline Mat<6> conic_similarity_matrix(double cx, double cy, double rms, double f0u) {
  Mat<6> k;
  for (int j = 0; j < 6; ++j) {
    Vec<6> e{}; e.fill(0.0); e[j] = 1.0;
    const Vec<6> col = conic_to_user(e, cx, cy, rms, f0u);
    for (int i = 0; i < 6; ++i) k[i * 6 + j] = col[i];
  }
  return k;
}

}  // namespace geomfit

namespace geomfit {

// Power sums of a conic problem with identity point covariances, in coordinates with
// f0 = 1: mu(p, q) = sum_a w_a X_a^p Y_a^q (p + q <= D).  Every sum that LS, Taubin,
// HyperLS and the FNS matrices need is a fixed linear combination of them
// (xi_i = C_i X^a_i Y^b_i and V0[xi] = sum_k phi_k B_k with phi_k = X^a_k Y^b_k), so one
// pass of (D+1)(D+2)/2 multiply-adds per point replaces the per-point 6 x 6 products.
template <int D> struct PowerIndex {
  static constexpr int count = (D + 1) * (D + 2) / 2;
  // flat index of (i, j): rows of decreasing length D + 1 - i
  static constexpr int at(int i, int j) { return i * (D + 1) - i * (i - 1) / 2 + j; }
};

// acc[k] += w X^p_k Y^q_k for one point (T = double), or four (T = V4, simd.hpp)
template <int D, class T> inline void add_powers(T X, T Y, T w, T* acc) {
  T px[D + 1], py[D + 1];
  px[0] = w; py[0] = splat<T>(1.0);
  for (int k = 1; k <= D; ++k) { px[k] = px[k - 1] * X; py[k] = py[k - 1] * Y; }
  T* row = acc;
  for (int i = 0; i <= D; ++i) {  // row i holds X^i Y^j, j = 0 .. D - i
    const T wxi = px[i];
    for (int j = 0; j <= D - i; ++j) row[j] += wxi * py[j];
    row += D + 1 - i;
  }
}

// The power sums of degree <= D in four lanes of partial sums (combined in a fixed order)
template <int D> inline void power_sums(const double* x, const double* w, int N, double* out) {
  constexpr int C = PowerIndex<D>::count;
  V4 A[C];
  for (auto& v : A) v = v4(0.0);
  const V4 zero = v4(0.0);
  int a = 0;
  for (; a + 4 <= N; a += 4) {
    const V4 wk = load4(w, a);
    const M4 use = wk != 0.0;  // (a zero weight contributes nothing, even 0 * inf)
    add_powers<D, V4>(select(use, load_x4(x, a), zero), select(use, load_y4(x, a), zero),
                      select(use, wk, zero), A);
  }
  for (int i = 0; i < C; ++i) out[i] = lane_sum(A[i]);
  for (; a < N; ++a) {
    if (w[a] == 0.0) continue;
    double one[C] = {};
    add_powers<D, double>(x[2 * a], x[2 * a + 1], w[a], one);
    for (int i = 0; i < C; ++i) out[i] += one[i];
  }
}

// M = sum w xi xi^T and N_T = sum w V0[xi] of a conic with identity covariances (f0 = 1)
// from its power sums of degree 4
struct ConicSums4 {
  using I4 = PowerIndex<4>;
  double s4[I4::count];
  ConicSums4(const double* x, const double* w, int N) { power_sums<4>(x, w, N, s4); }
  Mat<6> moment() const {
    static constexpr int a_[6] = {2, 1, 0, 1, 0, 0}, b_[6] = {0, 1, 2, 0, 1, 0};
    static constexpr double c_[6] = {1, 2, 1, 2, 2, 1};
    Mat<6> m;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) m[i * 6 + j] = c_[i] * c_[j] * s4[I4::at(a_[i] + a_[j], b_[i] + b_[j])];
    return m;
  }
  Mat<6> vsum() const {  // phi = (X^2, XY, Y^2, X, Y, 1)
    const double ph[6] = {s4[I4::at(2, 0)], s4[I4::at(1, 1)], s4[I4::at(0, 2)],
                          s4[I4::at(1, 0)], s4[I4::at(0, 1)], s4[I4::at(0, 0)]};
    return Conic::basis_sum(ph);
  }
};

struct ConicPowerSums {
  static constexpr int a_[6] = {2, 1, 0, 1, 0, 0}, b_[6] = {0, 1, 2, 0, 1, 0};
  static constexpr double c_[6] = {1, 2, 1, 2, 2, 1};
  using Ix = PowerIndex<6>;
  double acc[Ix::count];
  double mu(int i, int j) const { return acc[Ix::at(i, j)]; }

  // (four lanes of partial sums, combined in a fixed order: simd.hpp)
  ConicPowerSums(const double* x, const double* w, int N) {
    V4 A[Ix::count];
    for (auto& v : A) v = v4(0.0);
    const V4 zero = v4(0.0);
    int a = 0;
    for (; a + 4 <= N; a += 4) {
      const V4 wk = load4(w, a);
      const M4 use = wk != 0.0;  // (a zero weight contributes nothing, even 0 * inf)
      accumulate(A, select(use, wk, zero), select(use, load_x4(x, a), zero),
                 select(use, load_y4(x, a), zero));
    }
    for (int i = 0; i < Ix::count; ++i) acc[i] = lane_sum(A[i]);
    for (; a < N; ++a) {
      const double wa = w[a];
      if (wa == 0.0) continue;
      double one[Ix::count] = {};
      accumulate(one, wa, x[2 * a], x[2 * a + 1]);
      for (int i = 0; i < Ix::count; ++i) acc[i] += one[i];
    }
  }
  // += the weighted monomials; row i of PowerIndex<6>: X^i Y^j, j = 0 .. 6 - i
  template <class T> static void accumulate(T (&A)[Ix::count], T wa, T X, T Y) {
    const T y2 = Y * Y, y3 = y2 * Y, y4 = y2 * y2, y5 = y4 * Y, y6 = y3 * y3;
    const T w1 = wa * X, w2 = w1 * X, w3 = w2 * X, w4 = w3 * X, w5 = w4 * X, w6 = w5 * X;
    A[0] += wa; A[1] += wa * Y; A[2] += wa * y2; A[3] += wa * y3; A[4] += wa * y4;
    A[5] += wa * y5; A[6] += wa * y6;
    A[7] += w1; A[8] += w1 * Y; A[9] += w1 * y2; A[10] += w1 * y3; A[11] += w1 * y4;
    A[12] += w1 * y5;
    A[13] += w2; A[14] += w2 * Y; A[15] += w2 * y2; A[16] += w2 * y3; A[17] += w2 * y4;
    A[18] += w3; A[19] += w3 * Y; A[20] += w3 * y2; A[21] += w3 * y3;
    A[22] += w4; A[23] += w4 * Y; A[24] += w4 * y2;
    A[25] += w5; A[26] += w5 * Y;
    A[27] += w6;
  }
  // M = sum w xi xi^T
  Mat<6> moment() const {
    Mat<6> m;
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) m[i * 6 + j] = c_[i] * c_[j] * mu(a_[i] + a_[j], b_[i] + b_[j]);
    return m;
  }
  // N_T = sum w V0[xi]  (phi_k has the exponents of xi_k)
  Mat<6> vsum() const {
    double s[6];
    for (int k = 0; k < 6; ++k) s[k] = mu(a_[k], b_[k]);
    return Conic::basis_sum(s);
  }
  // sum w xi
  Vec<6> xsum() const {
    Vec<6> v;
    for (int i = 0; i < 6; ++i) v[i] = c_[i] * mu(a_[i], b_[i]);
    return v;
  }
  // the O(1/N) terms of HyperLS for a symmetric m = M^-:
  // sum w tr[m V0] xi xi^T + sum w (xi, m xi) V0 + 2 S[sum w V0 m xi xi^T].
  // With M_k = sum_a w phi_ak xi_a xi_a^T (power sums of degree <= 6) these are
  // sum_k tr[m B_k] M_k, sum_k tr[m M_k] B_k and 2 S[sum_k B_k m M_k].
  Mat<6> hyper_correction(const Mat<6>& m) const {
    struct Entry { int i, j; double v; };
    struct Tables {
      int idx[6][36];          // flat power-sum index of (M_k)_ij
      double cc[36];           // C_i C_j
      Entry b[6][12];          // non-zeros of B_k
      int nb[6];
    };
    static const Tables T = [] {
      Tables t{};
      for (int k = 0; k < 6; ++k) {
        for (int i = 0; i < 6; ++i)
          for (int j = 0; j < 6; ++j) {
            t.idx[k][i * 6 + j] = Ix::at(a_[k] + a_[i] + a_[j], b_[k] + b_[i] + b_[j]);
            t.cc[i * 6 + j] = c_[i] * c_[j];
          }
        double e[6] = {0, 0, 0, 0, 0, 0};
        e[k] = 1.0;
        const Mat<6> bk = Conic::basis_sum(e);
        t.nb[k] = 0;
        for (int i = 0; i < 6; ++i)
          for (int j = 0; j < 6; ++j)
            if (bk[i * 6 + j] != 0.0) t.b[k][t.nb[k]++] = Entry{i, j, bk[i * 6 + j]};
      }
      return t;
    }();
    Mat<6> corr = zeros<6>(), cross = zeros<6>();
    double s[6];
    for (int k = 0; k < 6; ++k) {
      double mk[36];
      for (int i = 0; i < 6; ++i)  // (symmetric)
        for (int j = i; j < 6; ++j) {
          const int t = i * 6 + j;
          mk[t] = mk[j * 6 + i] = T.cc[t] * acc[T.idx[k][t]];
        }
      double trb = 0.0;  // tr[m B_k]
      for (int e = 0; e < T.nb[k]; ++e) trb += m[T.b[k][e].j * 6 + T.b[k][e].i] * T.b[k][e].v;
      double trm = 0.0;  // tr[m M_k]
      for (int t = 0; t < 36; ++t) { corr[t] += trb * mk[t]; trm += m[t] * mk[t]; }
      s[k] = trm;
      // B_k (m M_k): rows of m M_k needed by the non-zeros of B_k
      double mm[36];
      for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) {
          double acc2 = 0.0;
          for (int l = 0; l < 6; ++l) acc2 += m[i * 6 + l] * mk[l * 6 + j];
          mm[i * 6 + j] = acc2;
        }
      for (int e = 0; e < T.nb[k]; ++e) {
        const Entry& be = T.b[k][e];
        for (int j = 0; j < 6; ++j) cross[be.i * 6 + j] += be.v * mm[be.j * 6 + j];
      }
    }
    const Mat<6> vq = Conic::basis_sum(s);
    for (int i = 0; i < 6; ++i)
      for (int j = 0; j < 6; ++j) corr[i * 6 + j] += vq[i * 6 + j] + cross[i * 6 + j] + cross[j * 6 + i];
    return corr;
  }
};

}  // namespace geomfit

namespace geomfit {

// The FNS matrices of a conic with identity covariances at u (f0 = 1), from one fused pass:
// W_a = 1/(u, V0_a u), M = sum w W xi xi^T from the W-weighted power sums of degree 4, and
// L = sum w W^2 (xi, u)^2 V0 from the weighted sums of phi (degree 2).
inline void conic_fns_matrices(const double* x, const double* w, int N, const Vec<6>& u,
                               Mat<6>& m, Mat<6>& l) {
  // s[k]: sum w W X^p Y^q (p + q <= 4, PowerIndex<4> order); t[k]: sum w W^2 r^2 phi_k.
  // Points are taken four at a time into four lanes of partial sums (simd.hpp).
  V4 S[15], T[6];
  for (auto& v : S) v = v4(0.0);
  for (auto& v : T) v = v4(0.0);
  const double u0 = u[0], u1 = u[1], u2 = u[2], u3 = u[3], u4 = u[4], u5 = u[5];
  const V4 zero = v4(0.0);
  int a = 0;
  for (; a + 4 <= N; a += 4) {
    const V4 X = load_x4(x, a), Y = load_y4(x, a), wk = load4(w, a);
    const V4 g0 = X * u0 + Y * u1 + u3, g1 = X * u1 + Y * u2 + u4;
    const V4 q = 4.0 * (g0 * g0 + g1 * g1);
    const V4 iq = select(q > 0.0, 1.0 / q, zero);
    const V4 r = X * (g0 + u3) + Y * (g1 + u4) + u5;
    const M4 use = wk != 0.0;  // (a zero weight contributes nothing, even 0 * inf)
    const V4 W = select(use, wk * iq, zero);
    const V4 C = select(use, W * r * r * iq, zero);
    const V4 X2 = X * X, XY = X * Y, Y2 = Y * Y;
    const V4 wY = W * Y, wY2 = W * Y2, wX = W * X, wX2 = W * X2, wXY = W * XY;
    S[0] += W; S[1] += wY; S[2] += wY2; S[3] += wY2 * Y; S[4] += wY2 * Y2;
    S[5] += wX; S[6] += wXY; S[7] += wXY * Y; S[8] += wXY * Y2;
    S[9] += wX2; S[10] += wX2 * Y; S[11] += wX2 * Y2;
    S[12] += wX2 * X; S[13] += wX2 * XY;
    S[14] += wX2 * X2;
    T[0] += C * X2; T[1] += C * XY; T[2] += C * Y2; T[3] += C * X; T[4] += C * Y; T[5] += C;
  }
  double s[15], t[6];
  for (int i = 0; i < 15; ++i) s[i] = lane_sum(S[i]);
  for (int i = 0; i < 6; ++i) t[i] = lane_sum(T[i]);
  for (; a < N; ++a) {
    const double wa = w[a];
    if (wa == 0.0) continue;
    const double X = x[2 * a], Y = x[2 * a + 1];
    const double g0 = X * u0 + Y * u1 + u3, g1 = X * u1 + Y * u2 + u4;
    const double q = 4 * (g0 * g0 + g1 * g1);
    const double iq = q > 0 ? 1.0 / q : 0.0;
    const double W = wa * iq;
    const double r = X * (g0 + u3) + Y * (g1 + u4) + u5;
    const double c = W * r * r * iq;
    const double X2 = X * X, XY = X * Y, Y2 = Y * Y;
    const double wY = W * Y, wY2 = W * Y2, wX = W * X, wX2 = W * X2, wXY = W * XY;
    s[0] += W; s[1] += wY; s[2] += wY2; s[3] += wY2 * Y; s[4] += wY2 * Y2;
    s[5] += wX; s[6] += wXY; s[7] += wXY * Y; s[8] += wXY * Y2;
    s[9] += wX2; s[10] += wX2 * Y; s[11] += wX2 * Y2;
    s[12] += wX2 * X; s[13] += wX2 * XY;
    s[14] += wX2 * X2;
    t[0] += c * X2; t[1] += c * XY; t[2] += c * Y2; t[3] += c * X; t[4] += c * Y; t[5] += c;
  }
  using I4 = PowerIndex<4>;
  const int* a_ = ConicPowerSums::a_;
  const int* b_ = ConicPowerSums::b_;
  const double* c_ = ConicPowerSums::c_;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) m[i * 6 + j] = c_[i] * c_[j] * s[I4::at(a_[i] + a_[j], b_[i] + b_[j])];
  l = Conic::basis_sum(t);
}

}  // namespace geomfit

namespace geomfit {

// ConicType codes (models/conic.py)
enum ConicTypeCode : int { CT_ELLIPSE = 0, CT_HYPERBOLA = 1, CT_PARABOLA = 2, CT_IMAGINARY = 3,
                           CT_DEGENERATE = 4, CT_INVALID = 5 };

// models/conic.py conic_type of a finite conic vector of unit norm: scale-free tests of
// det Q and det C (rtol 1e-10)
inline int conic_type_unit(double a, double b, double c, double d, double e, double f) {
  const double detq = a * c - b * b;
  const double qn = a * a + 2 * b * b + c * c;
  const double detc = a * (c * f - e * e) - b * (b * f - d * e) + d * (b * e - c * d);
  const double terms = std::fabs(a * c * f) + std::fabs(a * e * e) + std::fabs(b * b * f) +
                       2 * std::fabs(b * d * e) + std::fabs(c * d * d);
  const double rtol = 1e-10;
  if (std::fabs(detc) <= rtol * terms) return CT_DEGENERATE;
  if (std::fabs(detq) <= rtol * qn) return CT_PARABOLA;
  if (detq < 0) return CT_HYPERBOLA;
  return detc * (a + c) < 0 ? CT_ELLIPSE : CT_IMAGINARY;
}

inline int conic_type(Vec<6> u) {
  if (!all_finite<6>(u) || !normalize<6>(u)) return CT_INVALID;
  return conic_type_unit(u[0], u[1], u[2], u[3], u[4], u[5]);
}

// models/conic.py conic_to_ellipse for f0 = 1: centre (also of a hyperbola), semi-axes
// a >= b and the major axis' angle in (-pi/2, pi/2] of a real ellipse (NaN otherwise)
inline int conic_to_ellipse(const Vec<6>& u, double out[5]) {
  const int kind = conic_type(u);
  for (int k = 0; k < 5; ++k) out[k] = kNaN;
  if (kind != CT_ELLIPSE && kind != CT_HYPERBOLA) return kind;
  const double a = u[0], b = u[1], c = u[2], d = u[3], e = u[4], f = u[5];
  const double detq = a * c - b * b;
  const double cx = (-c * d + b * e) / detq, cy = (b * d - a * e) / detq;
  out[0] = cx; out[1] = cy;
  if (kind != CT_ELLIPSE) return kind;
  double cprime = f + d * cx + e * cy;
  const double half_tr = 0.5 * (a + c);
  const double rad = std::sqrt(0.25 * (a - c) * (a - c) + b * b);
  double lam_big = half_tr + rad, lam_small = half_tr - rad;
  const double sgn = half_tr < 0 ? -1.0 : 1.0;
  if (sgn < 0) { const double t = lam_big; lam_big = -lam_small; lam_small = -t; }
  cprime *= sgn;
  const double theta_big = 0.5 * std::atan2(2 * b * sgn, (a - c) * sgn);
  out[2] = std::sqrt(-cprime / lam_small);
  out[3] = std::sqrt(-cprime / lam_big);
  const double pi = 3.14159265358979323846;
  double t = std::fmod(theta_big + pi / 2 + pi / 2, pi);
  if (t < 0) t += pi;
  t -= pi / 2;
  if (t <= -pi / 2 + 1e-15) t += pi;
  out[4] = t;
  return kind;
}

}  // namespace geomfit
