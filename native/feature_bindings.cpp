// geomfit._core's feature functions: ORB keypoints + rBRIEF descriptors of a gray image and
// brute-force Hamming matching of two descriptor sets (native/include/geomfit/features).
// Arrays in, arrays out, the GIL released while the kernels run; the checks here keep the
// kernels memory-safe, the Python layer (geomfit.image.features) validates the images.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <vector>

#include "geomfit/features/hamming.hpp"
#include "geomfit/features/orb.hpp"

namespace nb = nanobind;
namespace gf = geomfit::features;

namespace {

using Img = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Desc = nb::ndarray<const std::uint8_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

// a numpy array owning a copy of v, shaped `shape`
template <class T>
nb::ndarray<nb::numpy, T> to_array(const std::vector<T>& v, std::initializer_list<std::size_t> shape) {
  T* data = new T[v.empty() ? 1 : v.size()];
  if (!v.empty()) std::memcpy(data, v.data(), v.size() * sizeof(T));
  nb::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
  return nb::ndarray<nb::numpy, T>(data, shape, owner);
}

gf::OrbParams params(int n_keypoints, int n_scales, double downscale, double fast_threshold, double harris_k) {
  if (n_keypoints < 0) throw std::invalid_argument("n_keypoints must be >= 0");
  if (n_scales < 1 || n_scales > 64) throw std::invalid_argument("n_scales must be in 1..64");
  if (!(downscale > 1.0 && downscale <= 4.0)) throw std::invalid_argument("downscale must be in (1, 4]");
  if (!(fast_threshold >= 0.0 && fast_threshold < 1e30)) throw std::invalid_argument("fast_threshold must be >= 0");
  if (!(harris_k >= 0.0 && harris_k < 1.0)) throw std::invalid_argument("harris_k must be in [0, 1)");
  gf::OrbParams p;
  p.n_keypoints = n_keypoints;
  p.n_scales = n_scales;
  p.downscale = downscale;
  p.fast_threshold = fast_threshold;
  p.harris_k = harris_k;
  return p;
}

void check_size(const Img& img) {
  if (img.shape(0) > 1u << 30 || img.shape(1) > 1u << 30 || img.shape(0) * img.shape(1) > (std::size_t{1} << 32))
    throw std::invalid_argument("image too large for the native ORB (at most 2**32 pixels)");
}

nb::tuple orb_detect(Img img, int n_keypoints, int n_scales, double downscale, double fast_threshold,
                     double harris_k) {
  const gf::OrbParams p = params(n_keypoints, n_scales, downscale, fast_threshold, harris_k);
  check_size(img);
  const int h = static_cast<int>(img.shape(0)), w = static_cast<int>(img.shape(1));
  gf::OrbResult r;
  {
    nb::gil_scoped_release release;
    r = gf::orb(img.data(), w, h, p);
  }
  const std::size_t n = r.kp.size();
  std::vector<std::int32_t> lxy(3 * n);
  std::vector<float> angle(n), response(n);
  for (std::size_t i = 0; i < n; ++i) {
    lxy[3 * i] = r.kp[i].x;
    lxy[3 * i + 1] = r.kp[i].y;
    lxy[3 * i + 2] = r.kp[i].level;
    angle[i] = r.kp[i].angle;
    response[i] = r.kp[i].response;
  }
  return nb::make_tuple(to_array(r.xy, {n, 2}), to_array(r.desc, {n, 32}), to_array(lxy, {n, 3}),
                        to_array(angle, {n}), to_array(response, {n}));
}

nb::list orb_pyramid(Img img, int n_scales, double downscale) {
  const gf::OrbParams p = params(1, n_scales, downscale, 0.08, 0.04);
  check_size(img);
  const int h = static_cast<int>(img.shape(0)), w = static_cast<int>(img.shape(1));
  std::vector<gf::Level> pyr;
  {
    nb::gil_scoped_release release;
    pyr = gf::build_pyramid(img.data(), w, h, p);
  }
  nb::list out;
  for (const gf::Level& L : pyr) {
    const std::vector<double> map{L.ax, L.bx, L.ay, L.by};
    out.append(nb::make_tuple(to_array(L.px, {static_cast<std::size_t>(L.h), static_cast<std::size_t>(L.w)}),
                              to_array(map, {4})));
  }
  return out;
}

nb::tuple hamming_match(Desc a, Desc b, int n_threads) {
  if (a.shape(1) != 32 || b.shape(1) != 32) throw std::invalid_argument("descriptors must be (N, 32) uint8");
  const std::size_t n = a.shape(0), m = b.shape(0);
  if (n > 0x7fffffffu || m > 0x7fffffffu) throw std::invalid_argument("too many descriptors");
  gf::HammingResult r;
  {
    nb::gil_scoped_release release;
    r = gf::hamming_match(a.data(), n, b.data(), m, n_threads);
  }
  return nb::make_tuple(to_array(r.best, {n}), to_array(r.d1, {n}), to_array(r.d2, {n}), to_array(r.back, {m}));
}

}  // namespace

void bind_features(nb::module_& m) {
  m.def("orb_detect", &orb_detect, nb::arg("image"), nb::arg("n_keypoints"), nb::arg("n_scales"),
        nb::arg("downscale"), nb::arg("fast_threshold"), nb::arg("harris_k"),
        "ORB of a (H, W) float64 gray image: (xy (N, 2) float64, descriptors (N, 32) uint8, "
        "level position and level (N, 3) int32, angle (N,) float32, Harris response (N,) float32), "
        "strongest first");
  m.def("orb_pyramid", &orb_pyramid, nb::arg("image"), nb::arg("n_scales"), nb::arg("downscale"),
        "the ORB pyramid: a list of (level (h, w) float32, map (4,): x0 = m0 x + m1, y0 = m2 y + m3)");
  m.def("hamming_match", &hamming_match, nb::arg("a"), nb::arg("b"), nb::arg("n_threads") = 0,
        "nearest neighbours of 256-bit descriptors (N, 32) and (M, 32) uint8: (best (N,), "
        "d_best (N,), d_second (N,), back (M,): the nearest of each of b in a), int32; "
        "n_threads <= 0: every core (the same result for any count)");
}
