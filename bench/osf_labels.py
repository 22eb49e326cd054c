#!/usr/bin/env python3
"""How many points RVLoss sees in clusters under each kind of OpenSceneFlow label.

Writes synthetic scenes in OpenSceneFlow's layout (rvloss.datasets.synthetic), runs
``python -m rvloss cluster`` over them, and, for every frame with ground truth, counts the
non-ground points (what their loader keeps) that lie in a cluster:

- ``cluster`` (``+ssl_label=cluster_auto``): HDBSCAN of all non-ground points, as ``rvloss
  cluster`` and their ``process.py`` write it; in a cluster where the label is > 0;
- ``seflow_auto``-style labels: their ``seflow_auto`` keeps a cluster id only on points that
  DUFOMap marks dynamic, from HDBSCAN of the dynamic points alone (``dufocluster``); every static
  point is 0. DUFOMap is stood in for by the ground truth (a point is dynamic where its own
  motion, the flow less the ego-motion flow, exceeds --dynamic metres per frame: a perfect
  DUFOMap), clustered with the same HDBSCAN settings (min_cluster_size=20,
  cluster_selection_epsilon=0.7); in a cluster where the label is >= 2.

With ``--av2`` (default ../shared/data/av2-demo when present) the real pair is measured the same
way (written to a temporary scene file; its flow has no ego motion). Every point not in a
cluster is a cluster of its own for RVLoss (the rigid term acts on it alone).

usage: osf_labels.py [--scenes 3] [--frames 6] [--dynamic 0.05] [--av2 DIR | --no-av2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np
import rvloss
from osf_scenes import clustered_scenes

REPO = Path(__file__).resolve().parents[1]


def seflow_auto_style(points: np.ndarray, dynamic: np.ndarray) -> np.ndarray:
    """seflow_auto of an ideal DUFOMap: shifted HDBSCAN ids (>= 2) of the dynamic points,
    1 for dynamic noise, 0 for every static point."""
    out = np.zeros(len(points), np.int64)
    if dynamic.sum() >= 20:
        c = rvloss.hdbscan(points[dynamic], min_cluster_size=20, cluster_selection_epsilon=0.7)
        out[dynamic] = np.where(c >= 0, c + 2, 1)
    return out


def measure(path: Path, dynamic_m: float):
    """[(non-ground points, in `cluster`, in seflow_auto-style)] of the frames with flow."""
    rows = []
    with h5py.File(path, "r") as f:
        keys = sorted(f.keys(), key=int)
        for a, b in zip(keys, keys[1:]):
            g = f[a]
            if "flow" not in g:
                continue
            ng = ~g["ground_mask"][:].astype(bool)
            lidar = g["lidar"][:][:, :3].astype(np.float64)
            pose0 = g["pose"][:].astype(np.float64)
            pose1 = f[b]["pose"][:].astype(np.float64)
            t = np.linalg.inv(pose1) @ pose0
            ego = lidar @ t[:3, :3].T + t[:3, 3] - lidar
            own = np.linalg.norm(g["flow"][:].astype(np.float64) - ego, axis=1)
            cluster = g["cluster"][:][ng]
            auto = seflow_auto_style(lidar[ng], own[ng] > dynamic_m)
            rows.append((int(ng.sum()), int((cluster > 0).sum()), int((auto >= 2).sum())))
    return rows


def report(name: str, rows) -> None:
    n = sum(r[0] for r in rows)
    c = sum(r[1] for r in rows)
    s = sum(r[2] for r in rows)
    print(
        f"{name:<28} {len(rows):>6} {n:>10} {100 * c / n:>22.1f} {100 * s / n:>26.1f}",
        flush=True,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--dynamic", type=float, default=0.05, help="m per frame (0.5 m/s at 10 Hz)")
    default_av2 = REPO.parent / "shared" / "data" / "av2-demo"
    ap.add_argument("--av2", type=Path, default=default_av2 if default_av2.exists() else None)
    ap.add_argument("--no-av2", dest="av2", action="store_const", const=None)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="osf_labels_") as tmp:
        sets = clustered_scenes(Path(tmp), args.scenes, args.frames, args.av2)
        print(
            f"{'scenes':<28} {'frames':>6} {'non-ground':>10} {'in clusters: cluster':>22}"
            f" {'in clusters: seflow_auto':>26}"
        )
        print(f"{'':<28} {'':>6} {'points':>10} {'(%)':>22} {'(%)':>26}")
        for name, d in sets:
            rows = []
            for p in sorted(d.glob("*.h5")):
                rows += measure(p, args.dynamic)
            label = f"{name} ({len(list(d.glob('*.h5')))} scene(s))"
            report(label, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
