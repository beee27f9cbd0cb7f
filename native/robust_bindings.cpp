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

#include "geomfit/batch.hpp"
#include "geomfit/robust/driver.hpp"

namespace nb = nanobind;
using namespace geomfit;

namespace {

using CArr = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using IArr = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

// the float and integer options, in the order of src/geomfit/robust/_native_loop.py
constexpr std::size_t kPF = 9, kPI = 20;

robust::Params unpack(const double* f, const std::int64_t* i, std::uint64_t seed) {
  robust::Params o;
  o.threshold = f[0]; o.score_threshold = f[1]; o.confidence = f[2]; o.eta = f[3];
  o.lo_multiplier = f[4]; o.lo_support = f[5]; o.band = f[6]; o.influence = f[7]; o.core_tol = f[8];
  o.scoring = static_cast<int>(i[0]);
  o.min_trials = i[1]; o.max_trials = i[2]; o.first_batch = i[3]; o.max_batch = i[4]; o.batch_size = i[5];
  o.lo = i[6] != 0;
  o.lo_method = static_cast<int>(i[7]); o.lo_max_iter = static_cast<int>(i[8]);
  o.lo_iterations = static_cast<int>(i[9]); o.lo_steps = static_cast<int>(i[10]);
  o.small_lo_method = static_cast<int>(i[11]); o.small_lo_max = static_cast<int>(std::min<std::int64_t>(i[12], 2147483647));
  o.small_lo_max_iter = static_cast<int>(i[13]);
  o.preempt_min_points = i[14]; o.preempt_points = i[15]; o.preempt_keep = i[16];
  o.significance = i[17] != 0;
  o.influence_min_dof = static_cast<int>(i[18]); o.core_method = static_cast<int>(i[19]);
  o.seed = seed;
  return o;
}

void check_params(const robust::Params& o, int n_methods) {
  auto method_ok = [&](int m, bool optional) { return (optional && m == -1) || (m >= 0 && m < n_methods); };
  if (!(o.threshold > 0) || !(o.score_threshold > 0) || !(o.confidence > 0 && o.confidence < 1) ||
      !(o.eta > 0 && o.eta <= 1) || !(o.band > 0) || !(o.influence > 0) || !(o.core_tol > 0) ||
      o.scoring < 0 || o.scoring > 2 || o.min_trials < 0 || o.max_trials < 1 || o.first_batch < 1 ||
      o.max_batch < 1 || (o.batch_size < 1 && o.batch_size != -1) || o.lo_max_iter < 1 ||
      o.lo_iterations < 0 || o.lo_steps < 0 || o.small_lo_max_iter < 1 || o.preempt_points < 1 ||
      o.preempt_keep < 1 || !method_ok(o.lo_method, false) || !method_ok(o.small_lo_method, true) ||
      !method_ok(o.core_method, false))
    throw std::invalid_argument("invalid robust options");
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
  const robust::Params o = unpack(pf.data(), pi.data(), seed);
  check_params(o, model == 0 ? static_cast<int>(FM_COUNT) : static_cast<int>(M_COUNT));
  const std::size_t P = np1 - 1, t = static_cast<std::size_t>(T);
  const std::size_t nd = 1 + 2 * n;
  auto* ints = new std::int64_t[std::max<std::size_t>(P * robust::kRInts, 1)];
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
    auto body = [&](std::int64_t i, Workspace& ws) {
      const std::int64_t a0 = off[i];
      const int N = static_cast<int>(off[i + 1] - a0);
      const std::size_t ii = static_cast<std::size_t>(i);
      if (model == 0) {
        const robust::ProblemOut<9> po{ints + robust::kRInts * ii, dbl + nd * ii, m8.data() + a0, wts + a0};
        robust::consensus_fundamental(xd + 4 * a0, N, o, solver, f0, static_cast<std::uint64_t>(i), ws, po);
      } else {
        const robust::ProblemOut<6> po{ints + robust::kRInts * ii, dbl + nd * ii, m8.data() + a0, wts + a0};
        robust::consensus_conic(xd + 2 * a0, N, o, f0, static_cast<std::uint64_t>(i), ws, po);
      }
    };
    // one problem per thread at a time (a problem's result depends on nothing but its
    // points, the options, the seed and its index)
    const std::int64_t np = static_cast<std::int64_t>(P);
    static const int hw = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
    int nt = n_threads <= 0 ? hw : n_threads;
    nt = static_cast<int>(std::min<std::int64_t>(nt, np));
    parallel_for(np, std::max(nt, 1), body);
    for (std::size_t a = 0; a < t; ++a) mask[a] = m8[a] != 0;
  }
  return nb::make_tuple(
      nb::ndarray<nb::numpy, std::int64_t>(ints, {P, static_cast<std::size_t>(robust::kRInts)}, ci),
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
                                            robust::kRInts);
}
