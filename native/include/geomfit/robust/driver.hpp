// One problem of the native consensus (robust/consensus.hpp) from the caller's points: the
// checks before any sampling (too few points; for F two identical images), the similarity
// normalization the loop runs in, the loop, and the models mapped back to the caller's
// coordinates.
#pragma once

#include <cmath>
#include <cstdint>

#include "consensus.hpp"

namespace geomfit {
namespace robust {

// Per-problem outputs: ints (kRInts): reason | trials | candidates | points within the
// threshold of the best model; dbl (1 + 2 n): log10 NFA | model u | start u (NaN: none);
// mask (N) 0/1 and weights (N) over the problem's points
constexpr int kRInts = 4;

template <int n> struct ProblemOut {
  std::int64_t* ints;
  double* dbl;
  unsigned char* mask;
  double* weights;
};

template <int n> inline void write_result(const Result<n>& r, int N, const ProblemOut<n>& o,
                                          const Vec<n>& mu, const Vec<n>& su) {
  o.ints[0] = r.reason; o.ints[1] = r.trials; o.ints[2] = r.n_cand; o.ints[3] = r.n_in;
  o.dbl[0] = r.lnfa;
  for (int k = 0; k < n; ++k) { o.dbl[1 + k] = mu[k]; o.dbl[1 + n + k] = su[k]; }
  const bool have = !r.mask.empty();
  for (int a = 0; a < N; ++a) {
    const unsigned char m = have ? r.mask[static_cast<std::size_t>(a)] : 0;
    o.mask[a] = m;
    o.weights[a] = r.weights.empty() ? static_cast<double>(m) : r.weights[static_cast<std::size_t>(a)];
  }
}

template <int n> inline void write_early(int reason, int N, const ProblemOut<n>& o) {
  Result<n> r;
  r.reason = reason;
  Vec<n> nan;
  nan.fill(kNaN);
  write_result<n>(r, N, o, nan, nan);
}

// The loop on the points (N, d) shifted by the centre c (d values) and divided by m.scale;
// the estimates written back in the caller's coordinates.
template <class Robust>
inline void run_normalized(const double* x, int N, const double* c, Robust& m, const Params& o,
                           std::uint64_t problem, Workspace& ws, const ProblemOut<Robust::n>& out) {
  constexpr int n = Robust::n, d = Robust::d;
  Points<d> pts;
  pts.N = N;
  pts.x.resize(static_cast<std::size_t>(d * N));
  const double ir = 1.0 / m.scale;
  for (int a = 0; a < N; ++a)
    for (int k = 0; k < d; ++k)
      pts.x[static_cast<std::size_t>(d * a + k)] = (x[d * a + k] - c[k]) * ir;
  pts.set_cols();
  m.pts = &pts;
  Consensus<Robust> loop(m, pts, o, ws, problem);
  const Result<n> r = loop.run(o.threshold / m.scale, o.score_threshold / m.scale);
  Vec<n> mu, su;
  mu.fill(kNaN);
  su.fill(kNaN);
  if (r.has_u) mu = m.to_user(r.u);
  if (r.has_start) su = m.to_user(r.start);
  write_result<n>(r, N, out, mu, su);
}

// x (N, 4) finite correspondences in pixels; s = 7 or 8
inline void consensus_fundamental(const double* x, int N, const Params& o, int s, double f0,
                                  std::uint64_t problem, Workspace& ws, const ProblemOut<9>& out) {
  if (N < s) return write_early<9>(RS_TOO_FEW, N, out);
  {  // two identical images (estimators.FundamentalEstimator.check_data)
    double disp = 0.0, ext = 0.0;
    for (int k = 0; k < 4; ++k) {
      double lo = x[k], hi = x[k];
      for (int a = 1; a < N; ++a) { lo = std::min(lo, x[4 * a + k]); hi = std::max(hi, x[4 * a + k]); }
      ext = std::max(ext, hi - lo);
    }
    for (int a = 0; a < N; ++a)
      disp = std::max(disp, std::max(std::fabs(x[4 * a] - x[4 * a + 2]), std::fabs(x[4 * a + 1] - x[4 * a + 3])));
    if (disp <= kZeroDisparityRtol * ext) return write_early<9>(RS_DEGENERATE, N, out);
  }
  FundRobust m;
  m.s = s;
  m.f0u = f0;
  std::vector<double> w(static_cast<std::size_t>(N), 1.0);
  double rms;
  fundamental_normalization(x, w.data(), N, m.c, rms);
  m.scale = rms > 0 && std::isfinite(rms) ? rms : 1.0;
  run_normalized(x, N, m.c, m, o, problem, ws, out);
}

// x (N, 2) finite points in pixels
inline void consensus_conic(const double* x, int N, const Params& o, double f0, std::uint64_t problem,
                            Workspace& ws, const ProblemOut<6>& out) {
  if (N < 5) return write_early<6>(RS_TOO_FEW, N, out);
  ConicRobust m;
  m.f0u = f0;
  std::vector<double> w(static_cast<std::size_t>(N), 1.0);
  double sx = 0.0, sy = 0.0;
  for (int a = 0; a < N; ++a) { sx += x[2 * a]; sy += x[2 * a + 1]; }
  double rms;
  conic_normalization(x, w.data(), N, static_cast<double>(N), sx, sy, m.cx, m.cy, rms, false);
  m.scale = rms > 0 && std::isfinite(rms) ? rms : 1.0;
  const double c[2] = {m.cx, m.cy};
  run_normalized(x, N, c, m, o, problem, ws, out);
}

}  // namespace robust
}  // namespace geomfit
