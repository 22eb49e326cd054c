#!/usr/bin/env python3
"""Same-machine speed ratio of rvloss::compute() against the numpy + cKDTree implementation
of SEMANTICS.md (bench/baseline_numpy.py), on the very same input pairs.

Pairs: the benchmark's synthetic scenes at each of --sizes points (written by
`rvloss_dump scene N 1`, DBSCAN clusters, guidance = ground truth + 0.1 m noise) and, when
--av2 is given and present, the real pair (ground removed, estimate0 as guidance, HDBSCAN
clusters with the OpenSceneFlow preset). For each pair it times the numpy baseline
(single-threaded, best of --repeat) and the Google Benchmark cases BM_ComputeData/threads:T
(one-shot compute() calls) and BM_ComputeDataWorkspace/threads:T (calls through a kept
rvloss::Workspace, as in a training loop), medians of --repeat, for T = 1, 2, and prints a
markdown table with the ratios (and the time a call may take to be 15x faster than the
baseline), one with the speedup of two threads over one and one with rvloss's time per stage
(one-shot calls).

usage: compare_baseline.py --build BUILD_DIR [--sizes 40000,80000] [--av2 DIR] [--repeat 3]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
STAGES = ("trees", "stage1", "vote1", "stage2", "free", "backnn")
EXTRA = ("ns_per_query", "outside_nn_stages")


def baseline_seconds(indir, repeat):
    out = os.path.join(indir, "baseline.json")
    subprocess.run(
        [
            sys.executable,
            os.path.join(HERE, "baseline_numpy.py"),
            indir,
            "--repeat",
            str(repeat),
            "--json",
            out,
        ],
        check=True,
    )
    with open(out) as f:
        return json.load(f)["seconds"]


def rvloss_seconds(bench, indir, threads, repeat, case="BM_ComputeData"):
    flt = f"{case}/threads:{threads}/real_time$"
    env = dict(os.environ, RVLOSS_BENCH_DATA=indir)
    res = subprocess.run(
        [
            bench,
            f"--benchmark_filter={flt}",
            "--benchmark_format=json",
            f"--benchmark_repetitions={repeat}",
            "--benchmark_report_aggregates_only=true",
        ],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    # One repetition reports no aggregates: its only run is the median.
    rows = json.loads(res.stdout)["benchmarks"]
    median = [b for b in rows if b.get("aggregate_name") == "median" or repeat < 2]
    if not median:
        sys.exit(f"no benchmark matched {flt}")
    scale = {"ms": 1e-3, "us": 1e-6, "ns": 1e-9, "s": 1.0}[median[0]["time_unit"]]
    stages = {k: median[0].get(k + "_ms", float("nan")) for k in STAGES}
    stages.update({k: median[0].get(k, float("nan")) for k in EXTRA})
    return median[0]["real_time"] * scale, stages


def av2_pair(build, data, indir, n=None):
    """The ground-removed av2-demo clouds (n random points of each, seed 0, when n is given),
    estimate0 as the guidance and HDBSCAN clusters (OpenSceneFlow preset) of each cloud, written
    to `indir` as P0, P1, F0, c0, c1 .npy."""
    keep0 = np.load(os.path.join(data, "ground0.npy")) == 0
    keep1 = np.load(os.path.join(data, "ground1.npy")) == 0
    P0 = np.load(os.path.join(data, "pc0.npy"))[keep0]
    P1 = np.load(os.path.join(data, "pc1.npy"))[keep1]
    F0 = np.load(os.path.join(data, "estimate0.npy"))[keep0]
    if n is not None:
        rng = np.random.default_rng(0)
        i0 = np.sort(rng.choice(len(P0), min(n, len(P0)), replace=False))
        i1 = np.sort(rng.choice(len(P1), min(n, len(P1)), replace=False))
        P0, P1, F0 = P0[i0], P1[i1], F0[i0]
    for name, value in (("P0", P0), ("P1", P1), ("F0", F0)):
        np.save(os.path.join(indir, name + ".npy"), value.astype(np.float64))
    for c in (0, 1):
        subprocess.run(
            [
                os.path.join(build, "tests", "hdbscan_dump"),
                os.path.join(indir, f"P{c}.npy"),
                os.path.join(indir, f"c{c}.npy"),
                "--preset",
                "opensceneflow",
            ],
            check=True,
            capture_output=True,
        )


def write_pairs(build, sizes, av2, root=None):
    """The synthetic pairs of `sizes` (comma-separated point counts) and, when `av2` names a
    folder that holds the demo pair, the real one, each written to a new folder below `root`
    (None = the system's temporary folder). Returns [(name, folder)]."""
    pairs = []
    for n in (int(s) for s in sizes.split(",") if s):
        indir = tempfile.mkdtemp(prefix=f"rvloss_cmp_{n}_", dir=root)
        subprocess.run(
            [os.path.join(build, "tests", "rvloss_dump"), "scene", str(n), "1", indir],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        pairs.append((f"synthetic {n}", indir))
    if av2 and os.path.isfile(os.path.join(av2, "pc0.npy")):
        indir = tempfile.mkdtemp(prefix="rvloss_cmp_av2_", dir=root)
        av2_pair(build, av2, indir)
        pairs.append(("av2-demo (HDBSCAN)", indir))
    elif av2:
        print(f"SKIP av2-demo: {av2} not found")
    return pairs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", required=True, help="build folder with bench/ and tests/")
    ap.add_argument("--sizes", default="40000,80000")
    ap.add_argument("--av2", default=None, help="folder laid out like shared/data/av2-demo")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    bench = os.path.join(args.build, "bench", "rvloss_bench")
    pairs = write_pairs(args.build, args.sizes, args.av2)
    rows = []
    for name, indir in pairs:
        L0 = len(np.load(os.path.join(indir, "P0.npy")))
        L1 = len(np.load(os.path.join(indir, "P1.npy")))
        base = baseline_seconds(indir, args.repeat)
        t1, s1 = rvloss_seconds(bench, indir, 1, args.repeat)
        t2, s2 = rvloss_seconds(bench, indir, 2, args.repeat)
        w1, _ = rvloss_seconds(bench, indir, 1, args.repeat, "BM_ComputeDataWorkspace")
        w2, _ = rvloss_seconds(bench, indir, 2, args.repeat, "BM_ComputeDataWorkspace")
        rows.append((name, L0, L1, base, t1, t2, w1, w2, s1, s2))
    print(
        "| pair | L0 | L1 | numpy + cKDTree, 1 thread (s) | 15x needs (s) | rvloss, 1 thread (s) | ratio | "
        "rvloss, 2 threads (s) | ratio | kept Workspace, 1 thread (s) | ratio | "
        "kept Workspace, 2 threads (s) | ratio |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, L0, L1, base, t1, t2, w1, w2, _, _ in rows:
        print(
            f"| {name} | {L0} | {L1} | {base:.3f} | {base / 15:.4f} | {t1:.4f} | {base / t1:.1f}x | {t2:.4f} | "
            f"{base / t2:.1f}x | {w1:.4f} | {base / w1:.1f}x | {w2:.4f} | {base / w2:.1f}x |"
        )
    print()
    print("| pair | 2 threads vs 1, one-shot | 2 threads vs 1, kept Workspace |")
    print("|---|---:|---:|")
    for name, _, _, _, t1, t2, w1, w2, _, _ in rows:
        print(f"| {name} | {t1 / t2:.2f}x | {w1 / w2:.2f}x |")
    print()
    print("rvloss per stage (ms per call, medians of the same runs):")
    print()
    print("| pair | threads | " + " | ".join(STAGES) + " | ns per NN search | outside NN stages |")
    print("|---|---:|" + "---:|" * (len(STAGES) + 2))
    for name, *_, s1, s2 in rows:
        for t, st in ((1, s1), (2, s2)):
            print(
                f"| {name} | {t} | "
                + " | ".join(f"{st[k]:.1f}" for k in STAGES)
                + f" | {st['ns_per_query']:.0f} | {100 * st['outside_nn_stages']:.0f}% |"
            )


if __name__ == "__main__":
    main()
