"""Frame pairs of OpenSceneFlow's preprocessed h5 scenes as a ``torch.utils.data.Dataset``.

One item is the pair (frame t, frame t+1) of one scene file, prepared as OpenSceneFlow's
models see it (``wrap_batch_pcs`` in their ``src/models/basic/__init__.py``): ground removed,
frame t's points moved into frame t+1's sensor frame by the ego motion
``T = inv(pose[t+1]) @ pose[t]``, both clouds cropped to the network's point range. The network
predicts the residual flow of those points (their own motion); the total flow is the
ego-motion flow plus the residual. Conventions of the layout: docs/datasets.md.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch
from rvloss.datasets.layout import (
    Frame,
    compensation,
    frame_keys,
    list_scenes,
    read_labels,
    read_mask,
    read_points,
)
from torch.utils.data import Dataset

#: x_min, y_min, z_min, x_max, y_max, z_max of the points the network sees (m, sensor frame
#: of frame t+1). x and y cover the official evaluation radius (max(|x|, |y|) < 35 m).
POINT_RANGE = (-36.0, -36.0, -3.0, 36.0, 36.0, 3.0)


@dataclass(frozen=True)
class PairIndex:
    path: str
    key0: str
    key1: str


def _in_range(p: np.ndarray, r) -> np.ndarray:
    return (
        (p[:, 0] >= r[0])
        & (p[:, 1] >= r[1])
        & (p[:, 2] >= r[2])
        & (p[:, 0] < r[3])
        & (p[:, 1] < r[4])
        & (p[:, 2] < r[5])
    )


class ScenePairs(Dataset):
    """Frame pairs of the ``*.h5`` scenes of ``data_dir``.

    Parameters
    ----------
    data_dir : path
        A split folder of ``{scene_id}.h5`` files (OpenSceneFlow's layout).
    point_range : 6 floats
        The crop of both clouds (m): ``x_min, y_min, z_min, x_max, y_max, z_max``.
    labels_key : str or None
        The cluster labels to read (``rvloss cluster`` writes ``cluster``: 0 = noise and ground,
        clusters >= 1); None: every point is unclustered. A frame without them is an error.
    need_flow : bool
        Only pairs whose frame t has ground truth (``flow``); its residual, validity and classes
        are then in the item.
    max_pairs : int or None
        The first ``max_pairs`` pairs only (in scene, then timestamp order).

    Items are dicts of tensors: ``pc0`` (N0, 3) float32, frame t's non-ground points in
    frame t+1's sensor frame, cropped; ``pc1`` (N1, 3) float32; ``pose_flow`` (N0, 3) the
    ego-motion flow of those points; ``labels0``, ``labels1`` int32 (-1 = no cluster);
    ``lidar0`` (N0, 3) the same points in frame t's sensor frame (for the evaluation radius);
    with ground truth ``gt_flow`` (N0, 3) residual flow, ``valid`` (N0,) bool, ``classes`` (N0,)
    int32 AV2 category (-1 = background); plus ``scene`` and ``key0`` (str).
    """

    def __init__(
        self,
        data_dir: str | os.PathLike,
        *,
        point_range=POINT_RANGE,
        labels_key: str | None = "cluster",
        need_flow: bool = False,
        max_pairs: int | None = None,
    ):
        if len(point_range) != 6:
            raise ValueError(f"point_range: expected 6 numbers, got {len(point_range)}")
        self.point_range = tuple(float(v) for v in point_range)
        if not all(self.point_range[i] < self.point_range[i + 3] for i in range(3)):
            raise ValueError(
                f"point_range: each minimum must be below its maximum, got {point_range}"
            )
        self.labels_key = labels_key
        self.need_flow = need_flow
        self.pairs: list[PairIndex] = []
        for path in list_scenes(data_dir):
            with h5py.File(path, "r") as f:
                keys = frame_keys(f)
                for k0, k1 in zip(keys, keys[1:]):
                    if need_flow and "flow" not in f[k0]:
                        continue
                    self.pairs.append(PairIndex(str(path), k0, k1))
        if max_pairs is not None:
            if max_pairs < 1:
                raise ValueError(f"max_pairs: must be >= 1, got {max_pairs}")
            self.pairs = self.pairs[:max_pairs]
        if not self.pairs:
            raise ValueError(f"data_dir: no frame pairs in {data_dir}")

    def __len__(self) -> int:
        return len(self.pairs)

    def _labels(self, group, key: str, rows: int, keep: np.ndarray) -> np.ndarray:
        if self.labels_key is None:
            return np.full(int(keep.sum()), -1, np.int32)
        if self.labels_key not in group:
            raise ValueError(
                f"labels_key: frame {key} has no {self.labels_key!r} (run `rvloss cluster` first)"
            )
        return (read_labels(group, self.labels_key, key, rows)[keep] - 1).astype(np.int32)

    def __getitem__(self, i: int) -> dict:
        pi = self.pairs[i]
        with h5py.File(pi.path, "r") as f:
            g0, g1 = f[pi.key0], f[pi.key1]
            fr0, fr1 = Frame(g0, pi.key0), Frame(g1, pi.key1)
            _, ego_flow = compensation(fr0, fr1)
            lidar0 = fr0.lidar.astype(np.float64)
            moved0 = lidar0 + ego_flow
            keep0 = ~fr0.ground & _in_range(moved0, self.point_range)
            keep1 = ~fr1.ground & _in_range(fr1.lidar, self.point_range)
            item = {
                "pc0": torch.from_numpy(moved0[keep0].astype(np.float32)),
                "pc1": torch.from_numpy(np.ascontiguousarray(fr1.lidar[keep1], np.float32)),
                "pose_flow": torch.from_numpy(ego_flow[keep0].astype(np.float32)),
                "lidar0": torch.from_numpy(lidar0[keep0].astype(np.float32)),
                "labels0": torch.from_numpy(self._labels(g0, pi.key0, fr0.rows, keep0)),
                "labels1": torch.from_numpy(self._labels(g1, pi.key1, fr1.rows, keep1)),
                "scene": Path(pi.path).stem,
                "key0": pi.key0,
            }
            if self.need_flow:
                n = fr0.rows
                gt = read_points(g0, "flow", pi.key0, n).astype(np.float64) - ego_flow
                valid = read_mask(g0, "flow_is_valid", pi.key0, n)
                if "eval_mask" in g0:
                    valid &= read_mask(g0, "eval_mask", pi.key0, n)
                cat = read_labels(g0, "flow_category_indices", pi.key0, n) - 1
                item["gt_flow"] = torch.from_numpy(gt[keep0].astype(np.float32))
                item["valid"] = torch.from_numpy(valid[keep0])
                item["classes"] = torch.from_numpy(cat[keep0].astype(np.int32))
        return item


def collate(items: list[dict]) -> dict:
    """A batch as OpenSceneFlow passes it: lists of per-sample tensors (clouds differ in size)."""
    return {k: [it[k] for it in items] for k in items[0]}
