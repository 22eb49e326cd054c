#!/usr/bin/env bash
# Builds the C++ test suite (rvloss_tests, release, warnings as errors) against another
# nanoflann and runs it: `scripts/test_nanoflann.sh VERSION`, VERSION one of the folders
# ../shared/third_party/nanoflann-VERSION (1.5.4, 1.12.1); build/nanoflann-VERSION.
# The default build (scripts/test.sh) uses the system's nanoflann (Debian 12: 1.4.3).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
version=${1:?usage: scripts/test_nanoflann.sh VERSION (e.g. 1.12.1)}
include="$root/../shared/third_party/nanoflann-$version/include"
if [ ! -f "$include/nanoflann.hpp" ]; then
  echo "test_nanoflann: no $include/nanoflann.hpp (../shared must sit beside the repository)" >&2
  exit 1
fi
RVLOSS_SETUP_PYTHON=0 bash "$root/scripts/setup.sh"
build="$root/build/nanoflann-$version"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_TESTS=ON \
  -DRVLOSS_BUILD_BENCH=OFF -DRVLOSS_BUILD_EXAMPLES=OFF -DRVLOSS_WERROR=ON \
  -DRVLOSS_CUDA_OMP_TESTS=OFF "-DRVLOSS_NANOFLANN_INCLUDE_DIR=$include" >/dev/null
cmake --build "$build" --target rvloss_tests -j "$(nproc)"
"$build/tests/rvloss_tests"
