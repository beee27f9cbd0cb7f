// The native consensus loop's entry point, one per instruction set (robust_base.cpp,
// robust_avx2.cpp compile native/kernels/robust.inc as the kernels are compiled, see
// entry.hpp); robust_bindings.cpp picks one at run time.  Plain pointers and scalars.
#pragma once

#include <cstdint>

namespace geomfit_entry {

struct RobustArgs {
  int model;                    // 0: fundamental matrix (x T * 4), 1: conic (x T * 2)
  const double* x;              // finite points
  const std::int64_t* offsets;  // P + 1
  std::int64_t n_problems;
  const double* pf;             // the float options (robust_bindings.cpp, unpack)
  const std::int64_t* pi;       // the integer options
  std::uint64_t seed;
  double f0;
  int solver;                   // F: 7 or 8
  int n_threads;                // resolved (>= 1)
  std::int64_t* ints;           // P * 4
  double* dbl;                  // P * (1 + 2 n)
  unsigned char* mask;          // T
  double* weights;              // T
};

using RobustFn = void (*)(const RobustArgs&);

}  // namespace geomfit_entry
