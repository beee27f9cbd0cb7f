// Opens the AVX2 + FMA target region of avx2.cpp and robust_avx2.cpp (close it with
// avx2_end.inc).  The standard headers come first, outside the region, so that every
// instantiation of a standard template stays baseline code shared safely with the baseline
// translation units; only the functions of include/geomfit are compiled for AVX2, in the
// namespace geomfit_avx2.
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <numeric>
#include <optional>
#include <thread>
#include <type_traits>
#include <utility>
#include <vector>

#if defined(__clang__)
#pragma clang attribute push(__attribute__((target("avx2,fma"))), apply_to = function)
#else
#pragma GCC push_options
#pragma GCC target("avx2,fma")
#endif
#define geomfit geomfit_avx2
