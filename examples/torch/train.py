"""Trains the pillar flow network of model.py on h5 scenes with one of the losses of losses.py.

    python examples/torch/train.py --data DATA/train --val DATA/val --loss rvloss \\
        --steps 1500 --out RUNS/rvloss

Writes ``OUT/model.pt`` (the checkpoint: weights, model config, the arguments; written all or
nothing at the end) and ``OUT/log.jsonl`` (one line per step: loss, terms and the step's cost
split into data loading, network forward + backward + optimiser step, and the loss call, wall
and CPU seconds of this process; one line per validation: the metrics of evaluate.py on the first
``--val-pairs`` pairs of ``--val``). Same seed, same data, same thread counts: same weights.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dataset import POINT_RANGE, ScenePairs, collate
from evaluate import evaluate
from losses import LOSSES, RVLOSS_VARIANTS, batch_loss
from model import PillarFlowNet, parameter_count


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="training split folder (h5 scenes)")
    ap.add_argument("--val", help="held-out split folder with ground truth, for the curve")
    ap.add_argument("--val-pairs", type=int, default=20, help="pairs of --val per validation")
    ap.add_argument("--val-every", type=int, default=100, help="validate every N steps (0: never)")
    ap.add_argument("--loss", required=True, choices=LOSSES)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--lr", type=float, default=2e-3, help="Adam learning rate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1, help="DataLoader worker processes")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--loss-threads", type=int, default=0, help="rvloss threads (0: all cores)")
    ap.add_argument("--max-pairs", type=int, default=None, help="train on the first N pairs")
    ap.add_argument("--voxel-size", type=float, default=0.5)
    ap.add_argument("--point-features", type=int, default=16)
    ap.add_argument("--widths", type=int, nargs=3, default=(16, 32, 64))
    ap.add_argument("--point-range", type=float, nargs=6, default=POINT_RANGE)
    ap.add_argument("--out", required=True, help="folder for model.pt and log.jsonl")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    args = ap.parse_args(argv)
    for name in ("steps", "batch_size", "val_pairs"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')}: must be >= 1")
    if not args.lr > 0 or not math.isfinite(args.lr):
        ap.error("--lr: must be finite and > 0")
    if args.workers < 0 or args.val_every < 0 or args.threads < 0 or args.loss_threads < 0:
        ap.error("--workers, --val-every, --threads, --loss-threads: must be >= 0")
    return args


def save_atomic(obj, path: Path) -> None:
    """torch.save to a temporary file in the same folder, then renamed over ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    os.close(fd)
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def _batches(loader: DataLoader):
    while True:
        yield from loader


def train(args: argparse.Namespace) -> dict:
    """Runs the training of ``args`` (parse_args); returns the checkpoint dict it saved."""
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    labels_key = "cluster" if args.loss in RVLOSS_VARIANTS else None
    ds = ScenePairs(
        args.data,
        point_range=args.point_range,
        labels_key=labels_key,
        need_flow=args.loss == "supervised",
        max_pairs=args.max_pairs,
    )
    val = None
    if args.val and args.val_every:
        val = ScenePairs(
            args.val,
            point_range=args.point_range,
            labels_key=None,
            need_flow=True,
            max_pairs=args.val_pairs,
        )
    gen = torch.Generator()
    gen.manual_seed(args.seed)
    loader = DataLoader(
        ds,
        batch_size=args.batch_size,
        shuffle=True,
        drop_last=len(ds) >= args.batch_size,
        collate_fn=collate,
        num_workers=args.workers,
        persistent_workers=args.workers > 0,
        generator=gen,
    )
    model = PillarFlowNet(
        point_range=args.point_range,
        voxel_size=args.voxel_size,
        point_features=args.point_features,
        widths=tuple(args.widths),
    )
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    log_path = out / "log.jsonl"
    log = open(log_path, "w")  # noqa: SIM115 (closed below)

    def validate(step: int) -> None:
        res = evaluate(model, val)
        log.write(json.dumps({"step": step, "val": res["summary"]}) + "\n")
        log.flush()
        model.train()
        if not args.quiet:
            s = res["summary"]
            print(
                f"step {step:5d} val dynamic mean {s['dynamic_mean']:.4f}"
                f" three-way mean {s['epe_mean']:.4f}",
                flush=True,
            )

    if not args.quiet:
        print(
            f"{args.loss}: {len(ds)} training pairs, {parameter_count(model)} parameters,"
            f" batch {args.batch_size}, {args.steps} steps",
            flush=True,
        )
    model.train()
    if val is not None:
        validate(0)
    batches = _batches(loader)
    started = time.perf_counter()
    loss_value = float("nan")
    try:
        for step in range(1, args.steps + 1):
            t0 = time.perf_counter()
            batch = next(batches)
            t1 = time.perf_counter()
            c1 = time.process_time()
            flows = model(batch["pc0"], batch["pc1"])
            t2 = time.perf_counter()
            c2 = time.process_time()
            loss, terms = batch_loss(args.loss, batch, flows, args.loss_threads)
            c3 = time.process_time()
            t3 = time.perf_counter()
            loss_value = float(loss)
            if not math.isfinite(loss_value):
                raise FloatingPointError(f"loss {args.loss}: {loss_value} at step {step}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            t4 = time.perf_counter()
            c4 = time.process_time()
            rec = {
                "step": step,
                "loss": loss_value,
                "terms": terms,
                "points": sum(len(p) for p in batch["pc0"]),
                "t_data": t1 - t0,
                "t_net": (t2 - t1) + (t4 - t3),
                "t_loss": t3 - t2,
                "cpu_loss": c3 - c2,
                "cpu_net": (c2 - c1) + (c4 - c3),
            }
            log.write(json.dumps(rec) + "\n")
            if step % 10 == 0:
                log.flush()
            if not args.quiet and (step % 50 == 0 or step == 1):
                rate = step / (time.perf_counter() - started)
                print(f"step {step:5d} loss {loss_value:.5f} ({rate:.2f} steps/s)", flush=True)
            if val is not None and step % args.val_every == 0:
                validate(step)
    finally:
        log.close()
    ck = {
        "model": model.state_dict(),
        "model_config": model.config,
        "args": vars(args) | {"point_range": list(args.point_range), "widths": list(args.widths)},
        "steps": args.steps,
        "final_loss": loss_value,
        "train_seconds": time.perf_counter() - started,
    }
    save_atomic(ck, out / "model.pt")
    return ck


def main(argv=None) -> int:
    train(parse_args(argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
