#!/usr/bin/env bash
# Builds m3vs's library and tests with ASan + UBSan (-DM3VS_SANITIZE=ON) in $ASAN_BUILD
# (default build-asan) and runs them; leaks count as failures (LeakSanitizer).
#
# usage: scripts/test-asan.sh [TEST_BINARY...]
#   no arguments: every test of the suite (ctest, as `make test`);
#   names (io_test util_test ...): only those gtest binaries and their ctest entries.
# ASAN_BUILD may also be an instrumented build configured elsewhere: `make test-asan-core` points
# it at the clang fuzz build (build-fuzz/, docs/reliability.md "Sanitizers").
# One-time allocations inside the uninstrumented LibTorch/OpenMP/oneDNN are suppressed
# (scripts/lsan.supp); nothing of m3vs's own code is.
#
# Every report goes to a file under $ASAN_BUILD/sanitizer-reports/ (log_path), and any file there
# fails the run: a report from an m3vs process that a test runs in a script, or whose exit code it
# expects to be 1 (error-path tests, PASS_REGULAR_EXPRESSION), would otherwise go unnoticed.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${ASAN_BUILD:-$here/build-asan}"
jobs="${JOBS:-$(nproc)}"
if [[ ! -f "$build/build.ninja" ]]; then
  cmake -S "$here" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DM3VS_SANITIZE=ON \
    -DM3VS_BUILD_BENCH=OFF
fi
build="$(cd "$build" && pwd)"
reports="$build/sanitizer-reports"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1:detect_stack_use_after_return=0:log_path=$reports/asan${ASAN_OPTIONS:+:$ASAN_OPTIONS}"
export LSAN_OPTIONS="suppressions=$here/scripts/lsan.supp:print_suppressions=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:log_path=$reports/ubsan"

# Prints every report file and returns 1 if there is any.
check_reports() {
  if compgen -G "$reports/*" >/dev/null; then
    for f in "$reports"/*; do
      echo "==== sanitizer report $f" >&2
      cat "$f" >&2
    done
    echo "test-asan: FAILED: sanitizer reports in $reports" >&2
    return 1
  fi
}

failed=()
if [[ $# -eq 0 ]]; then
  cmake --build "$build" -j "$jobs"
  rm -rf "$reports" && mkdir -p "$reports"
  (cd "$build" && ctest --output-on-failure -j "$jobs" --timeout 3600) || failed+=(ctest)
else
  cmake --build "$build" -j "$jobs" --target "$@"
  rm -rf "$reports" && mkdir -p "$reports"
  # Each binary whole, as ctest runs its tests: from the source tree, with the same environment.
  export M3VS_SOURCE_DIR="$here" M3VS_BINARY_DIR="$build"
  cd "$here"
  for name in "$@"; do
    bin="$(find "$build/src" "$build/tests" -name "$name" -type f -perm -u+x | head -n1)"
    [[ -n "$bin" ]] || { echo "test-asan: no binary $name in $build" >&2; exit 1; }
    echo "== $name (ASan + UBSan)"
    start=$SECONDS
    "$bin" || failed+=("$name")
    echo "== $name: $((SECONDS - start)) s"
  done
fi
check_reports || failed+=(reports)
if [[ ${#failed[@]} -gt 0 ]]; then
  echo "test-asan: FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "test-asan: OK: ${*:-every test}"
