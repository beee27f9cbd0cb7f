// geomfit._core's kernels of the detector's front end (native/include/geomfit/image/front.hpp):
// arrays in, arrays out.  The Python side (src/geomfit/image/_front_kernels.py) keeps the
// NumPy reference of each; this layer checks shapes and values, releases the GIL and
// copies the results into NumPy arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "geomfit/image/front.hpp"

namespace nb = nanobind;

namespace {

using D2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using D1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using I1 = nb::ndarray<const std::int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using U1 = nb::ndarray<const std::uint8_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using I2 = nb::ndarray<const std::int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using W2 = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using WU1 = nb::ndarray<std::uint8_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

template <class T> nb::ndarray<nb::numpy, T> to_numpy(const std::vector<T>& v) {
  T* data = new T[v.empty() ? 1 : v.size()];
  std::copy(v.begin(), v.end(), data);
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::ndarray<nb::numpy, T>(data, {v.size()}, owner);
}

void check_taps(const D1& k, int sym, const char* what) {
  const std::size_t n = k.shape(0);
  if (n % 2 != 1) throw std::invalid_argument(std::string(what) + ": odd-length taps only");
  const double* t = k.data();
  for (std::size_t i = 0; i < n / 2; ++i)
    if (t[i] != sym * t[n - 1 - i]) throw std::invalid_argument(std::string(what) + ": taps not (anti)symmetric");
}

// edge_front: gray (H, W), the Gaussian taps k0 and its derivative's k1 (same length),
// thresholds, border >= 1, the output smooth (H, W) and the working arrays a, gx, gy
// (H, W) and scratch (2 H W bytes) -> (r, c, m0, nx, ny, mp, mm, x, y); smooth written
nb::tuple edge_front(D2 g, D1 k0, D1 k1, double low, double high, std::int64_t border, W2 smooth, W2 a, W2 gx,
                     W2 gy, WU1 scratch) {
  const std::size_t h = g.shape(0), w = g.shape(1);
  if (k0.shape(0) != k1.shape(0)) throw std::invalid_argument("k0 and k1 must have the same length");
  check_taps(k0, 1, "k0");
  check_taps(k1, -1, "k1");
  if (border < 1) throw std::invalid_argument("border must be >= 1");
  for (const W2* o : {&smooth, &a, &gx, &gy})
    if (o->shape(0) != h || o->shape(1) != w) throw std::invalid_argument("smooth, a, gx, gy must have gray's shape");
  if (scratch.shape(0) != 2 * h * w) throw std::invalid_argument("scratch must hold 2 H W bytes");
  const std::int64_t s = static_cast<std::int64_t>(k0.shape(0) / 2);
  geomfit::image::EdgeFront f;
  {
    nb::gil_scoped_release release;
    f = geomfit::image::edge_front(g.data(), static_cast<std::int64_t>(h), static_cast<std::int64_t>(w), k0.data(),
                                   k1.data(), s, low, high, border, smooth.data(), a.data(), gx.data(), gy.data(),
                                   scratch.data());
  }
  const auto& e = f.px;
  return nb::make_tuple(to_numpy(e.r), to_numpy(e.c), to_numpy(e.m0), to_numpy(e.nx), to_numpy(e.ny), to_numpy(e.mp),
                        to_numpy(e.mm), to_numpy(f.x), to_numpy(f.y));
}

void check_chains(const I1& idx, const I1& off, std::size_t m) {
  const std::size_t nc1 = off.shape(0);
  if (nc1 < 1) throw std::invalid_argument("offsets must have C + 1 entries");
  const std::int64_t* o = off.data();
  if (o[0] != 0 || o[nc1 - 1] != static_cast<std::int64_t>(idx.shape(0))) throw std::invalid_argument("bad offsets");
  for (std::size_t c = 0; c + 1 < nc1; ++c)
    if (o[c + 1] < o[c]) throw std::invalid_argument("bad offsets");
  for (std::size_t i = 0; i < idx.shape(0); ++i)
    if (idx.data()[i] < 0 || static_cast<std::size_t>(idx.data()[i]) >= m)
      throw std::invalid_argument("chain index out of range");
}

// arc_pieces: the chains (flat indices, offsets C + 1), the points' normal angles (M,) and
// positions (M, 2), per chain the reversal limit (nan: max_reversal) and whether its
// angles are smoothed (by the symmetric taps ks) -> (chain, start, stop, turning, length)
// of the arcs, or None where a value is not finite
nb::object arc_pieces(I1 idx, I1 off, D1 ang, D2 xy, D1 rev, U1 smooth, D1 ks, double inv_radius,
                      double max_reversal, std::int64_t window, std::int64_t min_points) {
  const std::size_t m = ang.shape(0), nc = off.shape(0) - (off.shape(0) > 0 ? 1 : 0);
  if (xy.shape(0) != m || xy.shape(1) != 2) throw std::invalid_argument("xy must be (M, 2) as ang is (M,)");
  check_chains(idx, off, m);
  if (rev.shape(0) != nc || smooth.shape(0) != nc) throw std::invalid_argument("rev and smooth must be (C,)");
  check_taps(ks, 1, "ks");
  if (window < 1) throw std::invalid_argument("window must be >= 1");
  geomfit::image::ArcPieces out;
  bool ok;
  {
    nb::gil_scoped_release release;
    ok = geomfit::image::arc_pieces(idx.data(), off.data(), static_cast<std::int64_t>(nc), ang.data(), xy.data(),
                                    rev.data(), smooth.data(), ks.data(), static_cast<std::int64_t>(ks.shape(0) / 2),
                                    inv_radius, max_reversal, window, min_points, out);
  }
  if (!ok) return nb::none();
  return nb::make_tuple(to_numpy(out.chain), to_numpy(out.start), to_numpy(out.stop), to_numpy(out.turning),
                        to_numpy(out.length));
}

// chain_turnings: the chains (flat indices, offsets C + 1), the points' normal angles (M,)
// -> (C,) total turning of each
nb::ndarray<nb::numpy, double> chain_turnings(I1 idx, I1 off, D1 ang) {
  check_chains(idx, off, ang.shape(0));
  const std::size_t nc = off.shape(0) - 1;
  std::vector<double> out(nc);
  {
    nb::gil_scoped_release release;
    geomfit::image::chain_turnings(idx.data(), off.data(), static_cast<std::int64_t>(nc), ang.data(), out.data());
  }
  return to_numpy(out);
}

// join_walk: the chains (flat indices, offsets C + 1), the candidate end pairs p, q (ends
// 2 c and 2 c + 1 of chain c) and their distances, the shortest joined chain -> (flat,
// offsets) of the joined chains
nb::tuple join_walk(I1 idx, I1 off, I1 p, I1 q, D1 dist, std::int64_t min_length) {
  if (off.shape(0) < 1) throw std::invalid_argument("offsets must have C + 1 entries");
  const std::size_t nc = off.shape(0) - 1, np_ = p.shape(0);
  const std::int64_t* o = off.data();
  if (o[0] != 0 || o[nc] != static_cast<std::int64_t>(idx.shape(0))) throw std::invalid_argument("bad offsets");
  for (std::size_t c = 0; c < nc; ++c)
    if (o[c + 1] < o[c]) throw std::invalid_argument("bad offsets");
  if (q.shape(0) != np_ || dist.shape(0) != np_) throw std::invalid_argument("p, q and dist must have one length");
  for (std::size_t k = 0; k < np_; ++k) {
    const std::int64_t a = p.data()[k], b = q.data()[k];
    if (a < 0 || b < 0 || a >= static_cast<std::int64_t>(2 * nc) || b >= static_cast<std::int64_t>(2 * nc))
      throw std::invalid_argument("end index out of range");
    if (a / 2 == b / 2) throw std::invalid_argument("a pair joins a chain to itself");
  }
  std::vector<std::int64_t> out, out_off;
  {
    nb::gil_scoped_release release;
    geomfit::image::join_walk(idx.data(), o, static_cast<std::int64_t>(nc), p.data(), q.data(), dist.data(),
                              static_cast<std::int64_t>(np_), min_length, out, out_off);
  }
  return nb::make_tuple(to_numpy(out), to_numpy(out_off));
}

// edge_chains: rc (M, 2) int64 in raster order, normal (M, 2), the image shape, cos of the
// link angle, the shortest chain -> (nodes, offsets), or None for pixels not in raster
// order or outside the image
nb::object edge_chains(I2 rc, D2 normal, std::int64_t h, std::int64_t w, double cosmax, std::int64_t min_length) {
  const std::size_t m = rc.shape(0);
  if (rc.shape(1) != 2 || normal.shape(0) != m || normal.shape(1) != 2)
    throw std::invalid_argument("rc and normal must be (M, 2)");
  if (h < 0 || w < 0 || (h + 2) * (w + 2) > (std::int64_t{1} << 40)) throw std::invalid_argument("bad image shape");
  std::vector<std::int64_t> nodes, offsets;
  bool ok;
  {
    nb::gil_scoped_release release;
    ok = geomfit::image::edge_chains_sparse(rc.data(), normal.data(), static_cast<std::int64_t>(m), h, w, cosmax,
                                            min_length, nodes, offsets);
  }
  if (!ok) return nb::none();
  return nb::make_tuple(to_numpy(nodes), to_numpy(offsets));
}

}  // namespace

void bind_front(nb::module_& m) {
  m.def("edge_front", &edge_front, nb::arg("gray"), nb::arg("k0"), nb::arg("k1"), nb::arg("low"), nb::arg("high"),
        nb::arg("border"), nb::arg("smooth"), nb::arg("a"), nb::arg("gx"), nb::arg("gy"), nb::arg("scratch"), "the edge stage in one call (geomfit.image._front_kernels.edge_front)");
  m.def("arc_pieces", &arc_pieces, nb::arg("idx"), nb::arg("offsets"), nb::arg("ang"), nb::arg("xy"), nb::arg("rev"),
        nb::arg("smooth"), nb::arg("ks"), nb::arg("inv_radius"), nb::arg("max_reversal"), nb::arg("window"),
        nb::arg("min_points"), "chains cut into arcs in one call (geomfit.image._front_kernels.arc_pieces)");
  m.def("chain_turnings", &chain_turnings, nb::arg("idx"), nb::arg("offsets"), nb::arg("ang"),
        "total turning of the normal along each chain (geomfit.image._front_kernels.chain_turnings)");
  m.def("front_edge_chains", &edge_chains, nb::arg("rc"), nb::arg("normal"), nb::arg("h"), nb::arg("w"),
        nb::arg("cosmax"), nb::arg("min_length"),
        "ordered chains of edge pixels in raster order (geomfit.image.detect.chains.edge_chains)");
  m.def("join_walk", &join_walk, nb::arg("idx"), nb::arg("offsets"), nb::arg("p"), nb::arg("q"), nb::arg("dist"),
        nb::arg("min_length"), "chains joined end to end (geomfit.image.detect.chains.join_chains)");
}
