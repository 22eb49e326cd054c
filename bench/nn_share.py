#!/usr/bin/env python3
"""Share of compute()'s time spent inside the exact NN search routine, from a sampling profile.

For each pair (the benchmark's synthetic scenes at --sizes points and, with --av2, the real
pair, written as in compare_baseline.py) it runs the Google Benchmark case
BM_ComputeData/threads:T (with --workspace BM_ComputeDataWorkspace/threads:T) under
`perf record -e cpu-clock` for about --seconds seconds and
counts the samples whose function is `rvloss::KdTree<...>::search` (every NN search of
compute() ends there: guided, stage 2, free form and backward). Everything else (tree builds,
seed distances, quantization, votes, NMS, loss, loading the pair once) is "outside NN search";
of that, the samples in the kernel (mostly page faults of freshly allocated memory) are also
shown on their own. The call time is the benchmark's mean under the profiler, and "outside NN
search (ms)" is that time times the share outside: what a call would still take if every search
were free.

Needs Linux `perf` with permission to sample (perf_event_paranoid <= 2 or root).

usage: nn_share.py --build BUILD_DIR [--sizes 40000,80000] [--av2 DIR] [--threads 1]
                   [--seconds 5] [--workspace]
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from compare_baseline import write_pairs  # noqa: E402

SEARCH = re.compile(r"^rvloss::KdTree<[^>]*>::search(\s|\(|$)")


def profile(bench, indir, case, threads, seconds, workdir):
    data = os.path.join(workdir, "perf.data")
    out = os.path.join(workdir, "bench.json")
    env = dict(os.environ, RVLOSS_BENCH_DATA=indir)
    rec = subprocess.run(
        [
            "perf",
            "record",
            "-q",
            "-e",
            "cpu-clock",
            "-F",
            "2000",
            "-o",
            data,
            "--",
            bench,
            f"--benchmark_filter={case}/threads:{threads}/real_time$",
            f"--benchmark_min_time={seconds}",
            f"--benchmark_out={out}",
            "--benchmark_out_format=json",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    if rec.returncode != 0:
        sys.exit(f"perf record of {case} failed:\n{rec.stderr}")
    with open(out) as f:
        result = json.load(f)["benchmarks"][0]
    scale = {"ms": 1.0, "us": 1e-3, "ns": 1e-6, "s": 1e3}[result["time_unit"]]
    call_ms = result["real_time"] * scale
    report = subprocess.run(
        [
            "perf",
            "report",
            "-i",
            data,
            "--stdio",
            "--no-children",
            "--sort",
            "symbol",
            "--percent-limit",
            "0",
            "-g",
            "none",
        ],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    inside = kernel = total = 0.0
    for line in report.splitlines():
        m = re.match(r"\s*([0-9.]+)%\s+\[([.k])\]\s+(.*)", line)
        if not m:
            continue
        share = float(m.group(1))
        total += share
        if m.group(2) == "k":
            kernel += share
        elif SEARCH.search(m.group(3).strip()):
            inside += share
    if total <= 0:
        sys.exit("perf recorded no samples")
    return inside / total, kernel / total, call_ms


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True, help="build folder with bench/ and tests/")
    ap.add_argument("--sizes", default="40000,80000")
    ap.add_argument("--av2", default=None, help="folder laid out like shared/data/av2-demo")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument(
        "--workspace",
        action="store_true",
        help="profile calls through a kept Workspace (BM_ComputeDataWorkspace)",
    )
    args = ap.parse_args()
    if shutil.which("perf") is None:
        sys.exit("nn_share.py needs Linux perf (apt-get install linux-perf)")
    bench = os.path.join(args.build, "bench", "rvloss_bench")
    workdir = tempfile.mkdtemp(prefix="rvloss_nn_share_")
    pairs = write_pairs(args.build, args.sizes, args.av2, workdir)
    print(
        "| pair | threads | call (ms, under perf) | inside KdTree::search | outside NN search | "
        "outside NN search (ms) | of which in the kernel |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, indir in pairs:
        case = "BM_ComputeDataWorkspace" if args.workspace else "BM_ComputeData"
        share, kernel, call_ms = profile(bench, indir, case, args.threads, args.seconds, workdir)
        print(
            f"| {name} | {args.threads} | {call_ms:.1f} | {100 * share:.1f}% | "
            f"{100 * (1 - share):.1f}% | {call_ms * (1 - share):.1f} | {100 * kernel:.1f}% |"
        )
    shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
