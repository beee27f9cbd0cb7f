// Fixed-size dense linear algebra for the native kernels (n <= 9).
//
// Matrices are row-major std::array<double, n*n>.  Nothing here allocates or throws:
// a factorization that breaks down returns false and the caller sets a status.  The
// algorithms mirror src/geomfit/_linalg.py (the NumPy reference): the same rank-(n-1)
// generalized inverse, the same choice of generalized eigenvector (largest |mu| of
// N u = mu M u, with M's single null vector as the noise-free answer), the same shifted
// inverse iteration for the eigenvalue nearest zero.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <limits>

namespace geomfit {

template <int n> using Vec = std::array<double, n>;
template <int n> using Mat = std::array<double, n * n>;

constexpr double kEps = std::numeric_limits<double>::epsilon();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

template <int n> inline Mat<n> zeros() { Mat<n> a{}; a.fill(0.0); return a; }
template <int n> inline Mat<n> eye() {
  Mat<n> a = zeros<n>();
  for (int i = 0; i < n; ++i) a[i * n + i] = 1.0;
  return a;
}

template <int n> inline double dot(const Vec<n>& a, const Vec<n>& b) {
  double s = 0.0;
  for (int i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}
template <int n> inline double dot(const double* a, const Vec<n>& b) {
  double s = 0.0;
  for (int i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}

// ||v|| without overflow or underflow of the squares
template <int n> inline double norm(const Vec<n>& v) {
  double big = 0.0;
  for (int i = 0; i < n; ++i) big = std::max(big, std::fabs(v[i]));
  if (!(big > 0.0) || !std::isfinite(big)) return big == 0.0 ? 0.0 : kNaN;
  if (big > 1e-150 && big < 1e150) return std::sqrt(dot<n>(v, v));
  double s = 0.0;
  for (int i = 0; i < n; ++i) { const double t = v[i] / big; s += t * t; }
  return big * std::sqrt(s);
}

// N[v]; false (v set to NaN) for a zero or non-finite vector
template <int n> inline bool normalize(Vec<n>& v) {
  const double nr = norm<n>(v);
  if (!(nr > 0.0) || !std::isfinite(nr)) { v.fill(kNaN); return false; }
  for (int i = 0; i < n; ++i) v[i] /= nr;
  return true;
}

template <int n> inline bool all_finite(const Vec<n>& v) {
  for (int i = 0; i < n; ++i) if (!std::isfinite(v[i])) return false;
  return true;
}
template <int n> inline bool all_finite_m(const Mat<n>& a) {
  for (int i = 0; i < n * n; ++i) if (!std::isfinite(a[i])) return false;
  return true;
}

template <int n> inline Vec<n> matvec(const Mat<n>& a, const Vec<n>& v) {
  Vec<n> out;
  for (int i = 0; i < n; ++i) {
    double s = 0.0;
    for (int j = 0; j < n; ++j) s += a[i * n + j] * v[j];
    out[i] = s;
  }
  return out;
}
template <int n> inline Mat<n> matmul(const Mat<n>& a, const Mat<n>& b) {
  Mat<n> c = zeros<n>();
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < n; ++k) {
      const double aik = a[i * n + k];
      for (int j = 0; j < n; ++j) c[i * n + j] += aik * b[k * n + j];
    }
  return c;
}
template <int n> inline Mat<n> transpose(const Mat<n>& a) {
  Mat<n> t;
  for (int i = 0; i < n; ++i) for (int j = 0; j < n; ++j) t[j * n + i] = a[i * n + j];
  return t;
}
template <int n> inline void symmetrize(Mat<n>& a) {
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) {
      const double s = 0.5 * (a[i * n + j] + a[j * n + i]);
      a[i * n + j] = s; a[j * n + i] = s;
    }
}
// copy the upper triangle to the lower one (sums accumulated on the upper triangle only)
template <int n> inline void mirror_upper(Mat<n>& a) {
  for (int i = 0; i < n; ++i) for (int j = i + 1; j < n; ++j) a[j * n + i] = a[i * n + j];
}
template <int n> inline double max_abs(const Mat<n>& a) {
  double m = 0.0;
  for (int i = 0; i < n * n; ++i) m = std::max(m, std::fabs(a[i]));
  return m;
}
template <int n> inline double trace(const Mat<n>& a) {
  double t = 0.0;
  for (int i = 0; i < n; ++i) t += a[i * n + i];
  return t;
}

// Symmetric eigen-decomposition: Householder reduction to tridiagonal form with the
// transformations accumulated, then the implicit QL algorithm with Wilkinson shifts
// (the classical tred2 / tql2 pair; Wilkinson & Reinsch, Handbook for Automatic
// Computation II, 1971).  Backward stable: every eigenvalue to a few eps ||A||.  About
// 4x faster than cyclic Jacobi at n = 6 (docs/native.md).  w ascending, eigenvectors in
// the columns of v.  False for non-finite input or no convergence (30 iterations per
// eigenvalue; not seen in practice).
template <int n> inline bool eigh(const Mat<n>& a_in, Vec<n>& w, Mat<n>& v) {
  const double sc = max_abs<n>(a_in);
  if (!std::isfinite(sc)) { w.fill(kNaN); v.fill(kNaN); return false; }
  v = eye<n>();
  if (sc == 0.0) { w.fill(0.0); return true; }
  // z: the matrix scaled to unit max entry (no overflow / underflow in the squares below)
  double z[n][n];
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) z[i][j] = 0.5 * (a_in[i * n + j] + a_in[j * n + i]) / sc;
  double d[n], e[n];
  // --- tred2: Householder tridiagonalization, Q accumulated in z
  for (int i = n - 1; i > 0; --i) {
    const int l = i - 1;
    double h = 0.0;
    if (l > 0) {
      double scale = 0.0;
      for (int k = 0; k <= l; ++k) scale += std::fabs(z[i][k]);
      if (scale == 0.0) {
        e[i] = z[i][l];
      } else {
        for (int k = 0; k <= l; ++k) { z[i][k] /= scale; h += z[i][k] * z[i][k]; }
        double f = z[i][l];
        const double g = f >= 0 ? -std::sqrt(h) : std::sqrt(h);
        e[i] = scale * g;
        h -= f * g;
        z[i][l] = f - g;
        f = 0.0;
        for (int j = 0; j <= l; ++j) {
          z[j][i] = z[i][j] / h;
          double gg = 0.0;
          for (int k = 0; k <= j; ++k) gg += z[j][k] * z[i][k];
          for (int k = j + 1; k <= l; ++k) gg += z[k][j] * z[i][k];
          e[j] = gg / h;
          f += e[j] * z[i][j];
        }
        const double hh = f / (h + h);
        for (int j = 0; j <= l; ++j) {
          const double ff = z[i][j];
          const double gg = e[j] - hh * ff;
          e[j] = gg;
          for (int k = 0; k <= j; ++k) z[j][k] -= (ff * e[k] + gg * z[i][k]);
        }
      }
    } else {
      e[i] = z[i][l];
    }
    d[i] = h;
  }
  d[0] = 0.0;
  e[0] = 0.0;
  for (int i = 0; i < n; ++i) {
    const int l = i - 1;
    if (d[i] != 0.0) {
      for (int j = 0; j <= l; ++j) {
        double g = 0.0;
        for (int k = 0; k <= l; ++k) g += z[i][k] * z[k][j];
        for (int k = 0; k <= l; ++k) z[k][j] -= g * z[k][i];
      }
    }
    d[i] = z[i][i];
    z[i][i] = 1.0;
    for (int j = 0; j <= l; ++j) { z[j][i] = 0.0; z[i][j] = 0.0; }
  }
  // --- tql2: implicit QL on the tridiagonal (d, e), rotations applied to the columns of
  // z, held as the rows of zt (contiguous: the rotation loops vectorize; the same values)
  double zt[n][n];
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < n; ++k) zt[i][k] = z[k][i];
  for (int i = 1; i < n; ++i) e[i - 1] = e[i];
  e[n - 1] = 0.0;
  bool ok = true;
  for (int l = 0; l < n; ++l) {
    int iter = 0;
    int m;
    do {
      for (m = l; m < n - 1; ++m) {
        const double dd = std::fabs(d[m]) + std::fabs(d[m + 1]);
        if (std::fabs(e[m]) <= kEps * dd) break;
      }
      if (m != l) {
        if (++iter > 30) { ok = false; break; }
        double g = (d[l + 1] - d[l]) / (2.0 * e[l]);
        double r = std::sqrt(g * g + 1.0);
        g = d[m] - d[l] + e[l] / (g + (g >= 0 ? std::fabs(r) : -std::fabs(r)));
        double s = 1.0, c = 1.0, p = 0.0;
        int i;
        for (i = m - 1; i >= l; --i) {
          double f = s * e[i];
          const double b = c * e[i];
          r = std::sqrt(f * f + g * g);  // (scaled matrix: no overflow)
          e[i + 1] = r;
          if (r == 0.0) { d[i + 1] -= p; e[m] = 0.0; break; }
          s = f / r;
          c = g / r;
          g = d[i + 1] - p;
          r = (d[i] - g) * s + 2.0 * c * b;
          p = s * r;
          d[i + 1] = g + p;
          g = c * r - b;
          for (int k = 0; k < n; ++k) {
            const double zf = zt[i + 1][k], zi = zt[i][k];
            zt[i + 1][k] = s * zi + c * zf;
            zt[i][k] = c * zi - s * zf;
          }
        }
        if (r == 0.0 && i >= l) continue;
        d[l] -= p;
        e[l] = g;
        e[m] = 0.0;
      }
    } while (m != l);
    if (!ok) break;
  }
  // sort ascending
  int idx[n];
  for (int i = 0; i < n; ++i) idx[i] = i;
  std::sort(idx, idx + n, [&](int x, int y) { return d[x] < d[y]; });
  for (int j = 0; j < n; ++j) {
    w[j] = d[idx[j]] * sc;
    for (int k = 0; k < n; ++k) v[k * n + j] = zt[idx[j]][k];
  }
  return ok && all_finite<n>(w);
}

template <int n> inline Vec<n> column(const Mat<n>& v, int j) {
  Vec<n> c;
  for (int k = 0; k < n; ++k) c[k] = v[k * n + j];
  return c;
}

// Solve A x = b by LU with partial pivoting (A copied).  False on an exactly zero pivot
// or non-finite data / result.
template <int n> inline bool solve(Mat<n> a, Vec<n>& b) {
  for (int k = 0; k < n; ++k) {
    int piv = k;
    double best = std::fabs(a[k * n + k]);
    for (int i = k + 1; i < n; ++i)
      if (std::fabs(a[i * n + k]) > best) { best = std::fabs(a[i * n + k]); piv = i; }
    if (!(best > 0.0) || !std::isfinite(best)) return false;
    if (piv != k) {
      for (int j = 0; j < n; ++j) std::swap(a[k * n + j], a[piv * n + j]);
      std::swap(b[k], b[piv]);
    }
    const double inv = 1.0 / a[k * n + k];
    for (int i = k + 1; i < n; ++i) {
      const double f = a[i * n + k] * inv;
      if (f == 0.0) continue;
      // (whole rows: a fixed-length loop that vectorizes; the columns up to k, never
      // read again, take values of no use, the others the same numbers)
      for (int j = 0; j < n; ++j) a[i * n + j] -= f * a[k * n + j];
      b[i] -= f * b[k];
    }
  }
  for (int i = n - 1; i >= 0; --i) {
    double s = b[i];
    for (int j = i + 1; j < n; ++j) s -= a[i * n + j] * b[j];
    b[i] = s / a[i * n + i];
  }
  return all_finite<n>(b);
}

// Eigenvalues zero to working precision of a PSD matrix (at most 64 n eps of the largest)
template <int n> inline int null_count(const Vec<n>& w) {
  double scale = 0.0;
  for (int i = 0; i < n; ++i) scale = std::max(scale, std::fabs(w[i]));
  if (!(scale > 0.0)) scale = 1.0;
  int c = 0;
  for (int i = 0; i < n; ++i) if (w[i] <= 64.0 * n * kEps * scale) ++c;
  return c;
}

// N u = mu M u, eigenvector of largest |mu| (M symmetric PSD; N symmetric, maybe
// indefinite).  M with exactly one null direction: that direction (mu = inf).  The exact
// path of _linalg.gen_eig_max.  `eigm`: M's decomposition when the caller has it.
// Dominant eigenvector of k (real spectrum) by five squarings of k / max|k|, the column of
// largest norm of the (near rank-one) power and two power steps (_linalg._top_by_squaring).
// Returns the relative residual ||k v - mu v|| / |mu| (NaN where unknown).
template <int n> inline double top_by_squaring(const Mat<n>& k, Vec<n>& v) {
  // Fast path: plain power steps from k's column of largest norm, accepted once the
  // residual is below 1e-14 (the dominant eigenvalue of the algebraic fits' K = M^-1 N
  // stands out by the ratio of M's smallest eigenvalues, so two or three steps settle it;
  // the squarings below are the fallback for close eigenvalues).  The results agree with
  // the squarings' to the residual over the gap; the sign is that of the largest component.
  {
    int col = 0;
    double best = -1.0;
    for (int j = 0; j < n; ++j) {
      double c = 0.0;
      for (int i = 0; i < n; ++i) c += k[i * n + j] * k[i * n + j];
      if (c > best) { best = c; col = j; }
    }
    Vec<n> q = column<n>(k, col);
    if (normalize<n>(q)) {
      for (int it = 0; it < 8; ++it) {
        Vec<n> kq = matvec<n>(k, q);
        const double mu = dot<n>(q, kq);
        if (!(std::fabs(mu) > 0.0) || !std::isfinite(mu)) break;
        double r2 = 0.0;
        for (int i = 0; i < n; ++i) { const double r = kq[i] - mu * q[i]; r2 += r * r; }
        const double res = std::sqrt(r2) / std::fabs(mu);
        if (res < 1e-14) {
          int big = 0;
          for (int i = 1; i < n; ++i) if (std::fabs(q[i]) > std::fabs(q[big])) big = i;
          if (q[big] < 0) for (auto& x : q) x = -x;
          v = q;
          return res;
        }
        if (!normalize<n>(kq)) break;
        const double sg = mu > 0 ? 1.0 : -1.0;
        for (int i = 0; i < n; ++i) q[i] = kq[i] * sg;
      }
    }
  }
  auto scale_by_max = [](Mat<n>& m) {
    const double mx = max_abs<n>(m);
    for (auto& x : m) x /= mx;  // mx = 0 or non-finite: NaN, caught by the residual
  };
  Mat<n> p = k;
  scale_by_max(p);
  for (int s = 0; s < 5; ++s) {
    p = matmul<n>(p, p);
    scale_by_max(p);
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

// The dominant eigenvector where top_by_squaring settles (residual < 1e-12); false where
// it does not (the caller then takes a full decomposition).
template <int n> inline bool top_eigvec(const Mat<n>& c, Vec<n>& v) {
  return top_by_squaring<n>(c, v) < 1e-12 && all_finite<n>(v);
}

// Solve A X = B for a matrix of right-hand sides (LU with partial pivoting; B overwritten
// by X); false on an exactly zero pivot or non-finite data / result (_linalg.safe_solve).
template <int n> inline bool solve_mat(Mat<n> a, Mat<n>& b) {
  for (int k = 0; k < n; ++k) {
    int piv = k;
    double best = std::fabs(a[k * n + k]);
    for (int i = k + 1; i < n; ++i)
      if (std::fabs(a[i * n + k]) > best) { best = std::fabs(a[i * n + k]); piv = i; }
    if (!(best > 0.0) || !std::isfinite(best)) return false;
    if (piv != k)
      for (int j = 0; j < n; ++j) { std::swap(a[k * n + j], a[piv * n + j]); std::swap(b[k * n + j], b[piv * n + j]); }
    const double inv = 1.0 / a[k * n + k];
    for (int i = k + 1; i < n; ++i) {
      const double f = a[i * n + k] * inv;
      if (f == 0.0) continue;
      for (int j = k + 1; j < n; ++j) a[i * n + j] -= f * a[k * n + j];
      for (int j = 0; j < n; ++j) b[i * n + j] -= f * b[k * n + j];
    }
  }
  for (int i = n - 1; i >= 0; --i) {
    const double inv = 1.0 / a[i * n + i];
    for (int j = 0; j < n; ++j) {
      double s = b[i * n + j];
      for (int k = i + 1; k < n; ++k) s -= a[i * n + k] * b[k * n + j];
      b[i * n + j] = s * inv;
    }
  }
  return all_finite_m<n>(b);
}

// The batch path of _linalg.gen_eig_max for N u = mu M u (largest |mu|): K = M^{-1} N and
// top_by_squaring, accepted where the residual is below 1e-12; false elsewhere (M singular,
// K not settled: the caller takes gen_eig_max, the exact path).
template <int n> inline bool gen_eig_max_fast(const Mat<n>& nmat, const Mat<n>& mmat, Vec<n>& u) {
  Mat<n> k = nmat;
  if (!solve_mat<n>(mmat, k)) return false;
  Vec<n> v;
  if (!(top_by_squaring<n>(k, v) < 1e-12) || !all_finite<n>(v)) return false;
  u = v;
  return true;
}

template <int n>
inline bool gen_eig_max(const Mat<n>& nmat, const Vec<n>& wm, const Mat<n>& vm, Vec<n>& u) {
  const int nn = null_count<n>(wm);
  if (nn == 1) { u = column<n>(vm, 0); return normalize<n>(u); }
  if (nn > 1) { u.fill(kNaN); return false; }
  Mat<n> s;  // M^{-1/2} in the eigenbasis: columns v_j / sqrt(w_j)
  for (int j = 0; j < n; ++j) {
    const double r = 1.0 / std::sqrt(wm[j]);
    for (int k = 0; k < n; ++k) s[k * n + j] = vm[k * n + j] * r;
  }
  Mat<n> c = matmul<n>(transpose<n>(s), matmul<n>(nmat, s));
  symmetrize<n>(c);
  Vec<n> top;
  if (!top_eigvec<n>(c, top)) {
    Vec<n> cw; Mat<n> cv;
    if (!eigh<n>(c, cw, cv) && !all_finite<n>(cw)) { u.fill(kNaN); return false; }
    int best = 0;
    for (int j = 1; j < n; ++j) if (std::fabs(cw[j]) > std::fabs(cw[best])) best = j;
    top = column<n>(cv, best);
  }
  for (int k = 0; k < n; ++k) {
    double acc = 0.0;
    for (int j = 0; j < n; ++j) acc += s[k * n + j] * top[j];
    u[k] = acc;
  }
  return normalize<n>(u) && all_finite<n>(u);
}

template <int n> inline bool gen_eig_max(const Mat<n>& nmat, const Mat<n>& mmat, Vec<n>& u) {
  Vec<n> w; Mat<n> v;
  if (!eigh<n>(mmat, w, v) && !all_finite<n>(w)) { u.fill(kNaN); return false; }
  return gen_eig_max<n>(nmat, w, v, u);
}

// M^-_{n-1} (rank n-1 generalized inverse of a PSD matrix: its smallest eigenvalue
// dropped) from M's decomposition; false when the rest is singular.
template <int n> inline bool pinv_drop_smallest(const Vec<n>& w, const Mat<n>& v, Mat<n>& out) {
  out = zeros<n>();
  for (int j = 1; j < n; ++j) {
    if (!(w[j] != 0.0) || !std::isfinite(w[j])) return false;
    const double r = 1.0 / w[j];
    for (int a = 0; a < n; ++a) {
      const double va = v[a * n + j] * r;
      for (int b = a; b < n; ++b) out[a * n + b] += va * v[b * n + j];
    }
  }
  mirror_upper<n>(out);
  return all_finite_m<n>(out);
}

// Rank-r generalized inverse from a symmetric decomposition (w, v): the r eigenvalues of
// largest magnitude inverted, the others zeroed (_linalg.pinv_rank).
template <int n> inline void pinv_rank_from(const Vec<n>& w, const Mat<n>& v, int r, Mat<n>& out) {
  std::array<int, n> idx;
  for (int i = 0; i < n; ++i) idx[i] = i;
  std::stable_sort(idx.begin(), idx.end(),
                   [&](int x, int y) { return std::fabs(w[x]) > std::fabs(w[y]); });
  out = zeros<n>();
  for (int t = 0; t < r && t < n; ++t) {
    const int j = idx[t];
    if (w[j] == 0.0) continue;
    const double inv = 1.0 / w[j];
    for (int a = 0; a < n; ++a) {
      const double va = v[a * n + j] * inv;
      for (int b = a; b < n; ++b) out[a * n + b] += va * v[b * n + j];
    }
  }
  mirror_upper<n>(out);
}

// Rank-r generalized inverse of a symmetric matrix (_linalg.pinv_rank)
template <int n> inline bool pinv_rank(const Mat<n>& a, int r, Mat<n>& out) {
  Vec<n> w; Mat<n> v;
  if (!eigh<n>(a, w, v) && !all_finite<n>(w)) { out.fill(kNaN); return false; }
  pinv_rank_from<n>(w, v, r, out);
  return true;
}

// Unit eigenvector of symmetric X whose eigenvalue is nearest zero: one step of inverse
// iteration from u_prev with the shift 1e-11 max|X| (_linalg.eig_nearest_zero), the full
// decomposition where the solve fails.  Sign aligned with u_prev.
template <int n> inline bool eig_nearest_zero(const Mat<n>& x, const Vec<n>& u_prev, Vec<n>& u) {
  Mat<n> xs = x;
  const double mx = max_abs<n>(x);
  const double shift = 1e-11 * mx;
  for (int i = 0; i < n; ++i) xs[i * n + i] += shift;
  u = u_prev;
  bool ok = solve<n>(xs, u);
  if (!ok) {  // exact zero pivot: a slightly larger shift does not change the limit
    Mat<n> xt = xs;
    for (int i = 0; i < n; ++i) xt[i * n + i] += 8.0 * n * kEps * std::max(mx, 1e-300);
    u = u_prev;
    ok = solve<n>(xt, u);
  }
  ok = ok && normalize<n>(u);
  if (!ok) {
    Vec<n> w; Mat<n> v;
    if (!eigh<n>(x, w, v) && !all_finite<n>(w)) { u.fill(kNaN); return false; }
    int best = 0;
    for (int j = 1; j < n; ++j) if (std::fabs(w[j]) < std::fabs(w[best])) best = j;
    u = column<n>(v, best);
  }
  if (dot<n>(u, u_prev) < 0) for (auto& x2 : u) x2 = -x2;
  return all_finite<n>(u);
}

// P_u = I - u u^T
template <int n> inline Mat<n> tangent_projector(const Vec<n>& u) {
  Mat<n> p = eye<n>();
  for (int i = 0; i < n; ++i) for (int j = 0; j < n; ++j) p[i * n + j] -= u[i] * u[j];
  return p;
}

}  // namespace geomfit
