"""Measurements behind docs/training.md's reading: how good the clusters of ``rvloss cluster``
are on the training scenes, and how good RVLoss's pseudo labels are, compared with the
network's own prediction they are computed from, for checkpoints along training.

    python examples/torch/diagnose.py --data DATA/train --checkpoints RUN/model.pt ... \\
        [--zero] [--pairs 40]

Cluster quality (points with ground truth, moving = ground-truth residual >= 0.05 m/frame):
the share of moving points HDBSCAN leaves unclustered, the share of moving points whose cluster
also holds static points (a cluster mixing an object with the background), and the share of
clustered moving points whose cluster's majority object is their own object.

Pseudo labels: mean end-point error (m) on moving and on static points of the prediction F0,
of the rigid pseudo label T0'' and of the free-form one F0'' (rvloss.torch.rvloss's defaults).
A loss teaches where its labels are closer to the ground truth than the prediction is.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rvloss.torch
from dataset import ScenePairs
from evaluate import load_checkpoint
from rvloss.datasets.layout import frame_keys, list_scenes

MOVING = 0.05


def cluster_quality(data_dir: str, max_frames: int) -> dict:
    unclustered = mixed = pure = clustered = moving_total = 0
    frames = 0
    for path in list_scenes(data_dir):
        with h5py.File(path, "r") as f:
            for k in frame_keys(f):
                g = f[k]
                if "flow" not in g or "cluster" not in g or frames >= max_frames:
                    continue
                frames += 1
                ng = ~g["ground_mask"][()]
                lab = g["cluster"][()][ng].astype(np.int64)
                inst = g["flow_instance_id"][()][ng].astype(np.int64)
                # Moving: the box's own motion, read from the stored total flow less ego motion.
                em = g["ego_motion"][()].astype(np.float64)
                p = g["lidar"][()][ng].astype(np.float64)
                res = g["flow"][()][ng] - (p @ em[:3, :3].T + em[:3, 3] - p)
                moving = np.linalg.norm(res, axis=1) >= MOVING
                moving_total += int(moving.sum())
                unclustered += int((moving & (lab == 0)).sum())
                for c in np.unique(lab[moving & (lab > 0)]):
                    sel = lab == c
                    n_mov = int((sel & moving).sum())
                    if (sel & ~moving).any():
                        mixed += n_mov
                    ids, counts = np.unique(inst[sel & moving], return_counts=True)
                    pure += int(counts.max())
                    clustered += n_mov
    return {
        "frames": frames,
        "moving_points": moving_total,
        "moving_unclustered": unclustered / max(moving_total, 1),
        "moving_in_mixed_clusters": mixed / max(moving_total, 1),
        "majority_object_share": pure / max(clustered, 1),
    }


def _epe(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor) -> tuple[float, int]:
    return float(torch.linalg.vector_norm(a[mask] - b[mask], dim=1).sum()), int(mask.sum())


@torch.no_grad()
def label_quality(model, ds: ScenePairs) -> dict:
    sums: dict[str, list[float]] = {}
    for i in range(len(ds)):
        it = ds[i]
        flow = torch.zeros_like(it["pc0"]) if model is None else model([it["pc0"]], [it["pc1"]])[0]
        _, aux = rvloss.torch.rvloss(it["pc0"], it["pc1"], flow, it["labels0"], it["labels1"])
        pl = aux["pseudo_labels"]
        gt, valid = it["gt_flow"], it["valid"]
        moving = valid & (torch.linalg.vector_norm(gt, dim=1) >= MOVING)
        static = valid & ~moving
        for name, f in (("prediction", flow), ("rigid", pl.rigid0), ("free", pl.free0)):
            for part, m in (("moving", moving), ("static", static)):
                s, n = _epe(f, gt, m)
                acc = sums.setdefault(f"{name}_{part}", [0.0, 0])
                acc[0] += s
                acc[1] += n
    return {k: v[0] / max(v[1], 1) for k, v in sums.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="clustered split with ground truth")
    ap.add_argument("--checkpoints", nargs="*", default=[], help="model.pt files")
    ap.add_argument("--zero", action="store_true", help="also the zero flow (untrained)")
    ap.add_argument("--pairs", type=int, default=40, help="pairs for the pseudo labels")
    args = ap.parse_args(argv)
    cq = cluster_quality(args.data, args.pairs)
    print(
        f"clusters on {cq['frames']} frames, {cq['moving_points']} moving points: "
        f"unclustered {cq['moving_unclustered']:.1%}, in clusters with static points "
        f"{cq['moving_in_mixed_clusters']:.1%}, majority object {cq['majority_object_share']:.1%}"
    )
    ds = ScenePairs(args.data, need_flow=True, max_pairs=args.pairs)
    models = ([("zero flow", None)] if args.zero else []) + [
        (c, load_checkpoint(c)[0]) for c in args.checkpoints
    ]
    print(
        "| flow | prediction moving | rigid moving | free moving | prediction static | "
        "rigid static | free static |"
    )
    print("|---|---|---|---|---|---|---|")
    for name, model in models:
        q = label_quality(model, ds)
        print(
            f"| {name} | {q['prediction_moving']:.4f} | {q['rigid_moving']:.4f} | "
            f"{q['free_moving']:.4f} | {q['prediction_static']:.4f} | {q['rigid_static']:.4f} | "
            f"{q['free_static']:.4f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
