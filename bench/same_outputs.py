#!/usr/bin/env python3
"""Two builds of rvloss on the same pairs, in the same run: whether `compute()` with default
options gives the same outputs to the bit, and the ratio of their times.

For each pair (the benchmark's synthetic scenes of --sizes points and, with --av2, the real pair
with HDBSCAN clusters; written by bench/compare_baseline.write_pairs() with the --new build's
tools) it runs `rvloss_dump compute` of both builds --repeat times, alternating which goes first,
compares every output array of the two (loss, grad, rigid0, free0, flow1, rigid1, free1, nn)
byte for byte and prints a markdown table of the best `compute()` times (the call alone, as
rvloss_dump reports it), the best CPU times of the whole rvloss_dump process (user + system,
which time slices of other jobs on a busy machine inflate less than wall time; input and
output included) and their ratios new / base.

With --options="ARGS" (repeatable; the "=" keeps argparse from taking ARGS for its own
options), every pair also runs with those `rvloss_dump compute` options (e.g. "--selection
consistency --rigid-model se2", "--float"), one row each.

usage: same_outputs.py --base BUILD_A --new BUILD_B [--sizes 40000] [--av2 DIR] [--repeat 5]
                         [--threads 1,2] [--options="ARGS" ...]
"""

import argparse
import os
import re
import resource
import shlex
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from compare_baseline import write_pairs

OUTPUTS = ("loss", "grad", "rigid0", "free0", "flow1", "rigid1", "free1", "nn")


def cpu_children():
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def run(build, indir, outdir, threads, options=()):
    """(compute() wall seconds, CPU seconds of the process)."""
    os.makedirs(outdir, exist_ok=True)
    before = cpu_children()
    res = subprocess.run(
        [
            os.path.join(build, "tests", "rvloss_dump"),
            "compute",
            indir,
            outdir,
            "--threads",
            str(threads),
            *options,
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    cpu = cpu_children() - before
    return float(re.search(r"total_s=([0-9.]+)", res.stdout).group(1)), cpu


def identical(a, b):
    for name in OUTPUTS:
        x, y = (
            np.load(os.path.join(a, name + ".npy")),
            np.load(os.path.join(b, name + ".npy")),
        )
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            return False
    return True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", required=True, help="build folder of the reference (tests/)")
    ap.add_argument("--new", required=True, help="build folder under test (tests/)")
    ap.add_argument("--sizes", default="40000")
    ap.add_argument("--av2", default=None, help="folder laid out like shared/data/av2-demo")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--options", action="append", default=[], help="rvloss_dump compute options")
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="rvloss_builds_")
    pairs = write_pairs(args.new, args.sizes, args.av2, root=work)
    print(
        "| pair | threads | base compute() (s) | new compute() (s) | new / base | "
        "base CPU (s) | new CPU (s) | new / base | outputs |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    same_all = True
    runs = [
        (f"{name} {opts}".strip(), indir, shlex.split(opts), tag)
        for name, indir in pairs
        for tag, opts in enumerate([""] + args.options)
    ]
    for name, indir, options, tag in runs:
        for threads in (int(t) for t in args.threads.split(",")):
            times = {"base": [], "new": []}
            outs = {k: os.path.join(indir, f"out_{k}_{threads}_{tag}") for k in times}
            for r in range(args.repeat):
                for which in ("base", "new") if r % 2 == 0 else ("new", "base"):
                    build = args.base if which == "base" else args.new
                    times[which].append(run(build, indir, outs[which], threads, options))
            same = identical(outs["base"], outs["new"])
            same_all &= same
            b, n = (min(t for t, _ in times[k]) for k in ("base", "new"))
            cb, cn = (min(c for _, c in times[k]) for k in ("base", "new"))
            print(
                f"| {name} | {threads} | {b:.4f} | {n:.4f} | {n / b:.3f} | {cb:.3f} | "
                f"{cn:.3f} | {cn / cb:.3f} | {'identical' if same else 'DIFFER'} |"
            )
    return 0 if same_all else 1


if __name__ == "__main__":
    sys.exit(main())
