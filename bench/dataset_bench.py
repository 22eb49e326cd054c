#!/usr/bin/env python3
"""Frames per second of ``rvloss cluster`` against OpenSceneFlow's HDBSCAN step (the same loop
over scenes and frames calling the Python ``hdbscan`` package), on the same synthetic dataset
in OpenSceneFlow's layout, with one worker and with two.

Rows with one thread per worker (OMP/BLAS and the package's core_dist_n_jobs at 1, rvloss
``--threads 1``), each the best of --repeat runs on a fresh copy of the dataset:

- ``package loop``: OpenSceneFlow's step as their process.py does it: per scene, per frame,
  ``HDBSCAN(min_cluster_size=20, cluster_selection_epsilon=0.7, alpha=1.1).fit_predict`` of
  the non-ground points, + 1 into int16, written into the file in place; two workers are a
  ``multiprocessing`` pool over scenes;
- ``rvloss loop``: the same loop with ``rvloss.hdbscan`` in place of the package;
- ``rvloss cluster``: the real command (``--workers N``), with its validation, progress
  accounting and all-or-nothing update of each scene (a copy of the file per scene).

Then one worker each with its default threads, as a user runs them (the package's
``core_dist_n_jobs=4`` joblib workers for the core distances; rvloss on all cores); when
``../shared/data/av2-demo`` is present, the clustering alone on its two real sweeps; and the
projected hours for Argoverse 2's ~110k training frames on a 2-core and a 64-core
machine, from the one-worker rates, assuming the workers scale linearly with the cores (the
measured two-worker speedup is printed beside it) and that I/O keeps up.

  python bench/dataset_bench.py [--scenes 2] [--frames 6] [--repeat 2] [--work DIR]
"""

from __future__ import annotations

import argparse
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_v] = "1"

import multiprocessing as mp
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

AV2_TRAIN_FRAMES = 110_000


def av2_like_spec(seed: int, frames: int):
    """Frames of Argoverse 2's size: ~100k points, ~40k of them above the ground."""
    from rvloss.datasets.synthetic import SceneSpec

    return SceneSpec(
        seed=seed,
        frames=frames,
        beams=64,
        azimuth_steps=1800,
        max_range=70.0,
        min_elevation_deg=-25.0,
        max_elevation_deg=15.0,
        num_static=30,
        num_cars=16,
        num_trucks=4,
        num_pedestrians=6,
    )


def write_data(d: Path, scenes: int, frames: int) -> None:
    from rvloss.datasets import synthetic

    for i in range(scenes):
        synthetic.write_scene(d / f"scene_{i:03d}.h5", av2_like_spec(100 + i, frames))


def _package_labels(pc, ground, jobs=1):
    from hdbscan import HDBSCAN

    out = np.zeros(pc.shape[0], dtype=np.int16)
    out[ground == 0] = (
        HDBSCAN(
            min_cluster_size=20, cluster_selection_epsilon=0.7, alpha=1.1, core_dist_n_jobs=jobs
        ).fit_predict(pc[ground == 0])
        + 1
    )
    return out


def _rvloss_labels(pc, ground, threads=1):
    import rvloss

    out = np.zeros(pc.shape[0], dtype=np.int16)
    out[ground == 0] = (
        rvloss.hdbscan(
            pc[ground == 0].astype(np.float64),
            min_cluster_size=20,
            cluster_selection_epsilon=0.7,
            num_threads=threads,
        )
        + 1
    )
    return out


def loop_scene(args) -> int:
    """OpenSceneFlow's loop over one scene (process.py): read, cluster, write in place."""
    import h5py

    path, which = args
    fn = {
        "package": _package_labels,
        "rvloss": _rvloss_labels,
        "package-default": lambda pc, g: _package_labels(pc, g, jobs=4),
    }[which]
    n = 0
    with h5py.File(path, "r+") as f:
        for key in sorted(f.keys(), key=int):
            g = f[key]
            labels = fn(g["lidar"][:][:, :3], g["ground_mask"][:])
            if "cluster" in g:
                del g["cluster"]
            g.create_dataset("cluster", data=labels)
            n += 1
    return n


def run_loop(d: Path, which: str, workers: int) -> int:
    paths = [(str(p), which) for p in sorted(d.glob("*.h5"))]
    if workers == 1:
        return sum(loop_scene(a) for a in paths)
    with mp.get_context("spawn").Pool(workers) as pool:
        return sum(pool.map(loop_scene, paths, chunksize=1))


def run_cli(d: Path, workers: int, threads: int | None = 1) -> int:
    from rvloss.datasets.cli import main

    rc = main(
        ["cluster", str(d), "--workers", str(workers), "--quiet", "--overwrite"]
        + ([] if threads is None else ["--threads", str(threads)])
    )
    if rc != 0:
        raise SystemExit(f"rvloss cluster failed with exit status {rc}")
    return -1


def best_of(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def timed(src: Path, work: Path, fn, repeat: int, frames: int) -> float:
    best = float("inf")
    for r in range(repeat):
        d = work / f"run{r}"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(src, d)
        t = time.perf_counter()
        n = fn(d)
        best = min(best, time.perf_counter() - t)
        if n not in (-1, frames):
            raise SystemExit(f"processed {n} frames, expected {frames}")
        shutil.rmtree(d)
    return frames / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=2)
    ap.add_argument("--frames", type=int, default=6, help="frames per scene")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--work", default=None)
    args = ap.parse_args()

    import h5py

    work = Path(args.work or tempfile.mkdtemp(prefix="dataset_bench_"))
    src = work / "data"
    if not src.exists():
        write_data(src, args.scenes, args.frames)
    frames = args.scenes * args.frames
    with h5py.File(min(src.glob("*.h5")), "r") as f:
        g = f[min(f.keys(), key=int)]
        n, ng = g["lidar"].shape[0], int((~g["ground_mask"][()]).sum())
    print(
        f"dataset: {args.scenes} scenes x {args.frames} frames, {n} points per frame "
        f"({ng} non-ground), in {src}"
    )
    print(f"machine: {os.cpu_count()} cores (shared with other jobs: compare ratios of this run)")

    # Warm-up outside the timings: imports, and the package's joblib pool (kept across calls).
    rng = np.random.default_rng(0)
    warm = rng.uniform(-20, 20, (5000, 3)).astype(np.float32)
    no_ground = np.zeros(len(warm), bool)
    _package_labels(warm, no_ground)
    _package_labels(warm, no_ground, jobs=4)
    _rvloss_labels(warm, no_ground)

    rows = {}
    for workers in (1, 2):
        rows[("package loop", workers)] = timed(
            src, work, lambda d, w=workers: run_loop(d, "package", w), args.repeat, frames
        )
        rows[("rvloss loop", workers)] = timed(
            src, work, lambda d, w=workers: run_loop(d, "rvloss", w), args.repeat, frames
        )
        rows[("rvloss cluster", workers)] = timed(
            src, work, lambda d, w=workers: run_cli(d, w), args.repeat, frames
        )

    print(f"\n{'frames/s':<16} {'1 worker':>10} {'2 workers':>10} {'2w/1w':>7}")
    for name in ("package loop", "rvloss loop", "rvloss cluster"):
        a, b = rows[(name, 1)], rows[(name, 2)]
        print(f"{name:<16} {a:>10.3f} {b:>10.3f} {b / a:>7.2f}")
    for w in (1, 2):
        base = rows[("package loop", w)]
        print(
            f"ratio to the package loop, {w} worker{'s' if w > 1 else ''}: rvloss loop "
            f"{rows[('rvloss loop', w)] / base:.1f}x, rvloss cluster "
            f"{rows[('rvloss cluster', w)] / base:.1f}x (bar: >= 5x per worker)"
        )
    defaults = {
        "package loop": timed(
            src, work, lambda d: run_loop(d, "package-default", 1), args.repeat, frames
        ),
        "rvloss cluster": timed(src, work, lambda d: run_cli(d, 1, None), args.repeat, frames),
    }
    print(
        f"defaults, 1 worker: package loop (core_dist_n_jobs=4) {defaults['package loop']:.3f}"
        f" frames/s, rvloss cluster (all cores) {defaults['rvloss cluster']:.3f} frames/s: "
        f"{defaults['rvloss cluster'] / defaults['package loop']:.1f}x"
    )
    demo = Path(__file__).resolve().parents[2] / "shared" / "data" / "av2-demo"
    if (demo / "pc0.npy").exists():
        for i in (0, 1):
            pc = np.load(demo / f"pc{i}.npy")
            g = np.load(demo / f"ground{i}.npy") != 0
            tp = best_of(lambda pc=pc, g=g: _package_labels(pc, g), args.repeat)
            tr = best_of(lambda pc=pc, g=g: _rvloss_labels(pc, g), args.repeat)
            print(
                f"av2-demo sweep {i} ({int((~g).sum())} non-ground points), clustering only, "
                f"1 thread: package {tp:.3f} s, rvloss {tr:.3f} s: {tp / tr:.1f}x"
            )
    print(
        f"\nprojected hours for {AV2_TRAIN_FRAMES} frames (one worker per core, linear "
        "scaling assumed):"
    )
    for name in ("package loop", "rvloss cluster"):
        fps = rows[(name, 1)]
        hours = [AV2_TRAIN_FRAMES / (fps * cores) / 3600 for cores in (2, 64)]
        print(f"  {name:<16} 2 cores {hours[0]:8.2f} h, 64 cores {hours[1]:8.3f} h")
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
