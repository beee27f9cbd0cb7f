// Closes the target region opened by avx2_begin.inc.
#undef geomfit
#if defined(__clang__)
#pragma clang attribute pop
#else
#pragma GCC pop_options
#endif
