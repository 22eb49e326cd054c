#!/usr/bin/env python3
"""Overhead of the Python package over the C++ call, on the same pair and thread count.

Writes the benchmark's synthetic pair (`rvloss_dump scene N 1`: rotating-LiDAR scene, DBSCAN
clusters, guidance = ground truth + 0.1 m noise, float64) and, for each thread count T, times in
alternating rounds (so that drift of a shared machine hits all three alike):

- C++: the Google Benchmark case BM_ComputeData/threads:T of `rvloss_bench` on those files
  (one-shot `rvloss::compute()` calls, median of --reps repetitions);
- numpy: `rvloss.compute(p0, p1, f0, c0, c1, num_threads=T)` on the arrays loaded from the same
  files (median of --reps calls);
- torch: `rvloss.torch.rvloss(...)` forward and `loss.backward()` on CPU tensors sharing those
  arrays' memory, `num_threads=T` and T torch threads (median of --reps calls).

Prints the medians over --rounds rounds, the overheads (Python time / C++ time - 1) and the
torch layer's own (torch time / numpy time - 1).
Run it with the interpreter that has the package (the venv under build/).

usage: python_overhead.py --build BUILD_DIR [--points 80000] [--threads 1,2] [--rounds 5]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np


def cpp_seconds(bench, indir, threads, reps):
    flt = f"BM_ComputeData/threads:{threads}/real_time$"
    env = dict(os.environ, RVLOSS_BENCH_DATA=indir)
    cmd = [
        bench,
        f"--benchmark_filter={flt}",
        "--benchmark_format=json",
        f"--benchmark_repetitions={reps}",
        "--benchmark_report_aggregates_only=true",
    ]
    res = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    rows = [
        b
        for b in json.loads(res.stdout)["benchmarks"]
        if b.get("aggregate_name") == "median" or reps < 2
    ]
    if not rows:
        sys.exit(f"no benchmark matched {flt}")
    scale = {"ms": 1e-3, "us": 1e-6, "ns": 1e-9, "s": 1.0}[rows[0]["time_unit"]]
    return rows[0]["real_time"] * scale


def median_seconds(fn, reps):
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", required=True, help="build folder with bench/ and tests/")
    ap.add_argument("--points", type=int, default=80000)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reps", type=int, default=5, help="calls (repetitions) per round")
    args = ap.parse_args()

    import rvloss
    import rvloss.torch
    import torch

    bench = os.path.join(args.build, "bench", "rvloss_bench")
    with tempfile.TemporaryDirectory(prefix="rvloss_overhead_") as indir:
        subprocess.run(
            [
                os.path.join(args.build, "tests", "rvloss_dump"),
                "scene",
                str(args.points),
                "1",
                indir,
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        a = {n: np.load(os.path.join(indir, n + ".npy")) for n in ("P0", "P1", "F0", "c0", "c1")}
        t = {n: torch.from_numpy(v) for n, v in a.items()}
        print(
            f"pair: synthetic {args.points} (L0={len(a['P0'])}, L1={len(a['P1'])}), float64, "
            f"bidirectional, k=10, step 0.01 m; rvloss {rvloss.__version__}, torch {torch.__version__}"
        )
        print(
            "| threads | C++ BM_ComputeData (ms) | rvloss.compute, numpy (ms) | overhead | "
            "rvloss.torch.rvloss forward + backward (ms) | overhead | torch over numpy |"
        )
        print("|---:|---:|---:|---:|---:|---:|---:|")
        for threads in (int(s) for s in args.threads.split(",") if s):
            torch.set_num_threads(threads)

            def numpy_call(threads=threads):
                rvloss.compute(a["P0"], a["P1"], a["F0"], a["c0"], a["c1"], num_threads=threads)

            flows = []

            def torch_call(threads=threads, flows=flows):
                f = flows.pop()
                loss, _ = rvloss.torch.rvloss(
                    t["P0"], t["P1"], f, t["c0"], t["c1"], num_threads=threads
                )
                loss.backward()

            cpp, npy, trc = [], [], []
            numpy_call()  # warm up the allocator and the import
            for _ in range(args.rounds):
                cpp.append(cpp_seconds(bench, indir, threads, args.reps))
                npy.append(median_seconds(numpy_call, args.reps))
                flows[:] = [t["F0"].clone().requires_grad_() for _ in range(args.reps)]
                trc.append(median_seconds(torch_call, args.reps))
            c, n, r = (statistics.median(x) for x in (cpp, npy, trc))
            print(
                f"| {threads} | {1e3 * c:.1f} | {1e3 * n:.1f} | {100 * (n / c - 1):+.1f}% | "
                f"{1e3 * r:.1f} | {100 * (r / c - 1):+.1f}% | {100 * (r / n - 1):+.1f}% |",
                flush=True,
            )
            per_round = ", ".join(
                f"{100 * (x / y - 1):+.1f}%/{100 * (z / y - 1):+.1f}%"
                for x, y, z in zip(npy, cpp, trc)
            )
            print(f"<!-- threads {threads}: numpy/torch overhead per round: {per_round} -->")


if __name__ == "__main__":
    main()
