// The batch driver: problems [0, P) run on a pool of threads, each problem computed by one
// thread with its own workspace and no cross-problem reduction, so the results are
// bit-identical for any thread count and any batch composition.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

#include "problem.hpp"

namespace geomfit {

inline int resolve_threads(int requested, std::int64_t n_problems, std::int64_t n_points) {
  // (hardware_concurrency reads /sys on Linux: tens of microseconds, so asked once)
  static const int hw = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  if (requested == 1 || n_problems <= 1) return 1;
  int t = requested <= 0 ? hw : requested;
  // a thread costs tens of microseconds to start: small batches run on the caller's thread
  const std::int64_t per_thread_min_points = 20000;
  const std::int64_t by_work = std::max<std::int64_t>(1, n_points / per_thread_min_points);
  t = static_cast<int>(std::min<std::int64_t>({static_cast<std::int64_t>(t), by_work, n_problems}));
  return std::max(t, 1);
}

//: points per problem up to which the calling thread keeps its workspace between calls
constexpr std::size_t kKeepWorkspacePoints = 1 << 16;

// body(problem_index, workspace)
template <class Body>
void parallel_for(std::int64_t n_problems, int n_threads, Body&& body) {
  if (n_threads <= 1 || n_problems <= 1) {
    // the calling thread keeps its workspace between calls: a single small fit would
    // otherwise spend microseconds allocating it
    static thread_local Workspace ws;
    for (std::int64_t i = 0; i < n_problems; ++i) body(i, ws);
    if (ws.x.size() > kKeepWorkspacePoints * 2) ws = Workspace();  // do not hoard memory
    return;
  }
  std::atomic<std::int64_t> next{0};
  const std::int64_t chunk = std::max<std::int64_t>(1, std::min<std::int64_t>(64, n_problems / (8 * n_threads)));
  auto worker = [&]() {
    Workspace ws;
    for (;;) {
      const std::int64_t start = next.fetch_add(chunk);
      if (start >= n_problems) break;
      const std::int64_t stop = std::min(n_problems, start + chunk);
      for (std::int64_t i = start; i < stop; ++i) body(i, ws);
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(n_threads - 1));
  for (int k = 1; k < n_threads; ++k) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
}

}  // namespace geomfit
