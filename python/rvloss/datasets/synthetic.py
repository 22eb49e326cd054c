"""Synthetic scenes in OpenSceneFlow's preprocessed layout, for tests, benchmarks and trying
the dataset tools without Argoverse 2.

A rotating multi-beam LiDAR drives through a flat world (ground plane z = 0 of the map frame)
with oriented boxes: buildings, walls and poles (static), parked cars and trucks (static
foreground), moving cars and trucks (constant velocity and yaw rate; with ``turn_rate`` > 0
every other one drives an arc instead, its velocity turning with its heading) and
pedestrians. Every frame is one sweep at time
``t * frame_dt``; the sensor moves and turns between sweeps, so the poses are not the identity.
The file has exactly the layout of OpenSceneFlow's ``dataprocess/extract_av2.py`` (see
docs/datasets.md): one group per frame named by its timestamp in nanoseconds, ``lidar`` in the
sensor frame, ``pose`` sensor to map, ground truth ``flow`` (total flow, ego motion included,
from frame t's sensor frame to frame t+1's) on every frame but the last, and a predicted flow
(ground truth plus noise and a per-object speed error, the kind of flow a network writes)
under the names given in ``predicted``.

Only numpy and h5py; the output depends only on the arguments.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: ``flow_category_indices`` values (OpenSceneFlow: 0 = NONE, AV2 category index + 1).
CATEGORY_NONE = 0
CATEGORY_REGULAR_VEHICLE = 19  # AV2 REGULAR_VEHICLE (18) + 1
CATEGORY_TRUCK = 25  # AV2 TRUCK (24) + 1
CATEGORY_PEDESTRIAN = 17  # AV2 PEDESTRIAN (16) + 1

#: Timestamp of the first frame (ns), in the range of Argoverse 2's.
FIRST_TIMESTAMP_NS = 315_966_265_659_927_000


@dataclass
class Box:
    """An oriented box with vertical axis in the map frame (metres, radians, seconds)."""

    center: np.ndarray  # (2,) xy at time 0
    half: np.ndarray  # (3,) half extents: along heading, lateral, vertical
    yaw: float
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m/s, map frame
    yaw_rate: float = 0.0  # rad/s
    category: int = CATEGORY_NONE
    #: When True the velocity turns with the heading (a car driving an arc of radius
    #: speed / yaw_rate); otherwise the centre moves in a straight line.
    arc: bool = False

    @property
    def moving(self) -> bool:
        return bool(np.any(self.velocity != 0) or self.yaw_rate != 0)

    def pose(self, t: float) -> tuple[np.ndarray, float]:
        """Centre (xy) and heading at time t."""
        if not self.arc or self.yaw_rate == 0:
            return self.center + self.velocity * t, self.yaw + self.yaw_rate * t
        w = self.yaw_rate
        phi0 = math.atan2(self.velocity[1], self.velocity[0])
        phi = phi0 + w * t
        r = float(np.hypot(self.velocity[0], self.velocity[1])) / w
        moved = np.array([math.sin(phi) - math.sin(phi0), math.cos(phi0) - math.cos(phi)])
        return self.center + r * moved, self.yaw + w * t


@dataclass
class SceneSpec:
    """Parameters of write_scene()."""

    seed: int = 0
    frames: int = 6
    beams: int = 32
    azimuth_steps: int = 900
    min_elevation_deg: float = -22.0
    max_elevation_deg: float = 8.0
    max_range: float = 50.0
    sensor_height: float = 1.8
    #: Sensor speed along its heading (m/s) and yaw rate (rad/s).
    ego_speed: float = 8.0
    ego_yaw_rate: float = 0.15
    #: Where the first pose puts the sensor in the map (m, rad): far from the origin, as city
    #: coordinates are, so that float32 poses carry realistic rounding.
    map_offset: tuple[float, float, float] = (2150.0, -870.0, 0.7)
    num_moving: int = 6
    num_parked: int = 6
    num_static: int = 10
    num_pedestrians: int = 2
    range_noise: float = 0.01
    frame_dt: float = 0.1
    #: Noise of the predicted flow: Gaussian per point (m) and relative speed error per object.
    predicted_noise: float = 0.05
    predicted_speed_error: float = 0.2
    #: Yaw rate (rad/s) of the turning cars: when > 0, every other moving car or truck drives
    #: an arc with a yaw rate of random sign and magnitude uniform in [turn_rate / 2,
    #: turn_rate], drawn from a stream of its own (the other draws, hence the scenes of
    #: turn_rate = 0, do not change).
    turn_rate: float = 0.0
    #: When False, no ground truth (flow, flow_is_valid, ...) is written (a test split).
    ground_truth: bool = True
    #: Also write an ``eval_mask`` (every third point left out) on frames with ground truth.
    eval_mask: bool = False


def _rot(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sensor_pose(spec: SceneSpec, t: float) -> np.ndarray:
    """4 x 4 sensor-to-map transform at time t (float64)."""
    x0, y0, yaw0 = spec.map_offset
    w, v = spec.ego_yaw_rate, spec.ego_speed
    yaw = yaw0 + w * t
    if w == 0:
        dx, dy = v * t * math.cos(yaw0), v * t * math.sin(yaw0)
    else:
        dx = v / w * (math.sin(yaw) - math.sin(yaw0))
        dy = -v / w * (math.cos(yaw) - math.cos(yaw0))
    m = np.eye(4)
    m[:3, :3] = _rot(yaw)
    m[:3, 3] = (x0 + dx, y0 + dy, spec.sensor_height)
    return m


def _layout(spec: SceneSpec, rng: np.random.Generator) -> list[Box]:
    """Boxes placed in the sensor's frame at time 0, then moved into the map."""
    boxes: list[Box] = []
    taken: list[tuple[float, float, float]] = []  # x, y, radius (sensor frame at t = 0)
    travel = spec.ego_speed * spec.frame_dt * spec.frames

    def free(x: float, y: float, r: float) -> bool:
        if abs(y) < r + 2.5 and -6 < x < travel + 6:  # the ego's lane
            return False
        return all((x - a) ** 2 + (y - b) ** 2 > (r + c + 0.8) ** 2 for a, b, c in taken)

    def place(n, sample):
        for _ in range(n):
            for _attempt in range(200):
                box, r = sample()
                x, y = box.center
                if free(x, y, r):
                    taken.append((x, y, r))
                    boxes.append(box)
                    break

    def car(moving: bool) -> tuple[Box, float]:
        truck = rng.uniform() < 0.25
        half = np.array([4.0, 1.3, 1.6]) if truck else np.array([2.3, 0.95, 0.75])
        half = half * rng.uniform(0.9, 1.1, 3)
        lane = rng.choice([-1.0, 1.0])
        if moving:
            y = lane * rng.uniform(4.5, 8.0)
            yaw = (0.0 if lane < 0 else math.pi) + rng.normal(0, 0.05)
            speed = rng.uniform(3.0, 12.0)
            vel = speed * np.array([math.cos(yaw), math.sin(yaw)])
            rate = rng.normal(0, 0.05)
        else:
            y = lane * rng.uniform(9.0, 14.0)
            yaw = rng.choice([0.0, math.pi]) + rng.normal(0, 0.1)
            vel, rate = np.zeros(2), 0.0
        x = rng.uniform(-30.0, 40.0)
        cat = CATEGORY_TRUCK if truck else CATEGORY_REGULAR_VEHICLE
        r = float(np.hypot(half[0], half[1])) + (
            float(np.linalg.norm(vel)) * spec.frame_dt * spec.frames if moving else 0.0
        )
        return Box(np.array([x, y]), half, yaw, vel, rate, cat), r

    def structure() -> tuple[Box, float]:
        kind = rng.integers(0, 3)
        if kind == 0:  # building
            half = np.array([rng.uniform(4, 10), rng.uniform(4, 8), rng.uniform(3, 8)])
        elif kind == 1:  # wall
            half = np.array([rng.uniform(3, 8), 0.15, rng.uniform(0.8, 1.5)])
        else:  # pole
            half = np.array([0.12, 0.12, rng.uniform(2, 4)])
        ang = rng.uniform(0, 2 * math.pi)
        dist = rng.uniform(15.0, 40.0)
        x, y = dist * math.cos(ang), dist * math.sin(ang)
        r = float(np.hypot(half[0], half[1]))
        return Box(np.array([x, y]), half, rng.uniform(0, math.pi)), r

    def pedestrian() -> tuple[Box, float]:
        half = np.array([0.3, 0.3, 0.85])
        side = rng.choice([-1.0, 1.0])
        x, y = rng.uniform(-10, 30), side * rng.uniform(3.8, 6.0)
        yaw = rng.uniform(0, 2 * math.pi)
        vel = 1.4 * np.array([math.cos(yaw), math.sin(yaw)])
        return Box(np.array([x, y]), half, yaw, vel, 0.0, CATEGORY_PEDESTRIAN), 0.6

    place(spec.num_static, structure)
    place(spec.num_moving, lambda: car(True))
    place(spec.num_parked, lambda: car(False))
    place(spec.num_pedestrians, pedestrian)

    if spec.turn_rate > 0:
        turn_rng = np.random.default_rng([spec.seed, 1])
        movers = [b for b in boxes if b.moving and b.category != CATEGORY_PEDESTRIAN]
        for b in movers[::2]:
            sign = 1.0 if turn_rng.uniform() < 0.5 else -1.0
            b.yaw_rate = sign * turn_rng.uniform(0.5, 1.0) * spec.turn_rate
            b.arc = True

    # Into the map: the sensor frame at t = 0 (without its height) -> map.
    m0 = sensor_pose(spec, 0.0)
    r0 = m0[:2, :2]
    yaw0 = spec.map_offset[2]
    for b in boxes:
        b.center = r0 @ b.center + m0[:2, 3]
        b.velocity = r0 @ b.velocity
        b.yaw += yaw0
    return boxes


def _cast(spec: SceneSpec, boxes: list[Box], pose: np.ndarray, t: float, rng: np.random.Generator):
    """Ray casting of one sweep. Returns sensor-frame points, hit index (-1 ground) and the
    map-frame points (float64)."""
    el = np.deg2rad(np.linspace(spec.min_elevation_deg, spec.max_elevation_deg, spec.beams))
    az = np.arange(spec.azimuth_steps) * (2 * math.pi / spec.azimuth_steps)
    el_g, az_g = np.meshgrid(el, az, indexing="ij")
    d_s = np.stack(
        [np.cos(el_g) * np.cos(az_g), np.cos(el_g) * np.sin(az_g), np.sin(el_g)], axis=-1
    ).reshape(-1, 3)
    rot, origin = pose[:3, :3], pose[:3, 3]
    d_m = d_s @ rot.T
    n = len(d_s)
    best = np.full(n, np.inf)
    hit = np.full(n, -2, dtype=np.int64)  # -2 nothing, -1 ground, >= 0 box
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -origin[2] / d_m[:, 2]
    g = (d_m[:, 2] < 0) & (tg > 0)
    best[g], hit[g] = tg[g], -1
    ray_az = np.arctan2(d_m[:, 1], d_m[:, 0])
    for i, b in enumerate(boxes):
        c, yaw = b.pose(t)
        ox, oy = origin[0] - c[0], origin[1] - c[1]
        # Only rays within the azimuth range of the box's bounding circle can hit it.
        radius, dist = math.hypot(b.half[0], b.half[1]), math.hypot(ox, oy)
        if dist - radius > spec.max_range:
            continue
        if dist > radius:
            half = math.asin(radius / dist) + 1e-9
            diff = np.abs((ray_az - math.atan2(-oy, -ox) + math.pi) % (2 * math.pi) - math.pi)
            cand = np.flatnonzero(diff <= half)
        else:
            cand = np.arange(n)
        if cand.size == 0:
            continue
        dm = d_m[cand]
        cb, sb = math.cos(yaw), math.sin(yaw)
        q = np.array([cb * ox + sb * oy, -sb * ox + cb * oy, origin[2] - b.half[2]])
        dq = np.stack(
            [cb * dm[:, 0] + sb * dm[:, 1], -sb * dm[:, 0] + cb * dm[:, 1], dm[:, 2]], axis=1
        )
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-b.half - q) / dq
            t2 = (b.half - q) / dq
        lo = np.nanmax(np.minimum(t1, t2), axis=1)
        hi = np.nanmin(np.maximum(t1, t2), axis=1)
        ok = (lo <= hi) & (lo > 0) & (lo < best[cand])
        best[cand[ok]], hit[cand[ok]] = lo[ok], i
    keep = (hit >= -1) & (best <= spec.max_range)
    rng_noise = rng.normal(0.0, spec.range_noise, n) if spec.range_noise > 0 else np.zeros(n)
    dist = best[keep] + rng_noise[keep]
    p_s = d_s[keep] * dist[:, None]
    p_m = p_s @ rot.T + origin
    return p_s, hit[keep], p_m


def scene_frames(spec: SceneSpec) -> list[dict]:
    """The frames of one scene as dicts of numpy arrays in the h5 layout (float64 where the
    file has float32, before rounding), plus ``timestamp`` and ``hit`` (box index, -1 ground)."""
    rng = np.random.default_rng(spec.seed)
    boxes = _layout(spec, rng)
    frames = []
    for k in range(spec.frames):
        t = k * spec.frame_dt
        pose = sensor_pose(spec, t)
        p_s, hit, p_m = _cast(spec, boxes, pose, t, rng)
        frames.append(
            {
                "timestamp": FIRST_TIMESTAMP_NS + k * round(spec.frame_dt * 1e9),
                "lidar": p_s,
                "pose": pose,
                "hit": hit,
                "map_points": p_m,
                "t": t,
            }
        )
    for k, f in enumerate(frames):
        n = len(f["lidar"])
        f["ground_mask"] = f["hit"] == -1
        f["lidar_id"] = np.ones(n, np.uint8)
        f["lidar_dt"] = np.zeros(n, np.float32)
        if k + 1 == len(frames) or not spec.ground_truth:
            continue
        nxt = frames[k + 1]
        dt = nxt["t"] - f["t"]
        moved = f["map_points"].copy()
        category = np.zeros(n, np.uint8)
        instance = np.zeros(n, np.int16)
        for i, b in enumerate(boxes):
            sel = f["hit"] == i
            category[sel] = b.category
            instance[sel] = i + 1 if b.category != CATEGORY_NONE else 0
            if not b.moving or not sel.any():
                continue
            c, _ = b.pose(f["t"])
            a = b.yaw_rate * dt
            rz = _rot(a)[:2, :2]
            if b.arc:
                c_next, _ = b.pose(f["t"] + dt)
                moved[sel, :2] = (moved[sel, :2] - c) @ rz.T + c_next
            else:
                moved[sel, :2] = (moved[sel, :2] - c) @ rz.T + c + b.velocity * dt
        inv1 = np.linalg.inv(nxt["pose"])
        at1 = moved @ inv1[:3, :3].T + inv1[:3, 3]
        f["flow"] = at1 - f["lidar"]
        f["flow_is_valid"] = np.ones(n, bool)
        f["flow_category_indices"] = category
        f["flow_instance_id"] = instance
        f["ego_motion"] = inv1 @ f["pose"]
        if spec.eval_mask:
            f["eval_mask"] = (np.arange(n) % 3) != 0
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
