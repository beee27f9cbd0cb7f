// The kernel compiled for AVX2 + FMA (x86-64 processors since 2013), in the namespace
// geomfit_avx2; bindings.cpp calls it where the processor has both (kernels/dispatch.hpp).
#include "avx2_begin.inc"
#include "kernels.inc"
#include "avx2_end.inc"
