// The consensus loop compiled for AVX2 + FMA in the namespace geomfit_avx2 (as avx2.cpp
// compiles the kernels; the standard headers first, outside the target region)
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
#include "robust.inc"
#undef geomfit
#if defined(__clang__)
#pragma clang attribute pop
#else
#pragma GCC pop_options
#endif
