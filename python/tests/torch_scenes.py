"""Synthetic pairs for the torch tests: rigid objects moving over a static background."""

from __future__ import annotations

import numpy as np
import torch


def make_pair(n0: int, seed: int, *, n1: int | None = None, objects: int = 6, noise: float = 0.05):
    """(P0, P1, F0, c0, c1) float64 numpy arrays and int32 labels.

    Boxes of points (clusters with ids 3, 8, 13, ...: not contiguous) move rigidly in x/y by up
    to 1.5 m; the rest is a static background of noise points (-1) and a few static clusters.
    P1 is an independent sample of the moved scene (n1 points), so L1 != L0 and no point has an
    exact counterpart. F0 is the true motion plus `noise` m of Gaussian noise.
    """
    rng = np.random.default_rng(seed)
    n1 = n0 + n0 // 7 if n1 is None else n1
    centres = rng.uniform(-20, 20, size=(objects, 2))
    sizes = rng.uniform(1.0, 4.0, size=(objects, 3))
    motion = np.c_[rng.uniform(-1.5, 1.5, size=(objects, 2)), np.zeros(objects)]
    ids = 3 + 5 * np.arange(objects)

    def sample(n, moved):
        per = max(4, n // (2 * objects))
        pts, labels = [], []
        for o in range(objects):
            p = np.r_[centres[o], 0.5] + (rng.random((per, 3)) - 0.5) * sizes[o]
            pts.append(p + motion[o] if moved else p)
            labels.append(np.full(per, ids[o]))
        rest = n - per * objects
        bg = np.c_[rng.uniform(-30, 30, size=(rest, 2)), rng.uniform(0, 2, size=rest)]
        lab = np.full(rest, -1)
        lab[: rest // 3] = 100 + (rng.integers(0, 4, size=rest // 3))
        pts.append(bg)
        labels.append(lab)
        return np.concatenate(pts), np.concatenate(labels).astype(np.int32)

    P0, c0 = sample(n0, False)
    P1, c1 = sample(n1, True)
    gt = np.zeros_like(P0)
    for o in range(objects):
        gt[c0 == ids[o]] = motion[o]
    F0 = gt + noise * rng.standard_normal(P0.shape)
    return P0, P1, F0, c0, c1


def torch_pair(n0: int, seed: int, dtype=torch.float64, **kw):
    """make_pair() as torch tensors (clouds and flow of `dtype`, labels int32)."""
    P0, P1, F0, c0, c1 = make_pair(n0, seed, **kw)
    t = [torch.from_numpy(a).to(dtype) for a in (P0, P1, F0)]
    return (*t, torch.from_numpy(c0), torch.from_numpy(c1))
