"""The training losses compared in docs/training.md, each a function of a batch (lists of
per-sample tensors) and the predicted residual flows, returning the batch loss (a 0-dim
tensor, the mean of the samples') and a dict of float terms for the log.

- ``chamfer``: OpenSceneFlow's self-supervised baseline (``assets/cuda/chamfer3D``,
  ``nnChamferDis``): squared nearest-neighbour distances pc0 + flow -> pc1 and pc1 -> pc0 + flow,
  each direction's mean over the pairs within ``TRUNCATED_DIST`` (4 m^2), summed.
- ``rvloss`` and its variants: :func:`rvloss.torch.rvloss` with the options of ``LOSSES``.
- ``supervised``: DeFlow's loss on ground truth (``deflowLoss`` in their
  ``src/lossfuncs/supervise.py``): end-point error averaged in three speed bands and summed.
"""

from __future__ import annotations

import numpy as np
import rvloss.torch
import torch
from scipy.spatial import cKDTree
from torch import Tensor

#: Squared distance beyond which a Chamfer pair is left out (OpenSceneFlow's TRUNCATED_DIST).
TRUNCATED_DIST = 4.0

#: RVLoss options of each named loss (the paper's default and its Tab. 4 ablation rows).
RVLOSS_VARIANTS = {
    "rvloss": {},
    "rvloss_rigid": {"free_weight": 0.0},
    "rvloss_free": {"rigid_weight": 0.0},
    "rvloss_forward": {"bidirectional": False},
    "rvloss_consistency_se2": {"selection": "consistency", "rigid_model": "se2"},
}

LOSSES = ("chamfer", *RVLOSS_VARIANTS, "supervised")


def _nn(query: Tensor, points: Tensor) -> Tensor:
    tree = cKDTree(points.detach().numpy().astype(np.float64))
    _, idx = tree.query(query.detach().numpy().astype(np.float64), k=1)
    return torch.from_numpy(np.asarray(idx, np.int64))


def chamfer(pc0: Tensor, pc1: Tensor, flow: Tensor) -> Tensor:
    """Truncated bidirectional Chamfer distance of one sample (m^2). The nearest neighbours
    are found with a k-d tree on detached copies; the distances are differentiable in flow
    (the exact gradient: the nearest neighbour is piecewise constant in flow)."""
    warped = pc0 + flow
    d0 = (warped - pc1[_nn(warped, pc1)]).square().sum(1)
    d1 = (pc1 - warped[_nn(pc1, warped)]).square().sum(1)
    zero = flow.sum() * 0
    t0 = d0[d0 <= TRUNCATED_DIST]
    t1 = d1[d1 <= TRUNCATED_DIST]
    return (t0.mean() if len(t0) else zero) + (t1.mean() if len(t1) else zero)


def supervised(flow: Tensor, gt: Tensor, valid: Tensor) -> Tensor:
    """DeFlow's three-band end-point error (speed in m/s at 10 Hz) of one sample."""
    err = torch.linalg.vector_norm(flow[valid] - gt[valid], dim=1)
    speed = torch.linalg.vector_norm(gt[valid], dim=1) / 0.1
    total = flow.sum() * 0
    for band in (speed < 0.4, (speed >= 0.4) & (speed <= 1.0), speed > 1.0):
        if band.any():
            total = total + err[band].mean()
    return total


def batch_loss(name: str, batch: dict, flows: list[Tensor], loss_threads: int = 0):
    """(loss, terms) of the named loss over a batch; ``loss_threads``: rvloss's threads."""
    if name == "chamfer":
        per = [chamfer(p0, p1, f) for p0, p1, f in zip(batch["pc0"], batch["pc1"], flows)]
        loss = torch.stack(per).mean()
        return loss, {}
    if name == "supervised":
        per = [supervised(f, g, v) for f, g, v in zip(flows, batch["gt_flow"], batch["valid"])]
        return torch.stack(per).mean(), {}
    if name in RVLOSS_VARIANTS:
        loss, aux = rvloss.torch.rvloss(
            batch["pc0"],
            batch["pc1"],
            flows,
            batch["labels0"],
            batch["labels1"],
            num_threads=loss_threads,
            **RVLOSS_VARIANTS[name],
        )
        terms = {k: float(aux[k]) for k in ("rigid0", "free0", "rigid1", "free1") if k in aux}
        return loss, terms
    raise ValueError(f"loss: expected one of {', '.join(LOSSES)}, got {name!r}")
