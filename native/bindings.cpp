// geomfit._core: arrays in, arrays out.  Validation, errors and result objects stay in
// Python (src/geomfit/_native.py); this layer only checks what it must to stay memory-safe
// (shapes and offsets), releases the GIL and runs the batch driver.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/string.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "geomfit/batch.hpp"
#include "geomfit/conic_fit.hpp"
#include "geomfit/fundamental_fit.hpp"
#include "geomfit/image/fits.hpp"
#include "geomfit/image/merge_test.hpp"
#include "kernels/dispatch.hpp"

namespace nb = nanobind;
using namespace geomfit;

void bind_robust(nb::module_&);  // robust_bindings.cpp

// the kernel build in use (kernels/dispatch.hpp)
static geomfit_entry::Kernels g_kernels = geomfit_entry::select_kernels(geomfit_entry::isa_from_env());

using CArr = nb::ndarray<const double, nb::c_contig, nb::device::cpu>;
using IArr = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

template <class T> struct Owned {
  T* data;
  nb::capsule owner;
  explicit Owned(std::size_t count)
      : data(new T[count > 0 ? count : 1]),
        owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); }) {}
};

template <class T>
static nb::ndarray<nb::numpy, T> to_numpy(Owned<T>& o, std::initializer_list<std::size_t> shape) {
  return nb::ndarray<nb::numpy, T>(o.data, shape, o.owner);
}

static void check_offsets(const IArr& offsets, std::int64_t total) {
  const std::int64_t* off = offsets.data();
  const std::size_t n = offsets.shape(0);
  if (n < 1) throw std::invalid_argument("offsets must hold at least one entry");
  if (off[0] != 0 || off[n - 1] != total)
    throw std::invalid_argument("offsets must start at 0 and end at the number of points");
  for (std::size_t i = 1; i < n; ++i)
    if (off[i] < off[i - 1] || off[i] - off[i - 1] > 2147483647)
      throw std::invalid_argument("offsets must be non-decreasing");
}

// The inputs of one call: x (T, d) with offsets (P + 1) into it, optional w (T,),
// cov (T, d, d) and u0 (P, n), a method id below n_methods, f0 > 0; returns {T, P}
struct Sizes { std::int64_t T, P; };
static Sizes check_inputs(const CArr& x, const IArr& offsets, const std::optional<CArr>& w,
                          const std::optional<CArr>& cov, const std::optional<CArr>& u0,
                          std::size_t d, std::size_t n, int method, int n_methods, double f0) {
  const auto ds = [d] { return std::to_string(d); };  // (strings made for errors only)
  const auto ns = [n] { return std::to_string(n); };
  if (x.ndim() != 2 || x.shape(1) != d) throw std::invalid_argument("x must be (T, " + ds() + ")");
  const std::int64_t T = static_cast<std::int64_t>(x.shape(0));
  check_offsets(offsets, T);
  const std::int64_t P = static_cast<std::int64_t>(offsets.shape(0)) - 1;
  if (w && (w->ndim() != 1 || static_cast<std::int64_t>(w->shape(0)) != T))
    throw std::invalid_argument("w must be (T,)");
  if (cov && (cov->ndim() != 3 || static_cast<std::int64_t>(cov->shape(0)) != T ||
              cov->shape(1) != d || cov->shape(2) != d))
    throw std::invalid_argument("cov must be (T, " + ds() + ", " + ds() + ")");
  if (u0 && (u0->ndim() != 2 || static_cast<std::int64_t>(u0->shape(0)) != P || u0->shape(1) != n))
    throw std::invalid_argument("u0 must be (P, " + ns() + ")");
  if (method < 0 || method >= n_methods) throw std::invalid_argument("unknown method id");
  if (!(f0 > 0) || !std::isfinite(f0)) throw std::invalid_argument("f0 must be positive");
  return {T, P};
}

static nb::tuple fit_conic(CArr x, IArr offsets, std::optional<CArr> w, std::optional<CArr> cov,
                           std::optional<CArr> u0, int method, double f0, double tol, int max_iter,
                           int init, bool stabilized, bool safeguard, int inner, int starts,
                           bool want_xhat, bool hyperaccurate, bool want_resid, int n_threads) {
  const auto [T, P] = check_inputs(x, offsets, w, cov, u0, 2, 6, method, M_COUNT, f0);
  const std::size_t p = static_cast<std::size_t>(P), t = static_cast<std::size_t>(T);
  const std::size_t stride = hyperaccurate ? kRecHyper : kRec;
  Owned<double> rec(stride * p), resid(want_resid ? t : 0);
  std::optional<Owned<double>> xhat;
  if (want_xhat) xhat.emplace(2 * t);
  Owned<std::int64_t> ints(kInts * p);
  geomfit_entry::FitArgs a{x.data(), offsets.data(), w ? w->data() : nullptr,
                           cov ? cov->data() : nullptr, u0 ? u0->data() : nullptr, f0,
                           rec.data, ints.data, want_resid ? resid.data : nullptr,
                           want_xhat ? xhat->data : nullptr,
                           method, tol, max_iter, init, stabilized, safeguard, inner, starts,
                           hyperaccurate, P, 1};
  {
    nb::gil_scoped_release release;
    a.n_threads = resolve_threads(n_threads, P, T);
    g_kernels.fit(a);
  }
  std::int64_t n_not_ok = 0;
  for (std::size_t i = 0; i < p; ++i) n_not_ok += ints.data[kInts * i + I_STATUS] != OK;
  return nb::make_tuple(to_numpy(rec, {p, stride}),
                        to_numpy(ints, {p, static_cast<std::size_t>(kInts)}),
                        want_resid ? nb::cast(to_numpy(resid, {t})) : nb::none(),
                        want_xhat ? nb::cast(to_numpy(*xhat, {t, 2})) : nb::none(), n_not_ok);
}

// fit_conic for the façade's fast lane (no weights, covariances, start values or method
// options) into one output array the caller made: out = rec (P, kRec), then ints
// (P, kInts) stored as int64, then resid (T) where out has room for them (else they are
// not kept: conic_residuals) (fewer arguments to convert, no arrays to export); returns
// the number of problems not OK
using OutD = nb::ndarray<double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
static std::int64_t fit_conic_into(CArr x, IArr offsets, int method, double f0, double tol,
                                   int max_iter, int n_threads, OutD out) {
  const auto [T, P] = check_inputs(x, offsets, std::nullopt, std::nullopt, std::nullopt, 2, 6,
                                   method, M_COUNT, f0);
  const std::size_t p = static_cast<std::size_t>(P);
  const bool keep = out.size() == (kRec + kInts) * p + static_cast<std::size_t>(T);
  if (!keep && out.size() != (kRec + kInts) * p)
    throw std::invalid_argument("out must hold (kRec + kInts) P (+ T) numbers");
  double* rec = out.data();
  // (8-byte slots of a buffer only ever written and read as int64 here and in Python)
  std::int64_t* ints = reinterpret_cast<std::int64_t*>(rec + kRec * p);
  double* resid = keep ? rec + (kRec + kInts) * p : nullptr;
  geomfit_entry::FitArgs a{x.data(), offsets.data(), nullptr, nullptr, nullptr, f0,
                           rec, ints, resid, nullptr, method, tol, max_iter,
                           0, false, true, 0, 0, false, P, 1};
  {
    nb::gil_scoped_release release;
    a.n_threads = resolve_threads(n_threads, P, T);
    g_kernels.fit(a);
  }
  std::int64_t n_not_ok = 0;
  for (std::size_t i = 0; i < p; ++i) n_not_ok += ints[kInts * i + I_STATUS] != OK;
  return n_not_ok;
}

// merge_test: the detector's merge test (geomfit.image.detect.fits.check_groups) in one
// call: the groups' points (flat indices into xy (n, 2), sizes (G,)) padded to (G, lmax)
// (strided to max_points, as fits.padded), fitted by method with the façade's defaults,
// then tested (geomfit/image/merge_test.hpp) against pooled, loc (G,) and params (tol,
// group_within, min_axis, max_axis, merge_ratio, merge_floor, loc_pool, loc_residual,
// max_residual) -> ok (G,) bool, u (G, 6), ratio (G,) = rms / limit, status (G,) int64 (the
// fits' statuses); with want_cov also sigma (G,) (the fits' sigma_hat) and the normalized
// covariances (K, 6, 6) of the K groups that passed, in their order (conic_cov of their
// points: zero weights skipped, so those of the padded batch); None when a conic's norm
// overflows (the caller runs the NumPy code)
static nb::object merge_test(IArr flat, IArr sizes, CArr xy, std::int64_t max_points, std::int64_t lmax,
                             CArr pooled, CArr loc, CArr params, int method, double f0, bool want_cov) {
  const std::size_t g = sizes.shape(0);
  const std::int64_t G = static_cast<std::int64_t>(g);
  if (xy.ndim() != 2 || xy.shape(1) != 2) throw std::invalid_argument("xy must be (n, 2)");
  if (pooled.ndim() != 1 || pooled.shape(0) != g || loc.ndim() != 1 || loc.shape(0) != g)
    throw std::invalid_argument("pooled and loc must be (G,)");
  if (params.ndim() != 1 || params.shape(0) != 9) throw std::invalid_argument("params must hold 9 numbers");
  if (method < 0 || method >= M_COUNT) throw std::invalid_argument("unknown method id");
  if (!(f0 > 0) || !std::isfinite(f0)) throw std::invalid_argument("f0 must be positive");
  const std::int64_t nxy = static_cast<std::int64_t>(xy.shape(0));
  std::int64_t total = 0, longest = 0;
  for (std::size_t k = 0; k < g; ++k) {
    const std::int64_t n = sizes.data()[k];
    if (n < 0) throw std::invalid_argument("sizes must be >= 0");
    total += n;
    longest = std::max(longest, max_points < 0 ? n : std::min(n, max_points));
  }
  if (total != static_cast<std::int64_t>(flat.shape(0))) throw std::invalid_argument("flat must hold sum(sizes) indices");
  if (lmax < longest || lmax < 1) throw std::invalid_argument("lmax must hold the longest group");
  for (std::int64_t i = 0; i < total; ++i)
    if (flat.data()[i] < 0 || flat.data()[i] >= nxy) throw std::invalid_argument("flat indices out of range");
  // Each group padded only as far as the fit's sums need to stay those of the (G, lmax)
  // batch: the fit sums four points at a time (zero weights add exact zeros), then the
  // rest of lmax one by one; so a group of n points takes ceil(n / 4) * 4 slots where that
  // is within the four-point blocks of lmax, else lmax (the same numbers, less work)
  const std::int64_t blocks = lmax / 4 * 4;
  std::vector<std::int64_t> off(g + 1, 0);
  for (std::size_t k = 0; k < g; ++k) {
    const std::int64_t n = sizes.data()[k], m = max_points < 0 ? n : std::min(n, max_points);
    const std::int64_t q = (m + 3) / 4 * 4;
    off[k + 1] = off[k] + (q <= blocks ? q : lmax);
  }
  const std::size_t t = static_cast<std::size_t>(off[g]);
  std::vector<double> pts(2 * t, 0.0), w(t, 0.0), resid(t), rec(kRec * g);
  std::vector<std::int64_t> ints(kInts * g);
  Owned<bool> ok(g);
  Owned<double> u(6 * g), ratio(g);
  Owned<std::int64_t> status(g);
  const double* pr = params.data();
  const geomfit::image::MergeParams mp{pr[0], pr[1], pr[2], pr[3], pr[4], pr[5], pr[6], pr[7], pr[8]};
  bool fine;
  {
    nb::gil_scoped_release release;
    std::int64_t base = 0;
    for (std::size_t k = 0; k < g; ++k) {  // (group by group, each in its own slots)
      geomfit::image::padded(flat.data() + base, sizes.data() + k, 1, xy.data(), max_points, off[k + 1] - off[k],
                             pts.data() + 2 * off[k], w.data() + off[k]);
      base += sizes.data()[k];
    }
    geomfit_entry::FitArgs a{pts.data(), off.data(), w.data(), nullptr, nullptr, f0,
                             rec.data(), ints.data(), resid.data(), nullptr,
                             method, 1e-10, 100, 0, false, true, 0, 0, false, G, 1};
    a.n_threads = resolve_threads(0, G, static_cast<std::int64_t>(t));
    g_kernels.fit(a);
    for (std::size_t k = 0; k < g; ++k) {
      for (std::size_t j = 0; j < 6; ++j) u.data[6 * k + j] = rec[kRec * k + R_U + j];
      status.data[k] = ints[kInts * k + I_STATUS];
    }
    fine = geomfit::image::merge_test(rec.data() + R_U, kRec, resid.data(), w.data(), off.data(), G, lmax, pooled.data(),
                                      loc.data(), f0, mp, ok.data, ratio.data);
  }
  if (!fine) return nb::none();
  if (!want_cov)
    return nb::make_tuple(to_numpy(ok, {g}), to_numpy(u, {g, 6}), to_numpy(ratio, {g}), to_numpy(status, {g}));
  Owned<double> sigma(g);
  std::vector<std::int64_t> soff(1, 0), sints;
  std::vector<double> sx, sw, srec;
  for (std::size_t k = 0; k < g; ++k) {
    sigma.data[k] = rec[kRec * k + R_SIGMA];
    if (!ok.data[k]) continue;
    const std::size_t lo = static_cast<std::size_t>(off[k]), hi = static_cast<std::size_t>(off[k + 1]);
    sx.insert(sx.end(), pts.begin() + static_cast<std::ptrdiff_t>(2 * lo), pts.begin() + static_cast<std::ptrdiff_t>(2 * hi));
    sw.insert(sw.end(), w.begin() + static_cast<std::ptrdiff_t>(lo), w.begin() + static_cast<std::ptrdiff_t>(hi));
    srec.insert(srec.end(), rec.begin() + static_cast<std::ptrdiff_t>(kRec * k), rec.begin() + static_cast<std::ptrdiff_t>(kRec * (k + 1)));
    sints.insert(sints.end(), ints.begin() + static_cast<std::ptrdiff_t>(kInts * k), ints.begin() + static_cast<std::ptrdiff_t>(kInts * (k + 1)));
    soff.push_back(soff.back() + static_cast<std::int64_t>(hi - lo));
  }
  const std::size_t nk = soff.size() - 1;
  Owned<double> ncov(36 * nk);
  if (nk > 0) {
    geomfit_entry::CovArgs a{sx.data(), soff.data(), sw.data(), nullptr, f0, srec.data(), kRec, sints.data(),
                             ncov.data, static_cast<std::int64_t>(nk), 1};
    nb::gil_scoped_release release;
    a.n_threads = resolve_threads(0, static_cast<std::int64_t>(nk), soff.back());
    g_kernels.cov(a);
  }
  return nb::make_tuple(to_numpy(ok, {g}), to_numpy(u, {g, 6}), to_numpy(ratio, {g}), to_numpy(status, {g}),
                        to_numpy(sigma, {g}), to_numpy(ncov, {nk, 6, 6}));
}

// conic_cov and conic_residuals: the covariances (P, 6, 6) or the residuals (T,) of the
// problems of fit_conic's outputs rec (P, kRec or kRecHyper) and ints (P, kInts)
static nb::ndarray<nb::numpy, double> conic_after(
    CArr x, IArr offsets, std::optional<CArr> w, std::optional<CArr> cov, CArr rec,
    nb::ndarray<const std::int64_t, nb::c_contig, nb::device::cpu> ints, double f0, int n_threads,
    bool residuals) {
  if (x.ndim() != 2 || x.shape(1) != 2) throw std::invalid_argument("x must be (T, 2)");
  const std::int64_t T = static_cast<std::int64_t>(x.shape(0));
  check_offsets(offsets, T);
  const std::int64_t P = static_cast<std::int64_t>(offsets.shape(0)) - 1;
  const std::size_t p = static_cast<std::size_t>(P), t = static_cast<std::size_t>(T);
  const int stride = rec.size() == kRecHyper * p && p > 0 ? kRecHyper : kRec;
  if (rec.size() != static_cast<std::size_t>(stride) * p || ints.size() != kInts * p)
    throw std::invalid_argument("rec and ints must be fit_conic's outputs for these problems");
  if (w && static_cast<std::int64_t>(w->size()) != T) throw std::invalid_argument("w must be (T,)");
  if (cov && static_cast<std::int64_t>(cov->size()) != 4 * T) throw std::invalid_argument("cov must be (T, 2, 2)");
  Owned<double> out(residuals ? t : 36 * p);
  geomfit_entry::CovArgs a{x.data(), offsets.data(), w ? w->data() : nullptr,
                           cov ? cov->data() : nullptr, f0, rec.data(), stride, ints.data(),
                           out.data, P, 1};
  {
    nb::gil_scoped_release release;
    a.n_threads = resolve_threads(n_threads, P, T);
    (residuals ? g_kernels.resid : g_kernels.cov)(a);
  }
  if (residuals) return to_numpy(out, {t});
  return to_numpy(out, {p, 6, 6});
}

// fit_fundamental: correspondences x (T, 4) = (x, y, x', y'), problems as offsets (P + 1);
// returns rec (P, kFRec), ints (P, kFInts), resid (T,) and the number of problems not OK
static nb::tuple fit_fundamental(CArr x, IArr offsets, std::optional<CArr> w,
                                 std::optional<CArr> cov, std::optional<CArr> u0, int method,
                                 double f0, double tol, int max_iter, int init, bool stabilized,
                                 bool safeguard, int method_init, double efns_tol, bool correct,
                                 int rank, bool planar, int n_threads) {
  const auto [T, P] = check_inputs(x, offsets, w, cov, u0, 4, 9, method, FM_COUNT, f0);
  if (rank < RK_NONE || rank > RK_OPTIMAL) throw std::invalid_argument("unknown rank mode");
  const std::size_t p = static_cast<std::size_t>(P), t = static_cast<std::size_t>(T);
  Owned<double> rec(kFRec * p), resid(t);
  Owned<std::int64_t> ints(kFInts * p);
  geomfit_entry::FundArgs a{x.data(), offsets.data(), w ? w->data() : nullptr,
                            cov ? cov->data() : nullptr, u0 ? u0->data() : nullptr, f0,
                            rec.data, ints.data, resid.data, method, tol, max_iter, init,
                            stabilized, safeguard, method_init, efns_tol, correct, rank, planar,
                            P, 1};
  {
    nb::gil_scoped_release release;
    a.n_threads = resolve_threads(n_threads, P, T);
    g_kernels.fund(a);
  }
  std::int64_t n_not_ok = 0;
  for (std::size_t i = 0; i < p; ++i) n_not_ok += ints.data[kFInts * i + FI_STATUS] != OK;
  return nb::make_tuple(to_numpy(rec, {p, static_cast<std::size_t>(kFRec)}),
                        to_numpy(ints, {p, static_cast<std::size_t>(kFInts)}), to_numpy(resid, {t}),
                        n_not_ok);
}

NB_MODULE(_core, m) {
  m.doc() = "geomfit's compiled kernels (see docs/architecture.md)";
  { void bind_features(nb::module_&); bind_features(m); }  // native/feature_bindings.cpp
  m.def("fit_conic", &fit_conic, nb::arg("x"), nb::arg("offsets"), nb::arg("w").none(),
        nb::arg("cov").none(), nb::arg("u0").none(), nb::arg("method"), nb::arg("f0"),
        nb::arg("tol"), nb::arg("max_iter"), nb::arg("init"), nb::arg("stabilized"),
        nb::arg("safeguard"), nb::arg("inner"), nb::arg("starts"), nb::arg("want_xhat"),
        nb::arg("hyperaccurate"), nb::arg("want_resid"), nb::arg("n_threads"));
  // (positional only: keyword matching costs a quarter of a microsecond a call)
  m.def("merge_test", &merge_test,
        "merge_test(flat, sizes, xy, max_points, lmax, pooled, loc, params, method, f0, want_cov)");
  m.def("fit_conic_into", &fit_conic_into,
        "fit_conic_into(x, offsets, method, f0, tol, max_iter, n_threads, out)");
  m.def("conic_cov", [](CArr x, IArr offsets, std::optional<CArr> w, std::optional<CArr> cov,
                        CArr rec, nb::ndarray<const std::int64_t, nb::c_contig, nb::device::cpu> ints,
                        double f0, int n_threads) {
          return conic_after(x, offsets, w, cov, rec, ints, f0, n_threads, false);
        }, nb::arg("x"), nb::arg("offsets"), nb::arg("w").none(), nb::arg("cov").none(),
        nb::arg("rec"), nb::arg("ints"), nb::arg("f0"), nb::arg("n_threads"));
  m.def("conic_residuals", [](CArr x, IArr offsets, std::optional<CArr> w, std::optional<CArr> cov,
                              CArr rec, nb::ndarray<const std::int64_t, nb::c_contig, nb::device::cpu> ints,
                              double f0, int n_threads) {
          return conic_after(x, offsets, w, cov, rec, ints, f0, n_threads, true);
        }, nb::arg("x"), nb::arg("offsets"), nb::arg("w").none(), nb::arg("cov").none(),
        nb::arg("rec"), nb::arg("ints"), nb::arg("f0"), nb::arg("n_threads"));
  m.def("fit_fundamental", &fit_fundamental, nb::arg("x"), nb::arg("offsets"), nb::arg("w").none(),
        nb::arg("cov").none(), nb::arg("u0").none(), nb::arg("method"), nb::arg("f0"),
        nb::arg("tol"), nb::arg("max_iter"), nb::arg("init"), nb::arg("stabilized"),
        nb::arg("safeguard"), nb::arg("method_init"), nb::arg("efns_tol"), nb::arg("correct"),
        nb::arg("rank"), nb::arg("planar"), nb::arg("n_threads"));
  m.attr("FUND_COLUMNS") = nb::make_tuple(kFRec, kFInts);
  m.attr("REC_COLUMNS") = nb::make_tuple(kRec, static_cast<int>(R_U), static_cast<int>(R_UN),
                                         static_cast<int>(R_NORM), static_cast<int>(R_COST),
                                         static_cast<int>(R_SIGMA), static_cast<int>(R_WFAC));
  m.attr("n_methods") = static_cast<int>(M_COUNT);
  bind_robust(m);
  m.def("isa", []() { return std::string(g_kernels.isa); },
        "the instruction set of the kernel build in use: 'avx2' (AVX2 + FMA) or 'base'");
  m.def("set_isa", [](const std::string& want) {
        g_kernels = geomfit_entry::select_kernels(want);
        return std::string(g_kernels.isa);
      }, nb::arg("isa"),
        "choose the kernel build: 'base', or 'avx2' / '' for the best the processor has "
        "(returns the one chosen); not thread-safe against running fits");
  void bind_image(nb::module_&); bind_image(m);  // the detector's kernels: native/image_bindings.cpp
  void bind_front(nb::module_&); bind_front(m);  // the detector's front end: native/front_bindings.cpp
}
