"""Reading OpenSceneFlow's preprocessed scenes (``dataprocess/extract_av2.py``) with h5py.

One ``{scene_id}.h5`` per scene; one group per frame named by its timestamp (``str(ts)``, ns);
datasets ``lidar`` (float32, N x 3, sensor frame; further columns are ignored, as their loader
does), ``pose`` (float32, 4 x 4, sensor to map), ``ground_mask`` (bool, or uint8 as their
``process.py`` writes it), and on frames with ground truth ``flow`` (float32, N x 3),
``flow_is_valid`` (bool), ``flow_category_indices`` (uint8, 0 = NONE, AV2 category + 1),
``flow_instance_id`` (int16), ``ego_motion`` (float32, 4 x 4); ``eval_mask`` (bool) where added.

Frame pairs and flows follow their loaders (``src/dataset.py``, ``cal_pose0to1`` and
``wrap_batch_pcs`` in ``src/models/basic/__init__.py``): frame t is paired with the next frame
of the file in timestamp order; the ego motion is ``T = inv(pose[t+1]) @ pose[t]`` (frame t's
sensor frame -> frame t+1's); stored flows (ground truth and predictions) are *total* flows of
frame t's points: ``lidar[t] + flow`` is where the point is at t+1, in frame t+1's sensor frame.
The ego-motion flow is ``T(lidar[t]) - lidar[t]``; the rest is the points' own motion.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

#: Marks the files this package writes while it works on a scene (see atomic.py).
TEMP_MARKER = ".rvloss-"


class FrameError(ValueError):
    """A frame (or a whole scene, frame ``None``) that cannot be processed."""

    def __init__(self, message: str, frame: str | None = None):
        super().__init__(message)
        self.frame = frame


def list_scenes(data_dir: str | os.PathLike, scenes=None) -> list[Path]:
    """The scene files of ``data_dir`` (``*.h5``, sorted by name, temporary files left out),
    or those named in ``scenes`` (scene ids, with or without ``.h5``). Raises ValueError naming
    ``data_dir`` or ``scenes`` when the folder or a named scene does not exist."""
    d = Path(data_dir)
    if not d.is_dir():
        raise ValueError(f"data_dir: {d} is not a folder")
    found = {
        p.stem: p
        for p in d.iterdir()
        if p.suffix == ".h5" and not p.name.startswith(".") and TEMP_MARKER not in p.name
    }
    if scenes is None:
        return [found[k] for k in sorted(found)]
    out = []
    for s in dict.fromkeys(scenes):  # each scene once, in the order given
        stem = s.removesuffix(".h5")
        if stem not in found:
            raise ValueError(f"scenes: no scene {stem!r} in {d}")
        out.append(found[stem])
    return out


def frame_keys(f) -> list[str]:
    """Frame groups of an open scene file, in timestamp order (groups whose names are not
    integers are not frames and are left out)."""
    keys = []
    for k in f.keys():
        try:
            stamp = int(k)
        except ValueError:
            continue
        v = f.get(k)  # None for a dangling link
        if v is not None and hasattr(v, "keys"):
            keys.append((stamp, k))
    return [k for _, k in sorted(keys)]


def _dataset(group, name: str, frame: str):
    link = group.get(name, getlink=True)
    if link is None:
        raise FrameError(f"dataset {name!r} is missing", frame)
    try:
        d = group[name]
    except (KeyError, OSError) as e:  # a dangling soft link, a missing external file
        raise FrameError(
            f"dataset {name!r} cannot be opened ({type(link).__name__}: {e})", frame
        ) from e
    if not hasattr(d, "shape"):
        raise FrameError(f"{name!r} is not a dataset", frame)
    return d


def _read(d, name: str, frame: str, sel=()):
    """``d[sel]`` with h5py's read errors (a missing external raw data file, ...) as a
    FrameError naming the dataset."""
    try:
        return d[sel]
    except (KeyError, OSError) as e:
        raise FrameError(f"dataset {name!r} cannot be read: {e}", frame) from e


def _finite(a: np.ndarray, name: str, frame: str) -> np.ndarray:
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise FrameError(
            f"dataset {name!r} has a non-finite value at {tuple(int(i) for i in bad)}", frame
        )
    return a


def read_points(group, name: str, frame: str, rows: int | None = None) -> np.ndarray:
    """An N x 3 float dataset (columns past the third are ignored) as stored, checked for
    shape, dtype and finiteness; ``rows``: the N it must have."""
    d = _dataset(group, name, frame)
    if len(d.shape) != 2 or d.shape[1] < 3:
        raise FrameError(f"dataset {name!r} has shape {d.shape}, expected (N, 3)", frame)
    if d.dtype.kind != "f":
        raise FrameError(f"dataset {name!r} has dtype {d.dtype}, expected float", frame)
    if rows is not None and d.shape[0] != rows:
        raise FrameError(f"dataset {name!r} has {d.shape[0]} rows, 'lidar' has {rows}", frame)
    a = _read(d, name, frame, np.s_[:, :3]) if d.shape[1] > 3 else _read(d, name, frame)
    return _finite(np.ascontiguousarray(a), name, frame)


def read_mask(group, name: str, frame: str, rows: int) -> np.ndarray:
    """An N-vector of booleans (bool, or integers 0/1) as a bool array."""
    d = _dataset(group, name, frame)
    if d.shape not in ((rows,), (rows, 1)):
        raise FrameError(f"dataset {name!r} has shape {d.shape}, expected ({rows},)", frame)
    a = _read(d, name, frame).reshape(rows)
    if a.dtype == bool:
        return a
    if a.dtype.kind not in "iu" or (a.size and (a.min() < 0 or a.max() > 1)):
        raise FrameError(f"dataset {name!r} has dtype {a.dtype} or values other than 0/1", frame)
    return a != 0


def read_labels(group, name: str, frame: str, rows: int) -> np.ndarray:
    """An N-vector of integers as int64."""
    d = _dataset(group, name, frame)
    if d.shape not in ((rows,), (rows, 1)):
        raise FrameError(f"dataset {name!r} has shape {d.shape}, expected ({rows},)", frame)
    if d.dtype.kind not in "iu":
        raise FrameError(f"dataset {name!r} has dtype {d.dtype}, expected integers", frame)
    a = _read(d, name, frame).reshape(rows)
    if a.dtype == np.uint64 and a.size and a.max() > np.iinfo(np.int64).max:
        raise FrameError(f"dataset {name!r} has values beyond the int64 range", frame)
    return a.astype(np.int64)


def read_pose(group, frame: str, name: str = "pose") -> np.ndarray:
    """The 4 x 4 pose as float64, checked to be a rigid transform."""
    d = _dataset(group, name, frame)
    if d.shape != (4, 4):
        raise FrameError(f"dataset {name!r} has shape {d.shape}, expected (4, 4)", frame)
    m = _finite(_read(d, name, frame).astype(np.float64), name, frame)
    r = m[:3, :3]
    if (
        np.abs(m[3] - (0, 0, 0, 1)).max() > 1e-6
        or np.abs(r @ r.T - np.eye(3)).max() > 1e-3
        or np.linalg.det(r) < 0
    ):
        raise FrameError(f"dataset {name!r} is not a rigid transform", frame)
    return m


def ego_motion(pose_t: np.ndarray, pose_t1: np.ndarray) -> np.ndarray:
    """``inv(pose_t1) @ pose_t`` in float64: frame t's sensor frame -> frame t+1's."""
    inv = np.eye(4)
    r = pose_t1[:3, :3].T
    inv[:3, :3] = r
    inv[:3, 3] = -r @ pose_t1[:3, 3]
    return inv @ pose_t


def transform(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``m`` (4 x 4) applied to N x 3 points in float64, element by element:
    ``x' = m[i,0] * x + m[i,1] * y + m[i,2] * z + m[i,3]`` summed left to right (no BLAS, so a
    row's result does not depend on the other rows)."""
    p = np.asarray(points, np.float64)
    x, y, z = p[:, 0:1], p[:, 1:2], p[:, 2:3]
    return x * m[:3, 0] + y * m[:3, 1] + z * m[:3, 2] + m[:3, 3]


class Frame:
    """What the commands read of one frame (arrays as stored unless said otherwise)."""

    def __init__(self, group, key: str):
        self.group = group
        self.key = key
        self.lidar = read_points(group, "lidar", key)
        self.rows = len(self.lidar)
        self.ground = read_mask(group, "ground_mask", key, self.rows)

    @property
    def pose(self) -> np.ndarray:
        return read_pose(self.group, self.key)


def compensation(frame: Frame, following: Frame) -> tuple[np.ndarray, np.ndarray]:
    """Ego motion T of a frame pair and the ego-motion flow ``T(lidar) - lidar`` of frame t's
    points (float64, N x 3)."""
    t = ego_motion(frame.pose, following.pose)
    p = frame.lidar.astype(np.float64)
    return t, transform(p, t) - p


class _IndexUnpickler:
    """Unpickles an index with no globals but numpy's integer scalars (pickles can run code:
    an index is data, so anything else is refused)."""

    allowed = {
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy", "dtype"),
    }

    @classmethod
    def load(cls, f):
        import pickle

        class U(pickle.Unpickler):
            def find_class(self, module, name):
                if (module, name) in cls.allowed:
                    return super().find_class(module, name)
                raise pickle.UnpicklingError(f"{module}.{name} is not allowed in an index")

        return U(f).load()


def read_index(path: str | os.PathLike) -> list[tuple[str, str]]:
    """OpenSceneFlow's frame index (``index_total.pkl``, ``index_eval.pkl``, their
    ``assets/docs/index_eval_v2.pkl``): a pickled list of ``(scene_id, timestamp)`` pairs
    (lists or tuples; timestamps as integers, numpy integers or digit strings). Returns the
    pairs as ``(scene_id, frame key)`` in the file's order, each once. Raises ValueError
    naming ``--index`` for anything else."""
    import pickle

    try:
        with open(path, "rb") as f:
            data = _IndexUnpickler.load(f)
    except OSError as e:
        raise ValueError(f"--index: cannot read {path}: {os.strerror(e.errno)}") from e
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as e:
        raise ValueError(f"--index: {path} is not an index pickle: {e}") from e
    if not isinstance(data, (list, tuple)):
        raise ValueError(
            f"--index: {path} holds a {type(data).__name__}, expected a list of "
            "(scene_id, timestamp) pairs"
        )
    out: dict[tuple[str, str], None] = {}
    for i, item in enumerate(data):
        ok = isinstance(item, (list, tuple)) and len(item) == 2 and isinstance(item[0], str)
        ts = item[1] if ok else None
        if isinstance(ts, str) and ts.isdigit():
            key = str(int(ts))
        elif isinstance(ts, (int, np.integer)) and not isinstance(ts, bool) and ts >= 0:
            key = str(int(ts))
        else:
            raise ValueError(
                f"--index: entry {i} of {path} is {item!r}, expected (scene_id, timestamp)"
            )
        out[(item[0], key)] = None
    return list(out)
