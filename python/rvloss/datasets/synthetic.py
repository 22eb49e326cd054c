"""Synthetic scenes in OpenSceneFlow's preprocessed layout, for tests, benchmarks, the training
recipe and trying the dataset tools without Argoverse 2.

The scenes are those of the C++ simulator (``rvloss/synthetic/scene.hpp``, bound as
``rvloss._core.synthetic_sequence``): a rotating multi-beam LiDAR drives through a street of
buildings, walls and poles (static), parked cars (static foreground), moving cars and trucks
(some of them turning, on arcs) and pedestrians. Every frame is one sweep at time
``t * frame_dt``; the sensor moves and turns between sweeps, so the poses are not the identity.
This module writes them with exactly the layout of OpenSceneFlow's
``dataprocess/extract_av2.py`` (see docs/datasets.md): one group per frame named by its
timestamp in nanoseconds, ``lidar`` in the sensor frame (ground z = 0), ``pose`` sensor to map,
ground truth ``flow`` (total flow, ego motion included, from frame t's sensor frame to frame
t+1's) on every frame but the last, and a predicted flow (ground truth plus noise and a
per-object speed error, the kind of flow a network writes) under the names given in
``predicted``.

The output depends only on the arguments.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from .. import _core

#: ``flow_category_indices`` values (OpenSceneFlow: 0 = NONE, AV2 category index + 1).
CATEGORY_NONE = 0
CATEGORY_REGULAR_VEHICLE = 19  # AV2 REGULAR_VEHICLE (18) + 1
CATEGORY_TRUCK = 25  # AV2 TRUCK (24) + 1
CATEGORY_PEDESTRIAN = 17  # AV2 PEDESTRIAN (16) + 1

#: The category of each simulator object kind (walls, buildings, poles: NONE).
CATEGORY_OF_KIND = {
    "car": CATEGORY_REGULAR_VEHICLE,
    "truck": CATEGORY_TRUCK,
    "pedestrian": CATEGORY_PEDESTRIAN,
}

#: Timestamp of the first frame (ns), in the range of Argoverse 2's.
FIRST_TIMESTAMP_NS = 315_966_265_659_927_000

_TYPES = {"float": float, "int": int, "bool": bool}

#: The scene's own fields: the simulator's options (``rvloss.options_schema("scene",
#: preset="drive")``, declared in C++) come before them.
_WRITER_FIELDS = (
    ("frames", int, 6, "Sweeps per scene file."),
    ("predicted_noise", float, 0.05, "Gaussian noise of the predicted flow per point (m)."),
    (
        "predicted_speed_error",
        float,
        0.2,
        "Relative speed error of the predicted flow per object (uniform in +-).",
    ),
    ("ground_truth", bool, True, "Write the ground truth (flow, ...); False: a test split."),
    ("eval_mask", bool, False, "Also write an eval_mask (every third point left out)."),
)


def _scene_spec_class():
    rows = _core.options_schema("scene", preset="drive")
    fields = [(r["name"], _TYPES[r["type"]], dataclasses.field(default=r["default"])) for r in rows]
    fields += [(n, t, dataclasses.field(default=d)) for n, t, d, _ in _WRITER_FIELDS]
    lines = [f"    {r['name']} = {r['default']!r}: {r['doc']}" for r in rows]
    lines += [f"    {n} = {d!r}: {doc}" for n, _, d, doc in _WRITER_FIELDS]
    doc = (
        "Parameters of write_scene(): the simulator's options (rvloss::SceneOptions, defaults "
        "of its 'drive' preset), then the writer's.\n\n" + "\n".join(lines)
    )
    cls = dataclasses.make_dataclass("SceneSpec", fields, namespace={"__doc__": doc})
    cls.__module__ = __name__
    return cls, tuple(r["name"] for r in rows)


SceneSpec, _SCENE_OPTIONS = _scene_spec_class()


def scene_frames(spec: SceneSpec) -> list[dict]:
    """The frames of one scene as dicts of numpy arrays in the h5 layout (float64 where the
    file has float32, before rounding), plus ``timestamp``, ``t`` (s), ``hit`` (object index,
    -1 ground) and ``boxes`` (every object's centre x, y, z and heading in the frame's sensor
    frame)."""
    seq = _core.synthetic_sequence(
        spec.frames, **{name: getattr(spec, name) for name in _SCENE_OPTIONS}
    )
    category = np.array(
        [CATEGORY_OF_KIND.get(k, CATEGORY_NONE) for k in seq["objects"]["kind"]] + [0], np.uint8
    )  # the last entry: index -1, the ground
    step_ns = round(spec.frame_dt * 1e9)
    raw = seq["frames"]
    frames = []
    for k, f in enumerate(raw):
        hit = f["object"].astype(np.int64)
        n = len(hit)
        fr = {
            "timestamp": FIRST_TIMESTAMP_NS + k * step_ns,
            "t": f["time"],
            "lidar": np.ascontiguousarray(f["points"]),
            "pose": f["pose"],
            "hit": hit,
            "boxes": f["boxes"],
            "ground_mask": f["ground"],
            "lidar_id": np.ones(n, np.uint8),
            "lidar_dt": np.zeros(n, np.float32),
        }
        if f["flow"] is not None and spec.ground_truth:
            cat = category[hit]
            fr["flow"] = np.ascontiguousarray(f["flow"])
            fr["flow_is_valid"] = np.ones(n, bool)
            fr["flow_category_indices"] = cat
            fr["flow_instance_id"] = np.where(cat != CATEGORY_NONE, hit + 1, 0).astype(np.int16)
            fr["ego_motion"] = np.linalg.inv(raw[k + 1]["pose"]) @ f["pose"]
            if spec.eval_mask:
                fr["eval_mask"] = (np.arange(n) % 3) != 0
        frames.append(fr)
    return frames


def predicted_flow(spec: SceneSpec, frame: dict, salt: int) -> np.ndarray:
    """A network-like prediction of frame's total flow: ground truth with Gaussian noise on
    non-ground points and a relative speed error per moving object; ground points get the pure
    ego-motion flow, as OpenSceneFlow's trainer writes them."""
    rng = np.random.default_rng([spec.seed, salt, int(frame["timestamp"] % 1_000_000_007)])
    gt = frame["flow"]
    ego = frame["lidar"] @ frame["ego_motion"][:3, :3].T + frame["ego_motion"][:3, 3]
    ego_flow = ego - frame["lidar"]
    residual = gt - ego_flow
    out = gt.copy()
    hits = frame["hit"]
    for i in np.unique(hits[hits >= 0]):
        sel = hits == i
        out[sel] = ego_flow[sel] + residual[sel] * (
            1.0 + rng.uniform(-1, 1) * spec.predicted_speed_error
        )
    ng = ~frame["ground_mask"]
    out[ng] += rng.normal(0.0, spec.predicted_noise, (int(ng.sum()), 3))
    out[~ng] = ego_flow[~ng]
    return out


def write_scene(
    path: str | os.PathLike,
    spec: SceneSpec | None = None,
    *,
    predicted: tuple[str, ...] = ("flow_est",),
) -> list[str]:
    """Writes one scene file at ``path`` (overwritten) and returns its frame keys in order.
    ``predicted``: names of predicted flows to store on the frames with ground truth."""
    import h5py

    spec = spec or SceneSpec()
    frames = scene_frames(spec)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = []
    with h5py.File(path, "w") as f:
        for fr in frames:
            key = str(fr["timestamp"])
            keys.append(key)
            g = f.create_group(key)
            g.create_dataset("lidar", data=fr["lidar"].astype(np.float32))
            g.create_dataset("ground_mask", data=fr["ground_mask"].astype(bool))
            g.create_dataset("pose", data=fr["pose"].astype(np.float32))
            g.create_dataset("lidar_id", data=fr["lidar_id"])
            g.create_dataset("lidar_dt", data=fr["lidar_dt"])
            if "flow" in fr:
                g.create_dataset("flow", data=fr["flow"].astype(np.float32))
                g.create_dataset("flow_is_valid", data=fr["flow_is_valid"])
                g.create_dataset("flow_category_indices", data=fr["flow_category_indices"])
                g.create_dataset("flow_instance_id", data=fr["flow_instance_id"])
                g.create_dataset("ego_motion", data=fr["ego_motion"].astype(np.float32))
                if "eval_mask" in fr:
                    g.create_dataset("eval_mask", data=fr["eval_mask"])
                for salt, name in enumerate(predicted):
                    g.create_dataset(name, data=predicted_flow(spec, fr, salt).astype(np.float32))
    return keys


def write_dataset(
    data_dir: str | os.PathLike,
    scenes: int = 3,
    spec: SceneSpec | None = None,
    *,
    predicted: tuple[str, ...] = ("flow_est",),
) -> list[Path]:
    """Writes ``scenes`` scene files ``scene_000.h5``, ... into ``data_dir`` (seeds
    ``spec.seed``, ``spec.seed + 1``, ...) and returns their paths."""
    spec = spec or SceneSpec()
    out = []
    for i in range(scenes):
        s = SceneSpec(**{**spec.__dict__, "seed": spec.seed + i})
        p = Path(data_dir) / f"scene_{i:03d}.h5"
        write_scene(p, s, predicted=predicted)
        out.append(p)
    return out


def write_av2_demo_scene(
    path: str | os.PathLike, demo_dir: str | os.PathLike, *, flow_key: str = "flow_est"
) -> list[str]:
    """Writes the av2-demo pair (``../shared/data/av2-demo``) as a two-frame scene with
    identity poses: its ``pc1`` is already ego-motion compensated into pc0's frame, and its
    ``flow0`` has no ego motion, so identity poses state exactly that. ``estimate0`` is stored
    as ``flow_key``. The data is CC BY-NC-SA: write it to a temporary folder, never commit it."""
    import h5py

    d = Path(demo_dir)
    pc0, pc1 = np.load(d / "pc0.npy"), np.load(d / "pc1.npy")
    g0, g1 = np.load(d / "ground0.npy") != 0, np.load(d / "ground1.npy") != 0
    flow0, est0 = np.load(d / "flow0.npy"), np.load(d / "estimate0.npy")
    cls0 = np.load(d / "class0.npy").astype(np.int64) + 1  # -1 background -> 0 NONE
    keys = [str(FIRST_TIMESTAMP_NS), str(FIRST_TIMESTAMP_NS + 100_000_000)]
    eye = np.eye(4, dtype=np.float32)
    with h5py.File(path, "w") as f:
        a = f.create_group(keys[0])
        a.create_dataset("lidar", data=pc0.astype(np.float32))
        a.create_dataset("ground_mask", data=g0)
        a.create_dataset("pose", data=eye)
        a.create_dataset("flow", data=flow0.astype(np.float32))
        a.create_dataset("flow_is_valid", data=np.ones(len(pc0), bool))
        a.create_dataset("flow_category_indices", data=cls0.astype(np.uint8))
        a.create_dataset("flow_instance_id", data=np.zeros(len(pc0), np.int16))
        a.create_dataset("ego_motion", data=eye)
        a.create_dataset(flow_key, data=est0.astype(np.float32))
        b = f.create_group(keys[1])
        b.create_dataset("lidar", data=pc1.astype(np.float32))
        b.create_dataset("ground_mask", data=g1)
        b.create_dataset("pose", data=eye)
    return keys
