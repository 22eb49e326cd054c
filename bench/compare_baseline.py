#!/usr/bin/env python3
"""Same-machine speed ratio of rvloss::compute() against the numpy + cKDTree implementation
of SEMANTICS.md (bench/baseline_numpy.py), on the very same synthetic pairs.

For each size it writes the benchmark's input pair with `rvloss_dump scene`, times the numpy
baseline (single-threaded, best of --repeat), runs the Google Benchmark case
BM_Compute<rvloss::DefaultPolicy>/n:N/threads:T for T = 1, 2 and prints a table of seconds and
ratios (baseline / rvloss).

usage: compare_baseline.py --build BUILD_DIR [--sizes 40000,80000] [--repeat 3]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def baseline_seconds(indir, repeat):
    out = os.path.join(indir, "baseline.json")
    subprocess.run([sys.executable, os.path.join(HERE, "baseline_numpy.py"), indir,
                    "--repeat", str(repeat), "--json", out], check=True)
    with open(out) as f:
        return json.load(f)["seconds"]


def rvloss_seconds(bench, n, threads, repeat):
    flt = f"BM_Compute<rvloss::DefaultPolicy>/n:{n}/threads:{threads}/real_time$"
    res = subprocess.run([bench, f"--benchmark_filter={flt}", "--benchmark_format=json",
                          f"--benchmark_repetitions={repeat}",
                          "--benchmark_report_aggregates_only=true"],
                         check=True, capture_output=True, text=True)
    runs = json.loads(res.stdout)["benchmarks"]
    best = [b for b in runs if b.get("aggregate_name") == "median"]
    if not best:
        sys.exit(f"no benchmark matched {flt}")
    b = best[0]
    scale = {"ms": 1e-3, "us": 1e-6, "ns": 1e-9, "s": 1.0}[b["time_unit"]]
    return b["real_time"] * scale


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True, help="build folder with bench/ and tests/")
    ap.add_argument("--sizes", default="40000,80000")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    tool = os.path.join(args.build, "tests", "rvloss_dump")
    bench = os.path.join(args.build, "bench", "rvloss_bench")
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        indir = tempfile.mkdtemp(prefix=f"rvloss_cmp_{n}_")
        subprocess.run([tool, "scene", str(n), "1", indir], check=True)
        base = baseline_seconds(indir, args.repeat)
        t1 = rvloss_seconds(bench, n, 1, args.repeat)
        t2 = rvloss_seconds(bench, n, 2, args.repeat)
        rows.append((n, base, t1, t2))
    print("| points | numpy + cKDTree (s) | rvloss 1 thread (s) | ratio | "
          "rvloss 2 threads (s) | ratio |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n, base, t1, t2 in rows:
        print(f"| {n} | {base:.3f} | {t1:.4f} | {base / t1:.1f}x | {t2:.4f} | {base / t2:.1f}x |")


if __name__ == "__main__":
    main()
