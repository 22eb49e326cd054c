#!/usr/bin/env bash
# On a machine with an NVIDIA GPU: builds the CUDA backend's tests and benchmark with nvcc for
# that GPU, runs the parity tests on it (CPU backend vs GPU on synthetic pairs and, when present,
# av2-demo) and times compute() at about 40k and 80k points per sweep against the CPU backend on
# all cores of the same machine. Everything goes to one log.
#   bench/cuda/gpu_check.sh [LOG]      default LOG: build/gpu-check/gpu_check.log
# Environment: BUILD (build folder), RVLOSS_SHARED_DIR (folder holding data/av2-demo),
# CUDACXX (nvcc), REPETITIONS (benchmark repetitions, default 5).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${BUILD:-$root/build/gpu-check}
log=${1:-$build/gpu_check.log}
shared=${RVLOSS_SHARED_DIR:-$root/../shared}
nvcc=${CUDACXX:-$(command -v nvcc || echo /usr/local/cuda/bin/nvcc)}
mkdir -p "$build" "$(dirname "$log")"
exec > >(tee "$log") 2>&1

echo "== rvloss CUDA backend GPU check, $(date -u +%Y-%m-%dT%H:%M:%SZ)"
echo "commit: $(git -C "$root" rev-parse --short HEAD 2>/dev/null || echo unknown)" \
  "$(git -C "$root" status --porcelain 2>/dev/null | grep -q . && echo '(with local changes)')"
if ! command -v nvidia-smi >/dev/null 2>&1 || ! nvidia-smi -L; then
  echo "gpu_check: no NVIDIA GPU found (nvidia-smi); nothing measured"
  exit 1
fi
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv
[ -x "$nvcc" ] || { echo "gpu_check: nvcc not found (set CUDACXX)"; exit 1; }
"$nvcc" --version | tail -2
echo "CPU: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) hardware threads"

# Eigen, nanoflann, doctest, Google Benchmark when missing (no Python packages needed here).
RVLOSS_SETUP_PYTHON=0 bash "$root/scripts/setup.sh" || echo "gpu_check: setup.sh failed; trying with what is installed"

cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_TESTS=ON \
  -DRVLOSS_BUILD_BENCH=ON -DRVLOSS_BUILD_EXAMPLES=OFF -DRVLOSS_CUDA=ON \
  -DRVLOSS_CUDA_OMP_TESTS=OFF -DCMAKE_CUDA_COMPILER="$nvcc" -DCMAKE_CUDA_ARCHITECTURES=native \
  -DRVLOSS_SHARED_DIR="$shared" >/dev/null
cmake --build "$build" -j "$(nproc)" --target rvloss_cuda_tests rvloss_cuda_bench

echo "== parity tests on the GPU"
status=0
"$build/tests/cuda/rvloss_cuda_tests" || status=$?

echo "== compute(), bidirectional, k = 10: GPU (device pointers, kept Workspace) vs CPU (all cores)"
"$build/bench/cuda/rvloss_cuda_bench" --benchmark_repetitions="${REPETITIONS:-5}" \
  --benchmark_report_aggregates_only=true --benchmark_counters_tabular=true || status=$?
echo "gpu_check: log written to $log (exit status $status)"
exit "$status"
