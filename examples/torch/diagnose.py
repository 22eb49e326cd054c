"""Measurements behind docs/training.md's reading: how good the clusters of ``rvloss cluster``
are on the training scenes, and how good RVLoss's pseudo labels are, compared with the
network's own prediction they are computed from, for checkpoints along training.

    python examples/torch/diagnose.py --data DATA/train --checkpoints RUN/model.pt ... \\
        [--zero] [--pairs 40]

Cluster quality (points with ground truth, moving = ground-truth residual >= 0.05 m/frame):
the share of moving points HDBSCAN leaves unclustered, the share of moving points whose cluster
also holds static points (a cluster mixing an object with the background), and the share of
clustered moving points whose cluster's majority object is their own object; the share of
moving pedestrian points left unclustered.

Pseudo labels: mean end-point error (m) on moving and on static points of the prediction F0,
of the rigid pseudo label T0'' and of the free-form one F0'' (the vote's options of the loss
named by ``--labels``, default the paper's).
A loss teaches where its labels are closer to the ground truth than the prediction is. The
same three flows are also scored with the table's metric (dynamic bucket-normalised EPE).

Gradient share: which points the gradient of each loss (Chamfer, and the RVLoss variant of
``--labels``) comes from at each flow: the share of the summed per-point gradient norm on
moving points, next to their share of the points.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import h5py
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rvloss.metrics
import rvloss.torch
from dataset import ScenePairs
from evaluate import load_checkpoint
from losses import RVLOSS_VARIANTS, batch_loss
from rvloss.datasets.layout import frame_keys, list_scenes

MOVING = 0.05
PEDESTRIAN = 17  # flow_category_indices: AV2 PEDESTRIAN (16) + 1


def cluster_quality(data_dir: str, max_frames: int) -> dict:
    unclustered = mixed = pure = clustered = moving_total = ped_moving = ped_unclustered = 0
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
                ped = g["flow_category_indices"][()][ng] == PEDESTRIAN
                # Moving: the box's own motion, read from the stored total flow less ego motion.
                em = g["ego_motion"][()].astype(np.float64)
                p = g["lidar"][()][ng].astype(np.float64)
                res = g["flow"][()][ng] - (p @ em[:3, :3].T + em[:3, 3] - p)
                moving = np.linalg.norm(res, axis=1) >= MOVING
                moving_total += int(moving.sum())
                unclustered += int((moving & (lab == 0)).sum())
                ped_moving += int((moving & ped).sum())
                ped_unclustered += int((moving & ped & (lab == 0)).sum())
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
        "pedestrian_unclustered": ped_unclustered / max(ped_moving, 1),
    }


def _epe(a: torch.Tensor, b: torch.Tensor, mask: torch.Tensor) -> tuple[float, int]:
    return float(torch.linalg.vector_norm(a[mask] - b[mask], dim=1).sum()), int(mask.sum())


@torch.no_grad()
def label_quality(model, ds: ScenePairs, options: dict) -> dict:
    sums: dict[str, list[float]] = {}
    accs = {k: rvloss.metrics.Accumulator() for k in ("prediction", "rigid", "free")}
    for i in range(len(ds)):
        it = ds[i]
        flow = torch.zeros_like(it["pc0"]) if model is None else model([it["pc0"]], [it["pc1"]])[0]
        _, aux = rvloss.torch.rvloss(
            it["pc0"], it["pc1"], flow, it["labels0"], it["labels1"], **options
        )
        pl = aux["pseudo_labels"]
        gt, valid = it["gt_flow"], it["valid"]
        moving = valid & (torch.linalg.vector_norm(gt, dim=1) >= MOVING)
        static = valid & ~moving
        for name, f in (("prediction", flow), ("rigid", pl.rigid0), ("free", pl.free0)):
            accs[name].add(
                it["lidar0"].numpy(),
                f.numpy().astype(np.float32),
                gt.numpy(),
                it["classes"].numpy(),
                valid=valid.numpy(),
            )
            for part, m in (("moving", moving), ("static", static)):
                s, n = _epe(f, gt, m)
                acc = sums.setdefault(f"{name}_{part}", [0.0, 0])
                acc[0] += s
                acc[1] += n
    out = {k: v[0] / max(v[1], 1) for k, v in sums.items()}
    for name, acc in accs.items():
        b = acc.report()["bucketed"]
        out[f"{name}_bucketed"] = [b["mean_dynamic"]] + [
            b[c]["dynamic"] for c in ("CAR", "OTHER_VEHICLES", "PEDESTRIAN")
        ]
    return out


def gradient_share(model, ds: ScenePairs, losses: list[str]) -> dict:
    """Per loss: the share of the summed per-point gradient norm |dL/dF_i| that falls on
    moving points (ground truth >= MOVING), over the pairs of ``ds``, at ``model``'s flow."""
    num = dict.fromkeys(losses, 0.0)
    den = dict.fromkeys(losses, 0.0)
    moving_points = total_points = 0
    for i in range(len(ds)):
        it = ds[i]
        with torch.no_grad():
            base = (
                torch.zeros_like(it["pc0"]) if model is None else model([it["pc0"]], [it["pc1"]])[0]
            )
        moving = it["valid"] & (torch.linalg.vector_norm(it["gt_flow"], dim=1) >= MOVING)
        moving_points += int(moving.sum())
        total_points += len(moving)
        batch = {k: [v] for k, v in it.items()}
        for name in losses:
            flow = base.clone().requires_grad_(True)
            loss, _ = batch_loss(name, batch, [flow])
            (g,) = torch.autograd.grad(loss, flow)
            gn = torch.linalg.vector_norm(g, dim=1)
            num[name] += float(gn[moving].sum())
            den[name] += float(gn.sum())
    out = {name: num[name] / max(den[name], 1e-30) for name in losses}
    out["moving_point_share"] = moving_points / max(total_points, 1)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="clustered split with ground truth")
    ap.add_argument("--checkpoints", nargs="*", default=[], help="model.pt files")
    ap.add_argument("--zero", action="store_true", help="also the zero flow (untrained)")
    ap.add_argument("--pairs", type=int, default=40, help="pairs for the pseudo labels")
    ap.add_argument(
        "--labels", default="rvloss", choices=list(RVLOSS_VARIANTS), help="options of the vote"
    )
    args = ap.parse_args(argv)
    cq = cluster_quality(args.data, args.pairs)
    print(
        f"clusters on {cq['frames']} frames, {cq['moving_points']} moving points: "
        f"unclustered {cq['moving_unclustered']:.1%}, in clusters with static points "
        f"{cq['moving_in_mixed_clusters']:.1%}, majority object {cq['majority_object_share']:.1%}; "
        f"moving pedestrian points unclustered {cq['pedestrian_unclustered']:.1%}"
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
    bucketed = []
    for name, model in models:
        q = label_quality(model, ds, RVLOSS_VARIANTS[args.labels])
        print(
            f"| {name} | {q['prediction_moving']:.4f} | {q['rigid_moving']:.4f} | "
            f"{q['free_moving']:.4f} | {q['prediction_static']:.4f} | {q['rigid_static']:.4f} | "
            f"{q['free_static']:.4f} |",
            flush=True,
        )
        bucketed.append((name, q))
    losses = ["chamfer", args.labels]
    print(f"\n| flow | moving points | gradient on moving points: {' | '.join(losses)} |")
    print("|---|---|" + "---|" * len(losses))
    for name, model in models:
        gs = gradient_share(model, ds, losses)
        shares = " | ".join(f"{gs[n]:.1%}" for n in losses)
        print(f"| {name} | {gs['moving_point_share']:.1%} | {shares} |", flush=True)
    print("\n| flow | source | dyn. mean | CAR | OTHER_VEH. | PED. |")
    print("|---|---|---|---|---|---|")
    for name, q in bucketed:
        for src in ("prediction", "rigid", "free"):
            v = " | ".join(f"{x:.3f}" for x in q[f"{src}_bucketed"])
            print(f"| {name} | {src} | {v} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
