// Run-time choice of the kernel build (kernels/entry.hpp): AVX2 + FMA where the processor
// has both, else the baseline; GEOMFIT_ISA=base in the environment, or _core.set_isa,
// forces the baseline (the tests compare the two).  Both builds give the same results up
// to rounding (FMA contracts products and sums); each is bit-identical for any thread
// count and batch composition.
#pragma once

#include <cstdlib>
#include <cstring>
#include <string>

#include "entry.hpp"

namespace geomfit {
void fit_conic_batch(const geomfit_entry::FitArgs&);
void conic_cov_batch(const geomfit_entry::CovArgs&);
void conic_residuals_batch(const geomfit_entry::CovArgs&);
void fit_fundamental_batch(const geomfit_entry::FundArgs&);
}  // namespace geomfit

#if defined(GEOMFIT_HAVE_AVX2)
namespace geomfit_avx2 {
void fit_conic_batch(const geomfit_entry::FitArgs&);
void conic_cov_batch(const geomfit_entry::CovArgs&);
void conic_residuals_batch(const geomfit_entry::CovArgs&);
void fit_fundamental_batch(const geomfit_entry::FundArgs&);
}  // namespace geomfit_avx2
#endif

namespace geomfit_entry {

struct Kernels {
  FitFn fit;
  CovFn cov;
  CovFn resid;
  FundFn fund;
  const char* isa;
};

inline bool cpu_has_avx2() {
#if defined(GEOMFIT_HAVE_AVX2)
  __builtin_cpu_init();
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return false;
#endif
}

// "base", "avx2", or "" / anything else = the best the processor has
inline Kernels select_kernels(const std::string& want) {
#if defined(GEOMFIT_HAVE_AVX2)
  if (want != "base" && cpu_has_avx2())
    return {&geomfit_avx2::fit_conic_batch, &geomfit_avx2::conic_cov_batch,
            &geomfit_avx2::conic_residuals_batch, &geomfit_avx2::fit_fundamental_batch, "avx2"};
#else
  (void)want;
#endif
  return {&geomfit::fit_conic_batch, &geomfit::conic_cov_batch, &geomfit::conic_residuals_batch,
          &geomfit::fit_fundamental_batch, "base"};
}

inline std::string isa_from_env() {
  const char* e = std::getenv("GEOMFIT_ISA");
  return e ? std::string(e) : std::string();
}

}  // namespace geomfit_entry
