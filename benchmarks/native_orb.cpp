// The native ORB and Hamming matcher alone (no Python): time per image and a repeatable
// instruction count under callgrind (docs/features.md's "Speed" table).
//
//   (the image, one line)
//   python -c "import numpy as np, skimage.data; from geomfit.image import as_gray;
//     np.ascontiguousarray(as_gray(skimage.data.stereo_motorcycle()[0])).tofile('/tmp/left.f64')"
//   (one line)
//   g++ -O3 -std=c++17 -pthread -fno-math-errno -fno-trapping-math -Inative/include
//       benchmarks/native_orb.cpp -o /tmp/native_orb
//   /tmp/native_orb /tmp/left.f64 741 500 15      # best of 15 ORB calls, one match
//   valgrind --tool=callgrind --callgrind-out-file=/dev/null /tmp/native_orb /tmp/left.f64 741 500 1
//     (instructions of one ORB of the image and one 2000 x 2000 match of its descriptors
//     with themselves, on one thread)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "geomfit/features/hamming.hpp"
#include "geomfit/features/orb.hpp"

namespace gf = geomfit::features;

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr, "usage: %s IMAGE.f64 WIDTH HEIGHT [REPEAT]\n", argv[0]);
    return 2;
  }
  const int w = std::atoi(argv[2]), h = std::atoi(argv[3]);
  const int repeat = argc > 4 ? std::max(1, std::atoi(argv[4])) : 1;
  if (w <= 0 || h <= 0) return 2;
  std::vector<double> img(static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  std::FILE* f = std::fopen(argv[1], "rb");
  if (!f) return 1;
  const std::size_t got = std::fread(img.data(), sizeof(double), img.size(), f);
  std::fclose(f);
  if (got != img.size()) return 1;
  const gf::OrbParams p;  // 2000 keypoints, 5 levels of 1.2, FAST 0.08, Harris k 0.04
  double best = 1e300;
  gf::OrbResult r;
  for (int k = 0; k < repeat; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    r = gf::orb(img.data(), w, h, p);
    const auto t1 = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  const std::size_t n = r.kp.size();
  const auto t0 = std::chrono::steady_clock::now();
  const gf::HammingResult m = gf::hamming_match(r.desc.data(), n, r.desc.data(), n, 1);
  const auto t1 = std::chrono::steady_clock::now();
  std::size_t self = 0;
  for (std::size_t i = 0; i < n; ++i) self += m.d1[i] == 0;
  std::printf("%zu keypoints; ORB best of %d: %.2f ms; match %zu x %zu (1 thread): %.2f ms; %zu at distance 0\n",
              n, repeat, best, n, n, std::chrono::duration<double, std::milli>(t1 - t0).count(), self);
  return 0;
}
