// One problem as a method sees it (the C++ mirror of src/geomfit/methods/_problem.py):
// the points in the coordinates the method works in, their weights and covariances, the
// embedded points xi_a and the rows of T_a^T, and the sums every method is built from.
// Generic over the model; the storage is a per-thread Workspace, so nothing allocates per
// problem once the workspace has grown to the largest problem.
#pragma once

#include <optional>
#include <type_traits>
#include <vector>

#include "linalg.hpp"
#include "model_conic.hpp"
#include "fundamental_sums.hpp"
#include "model_fundamental.hpp"

namespace geomfit {

struct Workspace {
  std::vector<double> x, w, xi, t, r, q, s, tmp;
  std::vector<double> c;   // point covariances (N * d * d) of the problem being fitted
  std::vector<double> xh;  // corrected points x_hat (N * d) written by methods that have them (ml)
  std::vector<double> xu;  // the points in the user's coordinates (fundamental_fit.hpp)
  template <class Model> void reserve(int npts) {
    const std::size_t N = static_cast<std::size_t>(npts);
    if (x.size() < N * Model::d) x.resize(N * Model::d);
    if (w.size() < N) w.resize(N);
    if (xi.size() < N * Model::n) xi.resize(N * Model::n);
    if (t.size() < N * Model::d * Model::n) t.resize(N * Model::d * Model::n);
    for (auto* v : {&r, &q, &s}) if (v->size() < N) v->resize(N);
    if (tmp.size() < N * Model::n) tmp.resize(N * Model::n);
    if (c.size() < N * Model::d * Model::d) c.resize(N * Model::d * Model::d);
    if (xh.size() < N * Model::d) xh.resize(N * Model::d);
    if constexpr (std::is_same_v<Model, Fundamental>) { if (xu.size() < N * Model::d) xu.resize(N * Model::d); }
  }
};

template <class Model> struct Problem {
  static constexpr int n = Model::n;
  static constexpr int d = Model::d;
  Model model;
  int N = 0;
  const double* x = nullptr;    // N * d points (method coordinates)
  const double* w = nullptr;    // N weights (finite, >= 0; 0 = unused)
  const double* cov = nullptr;  // N * d * d point covariances V0[x_a], or nullptr = identity
  // N * n embedded points and N * d * n rows of T_a^T: filled by prepare(), or on first
  // use after prepare_lazy() (call ensure() before reading them directly)
  mutable const double* xi = nullptr;
  mutable const double* t = nullptr;
  mutable bool prepared = false;
  double wscale = 1.0;          // w_user = wscale * w (weights rescaled by a power of two)
  const Mat<n>* metric = nullptr;  // K^T K for metric-aware methods (u ∝ K u'), else null
  Workspace* ws = nullptr;
  // cache of the unweighted moment M = sum w xi xi^T and its eigen-decomposition
  mutable bool has_m = false, has_eig = false, eig_ok = false;
  mutable Mat<n> m_cache;
  mutable Vec<n> eig_w;
  mutable Mat<n> eig_v;

  // a conic with identity covariances: its power sums of degree 6 (cached; HyperLS)
  mutable std::conditional_t<std::is_same_v<Model, Conic>, std::optional<ConicPowerSums>, char> ps6{};
  mutable std::conditional_t<std::is_same_v<Model, Conic>, std::optional<ConicSums4>, char> ps4{};
  template <class M = Model>
  std::enable_if_t<std::is_same_v<M, Conic>, const ConicSums4&> conic_sums4() const {
    if (!ps4) ps4.emplace(x, w, N);
    return *ps4;
  }
  template <class M = Model>
  std::enable_if_t<std::is_same_v<M, Conic>, const ConicPowerSums&> power_sums() const {
    if (!ps6) {
      ps6.emplace(x, w, N);
      if (!has_m) { m_cache = ps6->moment(); has_m = true; }
    }
    return *ps6;
  }

  // M = sum_a w_a xi_a xi_a^T (cached; a conic with identity covariances takes it from
  // its power sums)
  const Mat<n>& moment0() const {
    if (!has_m) {
      if constexpr (std::is_same_v<Model, Conic>) {
        if (!cov && model.f0 == 1.0) {
          m_cache = conic_sums4().moment();
          has_m = true;
          return m_cache;
        }
      }
      m_cache = moment();
      has_m = true;
    }
    return m_cache;
  }
  // eigen-decomposition of moment0() (cached); false where it failed
  bool eig_moment(Vec<n>& w_out, Mat<n>& v_out) const {
    if (!has_eig) {
      eig_ok = eigh<n>(moment0(), eig_w, eig_v) || all_finite<n>(eig_w);
      has_eig = true;
    }
    w_out = eig_w; v_out = eig_v;
    return eig_ok;
  }

  // fill xi and T rows from x (call once after x, N, model are set)
  void prepare(Workspace& work) {
    prepare_lazy(work);
    ensure();
  }
  // the same, deferred to the first use of xi / t (the power-sum paths of the conic never
  // read them)
  void prepare_lazy(Workspace& work) {
    ws = &work;
    has_m = has_eig = false;
    prepared = false;
    if constexpr (std::is_same_v<Model, Conic>) { ps6.reset(); ps4.reset(); }
  }
  void ensure() const {
    if (prepared) return;
    double* xiw = ws->xi.data();
    double* tw = ws->t.data();
    for (int a = 0; a < N; ++a) {
      model.embed(x + a * d, xiw + a * n);
      model.jac_rows(x + a * d, tw + a * d * n);
    }
    xi = xiw;
    t = tw;
    prepared = true;
  }

  double wsum() const {
    double s = 0.0;
    for (int a = 0; a < N; ++a) s += w[a];
    return s;
  }

  // sum_a c_a w_a xi_a xi_a^T (c == nullptr: c = 1)
  Mat<n> moment(const double* c = nullptr) const {
    if constexpr (std::is_same_v<Model, Fundamental>) return fund_moment(x, w, c, N, model.f0);
    ensure();
    Mat<n> m = zeros<n>();
    for (int a = 0; a < N; ++a) {
      const double wa = c ? w[a] * c[a] : w[a];
      if (wa == 0.0) continue;
      const double* z = xi + a * n;
      for (int i = 0; i < n; ++i) {  // (whole rows: a fixed-length loop that vectorizes;
        const double zi = wa * z[i];  // the upper triangle is kept, the same numbers)
        for (int j = 0; j < n; ++j) m[i * n + j] += zi * z[j];
      }
    }
    mirror_upper<n>(m);
    return m;
  }

  // V0[xi_a] of one point (n x n)
  Mat<n> v0(int a) const {
    ensure();
    Mat<n> v = zeros<n>();
    const double* ta = t + a * d * n;
    for (int j = 0; j < d; ++j)
      for (int k = 0; k < d; ++k) {
        const double cjk = cov ? cov[a * d * d + j * d + k] : (j == k ? 1.0 : 0.0);
        if (cjk == 0.0) continue;
        for (int p = 0; p < n; ++p) {
          const double tp = cjk * ta[j * n + p];
          for (int q2 = 0; q2 < n; ++q2) v[p * n + q2] += tp * ta[k * n + q2];
        }
      }
    return v;
  }

  // sum_a c_a w_a V0[xi_a] (c == nullptr: c = 1)
  Mat<n> vsum(const double* c = nullptr) const {
    if constexpr (std::is_same_v<Model, Conic>) {  // N_T from the power sums
      if (!c && !cov && model.f0 == 1.0) return ps6 ? ps6->vsum() : conic_sums4().vsum();
    }
    if constexpr (std::is_same_v<Model, Fundamental>) {
      if (!cov) return fund_vsum(x, w, c, N, model.f0);
    }
    if (!cov) {  // structured form: sum_k (sum_a c_a w_a phi_ak) B_k
      double s[Model::K] = {};
      double ph[Model::K];
      for (int a = 0; a < N; ++a) {
        const double wa = c ? w[a] * c[a] : w[a];
        if (wa == 0.0) continue;
        model.phi(x + a * d, ph);
        for (int k = 0; k < Model::K; ++k) s[k] += wa * ph[k];
      }
      return Model::basis_sum(s);
    }
    ensure();
    Mat<n> m = zeros<n>();
    for (int a = 0; a < N; ++a) {
      const double wa = c ? w[a] * c[a] : w[a];
      if (wa == 0.0) continue;
      const double* ta = t + a * d * n;
      const double* ca = cov + a * d * d;
      for (int j = 0; j < d; ++j)
        for (int k = 0; k < d; ++k) {
          const double cjk = wa * ca[j * d + k];
          if (cjk == 0.0) continue;
          for (int p = 0; p < n; ++p) {
            const double tp = cjk * ta[j * n + p];
            for (int q2 = p; q2 < n; ++q2) m[p * n + q2] += tp * ta[k * n + q2];
          }
        }
    }
    mirror_upper<n>(m);
    return m;
  }

  // (T_a^T y) for one point, then (y, V0_a y') forms
  void tdot(int a, const Vec<n>& y, double* out) const {
    if constexpr (std::is_same_v<Model, Fundamental>) {  // (a = F p', b = F^T p)
      model.jac_rows_dot(x + a * d, y, out);
      return;
    }
    ensure();
    const double* ta = t + a * d * n;
    for (int j = 0; j < d; ++j) out[j] = dot<n>(ta + j * n, y);
  }
  double quad(int a, const double* ty) const {  // ty^T C_a ty
    if (!cov) { double s = 0.0; for (int j = 0; j < d; ++j) s += ty[j] * ty[j]; return s; }
    const double* ca = cov + a * d * d;
    double s = 0.0;
    for (int j = 0; j < d; ++j) for (int k = 0; k < d; ++k) s += ty[j] * ca[j * d + k] * ty[k];
    return s;
  }
  // q_a = (u, V0_a u) for every point
  void vu(const Vec<n>& u, double* q) const {
    double ty[d];
    for (int a = 0; a < N; ++a) { tdot(a, u, ty); q[a] = quad(a, ty); }
  }
  // V0_a y for one point
  void vapply(int a, const Vec<n>& y, double* out) const {
    double ty[d], cty[d];
    tdot(a, y, ty);
    for (int j = 0; j < d; ++j) {
      if (!cov) { cty[j] = ty[j]; continue; }
      double s = 0.0;
      for (int k = 0; k < d; ++k) s += cov[a * d * d + j * d + k] * ty[k];
      cty[j] = s;
    }
    if constexpr (std::is_same_v<Model, Fundamental>) {  // T c = c0 e0⊗p' + c1 e1⊗p' + p⊗(c2, c3, 0)
      const double* xa = x + a * d;
      const double p[3] = {xa[0], xa[1], model.f0}, q[3] = {xa[2], xa[3], model.f0};
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          out[3 * i + j] = (i < 2 ? cty[i] * q[j] : 0.0) + (j < 2 ? p[i] * cty[2 + j] : 0.0);
      return;
    }
    ensure();
    const double* ta = t + a * d * n;
    for (int p = 0; p < n; ++p) {
      double s = 0.0;
      for (int j = 0; j < d; ++j) s += ta[j * n + p] * cty[j];
      out[p] = s;
    }
  }
  // tr[m V0_a] for symmetric m: sum_jk C_jk t_k^T m t_j
  double trace_v0(int a, const Mat<n>& m) const {
    ensure();
    const double* ta = t + a * d * n;
    double s = 0.0;
    for (int j = 0; j < d; ++j)
      for (int k = 0; k < d; ++k) {
        const double cjk = cov ? cov[a * d * d + j * d + k] : (j == k ? 1.0 : 0.0);
        if (cjk == 0.0) continue;
        double acc = 0.0;
        for (int p = 0; p < n; ++p) {
          double mp = 0.0;
          for (int q2 = 0; q2 < n; ++q2) mp += m[p * n + q2] * ta[j * n + q2];
          acc += ta[k * n + p] * mp;
        }
        s += cjk * acc;
      }
    return s;
  }
  // tr[m V0_a] for every point (identity covariance: sum_k phi_ak tr[m B_k], O(K) a point)
  void trace_v0_all(const Mat<n>& m, double* out) const {
    if (cov) { for (int a = 0; a < N; ++a) out[a] = trace_v0(a, m); return; }
    double coef[Model::K];
    for (int k = 0; k < Model::K; ++k) {
      double e[Model::K] = {};
      e[k] = 1.0;
      const Mat<n> b = Model::basis_sum(e);
      double s = 0.0;
      for (int i = 0; i < n * n; ++i) s += m[i] * b[i];
      coef[k] = s;
    }
    double ph[Model::K];
    for (int a = 0; a < N; ++a) {
      model.phi(x + a * d, ph);
      double s = 0.0;
      for (int k = 0; k < Model::K; ++k) s += ph[k] * coef[k];
      out[a] = s;
    }
  }
  double residual(int a, const Vec<n>& u) const {
    if constexpr (std::is_same_v<Model, Conic>) {
      if (!prepared) {  // (u, xi(x)) from x itself
        const double X = x[2 * a], Y = x[2 * a + 1], f = model.f0;
        return X * (X * u[0] + 2 * Y * u[1] + 2 * f * u[3]) + Y * (Y * u[2] + 2 * f * u[4]) + f * f * u[5];
      }
    }
    ensure();
    return dot<n>(xi + a * n, u);
  }

  // Signed Sampson distances s_a (NaN-free: inf where q = 0 and r != 0) and
  // J = sum_a w_a s_a^2.  s may be nullptr.
  double sampson(const Vec<n>& u, double* s) const {
    if constexpr (std::is_same_v<Model, Fundamental>) {
      if (!cov) return fund_sampson(x, w, N, u, model.f0, s);  // (fundamental_sums.hpp)
    }
    double j = 0.0;
    if constexpr (std::is_same_v<Model, Conic>) {
      if (!cov) {  // (four lanes of partial sums, combined in a fixed order: vectorizable)
        const double f = model.f0;
        const double u0 = u[0], u1 = u[1], u2 = u[2], u3 = f * u[3], u4 = f * u[4], u5 = f * f * u[5];
        auto one = [&](int b) {
          const double X = x[2 * b], Y = x[2 * b + 1];
          const double g0 = X * u0 + Y * u1 + u3, g1 = X * u1 + Y * u2 + u4;
          const double q = 4 * (g0 * g0 + g1 * g1);
          const double r = X * (g0 + u3) + Y * (g1 + u4) + u5;
          return q > 0 ? r / std::sqrt(q) : (r == 0.0 ? 0.0 : kInf);
        };
        V4 jl = v4(0.0);
        const V4 zero = v4(0.0), inf = v4(kInf);
        int a = 0;
        for (; a + 4 <= N; a += 4) {  // (four lanes, simd.hpp)
          const V4 X = load_x4(x, a), Y = load_y4(x, a);
          const V4 g0 = X * u0 + Y * u1 + u3, g1 = X * u1 + Y * u2 + u4;
          const V4 q = 4.0 * (g0 * g0 + g1 * g1);
          const V4 r = X * (g0 + u3) + Y * (g1 + u4) + u5;
          const V4 sa = select(q > 0.0, r / vsqrt(q), select(r == 0.0, zero, inf));
          if (s) for (int k = 0; k < 4; ++k) s[a + k] = sa[k];
          const V4 wk = load4(w, a);
          jl += select(wk > 0.0, wk * sa * sa, zero);
        }
        j = (jl[0] + jl[1]) + (jl[2] + jl[3]);
        for (; a < N; ++a) {
          const double sa = one(a);
          if (s) s[a] = sa;
          if (w[a] > 0) j += w[a] * sa * sa;
        }
        return j;
      }
    }
    double ty[d];
    ensure();  // (every point's residual by the same formula, whatever was computed before)
    for (int a = 0; a < N; ++a) {
      const double r = residual(a, u);
      tdot(a, u, ty);
      const double q = quad(a, ty);
      double sa;
      if (q > 0) sa = r / std::sqrt(q);
      else sa = (r == 0.0) ? 0.0 : kInf;
      if (s) s[a] = sa;
      if (w[a] > 0) j += w[a] * sa * sa;
    }
    return j;
  }
  // J(u), NaN for non-finite u or J
  double cost(const Vec<n>& u) const {
    if (!all_finite<n>(u)) return kNaN;
    const double j = sampson(u, nullptr);
    return std::isfinite(j) ? j : kNaN;
  }

  // FNS matrices at u: M = sum w W xi xi^T, L = sum w W^2 r^2 V0 (X = M - L)
  void fns_matrices(const Vec<n>& u, Mat<n>& m, Mat<n>& l) const {
    if constexpr (std::is_same_v<Model, Conic>) {
      if (!cov && model.f0 == 1.0) { conic_fns_matrices(x, w, N, u, m, l); return; }
    }
    if constexpr (std::is_same_v<Model, Fundamental>) {
      if (!cov) { fund_fns_matrices(x, w, N, u, model.f0, m, l); return; }
    }
    ensure();
    double* wt = ws->q.data();
    double* c2 = ws->r.data();
    double ty[d];
    for (int a = 0; a < N; ++a) {
      tdot(a, u, ty);
      const double q = quad(a, ty);
      const double W = q > 0 ? 1.0 / q : 0.0;
      const double r = residual(a, u);
      wt[a] = W;
      c2[a] = W * W * r * r;
    }
    m = moment(wt);
    l = vsum(c2);
  }
};

}  // namespace geomfit
