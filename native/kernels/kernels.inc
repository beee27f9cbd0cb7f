// The body of native/kernels/{base,avx2}.cpp (see entry.hpp): the entry points over the
// headers of include/geomfit, in the namespace `geomfit` of the including file.
#include "entry.hpp"

#include "geomfit/batch.hpp"
#include "geomfit/conic_fit.hpp"
#include "geomfit/fundamental_fit.hpp"

namespace geomfit {

void fit_conic_batch(const geomfit_entry::FitArgs& a) {
  const ConicInput in{a.x, a.offsets, a.w, a.cov, a.u0, a.f0};
  const ConicOutput out{a.rec, a.ints, a.resid, a.xhat, a.hyperaccurate ? kRecHyper : kRec};
  Options opt;
  opt.tol = a.tol;
  opt.max_iter = a.max_iter;
  opt.init = static_cast<Init>(a.init);
  opt.stabilized = a.stabilized;
  opt.safeguard = a.safeguard;
  opt.inner = a.inner;
  opt.starts = a.starts;
  opt.hyperaccurate = a.hyperaccurate;
  const int method = a.method;
  parallel_for(a.n_problems, a.n_threads, [&](std::int64_t i, Workspace& ws) {
    fit_one_conic(i, in, out, method, opt, ws);
  });
}

void conic_cov_batch(const geomfit_entry::CovArgs& a) {
  const ConicInput in{a.x, a.offsets, a.w, a.cov, nullptr, a.f0};
  parallel_for(a.n_problems, a.n_threads, [&](std::int64_t i, Workspace& ws) {
    conic_cov_one(i, in, a.rec, a.rec_stride, a.ints, a.out, ws);
  });
}

void conic_residuals_batch(const geomfit_entry::CovArgs& a) {
  const ConicInput in{a.x, a.offsets, a.w, a.cov, nullptr, a.f0};
  parallel_for(a.n_problems, a.n_threads, [&](std::int64_t i, Workspace& ws) {
    conic_residuals_one(i, in, a.rec, a.rec_stride, a.ints, a.out, ws);
  });
}

void fit_fundamental_batch(const geomfit_entry::FundArgs& a) {
  const FundInput in{a.x, a.offsets, a.w, a.cov, a.u0, a.f0};
  const FundOutput out{a.rec, a.ints, a.resid};
  FundOptions fo;
  fo.base.tol = a.tol;
  fo.base.max_iter = a.max_iter;
  fo.base.init = static_cast<Init>(a.init);
  fo.base.stabilized = a.stabilized;
  fo.base.safeguard = a.safeguard;
  fo.init = a.method_init;
  fo.efns_tol = a.efns_tol;
  fo.correct = a.correct;
  fo.rank = a.rank;
  fo.planar = a.planar;
  const int method = a.method;
  parallel_for(a.n_problems, a.n_threads, [&](std::int64_t i, Workspace& ws) {
    fit_one_fundamental(i, in, out, method, fo, ws);
  });
}

}  // namespace geomfit
