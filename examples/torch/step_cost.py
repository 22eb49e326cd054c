"""Cost of one training step of train.py, split into data loading (waiting for the DataLoader's
worker), network forward + backward + optimiser step, and the loss call (wall and CPU seconds
of the training process), for RVLoss (1 and 2
vote threads) and the Chamfer baseline, at batch 1 and 4.

    python examples/torch/step_cost.py --data DATA/train --steps 20

Each configuration is a short run of train.py (its own log) with ``--warmup`` steps left out of
the means.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import train


def measure(
    data: str,
    loss: str,
    batch: int,
    loss_threads: int,
    steps: int,
    warmup: int,
    threads: int,
    workers: int,
) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        args = train.parse_args(
            [
                "--data",
                data,
                "--loss",
                loss,
                "--steps",
                str(steps + warmup),
                "--batch-size",
                str(batch),
                "--loss-threads",
                str(loss_threads),
                "--threads",
                str(threads),
                "--workers",
                str(workers),
                "--val-every",
                "0",
                "--out",
                tmp,
                "--quiet",
            ]
        )
        train.train(args)
        recs = [json.loads(x) for x in (Path(tmp) / "log.jsonl").read_text().splitlines()]
    recs = [r for r in recs if "loss" in r][warmup:]
    n = len(recs)
    keys = ("t_data", "t_net", "cpu_net", "t_loss", "cpu_loss", "points")
    return {k: sum(r[k] for r in recs) / n for k in keys}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="clustered training split folder")
    ap.add_argument("--steps", type=int, default=20, help="measured steps per configuration")
    ap.add_argument("--warmup", type=int, default=3, help="steps left out of the means")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    ap.add_argument("--workers", type=int, default=1, help="DataLoader workers")
    ap.add_argument("--json", help="write the rows here too")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.warmup < 0:
        ap.error("--steps must be >= 1 and --warmup >= 0")
    configs = [
        (loss, b, t) for b in (1, 4) for loss, t in (("rvloss", 1), ("rvloss", 2), ("chamfer", 1))
    ]
    rows = []
    print(
        "| loss | batch | loss threads | points/step | data s | net fwd+bwd s | net CPU s | "
        "loss wall s | loss CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for loss, b, t in configs:
        m = measure(args.data, loss, b, t, args.steps, args.warmup, args.threads, args.workers)
        rows.append({"loss": loss, "batch": b, "loss_threads": t, **m})
        lt = str(t) if loss == "rvloss" else "1 (k-d tree)"
        print(
            f"| {loss} | {b} | {lt} | {m['points']:.0f} | {m['t_data']:.4f} | "
            f"{m['t_net']:.4f} | {m['cpu_net']:.4f} | {m['t_loss']:.4f} | {m['cpu_loss']:.4f} |",
            flush=True,
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
