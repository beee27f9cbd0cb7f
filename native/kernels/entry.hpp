// The kernels' entry points, one set per instruction set: native/kernels/base.cpp and
// native/kernels/avx2.cpp each compile the whole kernel (the headers of include/geomfit)
// once, the latter for AVX2 + FMA under the namespace geomfit_avx2 (so that no inline
// function of one build can stand in for the other's).  bindings.cpp picks one at run time
// (kernels/dispatch.hpp).  The arguments are plain pointers and scalars, the same types in
// both builds.
#pragma once

#include <cstdint>

namespace geomfit_entry {

struct FitArgs {
  const double* x;              // T * 2
  const std::int64_t* offsets;  // P + 1
  const double* w;              // T or nullptr
  const double* cov;            // T * 4 or nullptr
  const double* u0;             // P * 6 or nullptr
  double f0;
  double* rec;                  // P * kRec (P * kRecHyper with hyperaccurate)
  std::int64_t* ints;           // P * kInts
  double* resid;                // T, or nullptr (conic_residuals later)
  double* xhat;                 // T * 2 or nullptr
  int method;
  double tol;
  int max_iter;
  int init;
  bool stabilized;
  bool safeguard;
  int inner;
  int starts;
  bool hyperaccurate;
  std::int64_t n_problems;
  int n_threads;                // resolved (>= 1)
};

struct CovArgs {
  const double* x;
  const std::int64_t* offsets;
  const double* w;
  const double* cov;
  double f0;
  const double* rec;            // fit_conic's outputs (P * rec_stride)
  int rec_stride;
  const std::int64_t* ints;
  double* out;                  // P * 36 (covariances) or T (residuals)
  std::int64_t n_problems;
  int n_threads;
};

// fit_fundamental (fundamental_fit.hpp)
struct FundArgs {
  const double* x;              // T * 4
  const std::int64_t* offsets;  // P + 1
  const double* w;              // T or nullptr
  const double* cov;            // T * 16 or nullptr
  const double* u0;             // P * 9 or nullptr
  double f0;
  double* rec;                  // P * kFRec
  std::int64_t* ints;           // P * kFInts
  double* resid;                // T
  int method;
  double tol;
  int max_iter;
  int init;                     // generic methods: 0 Taubin, 1 HyperLS
  bool stabilized;
  bool safeguard;
  int method_init;              // efns / direct: their init option (-1: the default)
  double efns_tol;
  bool correct;
  int rank;
  bool planar;
  std::int64_t n_problems;
  int n_threads;                // resolved (>= 1)
};

using FitFn = void (*)(const FitArgs&);
using FundFn = void (*)(const FundArgs&);
using CovFn = void (*)(const CovArgs&);

}  // namespace geomfit_entry
