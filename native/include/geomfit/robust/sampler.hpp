// Minimal samples from a counter-based generator: the k-th draw of trial `trial` of problem
// `problem` is splitmix64 of a key made from (seed, problem, trial, k), so a sample depends
// on nothing but its coordinates in that grid (the same samples for any thread count, any
// batch composition and any order of evaluation).
#pragma once

#include <cstdint>

namespace geomfit {
namespace robust {

// splitmix64's finalizer (Steele, Lea & Flood 2014, Fast splittable pseudorandom number
// generators): a bijection of 64-bit words with full avalanche
inline std::uint64_t mix64(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

struct CounterRng {
  std::uint64_t key;  // (seed, problem) mixed
  CounterRng(std::uint64_t seed, std::uint64_t problem) : key(mix64(mix64(seed) ^ (problem * 0xD1B54A32D192ED03ULL))) {}
  // the k-th 64-bit word of trial t
  std::uint64_t word(std::uint64_t t, std::uint64_t k) const {
    return mix64(key ^ mix64(t * 0x9E3779B97F4A7C15ULL + k));
  }
  // uniform integer in [0, n): the top 53 bits as a double in [0, 1) times n (exact
  // products below 2^53; the bias is below n / 2^53)
  int below(std::uint64_t t, std::uint64_t k, int n) const {
    const double u = static_cast<double>(word(t, k) >> 11) * 0x1.0p-53;
    const int v = static_cast<int>(u * n);
    return v < n ? v : n - 1;
  }
};

// s distinct indices in [0, n) for trial t (n >= s): rejection of repeats (n >= 4 s) or a
// partial Fisher-Yates shuffle over a scratch array of n entries (n < 4 s)
inline void draw_sample(const CounterRng& rng, std::uint64_t t, int n, int s, int* out) {
  if (n < 4 * s) {
    int perm[64];
    for (int i = 0; i < n; ++i) perm[i] = i;
    for (int i = 0; i < s; ++i) {
      const int j = i + rng.below(t, static_cast<std::uint64_t>(i), n - i);
      const int tmp = perm[i]; perm[i] = perm[j]; perm[j] = tmp;
      out[i] = perm[i];
    }
    return;
  }
  std::uint64_t k = 0;
  for (int i = 0; i < s; ++i) {
    for (;;) {
      const int v = rng.below(t, k++, n);
      bool dup = false;
      for (int j = 0; j < i; ++j) dup = dup || out[j] == v;
      if (!dup) { out[i] = v; break; }
    }
  }
}

}  // namespace robust
}  // namespace geomfit
