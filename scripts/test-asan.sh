#!/usr/bin/env bash
# Builds m3vs's library and tests with ASan + UBSan (-DM3VS_SANITIZE=ON) in $ASAN_BUILD
# (default build-asan) and runs them; leaks count as failures (LeakSanitizer, exit code 1).
#
# usage: scripts/test-asan.sh [TEST_BINARY...]
#   no arguments: every test of the suite (ctest, as `make test`);
#   names (io_test util_test ...): only those gtest binaries and their ctest entries.
# One-time allocations inside the uninstrumented LibTorch/OpenMP/oneDNN are suppressed
# (scripts/lsan.supp); nothing of m3vs's own code is.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${ASAN_BUILD:-$here/build-asan}"
jobs="${JOBS:-$(nproc)}"
if [[ ! -f "$build/build.ninja" ]]; then
  cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DM3VS_SANITIZE=ON \
    -DM3VS_BUILD_BENCH=OFF
fi
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1:detect_stack_use_after_return=0${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export LSAN_OPTIONS="suppressions=$here/scripts/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
if [[ $# -eq 0 ]]; then
  cmake --build "$build" -j "$jobs"
  cd "$build" && ctest --output-on-failure -j "$jobs" --timeout 3600
else
  cmake --build "$build" -j "$jobs" --target "$@"
  # Each binary whole, as ctest runs its tests: from the source tree, with the same environment.
  export M3VS_SOURCE_DIR="$here" M3VS_BINARY_DIR="$build"
  cd "$here"
  failed=()
  for name in "$@"; do
    bin="$(find "$build/src" "$build/tests" -name "$name" -type f -perm -u+x | head -n1)"
    [[ -n "$bin" ]] || { echo "test-asan: no binary $name in $build" >&2; exit 1; }
    echo "== $name (ASan + UBSan)"
    "$bin" || failed+=("$name")
  done
  if [[ ${#failed[@]} -gt 0 ]]; then
    echo "test-asan: FAILED: ${failed[*]}" >&2
    exit 1
  fi
  echo "test-asan: OK: $*"
fi
