"""rvloss cluster / refine / eval on OpenSceneFlow's layout (issue 14): the layout and the pose
convention, cluster against the hdbscan package, refine against rvloss.refine called directly,
eval against the official evaluator, --workers 2 against a serial run, a worker killed and
Ctrl-C mid-scene, broken frames and files, resuming. Ray runs are in test_datasets_ray.py."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import datasets_util
import h5py
import numpy as np
import pytest
import rvloss
from datasets_util import (
    AV2_DEMO,
    REPO,
    assert_same_datasets,
    copy,
    default_sigint,
    frame_keys,
    pristine,
    read_all,
    run_cli,
    rvloss_cmd,
    same_bytes,
    scene_files,
    stop_mid_scene,
    temp_files,
)
from rvloss.datasets import atomic, layout, synthetic
from rvloss.datasets.progress import Progress

FLOW = "flow_est"
OUTPUTS = (f"{FLOW}_rvloss_rigid", f"{FLOW}_rvloss_free")


# --- the layout and the frame/pose convention ---------------------------------------------


def test_synthetic_files_have_opensceneflow_layout(data):
    expected = {
        "lidar": (np.float32, 2),
        "pose": (np.float32, 2),
        "ground_mask": (np.bool_, 1),
        "lidar_id": (np.uint8, 1),
        "lidar_dt": (np.float32, 1),
    }
    truth = {
        "flow": (np.float32, 2),
        "flow_is_valid": (np.bool_, 1),
        "flow_category_indices": (np.uint8, 1),
        "flow_instance_id": (np.int16, 1),
        "ego_motion": (np.float32, 2),
        FLOW: (np.float32, 2),
    }
    for path in scene_files(data):
        with h5py.File(path, "r") as f:
            keys = list(f.keys())
            assert keys == sorted(keys, key=int) and len(keys) == 6
            stamps = [int(k) for k in keys]
            assert all(b - a == 100_000_000 for a, b in itertools.pairwise(stamps))
            for i, k in enumerate(keys):
                g = f[k]
                want = {**expected, **(truth if i + 1 < len(keys) else {})}
                assert set(g.keys()) == set(want), (path, k, set(g.keys()))
                n = g["lidar"].shape[0]
                assert g["lidar"].shape == (n, 3) and g["pose"].shape == (4, 4)
                for name, (dtype, ndim) in want.items():
                    assert g[name].dtype == dtype and g[name].ndim == ndim, (name, g[name].dtype)
                    if ndim == 1:
                        assert g[name].shape == (n,)
                    elif name not in ("pose", "ego_motion"):
                        assert g[name].shape == (n, 3)
                # The sensor moves: poses are not the identity and not all equal.
                assert np.abs(g["pose"][:3, 3]).max() > 100


def test_pose_convention_static_world(base):
    """A static world seen from a moving sensor: the stored total flow is the ego-motion flow
    T(p) - p with T = inv(pose[t+1]) @ pose[t], so after compensation static points have flow
    ~0 and frame t's points land on frame t+1's surfaces; the other order of the poses does
    not."""
    d = pristine(
        base, "static_world", scenes=1, num_cars=0, num_trucks=0, num_pedestrians=0, seed=7
    )
    path = scene_files(d)[0]
    with h5py.File(path, "r") as f:
        keys = layout.frame_keys(f)
        for k0, k1 in itertools.pairwise(keys):
            fr0, fr1 = layout.Frame(f[k0], k0), layout.Frame(f[k1], k1)
            t, ego_flow = layout.compensation(fr0, fr1)
            gt = f[k0]["flow"][()].astype(np.float64)
            assert np.linalg.norm(ego_flow, axis=1).mean() > 0.5  # the sensor moved ~0.8 m
            residual = np.linalg.norm(gt - ego_flow, axis=1)
            assert residual.max() < 2e-3, residual.max()  # float32 poses of city coordinates
            wrong = layout.ego_motion(fr1.pose, fr0.pose)
            p0 = fr0.lidar.astype(np.float64)
            assert np.median(np.linalg.norm(gt - (layout.transform(p0, wrong) - p0), axis=1)) > 1
            # Frame t moved by T lies on frame t+1's points (ground included).
            from scipy.spatial import cKDTree

            ng0, ng1 = ~fr0.ground, ~fr1.ground
            tree = cKDTree(fr1.lidar[ng1].astype(np.float64))
            before = np.median(tree.query(p0[ng0])[0])
            after = np.median(tree.query(layout.transform(p0[ng0], t))[0])
            assert after < 0.5 * before, (after, before)
            # The stored ego_motion (from float64 poses) is the same T up to the rounding of
            # float32 poses in city coordinates (~1e-4 m).
            np.testing.assert_allclose(f[k0]["ego_motion"][()], t, atol=2e-4)


# --- cluster --------------------------------------------------------------------------------


def _ari(a, b) -> float:
    from sklearn.metrics import adjusted_rand_score

    return adjusted_rand_score(a, b)


def _package_cluster(pc0: np.ndarray, ground: np.ndarray, **exact) -> np.ndarray:
    """OpenSceneFlow's step (process.py), verbatim in what it computes; ``exact``: extra
    arguments of the package (its exact minimum spanning tree). ``core_dist_n_jobs=1`` only
    keeps the package from starting a joblib pool (25 s on a loaded 2-core machine); the
    labels do not depend on it."""
    from hdbscan import HDBSCAN

    out = np.zeros(pc0.shape[0], dtype=np.int16)
    out[ground == 0] = (
        HDBSCAN(
            min_cluster_size=20,
            cluster_selection_epsilon=0.7,
            alpha=1.1,
            core_dist_n_jobs=1,
            **exact,
        ).fit_predict(pc0[ground == 0])
        + 1
    )
    return out


def _check_cluster_frame(g, key) -> tuple[float, float]:
    """``cluster`` of one frame against the package called as OpenSceneFlow's step calls it
    (its default: ``boruvka_kdtree`` with an *approximate* minimum spanning tree) and against
    the same call with the exact tree (``approx_min_span_tree=False``). Against the exact tree
    ARI >= 0.99; against the default ARI >= 0.99, or, where the default's approximation itself
    departs from the exact tree (av2-demo's second sweep: 0.986), at least as close to the
    default as the package's own exact run is."""
    lidar = g["lidar"][()][:, :3]
    ground = g["ground_mask"][()]
    ours = g["cluster"][()]
    assert ours.dtype == np.int16 and ours.shape == ground.shape
    assert (ours[ground] == 0).all() and ours.min() >= 0
    labels = np.unique(ours[~ground])
    assert labels.size > 3, key  # several clusters: not a degenerate comparison
    assert np.array_equal(labels[labels > 0], np.arange(1, labels.max() + 1))
    ng = ~ground
    default = _package_cluster(lidar, ground)
    ari_default = _ari(ours[ng], default[ng])
    ari_exact = math.nan
    if ari_default < 0.99:  # only then is the (slower) exact run needed
        exact = _package_cluster(lidar, ground, approx_min_span_tree=False)
        ari_exact = _ari(ours[ng], exact[ng])
        package_self = _ari(exact[ng], default[ng])
        assert ari_exact >= 0.99, (key, ari_exact)
        assert ari_default >= package_self - 0.002, (key, ari_default, package_self)
        default = exact
    # Same int16 encoding: noise (0) where the package has noise, but for a few tie points.
    assert np.mean((ours[ng] == 0) != (default[ng] == 0)) < 0.01
    # And exactly rvloss.hdbscan with OpenSceneFlow's settings, + 1.
    direct = rvloss.hdbscan(
        lidar[ng].astype(np.float64), min_cluster_size=20, cluster_selection_epsilon=0.7
    )
    assert np.array_equal(ours[ng], (np.asarray(direct) + 1).astype(np.int16))
    return ari_default, ari_exact


def test_cluster_matches_hdbscan_package(reference):
    aris = []
    for path in scene_files(reference):
        with h5py.File(path, "r") as f:
            for key in layout.frame_keys(f):
                aris.append(_check_cluster_frame(f[key], key))
    assert len(aris) == 18
    # Against the default as OpenSceneFlow calls it, or, on the frames where the default's
    # approximate tree departs from the exact one, against the exact tree.
    low = min(a if a >= 0.99 else e for a, e in aris)
    assert low >= 0.99
    departed = sum(a < 0.99 for a, _ in aris)
    assert departed <= 2, aris  # the approximation departs on few frames
    print(
        f"cluster vs hdbscan package: {len(aris)} frames, min ARI {low:.5f}, {departed} where "
        "the package's approximate tree departs from its exact one"
    )


def test_cluster_on_av2_demo(tmp_path):
    if not (AV2_DEMO / "pc0.npy").exists():
        pytest.skip(f"{AV2_DEMO} not found (the av2-demo cases need ../shared/data/av2-demo)")
    d = tmp_path / "av2"
    d.mkdir()
    synthetic.write_av2_demo_scene(d / "demo.h5", AV2_DEMO)
    run_cli("cluster", d, "--quiet")
    with h5py.File(d / "demo.h5", "r") as f:
        aris = [_check_cluster_frame(f[key], key) for key in layout.frame_keys(f)]
    print(f"cluster vs hdbscan package on av2-demo: ARI {aris}")


def test_cluster_edge_frames(tmp_path):
    """All-ground and almost-empty frames: cluster writes zeros (noise) there."""
    d = tmp_path / "d"
    d.mkdir()
    rng = np.random.default_rng(3)
    with h5py.File(d / "edge.h5", "w") as f:
        for i, (n, ground) in enumerate([(500, 1.0), (0, 0.0), (1, 0.0), (7, 0.0), (300, 0.0)]):
            g = f.create_group(str(1000 + i))
            g.create_dataset("lidar", data=rng.uniform(-5, 5, (n, 3)).astype(np.float32))
            g.create_dataset("ground_mask", data=rng.uniform(size=n) < ground)
            g.create_dataset("pose", data=np.eye(4, dtype=np.float32))
    run_cli("cluster", d, "--quiet")
    with h5py.File(d / "edge.h5", "r") as f:
        for key in layout.frame_keys(f):
            c = f[key]["cluster"][()]
            assert c.dtype == np.int16 and c.shape == (f[key]["lidar"].shape[0],)
            if key in ("1000", "1001", "1002", "1003"):
                assert (c == 0).all()


# --- refine ----------------------------------------------------------------------------------


def _independent_refine(path: Path, flow_key: str, cluster_key: str = "cluster") -> dict:
    """rvloss.refine called directly on each frame pair, with the convention of docs/datasets.md
    written out here: T = inv(pose[t+1]) @ pose[t] in float64 (rigid inverse), points moved
    element by element, F0 = stored flow - (T(p) - p), clusters = cluster - 1, ground rows keep
    the stored flow."""
    out = {}
    with h5py.File(path, "r") as f:
        keys = sorted(f.keys(), key=int)
        for k0, k1 in itertools.pairwise(keys):
            g0, g1 = f[k0], f[k1]
            if flow_key not in g0:
                continue
            pc0 = g0["lidar"][()][:, :3].astype(np.float64)
            pc1 = g1["lidar"][()][:, :3].astype(np.float64)
            ng0, ng1 = ~g0["ground_mask"][()].astype(bool), ~g1["ground_mask"][()].astype(bool)
            pose0, pose1 = g0["pose"][()].astype(np.float64), g1["pose"][()].astype(np.float64)
            inv1 = np.eye(4)
            inv1[:3, :3] = pose1[:3, :3].T
            inv1[:3, 3] = -pose1[:3, :3].T @ pose1[:3, 3]
            t = inv1 @ pose0
            moved = (
                pc0[:, 0:1] * t[:3, 0] + pc0[:, 1:2] * t[:3, 1] + pc0[:, 2:3] * t[:3, 2] + t[:3, 3]
            )
            ego = moved - pc0
            flow = g0[flow_key][()].astype(np.float64)
            c0 = g0[cluster_key][()][ng0].astype(np.int32) - 1
            rigid, free = rvloss.refine(moved[ng0], pc1[ng1], (flow - ego)[ng0], c0)
            r, fr = flow.copy(), flow.copy()
            r[ng0] = np.asarray(rigid) + ego[ng0]
            fr[ng0] = np.asarray(free) + ego[ng0]
            out[k0] = (r.astype(np.float32), fr.astype(np.float32))
    return out


def test_refine_bit_identical_to_an_independent_recipe(reference):
    n = 0
    for path in scene_files(reference):
        expected = _independent_refine(path, FLOW)
        assert len(expected) == 5
        with h5py.File(path, "r") as f:
            for key, (rigid, free) in expected.items():
                g = f[key]
                for name, want in zip(OUTPUTS, (rigid, free)):
                    got = g[name][()]
                    assert got.dtype == np.float32 and got.shape == want.shape
                    assert got.tobytes() == want.tobytes(), (path.name, key, name)
                ground = g["ground_mask"][()]
                assert np.array_equal(g[OUTPUTS[0]][()][ground], g[FLOW][()][ground])
                # The refinement changed the non-ground flow (not a copy of the input).
                assert np.abs(g[OUTPUTS[0]][()][~ground] - g[FLOW][()][~ground]).max() > 0.01
                n += 1
            assert OUTPUTS[0] not in f[layout.frame_keys(f)[-1]]  # the last frame has no pair
    assert n == 15


def test_refine_improves_the_flow(reference, tmp_path):
    rep = json.loads(
        run_cli("eval", reference, "--flow-key", FLOW, "--json", "-", "--quiet").stdout
    )
    res = rep["results"]
    assert set(res) == {FLOW, *OUTPUTS}
    assert (
        res[OUTPUTS[0]]["three_way"]["foreground_dynamic"]
        < res[FLOW]["three_way"]["foreground_dynamic"]
    )


def test_refine_computes_missing_clusters_like_cluster(data, reference, tmp_path):
    d = copy(data, tmp_path / "d")
    p = run_cli("refine", d, "--flow-key", FLOW, "--quiet")
    assert "15 frames written" in p.stderr
    for a, b in zip(scene_files(d), scene_files(reference)):
        da, db = read_all(a), read_all(b)
        assert not any(k.endswith("/cluster") for k in da)  # computed, not written
        for k, v in da.items():
            if "@" not in k:
                assert np.asarray(v).tobytes() == np.asarray(db[k]).tobytes(), k


def test_refine_on_av2_demo_matches_an_independent_recipe(tmp_path):
    if not (AV2_DEMO / "pc0.npy").exists():
        pytest.skip(f"{AV2_DEMO} not found (the av2-demo cases need ../shared/data/av2-demo)")
    d = tmp_path / "av2"
    d.mkdir()
    synthetic.write_av2_demo_scene(d / "demo.h5", AV2_DEMO)
    run_cli("cluster", d, "--quiet")
    run_cli("refine", d, "--flow-key", FLOW, "--quiet")
    ((rigid, free),) = _independent_refine(d / "demo.h5", FLOW).values()
    with h5py.File(d / "demo.h5", "r") as f:
        key = layout.frame_keys(f)[0]
        assert f[key][OUTPUTS[0]][()].tobytes() == rigid.tobytes()
        assert f[key][OUTPUTS[1]][()].tobytes() == free.tobytes()


# --- eval -----------------------------------------------------------------------------------


def _eval_python() -> str:
    """The official evaluator's Python (scripts/setup.sh: build/venv-eval, numpy 2)."""
    venv = Path(os.environ.get("RVLOSS_EVAL_VENV", REPO / "build" / "venv-eval"))
    exe = venv / "bin" / "python"
    if not exe.exists():
        pytest.skip(f"{exe} not found: the official evaluator's venv (scripts/setup.sh)")
    return str(exe)


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, prefix + k + "."))
        else:
            out[prefix + k] = math.nan if v is None else float(v)
    return out


def _official_frames(paths, flow_key: str, base: str = FLOW) -> list[dict]:
    """The evaluated frames as the official evaluator gets them, built here from the raw files:
    frames with ground truth and the prediction ``base``; flow_is_valid & ~ground (& eval_mask),
    flows less T(p) - p, category - 1."""
    frames = []
    for path in paths:
        with h5py.File(path, "r") as f:
            keys = sorted(f.keys(), key=int)
            for k0, k1 in itertools.pairwise(keys):
                g = f[k0]
                if "flow" not in g or flow_key not in g or base not in g:
                    continue
                pc0 = g["lidar"][()][:, :3]
                p = pc0.astype(np.float64)
                pose0, pose1 = (
                    g["pose"][()].astype(np.float64),
                    f[k1]["pose"][()].astype(np.float64),
                )
                t = np.linalg.inv(pose1) @ pose0
                ego = p @ t[:3, :3].T + t[:3, 3] - p
                mask = g["flow_is_valid"][()] & ~g["ground_mask"][()].astype(bool)
                if "eval_mask" in g:
                    mask &= g["eval_mask"][()]
                pred = (g[flow_key][()].astype(np.float64) - ego)[mask].astype(np.float32)
                gt = (g["flow"][()].astype(np.float64) - ego)[mask].astype(np.float32)
                cls = g["flow_category_indices"][()].astype(np.int32)[mask] - 1
                frames.append(
                    {
                        "pc": pc0[mask],
                        "pred": pred,
                        "gt": gt,
                        "classes": cls,
                        "valid": np.ones(int(mask.sum()), bool),
                    }
                )
    return frames


def _compare_with_official(rep: dict, paths, tmp_path) -> float:
    """Every value of each flow's report against the official evaluator's on the same frames
    (python/tests/official_eval.py in the evaluator's venv): within 1e-4, NaN with NaN."""
    files = []
    for key, ours in rep["results"].items():
        frames = _official_frames(paths, key)
        assert ours["frames"] == len(frames)
        arrays = {f"{k}{i}": v for i, f in enumerate(frames) for k, v in f.items()}
        files.append(tmp_path / f"{key}.npz")
        np.savez(files[-1], n=len(frames), **arrays)
    p = subprocess.run(
        [_eval_python(), str(REPO / "python" / "tests" / "official_eval.py"), str(tmp_path)]
        + [str(f) for f in files],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    refs = json.loads(p.stdout)
    worst = 0.0
    for key, ours in rep["results"].items():
        ref = refs[key]
        mine = _flatten({k: v for k, v in ours.items() if k != "frames"})
        assert set(ref) <= set(mine)
        for k, r in ref.items():
            v = mine[k]
            if math.isnan(r) or math.isnan(v):
                assert math.isnan(r) and math.isnan(v), (key, k, v, r)
                continue
            worst = max(worst, abs(v - r))
            assert abs(v - r) <= 1e-4, (key, k, v, r)
    return worst


def test_eval_matches_official_evaluator(reference, base, tmp_path):
    # One more scene with an eval_mask, as OpenSceneFlow's val split has.
    d = copy(reference, tmp_path / "d")
    extra = pristine(base, "with_eval_mask", scenes=1, seed=11, eval_mask=True)
    for p in scene_files(extra):
        (d / "masked.h5").write_bytes(p.read_bytes())
    out = tmp_path / "metrics.json"
    p = run_cli("eval", d, "--flow-key", FLOW, "--json", out)
    rep = json.loads(out.read_text())
    assert rep["convention"] == "official" and rep["failed"] == []
    assert rep["results"][FLOW]["frames"] == 20
    for name in (FLOW, *OUTPUTS):
        assert name in p.stdout  # the table
    worst = _compare_with_official(rep, scene_files(d), tmp_path)
    print(f"eval vs official evaluator: largest difference {worst:.2e}")
    # Pooled, not a mean of per-frame values: the per-frame mean differs.
    frames = _official_frames(scene_files(d), FLOW)
    per_frame = [rvloss.metrics.evaluate(f["pc"], f["pred"], f["gt"], f["classes"]) for f in frames]
    mean_fd = np.nanmean([r["three_way"]["foreground_dynamic"] for r in per_frame])
    assert abs(mean_fd - rep["results"][FLOW]["three_way"]["foreground_dynamic"]) > 1e-6


def test_eval_on_av2_demo_matches_official(tmp_path):
    if not (AV2_DEMO / "pc0.npy").exists():
        pytest.skip(f"{AV2_DEMO} not found (the av2-demo cases need ../shared/data/av2-demo)")
    d = tmp_path / "av2"
    d.mkdir()
    synthetic.write_av2_demo_scene(d / "demo.h5", AV2_DEMO)
    run_cli("refine", d, "--flow-key", FLOW, "--quiet")
    rep = json.loads(run_cli("eval", d, "--flow-key", FLOW, "--json", "-", "--quiet").stdout)
    assert set(rep["results"]) == {FLOW, *OUTPUTS}
    _compare_with_official(rep, scene_files(d), tmp_path)


# --- workers, interruptions, broken data, resuming -----------------------------------------


def test_workers_2_byte_identical_to_serial(data, reference, tmp_path):
    d = copy(data, tmp_path / "d")
    run_cli("cluster", d, "--workers", "2", "--quiet")
    run_cli("refine", d, "--flow-key", FLOW, "--workers", "2", "--quiet")
    for a, b in zip(scene_files(d), scene_files(reference)):
        assert same_bytes(a, b), a.name
    assert temp_files(d) == []


def test_workers_from_a_thread(data, clustered, tmp_path):
    """The CLI's main() called from a thread other than the main one (signals cannot be set
    there): --workers still works."""
    import threading

    d = copy(data, tmp_path / "d")
    result = {}
    t = threading.Thread(
        target=lambda: result.update(p=run_cli("cluster", d, "--workers", "2", "--quiet"))
    )
    t.start()
    t.join(timeout=300)
    assert "18 frames written" in result["p"].stderr
    for a in scene_files(d):
        assert same_bytes(a, clustered / a.name), a.name


def test_resume_skips_done_frames_and_overwrite_recomputes(reference, tmp_path):
    d = copy(reference, tmp_path / "d")
    stamps = [os.stat(p).st_mtime_ns for p in scene_files(d)]
    p = run_cli("refine", d, "--flow-key", FLOW)
    assert "0 frames written, 15 skipped" in p.stderr
    assert [os.stat(p).st_mtime_ns for p in scene_files(d)] == stamps  # not even rewritten
    p = run_cli("cluster", d, "--overwrite", "--quiet")
    assert "18 frames written" in p.stderr
    for a, b in zip(scene_files(d), scene_files(reference)):
        assert_same_datasets(a, b)


def _run_and_interrupt(args, d: Path, sig: int):
    """Starts ``rvloss ARGS``, stops the process working on a scene of ``d`` mid-scene, sends
    it ``sig`` and returns (exit status, stderr, interrupted pid, temp file)."""
    proc = subprocess.Popen(
        rvloss_cmd(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        preexec_fn=default_sigint,
    )
    try:
        pid, temp = stop_mid_scene(proc, d)
        os.kill(pid, sig)
        os.kill(pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err, pid, temp


def _readable_and_either_untouched_or_complete(d: Path, before: Path, after: Path):
    for p in scene_files(d):
        read_all(p)  # opens and reads every dataset: not corrupt
        b, a = before / p.name, after / p.name
        assert same_bytes(p, b) or same_bytes(p, a), p.name


@pytest.fixture(scope="session")
def clustered(base, data) -> Path:
    """The pristine dataset after a serial ``cluster``."""
    return datasets_util.clustered(base, data)


def test_killed_worker_mid_scene_then_resume(data, clustered, tmp_path):
    d = copy(data, tmp_path / "d")
    rc, err, pid, temp = _run_and_interrupt(
        ("cluster", d, "--workers", "2", "--quiet"), d, signal.SIGKILL
    )
    assert rc == 1, err
    assert f"worker process {pid} was killed by SIGKILL" in err, err
    scene = temp.name[1:].split(".rvloss-")[0]
    assert f"{d / scene}: worker process" in err
    _readable_and_either_untouched_or_complete(d, data, clustered)
    assert same_bytes(d / scene, data / scene)  # the killed scene: nothing written
    # The run went on with a new worker: the other scenes are done.
    for p in scene_files(d):
        if p.name != scene:
            assert same_bytes(p, clustered / p.name), p.name
    run_cli("cluster", d, "--workers", "2", "--quiet")
    for p in scene_files(d):
        assert same_bytes(p, clustered / p.name), p.name
    assert temp_files(d) == []  # the killed worker's copy was removed


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_mid_scene_then_resume(data, clustered, tmp_path, sig):
    """Ctrl-C, or the SIGTERM of a job scheduler, in the middle of a scene."""
    d = copy(data, tmp_path / "d")
    rc, err, _, _ = _run_and_interrupt(("cluster", d, "--quiet"), d, sig)
    assert rc == 130, err
    assert "INTERRUPTED" in err
    assert temp_files(d) == []  # Ctrl-C removes the copy
    _readable_and_either_untouched_or_complete(d, data, clustered)
    run_cli("cluster", d, "--quiet")
    for p in scene_files(d):
        assert same_bytes(p, clustered / p.name), p.name


def test_ctrl_c_with_workers(data, clustered, tmp_path):
    d = copy(data, tmp_path / "d")
    proc = subprocess.Popen(
        rvloss_cmd("cluster", d, "--workers", "2", "--quiet"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
        preexec_fn=default_sigint,
    )
    pid, _ = stop_mid_scene(proc, d)
    os.kill(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C reaches the main process
    os.kill(pid, signal.SIGCONT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert temp_files(d) == []
    _readable_and_either_untouched_or_complete(d, data, clustered)


def test_main_process_killed_mid_scene_then_resume(data, clustered, tmp_path):
    d = copy(data, tmp_path / "d")
    rc, _, _, temp = _run_and_interrupt(("cluster", d, "--quiet"), d, signal.SIGKILL)
    assert rc == -signal.SIGKILL
    assert temp.exists()  # left behind by SIGKILL ...
    _readable_and_either_untouched_or_complete(d, data, clustered)
    run_cli("cluster", d, "--quiet")
    assert temp_files(d) == []  # ... and removed by the next run
    for p in scene_files(d):
        assert same_bytes(p, clustered / p.name), p.name


def _break(d: Path):
    """scene_001: NaN in frame 2's lidar; scene_002: frame 1 without ground_mask, frame 3 with a
    flow of the wrong shape; bad.h5: not an HDF5 file."""
    keys1, keys2 = frame_keys(d / "scene_001.h5"), frame_keys(d / "scene_002.h5")
    with h5py.File(d / "scene_001.h5", "r+") as f:
        f[keys1[2]]["lidar"][17, 1] = np.nan
    with h5py.File(d / "scene_002.h5", "r+") as f:
        del f[keys2[1]]["ground_mask"]
        del f[keys2[3]][FLOW]
        f[keys2[3]].create_dataset(FLOW, data=np.zeros((5, 3), np.float32))
    (d / "bad.h5").write_bytes(b"this is not an HDF5 file\n" * 10)
    return keys1, keys2


def test_broken_frames_reported_others_processed(data, reference, tmp_path):
    d = copy(data, tmp_path / "d")
    keys1, keys2 = _break(d)
    p = run_cli("cluster", d, "--workers", "2", check_rc=1)
    err = p.stderr
    assert f"FAILED {d / 'scene_001.h5'} frame {keys1[2]}: dataset 'lidar' has a non-finite" in err
    assert f"FAILED {d / 'scene_002.h5'} frame {keys2[1]}: dataset 'ground_mask' is missing" in err
    assert f"FAILED {d / 'bad.h5'}: cannot read the file" in err
    assert "16 frames written" in err and "2 frames failed" in err
    for path in scene_files(d):
        if path.name == "bad.h5":
            continue
        with h5py.File(path, "r") as f, h5py.File(reference / path.name, "r") as ref:
            for key in layout.frame_keys(f):
                bad = (path.name, key) in {("scene_001.h5", keys1[2]), ("scene_002.h5", keys2[1])}
                assert ("cluster" in f[key]) != bad, (path.name, key)
                if not bad:
                    assert f[key]["cluster"][()].tobytes() == ref[key]["cluster"][()].tobytes()
    p = run_cli("refine", d, "--flow-key", FLOW, check_rc=1)
    assert f"frame {keys1[1]}: following frame {keys1[2]}: dataset 'lidar'" in p.stderr
    assert f"frame {keys2[3]}: dataset '{FLOW}' has shape (5, 3), expected" not in p.stderr
    assert f"frame {keys2[3]}: dataset '{FLOW}' has 5 rows, 'lidar' has" in p.stderr
    # A second run retries only what is missing.
    p = run_cli("cluster", d, check_rc=1)
    assert "0 frames written, 16 skipped" in p.stderr and "2 frames failed" in p.stderr
    p = run_cli("eval", d, "--flow-key", FLOW, "--quiet", check_rc=1)
    assert f"frame {keys2[3]}: dataset 'flow' has" not in p.stderr
    assert f"FAILED {d / 'scene_002.h5'} frame {keys2[3]}" in p.stderr


def test_unopenable_scene_in_worker_is_reported(data, tmp_path):
    """A file that breaks after planning (truncated): that scene fails, the others finish."""
    d = copy(data, tmp_path / "d")
    scene = d / "scene_001.h5"
    cmd = rvloss_cmd("cluster", d, "--quiet")
    # Truncate while the run starts: plan() may or may not see it; either way it is reported.
    raw = scene.read_bytes()
    scene.write_bytes(raw[: len(raw) // 3])
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300, check=False)
    assert p.returncode == 1
    assert f"FAILED {scene}" in p.stderr
    assert "12 frames written" in p.stderr
    assert temp_files(d) == []


def test_usage_errors(data, tmp_path):
    assert (
        run_cli("cluster", tmp_path / "missing", check_rc=2)
        .stderr.strip()
        .endswith("is not a folder")
    )
    assert "no scene 'nope'" in run_cli("cluster", data, "--scenes", "nope", check_rc=2).stderr
    run_cli("cluster", data, "--workers", "0", check_rc=2)
    run_cli("refine", data, check_rc=2)  # --flow-key is required
    run_cli("refine", data, "--flow-key", FLOW, "--voting-step", "0", check_rc=2)
    run_cli("eval", data, "--flow-key", FLOW, "--json", tmp_path / "no" / "x.json", check_rc=2)
    run_cli("cluster", data, "--workers", "2", "--ray", check_rc=2)


def test_scenes_option_and_quiet(data, tmp_path):
    d = copy(data, tmp_path / "d")
    p = run_cli("cluster", d, "--scenes", "scene_002", "scene_000.h5", "--quiet")
    assert "frames/s" not in p.stderr and "12 frames written" in p.stderr
    with h5py.File(d / "scene_001.h5", "r") as f:
        assert all("cluster" not in f[k] for k in f)
    p = run_cli("cluster", d)
    assert "frames/s" in p.stderr and "6 frames written" in p.stderr


def test_eval_without_predictions_reports_frames(data, tmp_path):
    d = copy(data, tmp_path / "d")
    p = run_cli("eval", d, "--flow-key", "no_such_flow", "--quiet", check_rc=1)
    assert "0 frames evaluated, 18 frames without ground truth or 'no_such_flow'" in p.stderr
    assert "no frame was evaluated" in p.stderr


def test_eval_predictions_on_some_frames_only(reference, tmp_path):
    """A prediction stored on some frames only (an evaluation index): those are evaluated."""
    d = copy(reference, tmp_path / "d")
    for path in scene_files(d):
        with h5py.File(path, "r+") as f:
            del f[layout.frame_keys(f)[0]][FLOW]
    out = tmp_path / "m.json"
    p = run_cli("eval", d, "--flow-key", FLOW, "--json", out, "--quiet")
    assert "12 frames evaluated, 6 frames without ground truth or" in p.stderr
    rep = json.loads(out.read_text())
    assert {k: r["frames"] for k, r in rep["results"].items()} == {
        FLOW: 12,
        **dict.fromkeys(OUTPUTS, 12),
    }
    # Exactly those frames, pooled (the official evaluator's parity is tested above).
    for key in (FLOW, *OUTPUTS):
        acc = rvloss.metrics.Accumulator()
        for f in _official_frames(scene_files(d), key):
            acc.add(f["pc"], f["pred"], f["gt"], f["classes"])
        want = _flatten(acc.report())
        got = _flatten({k: v for k, v in rep["results"][key].items() if k != "frames"})
        for k, v in want.items():
            assert (math.isnan(v) and math.isnan(got[k])) or abs(v - got[k]) <= 1e-6, (key, k)


def test_console_script_installed():
    import shutil
    import sys

    exe = Path(sys.executable).parent / "rvloss"
    assert exe.exists() or shutil.which("rvloss"), "the rvloss console script is not installed"
    p = subprocess.run(
        [str(exe) if exe.exists() else "rvloss", "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert p.returncode == 0 and "cluster" in p.stdout and "refine" in p.stdout


# --- building blocks ---------------------------------------------------------------------------


def test_scene_update_is_all_or_nothing(data, tmp_path):
    d = copy(data, tmp_path / "d")
    path = scene_files(d)[0]
    before = path.read_bytes()
    with pytest.raises(RuntimeError, match="boom"), atomic.SceneUpdate(path) as f:
        f[layout.frame_keys(f)[0]].create_dataset("x", data=np.zeros(3))
        raise RuntimeError("boom")
    assert path.read_bytes() == before and temp_files(d) == []
    # Changed by someone else meanwhile: refused, nothing swapped.
    up = atomic.SceneUpdate(path)
    with pytest.raises(RuntimeError, match="changed by someone else"), up as f:
        f[layout.frame_keys(f)[0]].create_dataset("x", data=np.zeros(3))
        time.sleep(0.01)
        with open(path, "ab") as g:
            g.write(b"")
        os.utime(path, ns=(1, 1))
        up.commit()
    assert temp_files(d) == []
    up = atomic.SceneUpdate(path)
    with up as f:
        f[layout.frame_keys(f)[0]].create_dataset("x", data=np.arange(3.0))
        up.commit()
    with h5py.File(path, "r") as f:
        assert f[layout.frame_keys(f)[0]]["x"][()].tolist() == [0.0, 1.0, 2.0]
    # A stale copy of an interrupted run (its process is gone) is removed by the next update
    # of the scene; this process's own copies are not stale.
    gone = subprocess.Popen(["true"])
    gone.wait()
    live = atomic.temp_name(path)
    stale = live.with_name(live.name.replace(f"-{os.getpid()}-", f"-{gone.pid}-"))
    stale.write_bytes(b"partial")
    live.write_bytes(b"live")
    assert atomic.stale_temps(path) == [stale]
    live.unlink()
    with atomic.SceneUpdate(path):
        pass
    assert not stale.exists()
    assert layout.list_scenes(d) == scene_files(d)  # temporary names are never scenes


def test_layout_reader_rejects_bad_frames(tmp_path):
    with h5py.File(tmp_path / "x.h5", "w") as f:
        g = f.create_group("1")
        g.create_dataset("lidar", data=np.zeros((4, 2), np.float32))
        g.create_dataset("ground_mask", data=np.array([0, 1, 2, 0], np.uint8))
        g.create_dataset("pose", data=np.diag([2.0, 1, 1, 1]).astype(np.float32))
        g.create_dataset("lidar4", data=np.ones((4, 4), np.float32))
        g.create_dataset("gm8", data=np.array([0, 1, 1, 0], np.uint8))
        f.create_group("notes")
    with h5py.File(tmp_path / "x.h5", "r") as f:
        assert layout.frame_keys(f) == ["1"]
        g = f["1"]
        with pytest.raises(layout.FrameError, match=r"'lidar' has shape \(4, 2\)"):
            layout.read_points(g, "lidar", "1")
        assert layout.read_points(g, "lidar4", "1").shape == (4, 3)  # extra columns ignored
        with pytest.raises(layout.FrameError, match="values other than 0/1"):
            layout.read_mask(g, "ground_mask", "1", 4)
        assert layout.read_mask(g, "gm8", "1", 4).tolist() == [False, True, True, False]
        with pytest.raises(layout.FrameError, match="not a rigid transform"):
            layout.read_pose(g, "1")
        with pytest.raises(layout.FrameError, match="'missing' is missing"):
            layout.read_points(g, "missing", "1")


def test_progress_bar_lines():
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    s = Tty()
    p = Progress(10, "rvloss cluster", stream=s)
    p.update(4)
    p.message("FAILED x")
    p.update(6, failed=1)
    p.close()
    text = s.getvalue()
    assert "\r\033[K" in text and "FAILED x\n" in text
    assert "10/10 frames (100%, 1 failed)" in text and "frames/s" in text and "left" in text
    log = io.StringIO()
    p = Progress(3, "rvloss eval", stream=log, log_interval=1e9)
    for _ in range(3):
        p.update()
    p.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and lines[-1].startswith("rvloss eval [") and "3/3" in lines[-1]
    q = io.StringIO()
    p = Progress(3, "x", stream=q, quiet=True)
    p.update(3)
    p.message("m")
    p.close()
    assert q.getvalue() == "m\n"
