// Four doubles as one value, for the per-point loops of the conic kernels (power sums,
// FNS matrices, Sampson residuals): each lane takes every fourth point into its own partial
// sums, combined in a fixed order at the end, so the results depend on the problem alone.
// GCC and Clang: their vector extension (one register in the AVX2 build, two SSE2 or NEON
// registers elsewhere); other compilers: a plain array with the same operations.
#pragma once

#include <cmath>

namespace geomfit {

#if defined(__GNUC__) || defined(__clang__)
typedef double V4 __attribute__((vector_size(32)));
typedef long long M4 __attribute__((vector_size(32)));  // lane masks: all ones / zero
inline V4 v4(double a) { return V4{a, a, a, a}; }
inline V4 select(M4 m, V4 a, V4 b) { return m ? a : b; }
inline V4 vsqrt(V4 a) { return V4{std::sqrt(a[0]), std::sqrt(a[1]), std::sqrt(a[2]), std::sqrt(a[3])}; }
// |a| and max(a, b) lane by lane (for numbers; b where either is NaN)
inline V4 vabs(V4 a) { return a < 0.0 ? -a : a; }
inline V4 vmax(V4 a, V4 b) { return a > b ? a : b; }
#else
struct M4 { bool v[4]; };
struct V4 {
  double v[4];
  double operator[](int k) const { return v[k]; }
  double& operator[](int k) { return v[k]; }
};
#define GEOMFIT_V4_OP(op)                                                                  \
  inline V4 operator op(V4 a, V4 b) { for (int k = 0; k < 4; ++k) a.v[k] = a.v[k] op b.v[k]; return a; } \
  inline V4 operator op(V4 a, double b) { for (int k = 0; k < 4; ++k) a.v[k] = a.v[k] op b; return a; } \
  inline V4 operator op(double a, V4 b) { for (int k = 0; k < 4; ++k) b.v[k] = a op b.v[k]; return b; } \
  inline V4& operator op##=(V4& a, V4 b) { a = a op b; return a; }
GEOMFIT_V4_OP(+)
GEOMFIT_V4_OP(-)
GEOMFIT_V4_OP(*)
GEOMFIT_V4_OP(/)
#undef GEOMFIT_V4_OP
#define GEOMFIT_V4_CMP(op)                                                                 \
  inline M4 operator op(V4 a, double b) { M4 m; for (int k = 0; k < 4; ++k) m.v[k] = a.v[k] op b; return m; }
GEOMFIT_V4_CMP(>)
GEOMFIT_V4_CMP(!=)
GEOMFIT_V4_CMP(==)
#undef GEOMFIT_V4_CMP
inline M4 operator<(V4 a, V4 b) { M4 m; for (int k = 0; k < 4; ++k) m.v[k] = a.v[k] < b.v[k]; return m; }
inline M4 operator|(M4 a, M4 b) { for (int k = 0; k < 4; ++k) a.v[k] = a.v[k] || b.v[k]; return a; }
inline V4 v4(double a) { return V4{{a, a, a, a}}; }
inline V4 select(M4 m, V4 a, V4 b) { for (int k = 0; k < 4; ++k) a.v[k] = m.v[k] ? a.v[k] : b.v[k]; return a; }
inline V4 vsqrt(V4 a) { for (int k = 0; k < 4; ++k) a.v[k] = std::sqrt(a.v[k]); return a; }
inline V4 vabs(V4 a) { for (int k = 0; k < 4; ++k) a.v[k] = a.v[k] < 0.0 ? -a.v[k] : a.v[k]; return a; }
inline V4 vmax(V4 a, V4 b) { for (int k = 0; k < 4; ++k) a.v[k] = a.v[k] > b.v[k] ? a.v[k] : b.v[k]; return a; }
#endif

// a constant as a double or in every lane
template <class T> inline T splat(double a);
template <> inline double splat<double>(double a) { return a; }
template <> inline V4 splat<V4>(double a) { return v4(a); }

// lanes k = 0..3: the x and y of points a + k of interleaved (x, y) pairs; their weights
inline V4 load_x4(const double* x, int a) { V4 r = v4(0.0); for (int k = 0; k < 4; ++k) r[k] = x[2 * (a + k)]; return r; }
inline V4 load_y4(const double* x, int a) { V4 r = v4(0.0); for (int k = 0; k < 4; ++k) r[k] = x[2 * (a + k) + 1]; return r; }
inline V4 load4(const double* w, int a) { V4 r = v4(0.0); for (int k = 0; k < 4; ++k) r[k] = w[a + k]; return r; }
// ((l0 + l1) + l2) + l3
inline double lane_sum(V4 a) { return ((a[0] + a[1]) + a[2]) + a[3]; }

}  // namespace geomfit
