#!/usr/bin/env bash
# On a machine with an NVIDIA GPU: builds with nvcc for that GPU the CUDA backend's tests, its
# benchmark and the Python modules (rvloss._core, rvloss._cuda), runs the C++ and Python parity
# tests on the GPU (CPU backend vs GPU on synthetic pairs and, when present, av2-demo), and times
# per call at about 40k and 80k points per sweep, bidirectional, k = 10: the C++ backend
# (device pointers, kept DeviceWorkspace), rvloss.torch.rvloss forward + backward on CUDA tensors
# (CUDA events, after warm-up), and the CPU path on all cores of the same machine. One log.
#   bench/cuda/gpu_check.sh [--dry-run] [LOG]     default LOG: $BUILD/gpu_check.log
# --dry-run (no GPU needed): checks the tools and runs the CPU-side parts at a small size (the
# timing script on CPU tensors), measuring nothing.
# Environment: BUILD (build folder, default build/gpu-check), RVLOSS_SHARED_DIR (folder holding
# data/av2-demo), CUDACXX (nvcc), PYTHON (a Python with torch built for CUDA and nanobind;
# default: build/venv's, else python3), REPETITIONS (C++ benchmark repetitions, default 5).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
dry=false
if [ "${1:-}" = "--dry-run" ]; then
  dry=true
  shift
fi
build=${BUILD:-$root/build/gpu-check}
log=${1:-$build/gpu_check.log}
shared=${RVLOSS_SHARED_DIR:-$root/../shared}
nvcc=${CUDACXX:-$(command -v nvcc || echo /usr/local/cuda/bin/nvcc)}
py=${PYTHON:-$root/build/venv/bin/python}
[ -x "$py" ] || py=$(command -v python3)
mkdir -p "$build" "$(dirname "$log")"
exec > >(tee "$log") 2>&1
t0=$SECONDS

echo "== rvloss CUDA backend GPU check, $(date -u +%Y-%m-%dT%H:%M:%SZ)$($dry && echo ' (dry run)')"
echo "commit: $(git -C "$root" rev-parse --short HEAD 2>/dev/null || echo unknown)" \
  "$(git -C "$root" status --porcelain 2>/dev/null | grep -q . && echo '(with local changes)')"
echo "CPU: $(lscpu | sed -n 's/^Model name: *//p'), $(nproc) hardware threads"
echo "python: $py ($("$py" -c 'import torch; print("torch", torch.__version__, "cuda", torch.version.cuda)' 2>&1 | tail -1))"

if $dry; then
  bash -n "$0"
  echo "== dry run: the timing script on CPU tensors (host path twice), nothing measured"
  "$py" -c 'import rvloss._core' ||
    { echo "gpu_check: the dry run needs the package installed in $py (pip install .)"; exit 1; }
  "$py" "$root/bench/cuda/torch_timing.py" --device cpu --sizes 3000 --repeats 2
  echo "gpu_check: dry run done in $((SECONDS - t0)) s"
  exit 0
fi

if ! command -v nvidia-smi >/dev/null 2>&1 || ! nvidia-smi -L; then
  echo "gpu_check: no NVIDIA GPU found (nvidia-smi); nothing measured"
  exit 1
fi
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv
[ -x "$nvcc" ] || { echo "gpu_check: nvcc not found (set CUDACXX)"; exit 1; }
"$nvcc" --version | tail -2

# Eigen, nanoflann, doctest, Google Benchmark when missing (no Python packages installed here).
RVLOSS_SETUP_PYTHON=0 bash "$root/scripts/setup.sh" >/dev/null 2>&1 ||
  echo "gpu_check: setup.sh failed; trying with what is installed"

python_on=ON
"$py" -c "import nanobind" 2>/dev/null || { python_on=OFF; echo "gpu_check: no nanobind in $py: the Python modules are not built"; }
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_TESTS=ON \
  -DRVLOSS_BUILD_BENCH=ON -DRVLOSS_BUILD_EXAMPLES=OFF -DRVLOSS_CUDA=ON \
  -DRVLOSS_CUDA_OMP_TESTS=OFF -DCMAKE_CUDA_COMPILER="$nvcc" -DCMAKE_CUDA_ARCHITECTURES=native \
  -DRVLOSS_PYTHON=$python_on -DPython_EXECUTABLE="$py" -DRVLOSS_SHARED_DIR="$shared" >/dev/null
targets=(rvloss_cuda_tests rvloss_cuda_bench)
[ $python_on = ON ] && targets+=(_core _cuda)
cmake --build "$build" -j "$(nproc)" --target "${targets[@]}"
echo "gpu_check: built in $((SECONDS - t0)) s"

echo "== C++ parity tests on the GPU (rvloss_cuda_tests)"
status=0
"$build/tests/cuda/rvloss_cuda_tests" || status=$?

pkg=$build/pkg
if [ $python_on = ON ]; then
  # The package from the source tree and the two modules just built (no pip needed).
  rm -rf "$pkg" && mkdir -p "$pkg"
  cp -r "$root/python/rvloss" "$pkg/"
  cp "$build"/python/_core.*.so "$build"/python/_cuda.*.so "$pkg/rvloss/"
  echo "== Python parity tests on the GPU (tests/cuda/test_torch_gpu.py)"
  (cd "$root" && PYTHONPATH="$pkg" RVLOSS_SHARED_DIR="$shared" "$py" -m pytest -q -p no:cacheprovider \
    --rootdir "$root/tests/cuda" tests/cuda/test_torch_gpu.py) || status=$?
fi

echo "== C++ compute(), bidirectional, k = 10: GPU (device pointers, kept DeviceWorkspace) vs CPU (all cores)"
"$build/bench/cuda/rvloss_cuda_bench" --benchmark_repetitions="${REPETITIONS:-5}" \
  --benchmark_report_aggregates_only=true --benchmark_counters_tabular=true || status=$?

if [ $python_on = ON ]; then
  echo "== rvloss.torch.rvloss forward + backward: CUDA tensors vs the host path on all cores"
  PYTHONPATH="$pkg" "$py" "$root/bench/cuda/torch_timing.py" --sizes 40000 80000 || status=$?
fi
echo "gpu_check: done in $((SECONDS - t0)) s; log written to $log (exit status $status)"
exit "$status"
