// The consensus loop compiled for AVX2 + FMA in the namespace geomfit_avx2 (as avx2.cpp
// compiles the kernels).
#include "avx2_begin.inc"
#include "robust.inc"
#include "avx2_end.inc"
