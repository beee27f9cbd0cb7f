// Brute-force Hamming matching of 256-bit binary descriptors (32 bytes each): for every
// descriptor of the first set its nearest and second-nearest in the second set, and for every
// descriptor of the second set its nearest in the first (the cross check).  Ties go to the
// lowest index, as numpy's argmin.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

namespace geomfit::features {

struct HammingResult {
  std::vector<std::int32_t> best;    // (N,) index into the second set
  std::vector<std::int32_t> d1, d2;  // (N,) nearest and second-nearest distances
  std::vector<std::int32_t> back;    // (M,) index into the first set of each one's nearest
};

inline int popcount64(std::uint64_t v) { return __builtin_popcountll(v); }

// the loop; compiled twice (with and without the POPCNT instruction) by the callers below
template <class Pop>
inline void hamming_loop(const std::uint64_t* a, std::size_t n, const std::uint64_t* b, std::size_t m,
                         HammingResult& r, Pop pop) {
  std::vector<std::int32_t> col_d(m, std::numeric_limits<std::int32_t>::max());
  for (std::size_t i = 0; i < n; ++i) {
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
      if (d < col_d[j]) {
        col_d[j] = d;
        r.back[j] = static_cast<std::int32_t>(i);
      }
    }
    r.best[i] = arg;
    r.d1[i] = best;
    r.d2[i] = m > 1 ? second : best;
  }
}

#if (defined(__GNUC__) || defined(__clang__)) && (defined(__x86_64__) || defined(__i386__))
__attribute__((target("popcnt"))) inline void hamming_popcnt(const std::uint64_t* a, std::size_t n,
                                                             const std::uint64_t* b, std::size_t m,
                                                             HammingResult& r) {
  hamming_loop(a, n, b, m, r, [](std::uint64_t v) { return static_cast<std::int32_t>(__builtin_popcountll(v)); });
}
inline bool have_popcnt() { return __builtin_cpu_supports("popcnt"); }
#else
inline void hamming_popcnt(const std::uint64_t* a, std::size_t n, const std::uint64_t* b, std::size_t m,
                           HammingResult& r) {
  hamming_loop(a, n, b, m, r, [](std::uint64_t v) { return static_cast<std::int32_t>(popcount64(v)); });
}
inline bool have_popcnt() { return true; }
#endif

// a (n, 32) and b (m, 32) descriptor bytes
inline HammingResult hamming_match(const std::uint8_t* a, std::size_t n, const std::uint8_t* b, std::size_t m) {
  HammingResult r;
  r.best.assign(n, -1);
  r.d1.assign(n, 0);
  r.d2.assign(n, 0);
  r.back.assign(m, -1);
  if (n == 0 || m == 0) return r;
  std::vector<std::uint64_t> wa(4 * n), wb(4 * m);
  std::memcpy(wa.data(), a, 32 * n);
  std::memcpy(wb.data(), b, 32 * m);
  if (have_popcnt()) {
    hamming_popcnt(wa.data(), n, wb.data(), m, r);
  } else {
    hamming_loop(wa.data(), n, wb.data(), m, r,
                 [](std::uint64_t v) { return static_cast<std::int32_t>(popcount64(v)); });
  }
  return r;
}

}  // namespace geomfit::features
