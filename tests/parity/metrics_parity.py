#!/usr/bin/env python3
"""Parity of rvloss::metrics (tests/tools/metrics_dump) with the official AV2 scene flow
evaluator, the Python package `bucketed-scene-flow-eval` (BucketedEPEEvaluator and
ThreeWayEPEEvaluator with the Argoverse 2 category map and meta categories).

Cases: the av2-demo pair (estimate0 vs flow0, all points and non-ground points), random
synthetic frames, an empty-bucket case, a no-dynamic-points case, points on the radius and speed
bucket edges, and a multi-frame accumulation. Every value must agree to 1e-4 (NaN with NaN).

Exit code 77 (ctest SKIP_RETURN_CODE) when the package cannot be imported; av2-demo cases are
left out with a message when the data folder is absent.

  metrics_parity.py --driver build/tests/metrics_dump [--shared ../shared] [--work DIR]
"""

import argparse
import contextlib
import io
import json
import math
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

SKIP = 77
TOL = 1e-4
CLASSES = ["CAR", "OTHER_VEHICLES", "PEDESTRIAN", "WHEELED_VRU", "BACKGROUND"]


def import_official():
    try:
        from bucketed_scene_flow_eval.datasets.argoverse2.argoverse_scene_flow import CATEGORY_MAP
        from bucketed_scene_flow_eval.datasets.argoverse2.av2_metacategories import (
            BUCKETED_METACATAGORIES,
            THREEWAY_EPE_METACATAGORIES,
        )
        from bucketed_scene_flow_eval.datastructures import (
            SE3,
            EgoLidarFlow,
            PointCloud,
            PoseInfo,
            RGBFrameLookup,
            SupervisedPointCloudFrame,
            TimeSyncedSceneFlowFrame,
        )
        from bucketed_scene_flow_eval.eval import BucketedEPEEvaluator, ThreeWayEPEEvaluator
    except Exception as e:  # ImportError, or a missing shared library of a dependency
        return None, f"{type(e).__name__}: {e}"
    return dict(
        CATEGORY_MAP=CATEGORY_MAP,
        BUCKETED=BUCKETED_METACATAGORIES,
        THREEWAY=THREEWAY_EPE_METACATAGORIES,
        SE3=SE3,
        EgoLidarFlow=EgoLidarFlow,
        PointCloud=PointCloud,
        PoseInfo=PoseInfo,
        RGBFrameLookup=RGBFrameLookup,
        SupervisedPointCloudFrame=SupervisedPointCloudFrame,
        TimeSyncedSceneFlowFrame=TimeSyncedSceneFlowFrame,
        BucketedEPEEvaluator=BucketedEPEEvaluator,
        ThreeWayEPEEvaluator=ThreeWayEPEEvaluator,
    ), None


def official_metrics(o, frames, out_dir):
    """Runs both official evaluators through their public eval() on `frames` (list of dicts
    pc, pred, gt, classes, valid) and returns the report in rvloss's JSON layout."""
    bucketed = o["BucketedEPEEvaluator"](
        class_id_to_name=o["CATEGORY_MAP"],
        meta_class_lookup=o["BUCKETED"],
        output_path=Path(out_dir) / "bucketed",
    )
    threeway = o["ThreeWayEPEEvaluator"](
        class_id_to_name=o["CATEGORY_MAP"],
        meta_class_lookup=o["THREEWAY"],
        output_path=Path(out_dir) / "threeway",
    )
    identity = o["PoseInfo"](o["SE3"].identity(), o["SE3"].identity())
    for i, f in enumerate(frames):
        pc = o["SupervisedPointCloudFrame"](
            full_pc=o["PointCloud"](f["pc"]),
            pose=identity,
            mask=f["valid"],
            full_pc_classes=f["classes"].astype(np.int8),
        )
        gt = o["TimeSyncedSceneFlowFrame"](
            pc=pc,
            auxillary_pc=None,
            rgbs=o["RGBFrameLookup"].empty(),
            log_id="parity",
            log_idx=i,
            log_timestamp=i,
            flow=o["EgoLidarFlow"](full_flow=f["gt"], mask=f["valid"]),
        )
        for ev in (bucketed, threeway):
            ev.eval(o["EgoLidarFlow"](full_flow=f["pred"], mask=f["valid"].copy()), gt)
    b = bucketed.compute_results()
    t = threeway.compute_results()
    fd, fs, bs = t["FOREGROUND"][1], t["FOREGROUND"][0], t["BACKGROUND"][0]
    with np.errstate(all="ignore"):
        mean_dynamic = (
            float(np.nanmean([b[c][1] for c in CLASSES]))
            if any(not math.isnan(b[c][1]) for c in CLASSES)
            else math.nan
        )
    return {
        "three_way": {
            "foreground_dynamic": fd,
            "foreground_static": fs,
            "background_static": bs,
            "mean": (fd + fs + bs) / 3,
        },
        "bucketed": {
            **{c: {"static": b[c][0], "dynamic": b[c][1]} for c in CLASSES},
            "mean_dynamic": mean_dynamic,
        },
    }


def flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flatten(v, prefix + k + "."))
        else:
            out[prefix + k] = math.nan if v is None else float(v)
    return out


def write_frame(d, f):
    d.mkdir(parents=True, exist_ok=True)
    np.save(d / "pc.npy", f["pc"].astype(np.float32))
    np.save(d / "pred.npy", f["pred"].astype(np.float32))
    np.save(d / "gt.npy", f["gt"].astype(np.float32))
    np.save(d / "classes.npy", f["classes"].astype(np.int32))
    np.save(d / "valid.npy", f["valid"].astype(bool))


def frame(pc, pred, gt, classes, valid=None):
    n = len(pc)
    return dict(
        pc=np.asarray(pc, np.float32).reshape(n, 3),
        pred=np.asarray(pred, np.float32).reshape(n, 3),
        gt=np.asarray(gt, np.float32).reshape(n, 3),
        classes=np.asarray(classes, np.int32).reshape(n),
        valid=np.ones(n, bool) if valid is None else np.asarray(valid, bool),
    )


def random_frame(rng, n, speed_max=3.0, classes=None):
    pc = rng.uniform(-50, 50, (n, 3))
    pc[:, 2] = rng.uniform(-2, 4, n)
    cls = rng.integers(-1, 30, n) if classes is None else rng.choice(classes, n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    speed = rng.uniform(0, speed_max, n) * (rng.uniform(size=n) < 0.6)
    gt = direction * speed[:, None]
    pred = gt + rng.normal(scale=0.1, size=(n, 3))
    return frame(pc, pred, gt, cls)


def cases(shared, rng):
    out = []
    demo = Path(shared) / "data" / "av2-demo"
    if (demo / "pc0.npy").exists():
        pc, gt = np.load(demo / "pc0.npy"), np.load(demo / "flow0.npy")
        est, cls = np.load(demo / "estimate0.npy"), np.load(demo / "class0.npy")
        ground = np.load(demo / "ground0.npy").astype(bool)
        out.append(("av2-demo estimate0, all points", [frame(pc, est, gt, cls)]))
        out.append(("av2-demo estimate0, non-ground", [frame(pc, est, gt, cls, ~ground)]))
        out.append(
            ("av2-demo zero flow, non-ground", [frame(pc, np.zeros_like(gt), gt, cls, ~ground)])
        )
    else:
        print(f"metrics_parity: {demo} not found, av2-demo cases left out")
    out.append(("random 2000 points", [random_frame(rng, 2000)]))
    out.append(
        (
            "random 3 frames (accumulation)",
            [random_frame(rng, 500), random_frame(rng, 1500, 1.0), random_frame(rng, 50)],
        )
    )
    # Only cars and background, speeds in a narrow band: most buckets and classes empty.
    f = random_frame(rng, 300, classes=[18, -1])
    f["gt"][:, :] = 0
    f["gt"][:150, 0] = rng.uniform(0.5, 0.6, 150)
    f["pred"] = f["gt"] + rng.normal(scale=0.05, size=(300, 3)).astype(np.float32)
    out.append(("empty buckets and classes", [f]))
    f = random_frame(rng, 400)
    f["gt"][:] = 0
    out.append(("no dynamic points", [f]))
    # Radius and bucket edges (float32): |x| or |y| exactly 35, speeds at bucket edges.
    edge_speeds = np.array([0.0, 0.04, 0.05, 0.08, 0.5, 1.0, 1.96, 2.0, 2.04], np.float32)
    pts, gts, cls = [], [], []
    for s in edge_speeds:
        for p in ([35, 0, 0], [0, -35, 1], [34.99, 34.99, 0], [-20, 10, 0]):
            for c in (18, -1, 16, 20):
                pts.append(p)
                gts.append([s, 0, 0])
                cls.append(c)
    pts, gts = np.array(pts, np.float32), np.array(gts, np.float32)
    out.append(
        (
            "radius and speed-bucket edges",
            [frame(pts, gts + rng.normal(scale=0.03, size=gts.shape), gts, cls)],
        )
    )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--driver", required=True)
    ap.add_argument("--shared", default=str(Path(__file__).resolve().parents[3] / "shared"))
    ap.add_argument("--work", default=None)
    args = ap.parse_args()

    official, why = import_official()
    if official is None:
        print(
            "SKIP: the official package bucketed_scene_flow_eval cannot be imported "
            f"({why}). Its eval module imports bucketed_scene_flow_eval.datastructures, which "
            "imports open3d and cv2; install them with RVLOSS_SETUP_OFFICIAL_EVAL=1 "
            "scripts/setup.sh (see docs/metrics.md)."
        )
        return SKIP

    work = Path(args.work or tempfile.mkdtemp(prefix="metrics_parity_"))
    rng = np.random.default_rng(20260)
    failures = 0
    worst = 0.0
    for i, (name, frames) in enumerate(cases(args.shared, rng)):
        case_dir = work / f"case{i}"
        dirs = []
        for j, f in enumerate(frames):
            write_frame(case_dir / f"frame{j}", f)
            dirs.append(str(case_dir / f"frame{j}"))
        out = case_dir / "rvloss.json"
        subprocess.run([args.driver, str(out), *dirs], check=True)
        ours = flatten(json.loads(out.read_text()))
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ref = flatten(official_metrics(official, frames, case_dir / "official"))
        bad = []
        for k, r in ref.items():
            v = ours[k]
            if math.isnan(r) or math.isnan(v):
                if not (math.isnan(r) and math.isnan(v)):
                    bad.append(f"{k}: rvloss {v} official {r}")
                continue
            worst = max(worst, abs(v - r))
            if abs(v - r) > TOL:
                bad.append(f"{k}: rvloss {v:.8f} official {r:.8f}")
        status = "ok" if not bad else "FAIL"
        print(
            f"[{status}] {name}: mean_dynamic rvloss {ours['bucketed.mean_dynamic']:.6f} "
            f"official {ref['bucketed.mean_dynamic']:.6f}, three-way mean "
            f"{ours['three_way.mean']:.6f} / {ref['three_way.mean']:.6f}"
        )
        for b in bad:
            print("    " + b)
        failures += bool(bad)
    print(
        f"metrics_parity: {failures} failing case(s); largest difference {worst:.2e} "
        f"(tolerance {TOL})"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
