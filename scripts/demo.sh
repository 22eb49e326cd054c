#!/usr/bin/env bash
# Installs what is missing, builds the demo and runs it: `scripts/demo.sh [demo options]`,
# e.g. `scripts/demo.sh --data ../shared/data/av2-demo`. Without options it runs on the
# embedded synthetic scene.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
RVLOSS_SETUP_PYTHON=0 bash "$root/scripts/setup.sh"
build="$root/build/demo"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_TESTS=OFF \
  -DRVLOSS_BUILD_BENCH=OFF -DRVLOSS_BUILD_EXAMPLES=ON >/dev/null
cmake --build "$build" --target rvloss_demo -j "$(nproc)" >/dev/null
"$build/examples/rvloss_demo" "$@"
