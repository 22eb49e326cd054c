#!/usr/bin/env bash
# Installs what is missing, builds the tests, benchmarks and examples with warnings as errors
# and runs the whole test suite. `scripts/test.sh --sanitize` does the same under
# AddressSanitizer and UndefinedBehaviorSanitizer (build/asan).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/scripts/setup.sh"
if [ "${1:-}" = "--sanitize" ]; then
  build="$root/build/asan"
  flags=(-DCMAKE_BUILD_TYPE=Debug -DRVLOSS_BUILD_BENCH=OFF
         "-DCMAKE_CXX_FLAGS=-O1 -g -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer")
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1
else
  build="$root/build/release"
  flags=(-DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_BENCH=ON)
fi
cmake -S "$root" -B "$build" -DRVLOSS_BUILD_TESTS=ON -DRVLOSS_BUILD_EXAMPLES=ON \
  -DRVLOSS_WERROR=ON "${flags[@]}" >/dev/null
cmake --build "$build" -j "$(nproc)"
ctest --test-dir "$build" --output-on-failure -j "$(nproc)"
