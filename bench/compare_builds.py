#!/usr/bin/env python3
"""Same-session speed of rvloss::compute() in two or more builds (e.g. before and after a
change), on the very same input pairs: the synthetic pairs of --sizes and, with --av2, the real
pair, written as bench/compare_baseline.py writes them (with the first build's tools).

Each round runs BM_ComputeData/threads:T (one-shot compute() calls) of every build once, the
builds in a rotated order, so that the machine's drift reaches all builds alike; the table shows
medians over the rounds of the wall time, the CPU time of the calling thread (robust on a
shared machine for T = 1) and the tree-build stage, and each build's ratio to the first.

usage: compare_builds.py --build old=build/base --build new=build/release [--sizes 40000]
                         [--av2 DIR] [--threads 1,2] [--rounds 5]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare_baseline import write_pairs


def run(bench, indir, threads):
    flt = f"BM_ComputeData/threads:{threads}/real_time$"
    env = dict(os.environ, RVLOSS_BENCH_DATA=indir)
    res = subprocess.run(
        [bench, f"--benchmark_filter={flt}", "--benchmark_format=json"],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    rows = json.loads(res.stdout)["benchmarks"]
    if not rows:
        sys.exit(f"{bench}: no benchmark matched {flt}")
    scale = {"ms": 1e-3, "us": 1e-6, "ns": 1e-9, "s": 1.0}[rows[0]["time_unit"]]
    return (
        rows[0]["real_time"] * scale * 1e3,
        rows[0]["cpu_time"] * scale * 1e3,
        rows[0].get("trees_ms", float("nan")),
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--build",
        action="append",
        required=True,
        help="NAME=DIR, a build folder with bench/rvloss_bench (first: reference)",
    )
    ap.add_argument("--sizes", default="40000")
    ap.add_argument("--av2", default=None, help="folder laid out like shared/data/av2-demo")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    builds = [b.split("=", 1) for b in args.build]
    for name, folder in builds:
        if not os.path.isfile(os.path.join(folder, "bench", "rvloss_bench")):
            sys.exit(f"{name}: no {folder}/bench/rvloss_bench")
    pairs = write_pairs(builds[0][1], args.sizes, args.av2)
    threads = [int(t) for t in args.threads.split(",")]
    times = {}  # (pair, threads, build) -> [(wall, cpu, trees)]
    for r in range(args.rounds):
        for pair, indir in pairs:
            for t in threads:
                for k in range(len(builds)):
                    name, folder = builds[(k + r) % len(builds)]
                    bench = os.path.join(folder, "bench", "rvloss_bench")
                    times.setdefault((pair, t, name), []).append(run(bench, indir, t))
    print(f"medians of {args.rounds} rounds (ms per call; ratio: time / {builds[0][0]}'s)")
    print()
    print("| pair | threads | build | wall | ratio | CPU (calling thread) | ratio | trees |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for pair, _ in pairs:
        for t in threads:
            ref = [statistics.median(x) for x in zip(*times[(pair, t, builds[0][0])])]
            for name, _ in builds:
                m = [statistics.median(x) for x in zip(*times[(pair, t, name)])]
                print(
                    f"| {pair} | {t} | {name} | {m[0]:.1f} | {m[0] / ref[0]:.3f} | {m[1]:.1f} | "
                    f"{m[1] / ref[1]:.3f} | {m[2]:.1f} |"
                )


if __name__ == "__main__":
    main()
