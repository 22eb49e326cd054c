#!/usr/bin/env bash
# Installs what is missing, builds the tests, benchmarks and examples with warnings as errors
# and runs the whole test suite: ctest (C++, parity with numpy, the hdbscan package and the
# official evaluator, through the venvs build/venv and build/venv-eval of setup.sh), then the
# Python package: `pip install .` into build/venv (build folder build/python, kept for fast
# reruns) and its pytest suite. `scripts/test.sh --sanitize` runs the C++ suite under AddressSanitizer and
# UndefinedBehaviorSanitizer (build/asan); the Python suite runs once, in the plain pass.
# With CI=true a skipped test fails, and so does a missing ../shared/data/av2-demo.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bash "$root/scripts/setup.sh"
vpy="${RVLOSS_VENV:-$root/build/venv}/bin/python"
eval_py="${RVLOSS_EVAL_VENV:-$root/build/venv-eval}/bin/python"  # the official evaluator's
[ -x "$eval_py" ] || eval_py=""  # RVLOSS_SETUP_OFFICIAL_EVAL=0: parity_metrics_official skips
ci=false
[ "${CI:-}" = true ] && ci=true
if $ci && [ ! -f "$root/../shared/data/av2-demo/pc0.npy" ]; then
  echo "test: CI=true needs ../shared/data/av2-demo (the real-data parity tests would skip)" >&2
  exit 1
fi
if [ "${1:-}" = "--sanitize" ]; then
  build="$root/build/asan"
  # -g1 (line tables) replaces Debug's -g, which takes ~1.6x the compile time. The consumer
  # builds (they compile without the sanitizers) ran in the plain pass; the fuzz inputs' replay
  # runs under ASan + UBSan in scripts/fuzz.sh.
  flags=(-DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS_DEBUG= -DRVLOSS_BUILD_BENCH=OFF
         -DRVLOSS_FUZZ_REPLAY=OFF
         "-DCMAKE_CXX_FLAGS=-O1 -g1 -fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all -fno-omit-frame-pointer")
  ctest_args=(-E '^consumer_')
  export ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1
else
  build="$root/build/release"
  flags=(-DCMAKE_BUILD_TYPE=Release -DRVLOSS_BUILD_BENCH=ON)
  # RVLOSS_CTEST_EXCLUDE=REGEX leaves those tests out of the plain pass (for quick local reruns).
  ctest_args=()
  [ -n "${RVLOSS_CTEST_EXCLUDE:-}" ] && ctest_args=(-E "$RVLOSS_CTEST_EXCLUDE")
fi
# RVLOSS_NANOFLANN=VERSION: against ../shared/third_party/nanoflann-VERSION instead of the
# system's nanoflann (.ci/run runs the sanitizer pass against 1.12.1).
if [ -n "${RVLOSS_NANOFLANN:-}" ]; then
  nf="$root/../shared/third_party/nanoflann-$RVLOSS_NANOFLANN/include"
  [ -f "$nf/nanoflann.hpp" ] || { echo "test: no $nf/nanoflann.hpp" >&2; exit 1; }
  flags+=("-DRVLOSS_NANOFLANN_INCLUDE_DIR=$nf")
  build="$build-nanoflann-$RVLOSS_NANOFLANN"
fi
cmake -S "$root" -B "$build" -DRVLOSS_BUILD_TESTS=ON -DRVLOSS_BUILD_EXAMPLES=ON \
  -DRVLOSS_WERROR=ON -DPython3_EXECUTABLE="$vpy" -DRVLOSS_EVAL_PYTHON="$eval_py" "${flags[@]}" \
  >/dev/null
t0=$SECONDS
cmake --build "$build" -j "$(nproc)"
t_build=$((SECONDS - t0))
t0=$SECONDS
ctest --test-dir "$build" --output-on-failure -j "$(nproc)" ${ctest_args[@]+"${ctest_args[@]}"} 2>&1 |
  tee "$build/ctest.log"
t_ctest=$((SECONDS - t0))
if $ci && grep -q "(Skipped)" "$build/ctest.log"; then
  echo "test: CI=true and ctest skipped tests (a missing install step or data set):" >&2
  grep "(Skipped)" "$build/ctest.log" >&2
  exit 1
fi

# The Python package and its tests (against the dump tools of this build).
if [ "${1:-}" != "--sanitize" ]; then
  t0=$SECONDS
  echo "test: installing the Python package into $(dirname "$(dirname "$vpy")")"
  CMAKE_BUILD_PARALLEL_LEVEL=$(nproc) "$vpy" -m pip install --quiet --disable-pip-version-check \
    --no-build-isolation --no-deps --config-settings=build-dir="$root/build/python" \
    --config-settings=cmake.define.RVLOSS_WERROR=ON \
    --config-settings=cmake.define.RVLOSS_CUDA_OMP_MODULE=AUTO "$root"  # rvloss._cuda_omp: tests
  (cd "$root" && RVLOSS_TOOLS_DIR="$build/tests" "$vpy" -m pytest -q python/tests)
  t_python=$((SECONDS - t0))
  t0=$SECONDS

  # Formatting and lint: ruff (pyproject.toml's rules) and .clang-format on the tracked sources.
  echo "test: ruff and clang-format"
  (cd "$root" && "$(dirname "$vpy")/ruff" format --check --quiet python bench scripts tests experiments examples &&
    "$(dirname "$vpy")/ruff" check --quiet python bench scripts tests experiments examples &&
    git ls-files -z '*.hpp' '*.cpp' '*.cuh' '*.cu' '*.inl' | xargs -0 clang-format --dry-run --Werror)
  echo "test: wall times: build ${t_build} s, ctest ${t_ctest} s, Python package and pytest" \
    "${t_python} s, ruff and clang-format $((SECONDS - t0)) s"
else
  echo "test: wall times: build ${t_build} s, ctest ${t_ctest} s"
fi
