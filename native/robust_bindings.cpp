// geomfit._core's sample-consensus entry point (robust_consensus): the native loop of
// src/geomfit/robust/_core.py for the built-in models (include/geomfit/robust/).  Arrays in,
// arrays out; the options are checked in Python (robust/options.py), this layer only checks
// what it must to stay memory-safe.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <stdexcept>
#include <thread>
#include <vector>

#include "kernels/dispatch.hpp"
#include "kernels/robust_entry.hpp"

namespace nb = nanobind;

namespace geomfit {
void robust_consensus_batch(const geomfit_entry::RobustArgs&);
}
#if defined(GEOMFIT_HAVE_AVX2)
namespace geomfit_avx2 {
void robust_consensus_batch(const geomfit_entry::RobustArgs&);
}
#endif

namespace {

using CArr = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using IArr = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// the float and integer options, in the order of src/geomfit/robust/_native_loop.py (_pack)
constexpr std::size_t kPF = 10, kPI = 21;
constexpr int kRInts = 4;
// method ids below these: fundamental_fit.hpp FM_COUNT, methods/registry.hpp M_COUNT
constexpr int kFundMethods = 10, kConicMethods = 12;

// the build of the loop for this processor (GEOMFIT_ISA=base: the baseline, as the kernels)
geomfit_entry::RobustFn select_robust() {
#if defined(GEOMFIT_HAVE_AVX2)
  if (geomfit_entry::isa_from_env() != "base" && geomfit_entry::cpu_has_avx2())
    return &geomfit_avx2::robust_consensus_batch;
#endif
  return &geomfit::robust_consensus_batch;
}

void check_params(const double* f, const std::int64_t* i, int n_methods) {
  auto method_ok = [&](std::int64_t m, bool optional) { return (optional && m == -1) || (m >= 0 && m < n_methods); };
  auto fits_int = [](std::int64_t v, std::int64_t lo) { return v >= lo && v <= 2147483647; };
  const bool ok = f[0] > 0 && f[1] > 0 && f[2] > 0 && f[2] < 1 && f[3] > 0 && f[3] <= 1 && f[4] > 0 &&
                  f[5] > 0 && f[6] > 0 && f[7] > 0 && f[8] > 0 && f[9] > 0 && f[9] <= 1 && i[0] >= 0 && i[0] <= 2 && i[1] >= 0 &&
                  i[2] >= 1 && i[1] <= i[2] && i[3] >= 1 && i[4] >= 1 && (i[5] >= 1 || i[5] == -1) &&
                  method_ok(i[7], false) && fits_int(i[8], 1) && fits_int(i[9], 0) && fits_int(i[10], 0) &&
                  method_ok(i[11], true) && fits_int(i[12], 0) && fits_int(i[13], 1) && i[14] >= 0 &&
                  i[15] >= 1 && i[16] >= 1 && fits_int(i[18], 0) && method_ok(i[19], false) &&
                  fits_int(i[20], 0);
  if (!ok) throw std::invalid_argument("invalid robust options");
}

// model 0: fundamental matrix (x (T, 4), solver 7 or 8), 1: conic (x (T, 2))
nb::tuple robust_consensus(int model, CArr x, IArr offsets, CArr pf, IArr pi, std::uint64_t seed,
                           double f0, int solver, int n_threads) {
  if (model != 0 && model != 1) throw std::invalid_argument("model must be 0 (F) or 1 (conic)");
  const std::size_t d = model == 0 ? 4 : 2, n = model == 0 ? 9 : 6;
  if (x.ndim() != 2 || x.shape(1) != d) throw std::invalid_argument("x must be (T, " + std::to_string(d) + ")");
  if (pf.size() != kPF || pi.size() != kPI) throw std::invalid_argument("wrong number of options");
  if (model == 0 && solver != 7 && solver != 8) throw std::invalid_argument("solver must be 7 or 8");
  if (!(f0 > 0) || !std::isfinite(f0)) throw std::invalid_argument("f0 must be positive");
  const std::int64_t T = static_cast<std::int64_t>(x.shape(0));
  const std::int64_t* off = offsets.data();
  const std::size_t np1 = offsets.shape(0);
  if (np1 < 1 || off[0] != 0 || off[np1 - 1] != T)
    throw std::invalid_argument("offsets must start at 0 and end at the number of points");
  for (std::size_t i = 1; i < np1; ++i)
    if (off[i] < off[i - 1] || off[i] - off[i - 1] > 2147483647)
      throw std::invalid_argument("offsets must be non-decreasing");
  const double* xd = x.data();
  for (std::int64_t k = 0; k < T * static_cast<std::int64_t>(d); ++k)
    if (!std::isfinite(xd[k])) throw std::invalid_argument("x must be finite (the caller drops the other points)");
  check_params(pf.data(), pi.data(), model == 0 ? kFundMethods : kConicMethods);
  const std::size_t P = np1 - 1, t = static_cast<std::size_t>(T);
  const std::size_t nd = 1 + 2 * n;
  auto* ints = new std::int64_t[std::max<std::size_t>(P * kRInts, 1)];
  auto* dbl = new double[std::max<std::size_t>(P * nd, 1)];
  auto* mask = new bool[std::max<std::size_t>(t, 1)];
  auto* wts = new double[std::max<std::size_t>(t, 1)];
  nb::capsule ci(ints, [](void* p) noexcept { delete[] static_cast<std::int64_t*>(p); });
  nb::capsule cd(dbl, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  nb::capsule cm(mask, [](void* p) noexcept { delete[] static_cast<bool*>(p); });
  nb::capsule cw(wts, [](void* p) noexcept { delete[] static_cast<double*>(p); });
  {
    nb::gil_scoped_release release;
    std::vector<unsigned char> m8(std::max<std::size_t>(t, 1));
    // one problem per thread at a time (a problem's result depends on nothing but its
    // points, the options, the seed and its index)
    static const int hw = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
    const std::int64_t np = static_cast<std::int64_t>(P);
    const int nt = static_cast<int>(std::max<std::int64_t>(1, std::min<std::int64_t>(n_threads <= 0 ? hw : n_threads, np)));
    static const geomfit_entry::RobustFn run = select_robust();
    const geomfit_entry::RobustArgs args{model, xd, off, np, pf.data(), pi.data(), seed, f0, solver, nt,
                                         ints, dbl, m8.data(), wts};
    run(args);
    for (std::size_t a = 0; a < t; ++a) mask[a] = m8[a] != 0;
  }
  return nb::make_tuple(
      nb::ndarray<nb::numpy, std::int64_t>(ints, {P, static_cast<std::size_t>(kRInts)}, ci),
      nb::ndarray<nb::numpy, double>(dbl, {P, nd}, cd), nb::ndarray<nb::numpy, bool>(mask, {t}, cm),
      nb::ndarray<nb::numpy, double>(wts, {t}, cw));
}

}  // namespace

void bind_robust(nb::module_& m) {
  m.def("robust_consensus", &robust_consensus, nb::arg("model"), nb::arg("x"), nb::arg("offsets"),
        nb::arg("pf"), nb::arg("pi"), nb::arg("seed"), nb::arg("f0"), nb::arg("solver"),
        nb::arg("n_threads"),
        "the sample-consensus search of robust/_core.py for the fundamental matrix (model 0) "
        "or the conic (model 1): (ints (P, 4), dbl (P, 1 + 2n), mask (T,), weights (T,))");
  m.attr("ROBUST_COLUMNS") = nb::make_tuple(static_cast<int>(kPF), static_cast<int>(kPI),
                                            kRInts);
}
