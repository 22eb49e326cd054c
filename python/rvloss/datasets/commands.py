"""What ``rvloss cluster``, ``refine`` and ``eval`` do to one scene.

Each command has a ``plan`` (run where the command was started, on the file opened read-only:
which frames need work) and a ``process_scene`` (run in a worker: the work itself). Frames that
cannot be processed are reported with the reason and the rest of the scene goes on; the
datasets of the frames that worked are written in one all-or-nothing update (atomic.py).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .atomic import SceneUpdate
from .layout import (
    Frame,
    FrameError,
    compensation,
    frame_keys,
    read_labels,
    read_mask,
    read_points,
    transform,
)

#: The HDBSCAN preset of ``cluster`` (rvloss.options_schema("hdbscan", preset=...)):
#: OpenSceneFlow's step (process.py), HDBSCAN(min_cluster_size=20, cluster_selection_epsilon=0.7,
#: alpha=1.1). The package's default algorithm (boruvka_kdtree) does not pass alpha on, so what
#: their step writes is alpha = 1.0: the "opensceneflow" preset (HdbscanOptions::opensceneflow()).
CLUSTER_PRESET = "opensceneflow"

#: Compute options that only shape the loss and do not change ``rvloss.refine`` (docs/python.md):
#: the refine command neither takes them nor records them.
LOSS_ONLY = ("bidirectional", "rigid_weight", "free_weight")

#: Options of the schemas that are not recorded in the outputs' provenance: the result does not
#: depend on them.
NOT_RECORDED = ("num_threads",)

#: Frame-level failures: bad data (FrameError) and what rvloss rejects (ValueError, TypeError).
FRAME_ERRORS = (FrameError, ValueError, TypeError)

#: What process_scene yields per frame: frame key, error (None: done), payload.
FrameResult = tuple[str, "str | None", Any]


@dataclass
class Plan:
    keys: list[str] = field(default_factory=list)  # frames to process
    done: int = 0  # frames that already have the output
    not_applicable: int = 0  # frames the command does not apply to (e.g. without the flow)
    has_input: int = 0  # frames that have the command's input (cluster: all; refine: NAME)
    missing: list[tuple[str, str]] = field(default_factory=list)  # (frame, why): --index


def _version() -> str:
    try:
        from .. import __version__

        return str(__version__)
    except (ImportError, AttributeError):
        return "unknown"


def written_by_rvloss(obj) -> bool:
    """Whether ``obj`` is a dataset this package wrote (it carries the ``rvloss`` attribute)."""
    return hasattr(obj, "shape") and "rvloss" in obj.attrs


def check_output_name(group, name: str, frame: str, overwrite: bool) -> None:
    """Refuses to write output ``name`` of a frame over something the tool did not write: a
    group or other object of that name, or (with ``overwrite``) a dataset without the
    ``rvloss`` attribute. Raises FrameError naming it."""
    import h5py

    link = group.get(name, getlink=True)
    if link is None:
        return
    if not isinstance(link, h5py.HardLink):
        raise FrameError(
            f"{group.name}/{name} exists and is a {type(link).__name__}; rvloss writes its "
            f"output {name!r} only where nothing of that name is, and leaves it alone",
            frame,
        )
    obj = group[name]
    if not hasattr(obj, "shape"):
        raise FrameError(
            f"{group.name}/{name} exists and is not a dataset; rvloss writes its output "
            f"{name!r} there only where nothing of that name is, and leaves it alone",
            frame,
        )
    if overwrite and not written_by_rvloss(obj):
        raise FrameError(
            f"dataset {group.name}/{name} was not written by rvloss (no 'rvloss' attribute); "
            "--overwrite replaces only datasets rvloss wrote, so it is left alone",
            frame,
        )


def has_output(group, name: str) -> bool:
    """An output that counts as done: a dataset of that name (whoever wrote it)."""
    return name in group and hasattr(group[name], "shape")


def _threads(options: dict) -> int:
    return int(options.get("threads", 0))


def _checked(kind: str, options: dict, preset: str | None = None) -> dict:
    """Every option of schema ``kind`` (rvloss.check_options): the defaults (of ``preset``) with
    those of ``options`` applied, checked; ``num_threads`` from ``options["threads"]``."""
    import rvloss

    names = {o["name"] for o in rvloss.options_schema(kind, preset=preset)}
    given = {k: v for k, v in options.items() if k in names and k != "num_threads"}
    return rvloss.check_options(kind, preset=preset, **given, num_threads=_threads(options))


def cluster_params(options: dict) -> dict:
    """The HDBSCAN options of ``cluster`` (and of ``refine``'s clusters computed on the fly):
    CLUSTER_PRESET with those of ``options`` applied, without ``num_threads``."""
    p = _checked("hdbscan", options, CLUSTER_PRESET)
    return {k: v for k, v in p.items() if k not in NOT_RECORDED}


def refine_params(options: dict) -> dict:
    """The keyword arguments of ``rvloss.refine`` for ``refine``: the schema's defaults with
    those of ``options`` applied (``num_threads`` from ``options["threads"]``), checked."""
    p = _checked("compute", options)
    return {k: v for k, v in p.items() if k not in LOSS_ONLY}


def cluster_labels(lidar: np.ndarray, ground: np.ndarray, options: dict) -> np.ndarray:
    """OpenSceneFlow's ``cluster`` of one frame: int16, HDBSCAN of the non-ground points + 1,
    so noise and ground are 0."""
    import rvloss

    out = np.zeros(len(lidar), np.int16)
    pts = np.ascontiguousarray(lidar[~ground], dtype=np.float64)
    if len(pts) < 2:  # no cluster of fewer than two points: all noise
        return out
    labels = np.asarray(rvloss.hdbscan(pts, **_checked("hdbscan", options, CLUSTER_PRESET)))
    if labels.size and labels.max() + 1 > np.iinfo(np.int16).max:
        raise FrameError(f"{labels.max() + 1} clusters do not fit the int16 'cluster' dataset")
    out[~ground] = (labels + 1).astype(np.int16)
    return out


class Command:
    name = ""
    writes = True

    def __init__(self, options: dict):
        self.options = options

    def plan(self, f) -> Plan:
        raise NotImplementedError

    def frame(self, f, keys: list[str], i: int) -> tuple[dict, Any]:
        """Outputs {dataset name: array} of frame keys[i] (all of the scene's frame keys are
        given, for the following frame) and a payload for the caller."""
        raise NotImplementedError

    def provenance(self) -> dict:
        return {"command": self.name, "version": _version()}

    def output_names(self) -> tuple[str, ...]:
        return ()

    def process_scene(self, path: str, todo: list[str]) -> Iterator[FrameResult]:
        """Processes frames ``todo`` of scene ``path``, yielding ``(key, error, payload)`` for
        each frame as it is done (error None on success). Writing commands then swap the
        datasets of the frames that worked into the file in one update. Raises when the scene
        as a whole fails (the file cannot be opened, copied, written, verified or swapped):
        nothing is written then, whatever was yielded; so does stopping the generator early."""
        import h5py

        if not self.writes:
            with h5py.File(path, "r") as f:
                yield from self._frames(f, todo, None)
            return
        update = SceneUpdate(path)
        with update as f:
            if (yield from self._frames(f, todo, update)):
                update.commit()

    def _frames(self, f, todo, update: SceneUpdate | None):
        keys = frame_keys(f)
        index = {k: i for i, k in enumerate(keys)}
        attrs = {"rvloss": json.dumps(self.provenance(), sort_keys=True)}
        overwrite = bool(self.options.get("overwrite"))
        written = 0
        for key in todo:
            if key not in index:
                yield key, f"frame {key} is no longer in the file", None
                continue
            try:
                if update is not None:
                    for name in self.output_names():
                        check_output_name(f[key], name, key, overwrite)
                outputs, payload = self.frame(f, keys, index[key])
            except FRAME_ERRORS as e:
                where = getattr(e, "frame", None)
                msg = str(e) if where in (None, key) else f"following frame {where}: {e}"
                yield key, msg, None
                continue
            except (KeyError, OSError) as e:  # h5py: a dangling link, a missing external file
                yield key, f"cannot read the frame: {type(e).__name__}: {e}", None
                continue
            if update is not None:
                for name, value in outputs.items():
                    update.put(f[key], name, value, attrs)
                written += 1
            yield key, None, payload
        return written


class Cluster(Command):
    name = "cluster"

    def plan(self, f) -> Plan:
        p = Plan()
        out = self.output_names()[0]
        for key in frame_keys(f):
            p.has_input += 1
            if has_output(f[key], out) and not self.options.get("overwrite"):
                p.done += 1
            else:
                p.keys.append(key)
        return p

    def output_names(self) -> tuple[str, ...]:
        return (self.options.get("output_key", "cluster"),)

    def provenance(self) -> dict:
        return {**super().provenance(), **cluster_params(self.options)}

    def frame(self, f, keys, i):
        key = keys[i]
        fr = Frame(f[key], key)
        labels = cluster_labels(fr.lidar, fr.ground, self.options)
        return {self.output_names()[0]: labels}, None


def refine_inputs(
    f, keys: list[str], i: int, flow_key: str, cluster_key: str, options: dict
) -> dict:
    """The arguments of ``rvloss.refine`` for frame keys[i] and its following frame, in float64:
    P0 = frame t's non-ground points moved into frame t+1's sensor frame by the ego motion,
    P1 = frame t+1's non-ground points, F0 = the stored flow less the ego-motion flow, c0 =
    ``cluster_key`` - 1 (computed with the cluster command's parameters when missing); plus
    the masks and the ego-motion flow of all of frame t's points."""
    if i + 1 >= len(keys):
        raise FrameError("the last frame of a scene has no following frame", keys[i])
    key, key1 = keys[i], keys[i + 1]
    fr0, fr1 = Frame(f[key], key), Frame(f[key1], key1)
    t, ego_flow = compensation(fr0, fr1)
    flow = read_points(f[key], flow_key, key, fr0.rows).astype(np.float64)
    ng0, ng1 = ~fr0.ground, ~fr1.ground
    if cluster_key in f[key]:
        c = read_labels(f[key], cluster_key, key, fr0.rows)
        if c.size and c.min() < 0:
            raise FrameError(
                f"dataset {cluster_key!r} has negative labels (expected 0 = noise, "
                "clusters from 1)",
                key,
            )
        c0 = c[ng0] - 1
        if c0.size and c0.max() > np.iinfo(np.int32).max:
            raise FrameError(
                f"dataset {cluster_key!r} has label {int(c0.max()) + 1}, beyond the int32 "
                "range of cluster ids",
                key,
            )
        c0 = c0.astype(np.int32)
    else:
        c0 = cluster_labels(fr0.lidar, fr0.ground, options)[ng0].astype(np.int32) - 1
    return {
        "p0": transform(fr0.lidar[ng0], t),
        "p1": np.ascontiguousarray(fr1.lidar[ng1], dtype=np.float64),
        "f0": flow[ng0] - ego_flow[ng0],
        "c0": c0,
        "ground0": fr0.ground,
        "ego_flow": ego_flow,
        "flow": flow,
    }


class Refine(Command):
    name = "refine"

    def __init__(self, options: dict):
        super().__init__(options)
        self._workspace = None

    def output_names(self) -> tuple[str, ...]:
        k = self.options["flow_key"]
        return f"{k}_rvloss_rigid", f"{k}_rvloss_free"

    def plan(self, f) -> Plan:
        p = Plan()
        keys = frame_keys(f)
        k = self.options["flow_key"]
        for i, key in enumerate(keys):
            g = f[key]
            p.has_input += k in g
            if i + 1 == len(keys) or k not in g:
                p.not_applicable += 1
            elif all(has_output(g, o) for o in self.output_names()) and not self.options.get(
                "overwrite"
            ):
                p.done += 1
            else:
                p.keys.append(key)
        return p

    def provenance(self) -> dict:
        o = self.options
        return {
            **super().provenance(),
            "flow_key": o["flow_key"],
            **{k: v for k, v in refine_params(o).items() if k not in NOT_RECORDED},
            "cluster_key": o.get("cluster_key", "cluster"),
            **cluster_params(o),
        }

    def frame(self, f, keys, i):
        import rvloss

        o = self.options
        a = refine_inputs(f, keys, i, o["flow_key"], o.get("cluster_key", "cluster"), o)
        rigid = a["flow"].copy()
        free = a["flow"].copy()
        ng0 = ~a["ground0"]
        if len(a["p0"]):
            if len(a["p1"]) == 0:
                raise FrameError("the following frame has no non-ground points", keys[i + 1])
            if self._workspace is None:  # kept across the frames of a scene: fewer allocations
                self._workspace = rvloss.Workspace()
            r, fr = self._workspace.refine(a["p0"], a["p1"], a["f0"], a["c0"], **refine_params(o))
            rigid[ng0] = np.asarray(r) + a["ego_flow"][ng0]
            free[ng0] = np.asarray(fr) + a["ego_flow"][ng0]
        # Ground points keep the stored flow (OpenSceneFlow stores the ego-motion flow there).
        rigid[~ng0] = a["flow"][~ng0]
        free[~ng0] = a["flow"][~ng0]
        name_r, name_f = self.output_names()
        return {name_r: rigid.astype(np.float32), name_f: free.astype(np.float32)}, None


@dataclass
class EvalFrame:
    """What one frame adds to the pooled metrics: the evaluated points of frame t (sensor
    frame), ego-motion compensated ground truth and predictions, AV2 category (-1 = none)."""

    points: np.ndarray
    gt: np.ndarray
    classes: np.ndarray
    preds: dict


def eval_inputs(f, keys: list[str], i: int, flow_keys: list[str]) -> EvalFrame:
    """Frame keys[i]'s evaluated points: ``flow_is_valid``, not ground, and ``eval_mask`` where
    stored (as OpenSceneFlow's evaluation reads it); flows less the ego-motion flow (as their
    evaluation and the official one score them), float32."""
    if i + 1 >= len(keys):
        raise FrameError("the last frame of a scene has no following frame", keys[i])
    key = keys[i]
    g = f[key]
    fr0, fr1 = Frame(g, key), Frame(f[keys[i + 1]], keys[i + 1])
    _, ego_flow = compensation(fr0, fr1)
    n = fr0.rows
    gt = read_points(g, "flow", key, n).astype(np.float64)
    valid = read_mask(g, "flow_is_valid", key, n)
    cat = read_labels(g, "flow_category_indices", key, n)
    if cat.size and (cat.min() < 0 or cat.max() > 30):
        raise FrameError("dataset 'flow_category_indices' has values outside 0..30", key)
    mask = valid & ~fr0.ground
    if "eval_mask" in g:
        mask &= read_mask(g, "eval_mask", key, n)
    preds = {}
    for k in flow_keys:
        if k in g:
            pred = read_points(g, k, key, n).astype(np.float64)
            preds[k] = (pred - ego_flow)[mask].astype(np.float32)
    if flow_keys[0] not in preds:
        raise FrameError(f"dataset {flow_keys[0]!r} is missing", key)
    return EvalFrame(
        points=np.ascontiguousarray(fr0.lidar[mask][:, :3], dtype=np.float32),
        gt=(gt - ego_flow)[mask].astype(np.float32),
        classes=(cat[mask] - 1).astype(np.int32),
        preds=preds,
    )


class Evaluate(Command):
    name = "eval"
    writes = False

    @property
    def flow_keys(self) -> list[str]:
        k = self.options["flow_key"]
        return [k, f"{k}_rvloss_rigid", f"{k}_rvloss_free"]

    def plan(self, f, wanted: set[str] | None = None) -> Plan:
        """Frames to evaluate; ``wanted``: only these frame keys (``--index``), each one that
        cannot be evaluated listed in ``missing`` with the reason."""
        p = Plan()
        keys = frame_keys(f)
        name = self.options["flow_key"]
        for i, key in enumerate(keys):
            if wanted is not None and key not in wanted:
                continue
            # Frames without the prediction are not evaluated (a prediction written only for
            # the frames of an evaluation index, as OpenSceneFlow's save.py can).
            why = None
            if i + 1 == len(keys):
                why = "the last frame of the scene (no following frame)"
            elif "flow" not in f[key]:
                why = "no ground truth 'flow'"
            elif name not in f[key]:
                why = f"no {name!r}"
            if why is None:
                p.keys.append(key)
            elif wanted is not None:
                p.missing.append((key, why))
            else:
                p.not_applicable += 1
        if wanted is not None:
            have = set(keys)
            p.missing += [(k, "no such frame in the file") for k in sorted(wanted - have, key=int)]
        return p

    def frame(self, f, keys, i):
        return {}, eval_inputs(f, keys, i, self.flow_keys)


COMMANDS = {c.name: c for c in (Cluster, Refine, Evaluate)}


def make(name: str, options: dict) -> Command:
    return COMMANDS[name](options)
