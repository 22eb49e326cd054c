#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz (clang, -fsanitize=fuzzer,address,undefined) and
# runs each for SECONDS (default 60) from the generated seeds, the committed regression inputs
# and the corpus kept in build/fuzz/corpus. A finding (crash, sanitizer report, broken invariant,
# leak, timeout, out of memory) is copied to tests/fuzz/regressions/<target>/, where the normal
# test suite replays it on every build, and makes the script exit 1 once every target ran.
#
#   scripts/fuzz.sh [SECONDS]    # scripts/fuzz.sh 1800: 30 minutes per target (docs/fuzzing.md)
#
# RVLOSS_FUZZ_JOBS=N runs N targets at a time (default: the number of cores, at most 3, one per target);
# RVLOSS_FUZZ_TARGETS="npy compute" runs only those. Installs clang and libFuzzer when missing.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
seconds=${1:-60}
targets=(${RVLOSS_FUZZ_TARGETS:-npy compute cluster})
jobs=${RVLOSS_FUZZ_JOBS:-$(($(nproc) < 3 ? $(nproc) : 3))}

# --- clang + libFuzzer (Debian: clang, libclang-rt-14-dev) and the library's own packages ---
as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }
missing=()
for p in cmake make clang libclang-rt-14-dev libeigen3-dev libnanoflann-dev; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  echo "fuzz: installing ${missing[*]}"
  as_root apt-get update -qq
  as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi
# --------------------------------------------------------------------------------------------

build="$root/build/fuzz"
start=$(date +%s)
cmake -S "$root" -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE= \
  -DRVLOSS_BUILD_TESTS=OFF -DRVLOSS_BUILD_BENCH=OFF -DRVLOSS_BUILD_EXAMPLES=OFF \
  -DRVLOSS_INSTALL=OFF -DRVLOSS_BUILD_FUZZERS=ON -DRVLOSS_WERROR=ON >/dev/null
cmake --build "$build" -j "$(nproc)"  # the three fuzz_<target> and fuzz_seeds
"$build/tests/fuzz/fuzz_seeds" "$build/seeds" >/dev/null
echo "fuzz: built in $(($(date +%s) - start)) s; running ${targets[*]} for $seconds s each," \
  "$jobs at a time"

run_target() {
  local t=$1 out="$build/findings/$1" log="$build/logs/$1.log"
  rm -rf "$out"  # this run's findings only
  mkdir -p "$build/corpus/$t" "$out" "$build/logs" "$root/tests/fuzz/regressions/$t"
  local extra=()
  [ -f "$root/tests/fuzz/$t.dict" ] && extra+=(-dict="$root/tests/fuzz/$t.dict")
  local rc=0 t0
  t0=$(date +%s)
  ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
    "$build/tests/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout=20 -rss_limit_mb=2560 \
    -max_len=4096 -print_final_stats=1 -artifact_prefix="$out/" "${extra[@]}" \
    "$build/corpus/$t" "$build/seeds/$t" "$root/tests/fuzz/regressions/$t" >"$log" 2>&1 || rc=$?
  local execs cov ft
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
  local found=0
  for f in "$out"/crash-* "$out"/leak-* "$out"/timeout-* "$out"/oom-*; do
    [ -e "$f" ] || continue
    cp "$f" "$root/tests/fuzz/regressions/$t/"
    echo "fuzz: $t FINDING $(basename "$f") -> tests/fuzz/regressions/$t/ (log: $log)"
    found=1
  done
  if [ "$rc" -ne 0 ] && [ "$found" -eq 0 ]; then
    echo "fuzz: $t exited with $rc without an artifact (log: $log)"
    found=1
  fi
  printf 'fuzz: %-12s %s s, %s executions, cov: %s, ft: %s, %s\n' "$t" "$(($(date +%s) - t0))" \
    "${execs:-?}" "${cov:-?}" "${ft:-?}" "$([ "$found" -eq 0 ] && echo 'no finding' || echo FINDING)"
  [ "$found" -eq 0 ]
}

status=0
pids=()
for t in "${targets[@]}"; do
  run_target "$t" &
  pids+=($!)
  if [ "${#pids[@]}" -ge "$jobs" ]; then
    wait "${pids[0]}" || status=1
    pids=("${pids[@]:1}")
  fi
done
for p in "${pids[@]}"; do wait "$p" || status=1; done
echo "fuzz: done in $(($(date +%s) - start)) s"
[ "$status" -eq 0 ] || echo "fuzz: findings were copied to tests/fuzz/regressions/; fix them and commit the inputs"
exit "$status"
