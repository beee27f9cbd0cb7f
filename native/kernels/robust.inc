// The body of native/kernels/robust_{base,avx2}.cpp (see robust_entry.hpp): the consensus
// loop of every problem of a call, in the namespace `geomfit` of the including file.
#include "robust_entry.hpp"

#include "geomfit/batch.hpp"
#include "geomfit/robust/driver.hpp"

namespace geomfit {

inline robust::Params unpack_robust(const double* f, const std::int64_t* i, std::uint64_t seed) {
  robust::Params o;
  o.threshold = f[0]; o.score_threshold = f[1]; o.confidence = f[2]; o.eta = f[3];
  o.lo_multiplier = f[4]; o.lo_support = f[5]; o.band = f[6]; o.influence = f[7]; o.core_tol = f[8];
  o.eta_closed = f[9];
  o.scoring = static_cast<int>(i[0]);
  o.min_trials = i[1]; o.max_trials = i[2]; o.first_batch = i[3]; o.max_batch = i[4]; o.batch_size = i[5];
  o.lo = i[6] != 0;
  o.lo_method = static_cast<int>(i[7]); o.lo_max_iter = static_cast<int>(i[8]);
  o.lo_iterations = static_cast<int>(i[9]); o.lo_steps = static_cast<int>(i[10]);
  o.small_lo_method = static_cast<int>(i[11]); o.small_lo_max = static_cast<int>(i[12]);
  o.small_lo_max_iter = static_cast<int>(i[13]);
  o.preempt_min_points = i[14]; o.preempt_points = i[15]; o.preempt_keep = i[16];
  o.significance = i[17] != 0;
  o.influence_min_dof = static_cast<int>(i[18]); o.core_method = static_cast<int>(i[19]);
  o.influence_rounds = static_cast<int>(i[20]);
  o.seed = seed;
  return o;
}

void robust_consensus_batch(const geomfit_entry::RobustArgs& a) {
  const robust::Params o = unpack_robust(a.pf, a.pi, a.seed);
  const std::size_t nd = a.model == 0 ? 19 : 13;
  parallel_for(a.n_problems, a.n_threads, [&](std::int64_t i, Workspace& ws) {
    const std::int64_t a0 = a.offsets[i];
    const int N = static_cast<int>(a.offsets[i + 1] - a0);
    const std::size_t ii = static_cast<std::size_t>(i);
    if (a.model == 0) {
      const robust::ProblemOut<9> po{a.ints + robust::kRInts * ii, a.dbl + nd * ii, a.mask + a0, a.weights + a0};
      robust::consensus_fundamental(a.x + 4 * a0, N, o, a.solver, a.f0, static_cast<std::uint64_t>(i), ws, po);
    } else {
      const robust::ProblemOut<6> po{a.ints + robust::kRInts * ii, a.dbl + nd * ii, a.mask + a0, a.weights + a0};
      robust::consensus_conic(a.x + 2 * a0, N, o, a.f0, static_cast<std::uint64_t>(i), ws, po);
    }
  });
}

}  // namespace geomfit
