// geomfit._core's kernels of the ellipse detector (geomfit.image): arrays in, arrays out.
// The Python side (src/geomfit/image/_native_image.py) checks dtypes and contiguity and
// keeps the NumPy code each kernel replaces as the reference; this layer checks the
// shapes, releases the GIL and copies the results into NumPy arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <algorithm>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "geomfit/image/chains.hpp"
#include "geomfit/image/edges.hpp"

namespace nb = nanobind;

namespace {

using Img = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using I2 = nb::ndarray<const std::int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using D2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

template <class T> nb::ndarray<nb::numpy, T> to_numpy(const std::vector<T>& v) {
  T* data = new T[v.empty() ? 1 : v.size()];
  std::copy(v.begin(), v.end(), data);
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::ndarray<nb::numpy, T>(data, {v.size()}, owner);
}

// edge_nms: (mag, gx, gy) (H, W), thresholds, border >= 1 -> r, c, m0, nx, ny, mp, mm of
// the edge pixels that survive non-maximum suppression and hysteresis, in raster order
nb::tuple edge_nms(Img mag, Img gx, Img gy, double low, double high, std::int64_t border) {
  const std::size_t h = mag.shape(0), w = mag.shape(1);
  if (gx.shape(0) != h || gx.shape(1) != w || gy.shape(0) != h || gy.shape(1) != w)
    throw std::invalid_argument("mag, gx and gy must have the same shape");
  if (border < 1) throw std::invalid_argument("border must be >= 1");
  geomfit::image::EdgePixels e;
  {
    nb::gil_scoped_release release;
    e = geomfit::image::nms_hysteresis(mag.data(), gx.data(), gy.data(), static_cast<std::int64_t>(h),
                                       static_cast<std::int64_t>(w), low, high, border);
  }
  return nb::make_tuple(to_numpy(e.r), to_numpy(e.c), to_numpy(e.m0), to_numpy(e.nx), to_numpy(e.ny),
                        to_numpy(e.mp), to_numpy(e.mm));
}

// edge_chains: rc (M, 2) int64, normal (M, 2), image shape, cos of the link angle, the
// shortest chain -> (nodes, offsets)
nb::tuple edge_chains(I2 rc, D2 normal, std::int64_t h, std::int64_t w, double cosmax,
                      std::int64_t min_length) {
  const std::size_t m = rc.shape(0);
  if (rc.shape(1) != 2 || normal.shape(0) != m || normal.shape(1) != 2)
    throw std::invalid_argument("rc and normal must be (M, 2)");
  if (h < 0 || w < 0 || (h + 2) * (w + 2) > (std::int64_t{1} << 40))
    throw std::invalid_argument("bad image shape");
  geomfit::image::ChainList c;
  {
    nb::gil_scoped_release release;
    c = geomfit::image::edge_chains(rc.data(), normal.data(), static_cast<std::int64_t>(m), h, w, cosmax,
                                    min_length);
  }
  return nb::make_tuple(to_numpy(c.nodes), to_numpy(c.offsets));
}

}  // namespace

void bind_image(nb::module_& m) {
  m.def("edge_nms", &edge_nms, nb::arg("mag"), nb::arg("gx"), nb::arg("gy"), nb::arg("low"),
        nb::arg("high"), nb::arg("border"),
        "non-maximum suppression and hysteresis of the edge detector (geomfit.image.edges)");
  m.def("edge_chains", &edge_chains, nb::arg("rc"), nb::arg("normal"), nb::arg("h"), nb::arg("w"),
        nb::arg("cosmax"), nb::arg("min_length"),
        "ordered chains of edge pixels (geomfit.image.detect.chains.edge_chains)");
}
