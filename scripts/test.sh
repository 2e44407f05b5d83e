#!/usr/bin/env bash
# The whole test suite on a fresh Debian 12 machine: installs what is missing, builds with warnings
# as errors, runs every test through CTest.
#   scripts/test.sh              release-with-debug-info build in build/
#   scripts/test.sh --sanitize   ASan + UBSan build in build-asan/
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/scripts/setup.sh"

build_dir="$root/build"
cmake_args=(-DLOOPVLA_WERROR=ON -DLOOPVLA_TESTS=ON -DLOOPVLA_BENCH=ON)
if [ "${1:-}" = "--sanitize" ]; then
  build_dir="$root/build-asan"
  cmake_args+=(-DLOOPVLA_SANITIZE=ON -DLOOPVLA_BENCH=OFF)
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
fi
BUILD_DIR="$build_dir" bash "$root/scripts/build.sh" "${cmake_args[@]}"
cd "$build_dir"
ctest --output-on-failure -j "$(nproc)"
