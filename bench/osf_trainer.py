#!/usr/bin/env python3
"""Cost of rvloss.opensceneflow's drop-in per sample in a simulated OpenSceneFlow training step.

Builds the inputs of their loss as their loader, collate and model do (non-ground points, pc0
moved into pc1's frame by the ego motion, labels from ``cluster_auto`` after ``python -m rvloss
cluster``, the predicted flow less the ego-motion flow as the network's output, a leaf tensor
that requires grad), then times what their trainer does per step with ``loss_fn=rvLoss``:

- ``current``: ssl_loss_calculator's list-form dict, one rvLoss call per batch, the sum of the
  non-NaN terms weighted by add_seloss = {rvloss: 1.0}, ``backward()``;
- ``older``: the older trainers' loop, one per-sample dict and rvLoss call per sample, the sum of
  res_loss['loss'], ``backward()``;
- ``torch op``: the baseline, ``rvloss.torch.rvloss`` on the same lists and ``backward()``
  (what the drop-in adds is the difference).

At batch sizes 1 and 4 (--batch), wall seconds (perf_counter) and CPU seconds of the process
(process_time: all its threads) per step, divided by the batch size: the median of --reps
steps after one warm-up step. The threads are torch.get_num_threads() (the drop-in's default;
--threads sets them). Pairs: synthetic scenes (rvloss.datasets.synthetic, 3 scenes of 6 frames:
the first B pairs), and with --av2 (default ../shared/data/av2-demo when present) the real pair,
B times.

usage: osf_trainer.py [--batch 1,4] [--reps 7] [--threads T] [--av2 DIR | --no-av2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import torch
from osf_scenes import clustered_scenes
from rvloss.opensceneflow import cluster_auto, make_loss, to_rvloss_labels
from rvloss.torch import rvloss

REPO = Path(__file__).resolve().parents[1]


def pairs_of(path: Path, flow_key: str = "flow_est"):
    """[(pc0 in pc1's frame, pc1, est_flow, labels0, labels1)] float32 tensors and int16 labels
    of the frames of a scene file that have `flow_key` and a next frame."""
    out = []
    with h5py.File(path, "r") as f:
        keys = sorted(f.keys(), key=int)
        for a, b in zip(keys, keys[1:]):
            fa, fb = f[a], f[b]
            if flow_key not in fa:
                continue
            ga, gb = fa["ground_mask"][:].astype(bool), fb["ground_mask"][:].astype(bool)
            p0 = fa["lidar"][:][:, :3].astype(np.float64)
            t = np.linalg.inv(fb["pose"][:].astype(np.float64)) @ fa["pose"][:].astype(np.float64)
            moved = p0 @ t[:3, :3].T + t[:3, 3]
            est = fa[flow_key][:].astype(np.float64) - (moved - p0)
            out.append(
                (
                    torch.from_numpy(moved[~ga].astype(np.float32)),
                    torch.from_numpy(fb["lidar"][:][:, :3][~gb].astype(np.float32)),
                    torch.from_numpy(est[~ga].astype(np.float32)),
                    torch.from_numpy(cluster_auto(fa)[~ga]),
                    torch.from_numpy(cluster_auto(fb)[~gb]),
                )
            )
    return out


def step_current(fn, pairs):
    flows = [p[2].clone().requires_grad_() for p in pairs]
    d = {
        "pc0_list": [p[0] for p in pairs],
        "est_flow_list": flows,
        "pc0_labels_list": [p[3] for p in pairs],
        "batch_size": len(pairs),
        "pc1_list": [p[1] for p in pairs],
        "pc1_labels_list": [p[4] for p in pairs],
        "loss_weights_dict": {"rvloss": 1.0},
        "cluster_loss_args": {},
    }
    out = fn(d)
    total = 0.0
    if not torch.isnan(out["rvloss"]):
        total += 1.0 * out["rvloss"]
    total.backward()


def step_older(fn, pairs):
    total = 0.0
    for p in pairs:
        d = {"est_flow": p[2].clone().requires_grad_(), "gt_flow": None, "gt_classes": None}
        d.update(pc0_labels=p[3], pc1_labels=p[4], pc0=p[0], pc1=p[1])
        total += 1.0 * fn(d)["loss"]
    total.backward()


def step_direct(fn, pairs):
    del fn
    flows = [p[2].clone().requires_grad_() for p in pairs]
    labels = [[to_rvloss_labels(p[j]) for p in pairs] for j in (3, 4)]
    loss, _ = rvloss([p[0] for p in pairs], [p[1] for p in pairs], flows, *labels)
    loss.backward()


def timed(step, fn, pairs, reps):
    step(fn, pairs)  # warm-up
    wall, cpu = [], []
    for _ in range(reps):
        w, c = time.perf_counter(), time.process_time()
        step(fn, pairs)
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    b = len(pairs)
    return statistics.median(wall) / b, statistics.median(cpu) / b


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", default="1,4")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's)")
    default_av2 = REPO.parent / "shared" / "data" / "av2-demo"
    ap.add_argument("--av2", type=Path, default=default_av2 if default_av2.exists() else None)
    ap.add_argument("--no-av2", dest="av2", action="store_const", const=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    sizes = [int(b) for b in args.batch.split(",")]
    fn = make_loss()

    with tempfile.TemporaryDirectory(prefix="osf_trainer_") as tmp:
        sets = clustered_scenes(Path(tmp), 3, 6, args.av2)
        print(f"torch threads: {torch.get_num_threads()}, os.cpu_count(): {os.cpu_count()}")
        print(
            f"{'pairs':<10} {'points/sample':>13} {'trainer':>8} {'batch':>5}"
            f" {'wall s/sample':>13} {'CPU s/sample':>12}"
        )
        for name, d in sets:
            pool = []
            for p in sorted(d.glob("*.h5")):
                pool += pairs_of(p)
            for b in sizes:
                pairs = [pool[i % len(pool)] for i in range(b)]
                pts = int(np.mean([len(p[0]) for p in pairs]))
                steps = (
                    ("current", step_current),
                    ("older", step_older),
                    ("torch op", step_direct),
                )
                for label, step in steps:
                    wall, cpu = timed(step, fn, pairs, args.reps)
                    print(
                        f"{name:<10} {pts:>13} {label:>8} {b:>5} {wall:>13.4f} {cpu:>12.4f}",
                        flush=True,
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
