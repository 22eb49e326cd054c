#!/usr/bin/env python3
"""Time against points: rvloss::compute() (1 and 2 threads) and the numpy + cKDTree baseline
on the benchmark's synthetic scenes at each of --sizes points, as a markdown table and a
log-log PNG for the docs.

Pairs are made exactly as in compare_baseline.py (`rvloss_dump scene N 1`), and timed with its
baseline_seconds (numpy, single-threaded, best of --repeat) and rvloss_seconds (Google
Benchmark BM_ComputeData/threads:T, median of --repeat), bidirectional, k=10.
The last table column is the 1-thread time / (n log2 n), normalised to the smallest size:
values that climb above 1.00 mean cost grows faster than n log n. --no-baseline skips numpy
(slow at 160k).

usage: plot_scaling.py --build BUILD_DIR [--sizes 10000,20000,40000,80000,160000] [--repeat 3]
                       [--out docs/scaling.png] [--json OUT] [--no-baseline]
"""

import argparse
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import compare_baseline  # noqa: E402

TITLE = "compute() time against points (synthetic scenes)"


def measure(build, n, repeat, baseline):
    bench = os.path.join(build, "bench", "rvloss_bench")
    with tempfile.TemporaryDirectory(prefix=f"rvloss_scaling_{n}_") as indir:
        subprocess.run(
            [os.path.join(build, "tests", "rvloss_dump"), "scene", str(n), "1", indir],
            check=True,
            capture_output=True,
        )
        L0 = len(np.load(os.path.join(indir, "P0.npy")))
        L1 = len(np.load(os.path.join(indir, "P1.npy")))
        base = compare_baseline.baseline_seconds(indir, repeat) if baseline else None
        t1, s1 = compare_baseline.rvloss_seconds(bench, indir, 1, repeat)
        t2, s2 = compare_baseline.rvloss_seconds(bench, indir, 2, repeat)
    return {
        "size": n,
        "L0": L0,
        "L1": L1,
        "numpy": base,
        "rvloss_1": t1,
        "rvloss_2": t2,
        "stages_1": s1,
        "stages_2": s2,
    }


def nlogn(n):
    return n * math.log2(n)


def print_table(rows):
    per0 = rows[0]["rvloss_1"] / nlogn(rows[0]["L0"])
    print(
        "| n (L0) | numpy + cKDTree, 1 thread (s) | rvloss, 1 thread (s) | ratio | "
        "rvloss, 2 threads (s) | ratio | speedup 2 vs 1 threads | "
        "1 thread, ns / (n log2 n) | relative to first row | 1 thread, ns per NN search |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        base, t1, t2 = r["numpy"], r["rvloss_1"], r["rvloss_2"]
        per = t1 / nlogn(r["L0"])
        if base is None:
            b, q1, q2 = "-", "-", "-"
        else:
            b, q1, q2 = f"{base:.3f}", f"{base / t1:.1f}x", f"{base / t2:.1f}x"
        print(
            f"| {r['L0']} | {b} | {t1:.4f} | {q1} | {t2:.4f} | {q2} | {t1 / t2:.2f}x | "
            f"{per * 1e9:.2f} | {per / per0:.2f} | {r['stages_1']['ns_per_query']:.0f} |"
        )


def plot(rows, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["L0"] for r in rows]
    fig, ax = plt.subplots(figsize=(7, 5))
    if all(r["numpy"] is not None for r in rows):
        ax.plot(n, [r["numpy"] for r in rows], "o-", label="numpy + cKDTree, 1 thread")
    ax.plot(n, [r["rvloss_1"] for r in rows], "s-", label="rvloss, 1 thread")
    ax.plot(n, [r["rvloss_2"] for r in rows], "^-", label="rvloss, 2 threads")
    ref = [rows[0]["rvloss_1"] * nlogn(x) / nlogn(n[0]) for x in n]
    ax.plot(n, ref, "k--", linewidth=1, label="n log n (through rvloss, 1 thread)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("points L0")
    ax.set_ylabel("seconds per compute() call (bidirectional, k=10)")
    ax.set_title(TITLE)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    if os.path.dirname(out):
        os.makedirs(os.path.dirname(out), exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True, help="build folder with bench/ and tests/")
    ap.add_argument("--sizes", default="10000,20000,40000,80000,160000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs", "scaling.png"))
    ap.add_argument("--json", metavar="OUT", help="save the raw numbers here")
    ap.add_argument("--no-baseline", action="store_true", help="skip numpy (slow at 160k)")
    args = ap.parse_args()
    sizes = sorted(int(s) for s in args.sizes.split(",") if s)
    rows = [measure(args.build, n, args.repeat, not args.no_baseline) for n in sizes]
    print_table(rows)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    if importlib.util.find_spec("matplotlib") is None:
        print(
            "matplotlib is missing: install it with `python3 -m pip install matplotlib`",
            file=sys.stderr,
        )
        sys.exit(2)
    plot(rows, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
