// The native sample-consensus loop of one problem, templated over the model
// (robust/models.hpp): the algorithm of src/geomfit/robust/_core.py (_consensus,
// _local_opt, _bounded_influence) step for step -- batches of minimal samples drawn from a
// counter-based generator (robust/sampler.hpp), the degeneracy test and the minimal solver,
// preemptive scoring on a fixed point subset, MSAC / RANSAC / LMedS losses on squared
// Sampson distances, local optimization by the registered methods' native kernels, the
// adaptive number of trials, the chance-consensus test and the bounded-influence step.  The
// final optimal refit stays with the caller (geomfit.fit's native kernel, as on the NumPy
// path).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <utility>
#include <vector>

#include "models.hpp"
#include "sampler.hpp"

namespace geomfit {
namespace robust {

enum Scoring : int { SC_MSAC = 0, SC_RANSAC = 1, SC_LMEDS = 2 };
// RobustFit.stop_reason (robust/result.py STOP_REASONS, in that order)
enum Reason : int { RS_CONVERGED = 0, RS_MAX_TRIALS = 1, RS_TOO_FEW = 2, RS_DEGENERATE = 3,
                    RS_NO_VALID = 4, RS_NO_CONSENSUS = 5 };

// the resolved RobustOptions (robust/options.py; thresholds in the caller's pixels)
struct Params {
  double threshold = 1.0, score_threshold = 1.5;
  int scoring = SC_MSAC;
  double confidence = 0.99, eta = 1.0;
  double eta_closed = 1.0;  // eta where the best model closes (the model's efficiency())
  std::int64_t min_trials = 0, max_trials = 10000, first_batch = 32, max_batch = 512,
               batch_size = -1;  // -1: adaptive
  bool lo = true;
  int lo_method = 0, lo_max_iter = 50, lo_iterations = 10, lo_steps = 3;
  double lo_multiplier = 3.0, lo_support = 0.5;
  int small_lo_method = -1, small_lo_max = 0, small_lo_max_iter = 50;
  std::int64_t preempt_min_points = 300, preempt_points = 100, preempt_keep = 8;
  bool significance = true;
  double band = 5.0;
  double influence = std::numeric_limits<double>::infinity();
  int influence_min_dof = 20, core_method = 0, influence_rounds = 0;
  double core_tol = 1e-6;
  std::uint64_t seed = 0;
};

template <int n> struct Result {
  int reason = RS_NO_VALID;
  std::int64_t trials = 0, n_cand = 0;
  int n_in = 0;              // points within the threshold of the best model
  double lnfa = kNaN;
  Vec<n> u, start;           // loop coordinates (start: NaN when none)
  bool has_u = false, has_start = false;
  std::vector<unsigned char> mask;
  std::vector<double> weights;  // (empty: none, the caller uses the mask)
};

// log P(X >= k), X ~ Binomial(m, p) (scipy.stats.binom.logsf(k - 1, m, p))
inline double binom_log_tail(int k, int m, double p) {
  if (!(p >= 0) || p > 1) return kNaN;
  if (k <= 0) return 0.0;
  if (k > m) return -kInf;
  if (p == 0) return -kInf;
  if (p == 1) return 0.0;
  const double lp = std::log(p), lq = std::log1p(-p);
  const double lg = std::lgamma(m + 1.0);
  double big = -kInf;
  std::vector<double> t(static_cast<std::size_t>(m - k + 1));
  for (int j = k; j <= m; ++j) {
    const double v = lg - std::lgamma(j + 1.0) - std::lgamma(m - j + 1.0) + j * lp + (m - j) * lq;
    t[static_cast<std::size_t>(j - k)] = v;
    big = std::max(big, v);
  }
  if (!std::isfinite(big)) return big;
  double s = 0.0;
  for (double v : t) s += std::exp(v - big);
  return big + std::log(s);
}

// log(1 - p) / log(1 - eta w^s), w = n_in / n (robust/_core.py _trials_needed)
inline double trials_needed(int n_in, int n, int s, double confidence, double eta) {
  if (n <= 0) return kInf;
  const double w = static_cast<double>(n_in) / n;
  if (w >= 1.0) return 0.0;
  const double ps = eta * std::pow(w, s);
  if (ps <= 0.0) return kInf;
  const double den = std::log1p(-ps);
  if (den == 0.0) return kInf;
  return std::ceil(std::log1p(-confidence) / den);
}

template <class M> class Consensus {
 public:
  static constexpr int n = M::n, d = M::d;
  Consensus(M& model, const Points<d>& pts, const Params& o, Workspace& ws, std::uint64_t problem)
      : m_(model), p_(pts), o_(o), ws_(ws), rng_(o.seed, problem), N_(pts.N) {}

  // the search on the problem's points, thresholds in the loop's units (t, ts)
  Result<n> run(double t, double ts) {
    Result<n> res;
    res.mask.assign(static_cast<std::size_t>(N_), 0);
    const int s = m_.sample_size();
    t2_ = t * t;
    ts2_ = ts * ts;
    const std::size_t N = static_cast<std::size_t>(N_);
    d2_.resize(N);
    bd2_.resize(N);
    lo_d2_.resize(N);
    tmp_d2_.resize(N);
    wbuf_.resize(N);
    for (int k = 0; k < d; ++k) cols_[k] = p_.cols[k].data();
    // preemptive scoring subset (fixed: drawn from the number of points, not the seed)
    bool pre = N_ >= o_.preempt_min_points;
    if (pre) {
      const int k = static_cast<int>(std::min<std::int64_t>(o_.preempt_points, N_));
      std::vector<int> idx(N);
      std::iota(idx.begin(), idx.end(), 0);
      const CounterRng prng(0x5eed, static_cast<std::uint64_t>(N_));
      for (int i = 0; i < k; ++i) {
        const int j = i + prng.below(0, static_cast<std::uint64_t>(i), N_ - i);
        std::swap(idx[static_cast<std::size_t>(i)], idx[static_cast<std::size_t>(j)]);
      }
      std::sort(idx.begin(), idx.begin() + k);
      npre_ = k;
      for (int c = 0; c < d; ++c) {
        pre_cols_[c].resize(static_cast<std::size_t>(k));
        for (int i = 0; i < k; ++i) pre_cols_[c][i] = p_.cols[c][idx[static_cast<std::size_t>(i)]];
        pre_ptr_[c] = pre_cols_[c].data();
      }
      pre_d2_.resize(static_cast<std::size_t>(k));
    }
    bool have_best = false;
    Vec<n> best_u{};
    double best_loss = kInf;
    int best_in = 0;
    std::int64_t trials = 0, n_cand = 0;
    double needed = kInf;
    const double min_t = static_cast<double>(o_.min_trials), max_t = static_cast<double>(o_.max_trials);
    std::int64_t b = o_.batch_size < 0 ? o_.first_batch : o_.batch_size;
    std::vector<Vec<n>> cand;
    std::vector<double> closs;
    std::vector<int> order;
    std::vector<std::pair<double, int>> top;
    int sidx[16];
    double sample[16 * d];
    Vec<n> sol[M::Kmax];
    for (;;) {
      const double limit = std::min(std::max(needed, min_t), max_t);
      if (static_cast<double>(trials) >= limit) break;
      if (o_.batch_size < 0 && trials) {
        const double bb = std::min({std::max(limit - static_cast<double>(trials), 16.0), 2.0 * static_cast<double>(b),
                                    static_cast<double>(o_.max_batch)});
        b = static_cast<std::int64_t>(bb);
      }
      const std::int64_t bb = std::min(b, o_.max_trials - trials);
      cand.clear();
      for (std::int64_t k = 0; k < bb; ++k) {
        draw_sample(rng_, static_cast<std::uint64_t>(trials + k), N_, s, sidx);
        for (int i = 0; i < s; ++i)
          for (int c = 0; c < d; ++c) sample[d * i + c] = p_.x[static_cast<std::size_t>(d * sidx[i] + c)];
        if (m_.degenerate(sample)) continue;
        const int ns = m_.solve(sample, sol);
        for (int r = 0; r < ns; ++r) cand.push_back(sol[r]);
      }
      trials += bb;
      if (cand.empty()) continue;
      n_cand += static_cast<std::int64_t>(cand.size());
      const int C = static_cast<int>(cand.size());
      order.resize(static_cast<std::size_t>(C));
      std::iota(order.begin(), order.end(), 0);
      int keep = C;
      const bool msac = o_.scoring == SC_MSAC;
      if (pre && C > o_.preempt_keep) {
        keep = static_cast<int>(o_.preempt_keep);
        if (msac) {
          // the `keep` best on the subset, ties by index (what a stable sort keeps); a
          // candidate's sum stops once it exceeds the keep-th best so far
          top.clear();
          for (int c = 0; c < C; ++c) {
            const double bound = static_cast<int>(top.size()) == keep ? top.back().first : kInf;
            const double l = M::msac_cols(cand[static_cast<std::size_t>(c)], pre_ptr_, npre_, ts2_, bound);
            const std::pair<double, int> e{l, c};
            if (static_cast<int>(top.size()) == keep && !(e < top.back())) continue;
            top.insert(std::upper_bound(top.begin(), top.end(), e), e);
            if (static_cast<int>(top.size()) > keep) top.pop_back();
          }
          for (int q = 0; q < keep; ++q) order[static_cast<std::size_t>(q)] = top[static_cast<std::size_t>(q)].second;
        } else {
          closs.resize(static_cast<std::size_t>(C));
          for (int c = 0; c < C; ++c) {
            M::dist2_cols(cand[static_cast<std::size_t>(c)], pre_ptr_, npre_, pre_d2_.data());
            closs[static_cast<std::size_t>(c)] = loss(pre_d2_.data(), npre_);
          }
          std::stable_sort(order.begin(), order.end(), [&](int x, int y) {
            return less(closs[static_cast<std::size_t>(x)], closs[static_cast<std::size_t>(y)]);
          });
        }
      }
      int j = -1;
      double lj = kInf;
      for (int q = 0; q < keep; ++q) {
        const int c = order[static_cast<std::size_t>(q)];
        double l;
        if (msac) {  // (a partial sum above the batch's best: that candidate cannot win)
          l = M::msac_cols(cand[static_cast<std::size_t>(c)], cols_, N_, ts2_, j < 0 ? kInf : lj);
        } else {
          M::dist2_cols(cand[static_cast<std::size_t>(c)], cols_, N_, d2_.data());
          l = loss(d2_.data(), N_);
        }
        if (j < 0 || less(l, lj)) { j = c; lj = l; }
      }
      M::dist2_cols(cand[static_cast<std::size_t>(j)], cols_, N_, d2_.data());
      if (msac) lj = loss(d2_.data(), N_);  // (the same sum as the other losses, in one order)
      const bool better = lj < best_loss;
      bool cand_lo = false;
      if (o_.lo && have_best && !better)
        cand_lo = count(d2_.data(), t2_) >= o_.lo_support * best_in;
      if (better || cand_lo) {
        Vec<n> uj = cand[static_cast<std::size_t>(j)];
        if (o_.lo) local_opt(uj, lj, have_best ? bd2_.data() : nullptr, t);
        if (lj < best_loss) {
          best_u = uj;
          best_loss = lj;
          std::copy(d2_.begin(), d2_.end(), bd2_.begin());
          best_in = count(bd2_.data(), t2_);
          have_best = true;
          needed = trials_needed(best_in, N_, s, o_.confidence,
                                 m_.efficiency(best_u, bd2_.data(), t2_, o_.eta, o_.eta_closed));
        }
      }
    }
    res.trials = trials;
    res.n_cand = n_cand;
    if (!have_best) { res.reason = RS_NO_VALID; return res; }
    res.u = best_u;
    res.has_u = true;
    res.n_in = best_in;
    {  // the chance-consensus test (robust/_core.py _log10_nfa)
      const int k = best_in - 2 * s;
      const int nb = count(bd2_.data(), o_.band * o_.band * t2_) - 2 * s;
      const double lt = std::log10(static_cast<double>(std::max<std::int64_t>(n_cand, 1)));
      res.lnfa = (k <= 0 || nb <= 0) ? lt : lt + binom_log_tail(k, nb, 1.0 / o_.band) / std::log(10.0);
    }
    if (o_.significance && !(res.lnfa < 0)) { res.reason = RS_NO_CONSENSUS; return res; }
    res.reason = std::max(needed, min_t) <= static_cast<double>(trials) ? RS_CONVERGED : RS_MAX_TRIALS;
    for (int a = 0; a < N_; ++a) res.mask[static_cast<std::size_t>(a)] = bd2_[static_cast<std::size_t>(a)] <= t2_;
    if (std::isfinite(o_.influence)) bounded_influence(res);
    return res;
  }

 private:
  M& m_;
  const Points<d>& p_;
  const Params& o_;
  Workspace& ws_;
  CounterRng rng_;
  int N_;
  double t2_ = 1.0, ts2_ = 1.0;
  std::vector<double> d2_, bd2_, lo_d2_, tmp_d2_, wbuf_, pre_d2_;
  const double* cols_[d];
  std::vector<double> pre_cols_[d];
  const double* pre_ptr_[d];
  int npre_ = 0;
  std::vector<double> med_;

  // a < b for losses (NaN last, as np.argmin / np.argsort see them)
  static bool less(double a, double b) { return a < b || (b != b && a == a); }

  int count(const double* d2, double lim2) const {
    int c = 0;
    for (int a = 0; a < N_; ++a) c += d2[a] <= lim2;
    return c;
  }

  // the loss (lower is better) of squared distances d2 (m of them) at the scoring threshold
  double loss(const double* d2, int m) {
    double msac = 0.0;
    for (int a = 0; a < m; ++a) msac += std::min(d2[a], ts2_);
    if (o_.scoring == SC_MSAC) return msac;
    if (o_.scoring == SC_RANSAC) {
      int c = 0;
      for (int a = 0; a < m; ++a) c += d2[a] <= ts2_;
      return -c + msac / (m * ts2_ * (1.0 + 1e-9) + 1e-300);
    }
    med_.assign(d2, d2 + m);  // the median of d^2 (np.median: the mean of the middle two)
    const std::size_t h = static_cast<std::size_t>(m / 2);
    std::nth_element(med_.begin(), med_.begin() + static_cast<std::ptrdiff_t>(h), med_.end());
    const double hi = med_[h];
    if (m % 2) return hi;
    const double lo = *std::max_element(med_.begin(), med_.begin() + static_cast<std::ptrdiff_t>(h));
    return lo == hi ? lo : 0.5 * (lo + hi);
  }

  // one LO refit of the points d2 <= lim2 (robust/_core.py _lo_refit)
  bool lo_refit(const double* d2, double lim2, const Vec<n>& u0, Vec<n>& u, double* out) {
    for (int a = 0; a < N_; ++a) wbuf_[static_cast<std::size_t>(a)] = d2[a] <= lim2 ? 1.0 : 0.0;
    const bool small = o_.small_lo_method >= 0 && N_ < o_.small_lo_max;
    return m_.refit(wbuf_.data(), small ? o_.small_lo_method : o_.lo_method, &u0, 1e-8,
                    small ? o_.small_lo_max_iter : o_.lo_max_iter, ws_, u, out);
  }

  bool same_set(const double* a2, const double* b2, double lim2) const {
    for (int a = 0; a < N_; ++a) if ((a2[a] <= lim2) != (b2[a] <= lim2)) return false;
    return true;
  }

  // local optimization (robust/_core.py _local_opt) of the model u with loss `loss_u` and
  // squared distances d2_; `known`: the best model's squared distances (or null).  Leaves
  // the best refit in u, loss_u, d2_.
  void local_opt(Vec<n>& u, double& loss_u, const double* known, double t) {
    const double mult = o_.lo_multiplier;
    const int steps = o_.lo_steps;
    Vec<n> ui = u, un;
    // ri: the distances of the last iterate (starts as d2_)
    std::copy(d2_.begin(), d2_.end(), lo_d2_.begin());
    if (steps > 1 && mult > 1) {
      for (int i = 0; i < steps; ++i) {
        const double k = mult + (1.0 - mult) * i / (steps - 1);
        const double kt = k * t;
        if (!lo_refit(lo_d2_.data(), kt * kt, ui, un, tmp_d2_.data())) break;
        ui = un;
        std::copy(tmp_d2_.begin(), tmp_d2_.end(), lo_d2_.begin());
        const double li = loss(lo_d2_.data(), N_);
        if (li < loss_u) { u = ui; loss_u = li; std::copy(lo_d2_.begin(), lo_d2_.end(), d2_.begin()); }
      }
    }
    // prev: the inlier set of the previous refit (lo_d2_ holds its distances)
    bool have_prev = false;
    for (int it = 0; it < o_.lo_iterations; ++it) {
      if (have_prev && same_set(d2_.data(), lo_d2_.data(), t2_)) break;
      if (known && same_set(d2_.data(), known, t2_)) break;
      std::copy(d2_.begin(), d2_.end(), lo_d2_.begin());
      have_prev = true;
      if (!lo_refit(d2_.data(), t2_, u, un, tmp_d2_.data())) break;
      const double ln = loss(tmp_d2_.data(), N_);
      if (!(ln < loss_u)) break;
      u = un;
      loss_u = ln;
      std::copy(tmp_d2_.begin(), tmp_d2_.end(), d2_.begin());
    }
  }

  // leverages h_a (robust/estimators.py leverages) of every point under u fitted to `mask`:
  // h_a = W_a (P xi_a)^T V (P xi_a), V = (P S P)^-_dof with S = sum_mask W xi xi^T, i.e.
  // h_a = W_a xi_a^T (P V P) xi_a (P symmetric), one n x n form per point
  void leverages(const Vec<n>& u, const std::vector<unsigned char>& mask, std::vector<double>& h) {
    const Mat<n> P = M::projector(u);
    const std::size_t N = static_cast<std::size_t>(N_);
    xis_.resize(N * n);
    wgt_.resize(N);
    Mat<n> S = zeros<n>();
    double tu[M::tu_dim];
    for (int a = 0; a < N_; ++a) {
      double* xi = xis_.data() + static_cast<std::size_t>(a) * n;
      m_.xi_tu(a, u, xi, tu);
      double q = 0.0;
      for (int k = 0; k < M::tu_dim; ++k) q += tu[k] * tu[k];
      const double W = q > 0 ? 1.0 / q : 0.0;
      wgt_[static_cast<std::size_t>(a)] = W;
      if (!mask[static_cast<std::size_t>(a)]) continue;
      for (int i = 0; i < n; ++i) {
        const double wi = W * xi[i];
        for (int j = i; j < n; ++j) S[i * n + j] += wi * xi[j];
      }
    }
    mirror_upper<n>(S);
    const Mat<n> A = matmul<n>(P, matmul<n>(S, P));
    double sc[n];
    for (int i = 0; i < n; ++i) sc[i] = std::sqrt(std::max(A[i * n + i], 1e-300));
    Mat<n> As;
    for (int i = 0; i < n; ++i) for (int j = 0; j < n; ++j) As[i * n + j] = A[i * n + j] / (sc[i] * sc[j]);
    Vec<n> ev; Mat<n> vec;
    h.assign(N, kNaN);
    if (!eigh<n>(As, ev, vec) && !all_finite<n>(ev)) return;
    Mat<n> V = zeros<n>();
    for (int t = n - M::dof; t < n; ++t) {
      const double inv = 1.0 / ev[t];
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) V[i * n + j] += vec[i * n + t] * inv * vec[j * n + t];
    }
    for (int i = 0; i < n; ++i) for (int j = 0; j < n; ++j) V[i * n + j] /= sc[i] * sc[j];
    const Mat<n> B = matmul<n>(P, matmul<n>(V, P));
    for (int a = 0; a < N_; ++a) {
      const double* xi = xis_.data() + static_cast<std::size_t>(a) * n;
      double acc = 0.0;
      for (int i = 0; i < n; ++i) {
        double r = 0.5 * B[i * n + i] * xi[i];
        for (int j = i + 1; j < n; ++j) r += B[i * n + j] * xi[j];
        acc += xi[i] * r;
      }
      h[static_cast<std::size_t>(a)] = 2.0 * wgt_[static_cast<std::size_t>(a)] * acc;
    }
  }
  std::vector<double> xis_, wgt_, h_;

  // step 6 of robust/_core.py ransac with an influence bound: _bounded_influence
  void bounded_influence(Result<n>& res) {
    const double c = o_.influence;
    const int dof = M::dof;
    std::vector<unsigned char>& mask = res.mask;
    const std::size_t N = static_cast<std::size_t>(N_);
    int ms = 0;
    for (auto v : mask) ms += v;
    if (ms < o_.influence_min_dof * dof) return;  // (weights = the mask, no start)
    const Vec<n> u0 = res.u;
    leverages(u0, mask, h_);
    std::vector<unsigned char> core(N);
    int cs = 0;
    bool same = true;
    for (std::size_t a = 0; a < N; ++a) {
      core[a] = mask[a] && h_[a] <= c * dof / ms;
      cs += core[a];
      same = same && core[a] == mask[a];
    }
    Vec<n> u_c{};
    bool has_c = false;
    if (cs > 2 * m_.sample_size() && !same) {
      for (std::size_t a = 0; a < N; ++a) wbuf_[a] = core[a] ? 1.0 : 0.0;
      has_c = m_.refit(wbuf_.data(), o_.core_method, &u0, o_.core_tol, 50, ws_, u_c, tmp_d2_.data());
      if (has_c) {
        bool changed = false;
        std::vector<unsigned char> nm(N);
        for (std::size_t a = 0; a < N; ++a) {
          nm[a] = core[a] || tmp_d2_[a] <= t2_;
          changed = changed || nm[a] != mask[a];
        }
        if (changed) {
          mask = nm;
          ms = 0;
          for (auto v : mask) ms += v;
          leverages(u_c, mask, h_);
        }
      }
    }
    res.weights.assign(N, 0.0);
    for (std::size_t a = 0; a < N; ++a) {
      if (!mask[a]) continue;
      double w = std::min(1.0, c * dof / (ms * h_[a]));
      if (!std::isfinite(w)) w = 0.0;  // (h = 0: inf -> 0, then 1 below, as the NumPy path)
      res.weights[a] = w > 0 ? w : 1.0;
    }
    Vec<n> u_f;
    bool fresh = m_.refit(res.weights.data(), o_.core_method, has_c ? &u_c : &u0, o_.core_tol, 50, ws_,
                          u_f, tmp_d2_.data());
    if (fresh) {
      u_c = u_f;
      has_c = true;
    }
    // influence_rounds (robust/_core.py _bounded_influence, step 5): the inliers re-judged
    // under the weighted fit u_c (tmp_d2_: its squared residuals) by deletion residuals,
    // the weights recomputed on that set, the weighted fit repeated
    for (int k = 0; k < o_.influence_rounds && fresh; ++k) {
      std::vector<unsigned char> m2(N);
      int c2 = 0;
      for (std::size_t a = 0; a < N; ++a) {
        m2[a] = tmp_d2_[a] <= t2_;
        c2 += m2[a];
      }
      if (c2 < o_.influence_min_dof * dof) break;
      leverages(u_c, m2, h_);
      c2 = 0;
      for (std::size_t a = 0; a < N; ++a) {
        if (!m2[a]) continue;
        const double g = std::max(1.0 - h_[a], 1e-12);  // (NaN h: NaN g, not kept)
        m2[a] = tmp_d2_[a] <= t2_ * g * g;
        c2 += m2[a];
      }
      if (c2 < o_.influence_min_dof * dof) break;
      leverages(u_c, m2, h_);
      mask = m2;
      ms = c2;
      for (std::size_t a = 0; a < N; ++a) {
        double w = 0.0;
        if (mask[a]) {
          w = std::min(1.0, c * dof / (ms * h_[a]));
          if (!std::isfinite(w)) w = 0.0;
          if (!(w > 0)) w = 1.0;
        }
        res.weights[a] = w;
      }
      fresh = m_.refit(res.weights.data(), o_.core_method, &u_c, o_.core_tol, 50, ws_, u_f, tmp_d2_.data());
      if (fresh) u_c = u_f;
    }
    if (has_c) { res.start = u_c; res.has_start = true; }
  }
};

}  // namespace robust
}  // namespace geomfit
