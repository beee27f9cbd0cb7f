cmake_minimum_required(VERSION 3.18...3.31)
project(geomfit_core LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)
find_package(Threads REQUIRED)

# The kernel is compiled twice: for the target's baseline instruction set and, on x86-64,
# for AVX2 + FMA (native/kernels/avx2.cpp; chosen at run time, native/kernels/dispatch.hpp)
set(GEOMFIT_KERNELS native/kernels/base.cpp native/kernels/robust_base.cpp)
set(GEOMFIT_HAVE_AVX2 OFF)
if(NOT MSVC AND CMAKE_SYSTEM_PROCESSOR MATCHES "^(x86_64|AMD64|amd64)$")
  list(APPEND GEOMFIT_KERNELS native/kernels/avx2.cpp native/kernels/robust_avx2.cpp)
  set(GEOMFIT_HAVE_AVX2 ON)
endif()
nanobind_add_module(_core NB_STATIC native/bindings.cpp native/robust_bindings.cpp
                    native/image_bindings.cpp native/front_bindings.cpp native/feature_bindings.cpp
                    ${GEOMFIT_KERNELS})
target_include_directories(_core PRIVATE native/include native)
if(GEOMFIT_HAVE_AVX2)
  target_compile_definitions(_core PRIVATE GEOMFIT_HAVE_AVX2=1)
endif()
target_link_libraries(_core PRIVATE Threads::Threads)
if(MSVC)
  target_compile_options(_core PRIVATE /W4)
else()
  target_compile_options(_core PRIVATE -Wall -Wextra -Wpedantic -Wconversion
                         -Wno-sign-conversion -Wno-psabi -O3 -fno-math-errno -fno-trapping-math)
endif()

# GEOMFIT_SANITIZE=address,undefined builds the extension under AddressSanitizer/UBSan
# (tools/sanitize.sh runs the native tests with it)
set(GEOMFIT_SANITIZE "" CACHE STRING "sanitizers for the native core (e.g. address,undefined)")
if(GEOMFIT_SANITIZE)
  target_compile_options(_core PRIVATE -fsanitize=${GEOMFIT_SANITIZE} -fno-omit-frame-pointer
                         -fno-sanitize-recover=undefined -O1 -g)
  target_link_options(_core PRIVATE -fsanitize=${GEOMFIT_SANITIZE})
endif()

install(TARGETS _core LIBRARY DESTINATION geomfit)
