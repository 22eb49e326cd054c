"""The scenes of bench/osf_labels.py and bench/osf_trainer.py: synthetic OpenSceneFlow scenes
and, when given, the av2-demo pair as a scene, each folder clustered by ``rvloss cluster``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from rvloss.datasets import synthetic


def clustered_scenes(
    tmp: Path, scenes: int, frames: int, av2: Path | None
) -> list[tuple[str, Path]]:
    """(name, folder) of the synthetic set and, with ``av2``, of av2-demo, written under ``tmp``
    and clustered (the ``cluster`` key, 0 = noise)."""
    data = tmp / "synthetic"
    synthetic.write_dataset(data, scenes, synthetic.SceneSpec(frames=frames))
    sets = [("synthetic", data)]
    if av2 is not None:
        demo = tmp / "av2"
        demo.mkdir()
        synthetic.write_av2_demo_scene(demo / "demo.h5", av2)
        sets.append(("av2-demo", demo))
    for _, d in sets:
        subprocess.run(
            [sys.executable, "-m", "rvloss", "cluster", str(d), "--quiet"],
            check=True,
            env=dict(os.environ),
        )
    return sets
