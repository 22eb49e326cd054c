#!/usr/bin/env python3
"""Single-threaded timing of the numpy + scipy.spatial.cKDTree reference (bidirectional, k=10).

usage: baseline_numpy.py INPUT_DIR [--repeat 3] [--json OUT]
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

sys.path.insert(
    0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "parity")
)
import reference  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("input_dir")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", metavar="OUT")
    a = ap.parse_args()

    reference.WORKERS = 1
    inputs = reference.load_inputs(a.input_dir)
    L0, L1 = len(inputs[0]), len(inputs[1])
    best = float("inf")
    for _ in range(max(1, a.repeat)):
        t = time.perf_counter()
        reference.compute(*inputs, step=0.01, k=10, bidirectional=True)
        best = min(best, time.perf_counter() - t)
    print(
        f"baseline_numpy: N0={L0} N1={L1} seconds_per_call={best:.6f} "
        f"seconds_per_direction={best / 2:.6f}"
    )
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"L0": L0, "L1": L1, "seconds": best}, f)


if __name__ == "__main__":
    main()
