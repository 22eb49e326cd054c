#!/usr/bin/env python3
"""Runs rvloss (through the rvloss_dump tool) and the numpy reference on the same pairs and
checks parity with compare.py: synthetic scenes in double (exact), in float (thresholds of the
core issue) and forward-only with other step/k, and the real pair of ../shared/data/av2-demo
(ground removed, DBSCAN clusters, estimate0 as the guidance), skipped when absent.

usage: run_parity.py --tool PATH [--shared DIR] [--work DIR]
"""

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def run(cmd):
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def compare(indir, outdir, *flags):
    cmd = [sys.executable, os.path.join(HERE, "compare.py"), indir, outdir, *flags]
    print("$", " ".join(cmd), flush=True)
    return subprocess.run(cmd).returncode == 0


def av2_inputs(tool, data, indir):
    """Non-ground points of both sweeps, estimate0 as F0, DBSCAN(0.5 m, 5) clusters."""
    keep0 = np.load(os.path.join(data, "ground0.npy")) == 0
    keep1 = np.load(os.path.join(data, "ground1.npy")) == 0
    P0 = np.load(os.path.join(data, "pc0.npy"))[keep0].astype(np.float64)
    P1 = np.load(os.path.join(data, "pc1.npy"))[keep1].astype(np.float64)
    F0 = np.load(os.path.join(data, "estimate0.npy"))[keep0].astype(np.float64)
    for name, value in (("P0", P0), ("P1", P1), ("F0", F0)):
        np.save(os.path.join(indir, name + ".npy"), value)
    for c, name in ((0, "P0"), (1, "P1")):
        run(
            [
                tool,
                "dbscan",
                os.path.join(indir, name + ".npy"),
                os.path.join(indir, f"c{c}.npy"),
                "0.5",
                "5",
            ]
        )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tool", required=True)
    ap.add_argument("--shared", default=os.path.join(HERE, "..", "..", "..", "shared"))
    ap.add_argument("--work", default=None)
    args = ap.parse_args()
    work = args.work or tempfile.mkdtemp(prefix="rvloss_parity_")
    results = {}

    def case(name, prepare, compute_flags=(), compare_flags=()):
        indir, outdir = os.path.join(work, name, "in"), os.path.join(work, name, "out")
        os.makedirs(indir, exist_ok=True)
        os.makedirs(outdir, exist_ok=True)
        prepare(indir)
        run([args.tool, "compute", indir, outdir, *compute_flags])
        results[name] = compare(indir, outdir, *compare_flags)

    case(
        "synthetic-double",
        lambda d: run([args.tool, "scene", "20000", "3", d]),
        compare_flags=["--strict"],
    )
    case(
        "synthetic-float",
        lambda d: run([args.tool, "scene", "20000", "4", d]),
        ["--float"],
        ["--tol", "1e-5"],
    )
    case(
        "synthetic-forward-k3",
        lambda d: run([args.tool, "scene", "10000", "5", d]),
        ["--k", "3", "--step", "0.05", "--no-bidirectional"],
        ["--k", "3", "--step", "0.05", "--no-bidirectional", "--strict"],
    )
    data = os.path.join(args.shared, "data", "av2-demo")
    if os.path.isfile(os.path.join(data, "pc0.npy")):
        case("av2-demo", lambda d: av2_inputs(args.tool, data, d))
    else:
        print(f"SKIP av2-demo: {os.path.abspath(data)} not found")

    for name, ok in results.items():
        print(f"parity case {name}: {'PASS' if ok else 'FAIL'}")
    failed = sum(not ok for ok in results.values())
    print(f"{len(results) - failed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
