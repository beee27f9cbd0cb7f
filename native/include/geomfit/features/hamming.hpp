// Brute-force Hamming matching of 256-bit binary descriptors (32 bytes each): for every
// descriptor of the first set its nearest and second-nearest in the second set, and for every
// descriptor of the second set its nearest in the first (the cross check).  Ties go to the
// lowest index, as numpy's argmin.  The rows of the first set may be split over threads:
// each block keeps its own column minima, merged in block order, so the result is the same
// for any thread count.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <system_error>
#include <thread>
#include <vector>

namespace geomfit::features {

struct HammingResult {
  std::vector<std::int32_t> best;    // (N,) index into the second set
  std::vector<std::int32_t> d1, d2;  // (N,) nearest and second-nearest distances
  std::vector<std::int32_t> back;    // (M,) index into the first set of each one's nearest
};

// a block of rows [i0, i1) of the first set against all m of the second: the rows' results
// into r, the block's column minima into col_d / col_i
struct HammingBlock {
  std::size_t i0, i1;
  std::vector<std::int32_t> col_d, col_i;
};

inline int popcount64(std::uint64_t v) { return __builtin_popcountll(v); }

// the loop; compiled twice (with and without the POPCNT instruction) by the callers below
template <class Pop>
inline void hamming_loop(const std::uint64_t* a, const std::uint64_t* b, std::size_t m, HammingResult& r,
                         HammingBlock& blk, Pop pop) {
  blk.col_d.assign(m, std::numeric_limits<std::int32_t>::max());
  blk.col_i.assign(m, -1);
  for (std::size_t i = blk.i0; i < blk.i1; ++i) {
    const std::uint64_t a0 = a[4 * i], a1 = a[4 * i + 1], a2 = a[4 * i + 2], a3 = a[4 * i + 3];
    std::int32_t best = 1 << 20, second = 1 << 20, arg = -1;
    for (std::size_t j = 0; j < m; ++j) {
      const std::uint64_t* q = b + 4 * j;
      const std::int32_t d = pop(a0 ^ q[0]) + pop(a1 ^ q[1]) + pop(a2 ^ q[2]) + pop(a3 ^ q[3]);
      if (d < second) {
        if (d < best) {
          second = best;
          best = d;
          arg = static_cast<std::int32_t>(j);
        } else {
          second = d;
        }
      }
      if (d < blk.col_d[j]) {
        blk.col_d[j] = d;
        blk.col_i[j] = static_cast<std::int32_t>(i);
      }
    }
    r.best[i] = arg;
    r.d1[i] = best;
    r.d2[i] = m > 1 ? second : best;
  }
}

#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
__attribute__((target("popcnt"))) inline void hamming_popcnt(const std::uint64_t* a, const std::uint64_t* b,
                                                             std::size_t m, HammingResult& r,
                                                             HammingBlock& blk) {
  hamming_loop(a, b, m, r, blk, [](std::uint64_t v) { return static_cast<std::int32_t>(__builtin_popcountll(v)); });
}
inline bool have_popcnt() { return __builtin_cpu_supports("popcnt"); }
#else
inline void hamming_popcnt(const std::uint64_t* a, const std::uint64_t* b, std::size_t m, HammingResult& r,
                           HammingBlock& blk) {
  hamming_loop(a, b, m, r, blk, [](std::uint64_t v) { return static_cast<std::int32_t>(popcount64(v)); });
}
inline bool have_popcnt() { return true; }
#endif

// at least this many rows per thread (a block of 256 x 2000 is ~1 ms)
inline constexpr std::size_t kRowsPerThread = 256;

// a (n, 32) and b (m, 32) descriptor bytes; n_threads <= 0: every core
inline HammingResult hamming_match(const std::uint8_t* a, std::size_t n, const std::uint8_t* b, std::size_t m,
                                   int n_threads = 1) {
  HammingResult r;
  r.best.assign(n, -1);
  r.d1.assign(n, 0);
  r.d2.assign(n, 0);
  r.back.assign(m, -1);
  if (n == 0 || m == 0) return r;
  std::vector<std::uint64_t> wa(4 * n), wb(4 * m);
  std::memcpy(wa.data(), a, 32 * n);
  std::memcpy(wb.data(), b, 32 * m);
  std::size_t t = n_threads > 0 ? static_cast<std::size_t>(n_threads)
                                : std::max<std::size_t>(1, std::thread::hardware_concurrency());
  t = std::max<std::size_t>(1, std::min(t, n / kRowsPerThread));
  std::vector<HammingBlock> blocks(t);
  for (std::size_t k = 0; k < t; ++k) blocks[k] = HammingBlock{k * n / t, (k + 1) * n / t, {}, {}};
  const bool pc = have_popcnt();
  auto run = [&](std::size_t k) {
    if (pc) {
      hamming_popcnt(wa.data(), wb.data(), m, r, blocks[k]);
    } else {
      hamming_loop(wa.data(), wb.data(), m, r, blocks[k],
                   [](std::uint64_t v) { return static_cast<std::int32_t>(popcount64(v)); });
    }
  };
  if (t == 1) {
    run(0);
  } else {
    std::vector<std::thread> pool;
    pool.reserve(t - 1);
    try {
      for (std::size_t k = 1; k < t; ++k) pool.emplace_back(run, k);
    } catch (const std::system_error&) {  // no more threads: the rest on this one
    }
    run(0);
    for (std::size_t k = pool.size() + 1; k < t; ++k) run(k);
    for (std::thread& th : pool) th.join();
  }
  // column minima in block order: a later block wins only when strictly closer (ties keep
  // the lowest row, as one pass would)
  std::vector<std::int32_t> col_d = std::move(blocks[0].col_d);
  r.back = std::move(blocks[0].col_i);
  for (std::size_t k = 1; k < t; ++k)
    for (std::size_t j = 0; j < m; ++j)
      if (blocks[k].col_d[j] < col_d[j]) {
        col_d[j] = blocks[k].col_d[j];
        r.back[j] = blocks[k].col_i[j];
      }
  return r;
}

}  // namespace geomfit::features
