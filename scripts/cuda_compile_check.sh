#!/usr/bin/env bash
# nvcc compile-and-link check of the CUDA backend (include/rvloss/cuda/rvloss.cuh, target
# rvloss::cuda), of its tests and of the Python module rvloss._cuda (python/src_cuda) for sm_80
# and sm_90, with -Xcompiler -Wall and every nvcc
# warning an error. No GPU is needed (nothing runs on one). Skips, saying so, without nvcc.
# Environment: CUDACXX (nvcc), BUILD (build folder, default build/cuda-check), RVLOSS_CUDA_ARCHS
# (default "80;90", as .ci/run checks them).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
nvcc=${CUDACXX:-$(command -v nvcc || echo /usr/local/cuda/bin/nvcc)}
if [ ! -x "$nvcc" ]; then
  echo "cuda_compile_check: skipped: nvcc not found (set CUDACXX); the CUDA backend was not compiled"
  exit 0
fi
bash "$root/scripts/setup.sh"
vpy="${RVLOSS_VENV:-$root/build/venv}/bin/python"  # nanobind, for rvloss._cuda
build=${BUILD:-$root/build/cuda-check}
archs=${RVLOSS_CUDA_ARCHS:-80;90}
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_TESTS=ON \
  -DRVLOSS_BUILD_BENCH=OFF -DRVLOSS_BUILD_EXAMPLES=OFF -DRVLOSS_WERROR=ON -DRVLOSS_CUDA=ON \
  -DRVLOSS_CUDA_OMP_TESTS=OFF -DCMAKE_CUDA_COMPILER="$nvcc" "-DCMAKE_CUDA_ARCHITECTURES=$archs" \
  -DRVLOSS_PYTHON=ON -DPython_EXECUTABLE="$vpy" >/dev/null
cmake --build "$build" -j "$(nproc)" --target rvloss_cuda_builds  # all three, side by side
"$build/tests/cuda/rvloss_cuda_compile_check"
ls "$build"/python/_cuda.*.so >/dev/null
echo "cuda_compile_check: rvloss::cuda, its tests and rvloss._cuda compile and link for sm ${archs//;/, } without warnings"
