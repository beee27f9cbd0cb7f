// The kernel of one conic problem alone (no Python): time per fit, and a repeatable
// instruction count under callgrind (the shared machines make wall times noisy).
//
//   g++ -O3 -std=gnu++17 -mavx2 -mfma -Wno-psabi -fno-math-errno -fno-trapping-math \
//       -Inative/include benchmarks/native_kernel.cpp -o /tmp/native_kernel
//     (as the AVX2 build of the extension is compiled; without -mavx2 -mfma: the baseline)
//   /tmp/native_kernel                  # every method, 20,000 fits each
//   valgrind --tool=callgrind --callgrind-out-file=/dev/null /tmp/native_kernel 3 1000
//     (instructions of 1,000 FNS fits; subtract the run with 0 fits for the set-up)
//
// The problem: 100 points on a 240-degree arc of a 120 x 60 ellipse, sigma = 1 px.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include "geomfit/conic_fit.hpp"

using namespace geomfit;

int main(int argc, char** argv) {
  const int N = 100;
  std::mt19937 gen(1);
  std::normal_distribution<double> noise;
  std::vector<double> x(2 * N);
  for (int a = 0; a < N; ++a) {
    const double t = 4.0 * a / N;
    x[2 * a] = 300 + 120 * std::cos(t) + noise(gen);
    x[2 * a + 1] = 250 + 60 * std::sin(t) + noise(gen);
  }
  std::int64_t off[2] = {0, N};
  std::vector<double> rec(kRec), resid(N);
  std::vector<std::int64_t> ints(kInts);
  const ConicInput in{x.data(), off, nullptr, nullptr, nullptr, 600.0};
  const ConicOutput out{rec.data(), ints.data(), resid.data(), nullptr, kRec};
  Workspace ws;
  const Options opt;
  const int only = argc > 1 ? std::atoi(argv[1]) : -1;
  const int reps = argc > 2 ? std::atoi(argv[2]) : 20000;
  const char* names[M_COUNT] = {"ls", "taubin", "hyper_ls", "fns", "ml", "iterative_reweight",
                                "renormalization", "hyper_renormalization", "heiv", "pgn",
                                "direct_ellipse", "guaranteed_ellipse"};
  for (int m = 0; m < M_COUNT; ++m) {
    if (only >= 0 && m != only) continue;
    const auto t0 = std::chrono::steady_clock::now();
    for (int r = 0; r < reps; ++r) fit_one_conic(0, in, out, m, opt, ws);
    const auto t1 = std::chrono::steady_clock::now();
    std::printf("%-22s %8.2f us per fit  status %ld  n_iter %ld\n", names[m],
                reps ? std::chrono::duration<double>(t1 - t0).count() / reps * 1e6 : 0.0,
                static_cast<long>(ints[0]), static_cast<long>(ints[1]));
  }
  return 0;
}
