#!/usr/bin/env bash
# Build the native core under AddressSanitizer + UndefinedBehaviorSanitizer and run the
# native tests (conic, fundamental and detector kernels, including the hypothesis fuzzing) against
# that build.  Run by .ci/run.
#   tools/sanitize.sh [pytest args...]
set -euo pipefail
cd "$(dirname "$0")/.."
B=${GEOMFIT_ASAN_BUILD:-build/asan}
# (nanobind and ninja come with the test extra; pip's isolated build environment of the
# regular build is gone by now)
python -c "import nanobind" 2>/dev/null || { echo "tools/sanitize.sh needs nanobind: pip install -e '.[test]'"; exit 1; }
cmake -S . -B "$B" -G Ninja -Dnanobind_DIR="$(python -m nanobind --cmake_dir)" -DCMAKE_BUILD_TYPE=Debug -DGEOMFIT_SANITIZE=address,undefined \
  -DPython_EXECUTABLE="$(command -v python)" > "$B.log" 2>&1 || { cat "$B.log"; exit 1; }
cmake --build "$B" >> "$B.log" 2>&1 || { cat "$B.log"; exit 1; }
so=$(ls "$B"/_core*.so | head -1)
asan=$(gcc -print-file-name=libasan.so)
ubsan=$(gcc -print-file-name=libubsan.so)
echo "sanitized core: $so"
# the native tests (conic and fundamental-matrix kernels, the detector's kernels, the
# fuzzing), wherever they live
shopt -s nullglob
tests=(tests/test_native*.py tests/native/test_native*.py tests/image/test_image_kernels.py tests/image/test_front_kernels.py)
GEOMFIT_CORE="$so" LD_PRELOAD="$asan:$ubsan" \
  ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 \
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
  python -m pytest -q -p no:cacheprovider "${tests[@]}" "$@"
