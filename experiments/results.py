#!/usr/bin/env python3
"""Regenerates docs/results.md: the paper's "RVLoss as offline flow refinement" and "Ablation of
k" tables reproduced with rvloss::refine() on the av2-demo pair and on synthetic scenes, plus the
pictures of one scene. Every number written is computed here from the outputs of the build's
tools; the metrics (rvloss::metrics, tests/metrics_dump) are also recomputed by an independent
numpy implementation of the official AV2 definitions (below) and must match.

  python3 experiments/results.py --build build/release --shared ../shared [--out docs/results.md]

Needs the build's tests/rvloss_dump, hdbscan_dump, metrics_dump, scene_dump, png_frame and
cluster_report, numpy, and the av2-demo folder. The "Beyond the paper" and "Why the static
error rises on av2-demo" sections come from experiments/results_beyond.py.
"""

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import results_beyond as beyond

ROOT = Path(__file__).resolve().parents[1]
CLASSES = ["CAR", "OTHER_VEHICLES", "PEDESTRIAN", "WHEELED_VRU", "BACKGROUND"]
KS = [3, 5, 10, 20]
SEEDS = [1, 2, 3]
BUCKET_OF = {18: "CAR", -1: "BACKGROUND"}
BUCKET_OF.update({c: "OTHER_VEHICLES" for c in (1, 5, 6, 10, 17, 19, 24, 25, 26)})
BUCKET_OF.update({c: "PEDESTRIAN" for c in (15, 16, 22, 27)})
BUCKET_OF.update({c: "WHEELED_VRU" for c in (2, 3, 13, 14, 28, 29)})


def numpy_metrics(pc, pred, gt, classes, valid):
    """Official AV2 definitions, written independently of the C++ (one frame): L-inf radius
    < 35 m, 51 speed buckets linspace(0, 2, 51) + inf, buckets normalized by mean speed,
    three-way with threshold 0.05 over the four object buckets."""
    pc, pred, gt = (np.asarray(a, np.float32)[valid] for a in (pc, pred, gt))
    classes = np.asarray(classes)[valid]
    epe = np.linalg.norm(gt - pred, axis=1).astype(np.float64)
    speed = np.linalg.norm(gt, axis=1).astype(np.float64)
    near = np.max(np.abs(pc[:, :2]), axis=1) < 35.0
    names = np.array([BUCKET_OF.get(int(c), "NONE") for c in classes])
    edges = np.concatenate([np.linspace(0, 2.0, 51), [np.inf]])
    idx = np.searchsorted(edges, speed, side="right") - 1
    out = {"bucketed": {}}
    dyn = []
    for name in CLASSES:
        m = near & (names == name)
        static = epe[m & (idx == 0)].mean() if np.any(m & (idx == 0)) else math.nan
        vals = [
            epe[m & (idx == j)].mean() / speed[m & (idx == j)].mean()
            for j in range(1, 51)
            if np.any(m & (idx == j))
        ]
        d = float(np.mean(vals)) if vals else math.nan
        out["bucketed"][name] = {"static": static, "dynamic": d}
        dyn.append(d)
    dyn = [d for d in dyn if not math.isnan(d)]
    out["bucketed"]["mean_dynamic"] = float(np.mean(dyn)) if dyn else math.nan
    fg = near & np.isin(names, CLASSES[:4])
    bg = near & (names == "BACKGROUND")
    moving = speed >= 0.05
    mean = lambda m: float(epe[m].mean()) if np.any(m) else math.nan  # noqa: E731
    fd, fs, bs = mean(fg & moving), mean(fg & ~moving), mean(bg & ~moving)
    out["three_way"] = {
        "foreground_dynamic": fd,
        "foreground_static": fs,
        "background_static": bs,
        "mean": (fd + fs + bs) / 3,
    }
    return out


def close(a, b, tol=1e-5):
    for k, v in a.items():
        w = b[k]
        if isinstance(v, dict):
            if not close(v, w, tol):
                return False
            continue
        v = math.nan if v is None else v
        w = math.nan if w is None else w
        if math.isnan(v) or math.isnan(w):
            if not (math.isnan(v) and math.isnan(w)):
                return False
        elif abs(v - w) > tol:
            return False
    return True


class Runner:
    """Refines frame folders laid out like av2-demo (pc0 pc1 FLOW flow0 class0 .npy, optional
    ground0 ground1 and labels0) as one call of rvloss::refine() per frame: float clouds without
    the ground rows, clusters from labels0.npy or else HDBSCAN with OpenSceneFlow's settings
    (tests/hdbscan_dump), rvloss::refine() (tests/rvloss_dump refine --float), outputs with the
    ground rows 0, and the AV2 metrics of the input and refined flows pooled over the frames
    (tests/metrics_dump), checked against numpy."""

    def __init__(self, build, work):
        self.tests = build / "tests"
        self.scene = self.tests / "scene_dump"
        for t in (
            "rvloss_dump",
            "hdbscan_dump",
            "metrics_dump",
            "scene_dump",
            "png_frame",
            "cluster_report",
        ):
            if not (self.tests / t).exists():
                sys.exit(f"results.py: {self.tests / t} not found (build the tests first)")
        self.work = work
        self.checked = 0

    def refine_one(self, frame, flow_name, out, extra=(), threads=None):
        """Refines one frame into out/rigid.npy and out/free.npy (float32, all rows of pc0);
        returns the rvloss_dump line (refine_s, se2_s)."""
        inp = out / "in"
        inp.mkdir(parents=True, exist_ok=True)
        pc0, pc1 = np.load(frame / "pc0.npy"), np.load(frame / "pc1.npy")
        keep0, keep1 = np.ones(len(pc0), bool), np.ones(len(pc1), bool)
        if (frame / "ground0.npy").exists():
            keep0 = ~np.load(frame / "ground0.npy").astype(bool)
            keep1 = ~np.load(frame / "ground1.npy").astype(bool)
        flow = np.load(frame / f"{flow_name}.npy")
        np.save(inp / "P0.npy", pc0[keep0].astype(np.float32))
        np.save(inp / "P1.npy", pc1[keep1].astype(np.float32))
        np.save(inp / "F0.npy", flow[keep0].astype(np.float32))
        if (frame / "labels0.npy").exists():
            np.save(inp / "c0.npy", np.load(frame / "labels0.npy")[keep0].astype(np.int32))
        elif not (inp / "c0.npy").exists():
            subprocess.run(
                [str(self.tests / "hdbscan_dump"), str(inp / "P0.npy"), str(inp / "c0.npy"),
                 "--preset", "opensceneflow"],
                check=True, stdout=subprocess.DEVNULL,
            )  # fmt: skip
        cmd = [str(self.tests / "rvloss_dump"), "refine", str(inp), str(out), "--float", *extra]
        if threads is not None:
            cmd += ["--threads", str(threads)]
        line = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        for name in ("rigid", "free"):
            full = np.zeros((len(pc0), 3), np.float32)
            full[keep0] = np.load(out / f"{name}.npy").astype(np.float32)
            np.save(out / f"{name}.npy", full)
        return line

    def metrics(self, frames, flows, out):
        """rvloss::metrics of `flows` (one (N, 3) array per frame) pooled over `frames`."""
        dirs = []
        for i, (frame, fl) in enumerate(zip(frames, flows)):
            d = out / f"metrics_{i:04d}"
            d.mkdir(parents=True, exist_ok=True)
            np.save(d / "pc.npy", np.load(frame / "pc0.npy").astype(np.float32))
            np.save(d / "pred.npy", np.asarray(fl, np.float32))
            np.save(d / "gt.npy", np.load(frame / "flow0.npy").astype(np.float32))
            np.save(d / "classes.npy", np.load(frame / "class0.npy").astype(np.int32))
            g = frame / "ground0.npy"
            valid = ~np.load(g).astype(bool) if g.exists() else np.ones(len(fl), bool)
            np.save(d / "valid.npy", valid.astype(np.uint8))
            dirs.append(str(d))
        subprocess.run(
            [str(self.tests / "metrics_dump"), str(out / "metrics.json"), *dirs], check=True
        )
        return json.loads((out / "metrics.json").read_text())

    def refine(self, frame, tag, flow_name, extra=(), png=None):
        return pooled(self, [frame], tag, flow_name, extra, png)


def make_guidance(frame, seed):
    """zero.npy (untrained-like) and half.npy (half-trained-like: 0.7 x ground truth, a
    per-cluster-like bias of 0.05 m along x on every moving point, plus 0.05 m Gaussian noise)."""
    gt = np.load(frame / "flow0.npy")
    rng = np.random.default_rng(seed)
    np.save(frame / "zero.npy", np.zeros_like(gt))
    moving = np.linalg.norm(gt, axis=1) >= 0.05
    half = 0.7 * gt + rng.normal(scale=0.05, size=gt.shape)
    half[moving, 0] += 0.05
    np.save(frame / "half.npy", half.astype(np.float32))


def f3(v):
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.3f}"


def cm(v):
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.2f}"


def row(label, js):
    b, t = js["bucketed"], js["three_way"]
    return (
        f"| {label} | {f3(b['mean_dynamic'])} | "
        + " | ".join(f3(b[c]["dynamic"]) for c in CLASSES[:4])
        + f" | {cm(t['mean'])} | {cm(t['foreground_dynamic'])} | "
        f"{cm(t['foreground_static'])} | {cm(t['background_static'])} |"
    )


HEADER = (
    "| {} | Mean | CAR | O.V. | PED | VRU | 3-way mean (cm) | FD (cm) | FS (cm) | BS (cm) |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def nanget(js, *keys):
    v = js
    for k in keys:
        v = v[k]
    return math.nan if v is None else v


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", default=str(ROOT / "build" / "release"))
    ap.add_argument("--shared", default=str(ROOT.parent / "shared"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "results.md"))
    a = ap.parse_args()
    build, demo = Path(a.build).resolve(), Path(a.shared).resolve() / "data" / "av2-demo"
    if not (demo / "pc0.npy").exists():
        sys.exit(f"results.py: {demo} not found")
    work = build / "results"
    work.mkdir(parents=True, exist_ok=True)
    run = Runner(build, work)

    # Inputs: the real pair (its folder plus generated guidance in a copy) and synthetic scenes.
    real = work / "av2-demo"
    real.mkdir(exist_ok=True)
    for f in demo.glob("*.npy"):
        dst = real / f.name
        if not dst.exists():
            dst.symlink_to(f)
    make_guidance(real, 0)
    scenes = []
    for s in SEEDS:
        d = work / f"scene{s}"
        subprocess.run([str(run.scene), str(d), str(s)], check=True, stdout=subprocess.DEVNULL)
        make_guidance(d, s)
        scenes.append(d)
    turning = []  # every moving vehicle turns, up to 1 rad/s (results_beyond.py)
    for s in SEEDS:
        d = work / f"turning{s}"
        subprocess.run(
            [str(run.scene), str(d), str(s), "1.0"], check=True, stdout=subprocess.DEVNULL
        )
        make_guidance(d, s)
        turning.append(d)

    lines = [
        "# Results",
        "",
        "Generated by `python3 experiments/results.py --build build/release --shared ../shared` "
        "(do not edit by hand). Every number is computed by the script from the outputs of "
        "`rvloss::refine()` (one call per frame: float clouds, ground removed; "
        "`tests/rvloss_dump refine`), and every metric (`rvloss::metrics`) is recomputed from "
        "those outputs by an independent numpy implementation of the official AV2 "
        "definitions, which must agree to 1e-5. Metrics: official AV2 2024/2026 challenge definitions "
        "([metrics.md](metrics.md)); dynamic bucket-normalized EPE (ratio, lower is better) "
        "and three-way EPE in cm. Ground points are removed (av2-demo masks) before "
        "clustering and are not evaluated. Clusters: HDBSCAN with OpenSceneFlow's settings. "
        "Voting step 0.01 m.",
        "",
    ]

    # Table 1: offline refinement of estimate0.
    # The av2-demo figure stays in the build folder: it is drawn from CC BY-NC-SA data.
    js = run.refine(real, "refine_estimate0", "estimate0", png=work / "results_av2_demo.png")
    js_estimate0 = js
    lines += [
        '## 1. RVLoss as offline flow refinement (paper Tab. "RVLoss as offline flow refinement")',
        "",
        "`rvloss::refine()` on ../shared/data/av2-demo (k = 10): the `estimate0.npy` "
        "prediction (ICP-Flow) of the single av2-demo pair, refined.",
        "",
        HEADER.format("flow"),
        row("predicted (estimate0)", js["input"]),
        row("refined rigid", js["rigid"]),
        row("refined free-form", js["free"]),
        "",
    ]
    p, r, f = js["input"]["bucketed"], js["rigid"]["bucketed"], js["free"]["bucketed"]
    claims = []

    def cmp(cls, a, b):
        x, y = nanget(a, cls, "dynamic"), nanget(b, cls, "dynamic")
        if math.isnan(x) or math.isnan(y):
            return None
        return y < x

    for cls, name in [("CAR", "Car"), ("OTHER_VEHICLES", "Other vehicles")]:
        c = cmp(cls, p, r)
        claims.append(
            f"- Paper: the refined rigid flow improves over the predicted flow for "
            f"{name}. Here: "
            + (
                "no dynamic points of this class."
                if c is None
                else ("**agrees**" if c else "**does not agree**")
            )
            + f" ({f3(nanget(p, cls, 'dynamic'))} -> {f3(nanget(r, cls, 'dynamic'))})."
        )
    c = cmp("PEDESTRIAN", p, r)
    claims.append(
        "- Paper: rigid refinement may degrade Pedestrian. Here: "
        + (
            "no pedestrians."
            if c is None
            else (
                "rigid **improves** Pedestrian, so the caveat does not show on this pair"
                if c
                else "rigid **degrades** Pedestrian, as the paper warns"
            )
        )
        + f" ({f3(nanget(p, 'PEDESTRIAN', 'dynamic'))} -> "
        f"{f3(nanget(r, 'PEDESTRIAN', 'dynamic'))})."
    )
    fm, pm, rm = (nanget(x, "mean_dynamic") for x in (f, p, r))
    claims.append(
        "- Paper: the refined free-form flow improves over a weaker prediction (DeFlow) "
        "but not over a strong one (DeltaFlow), with mean about 0.28, and is worse than "
        f"the rigid flow. Here: free-form mean {f3(fm)} vs predicted {f3(pm)} and rigid "
        f"{f3(rm)}: free-form is "
        + ("better" if fm < pm else "worse")
        + " than the prediction and "
        + ("better" if fm < rm else "worse")
        + " than the rigid flow."
    )
    gt0 = np.load(real / "flow0.npy")[~np.load(real / "ground0.npy").astype(bool)]
    n_moving = int(np.sum(np.linalg.norm(gt0, axis=1) >= 0.05))
    claims.append(
        f"- Scope: one frame pair with {n_moving} moving non-ground points, against the "
        "paper's full AV2 val split; the numbers show direction, not statistics."
    )
    lines += claims + [""]

    # Table 2: ablation of k.
    lines += [
        '## 2. Ablation of k (paper Tab. "Ablation of k")',
        "",
        "The paper trains a network with each setting; here the runoff vote refines a fixed "
        "guidance instead (the closest offline analogue), and the table reports the refined "
        '**rigid** flow. "Single stage" is the rigid flow of each cluster\'s stage-1 winner '
        "(the top GRF peak, `rvloss_dump refine --single-stage`, no stage-2 vote). This is *not* "
        "k = 1: with k = 1 the stage-2 vote still re-votes the cluster's points with the one "
        "candidate as guidance, which can move the result (SEMANTICS.md, stage 2). "
        "Guidance: *untrained-like* = zero flow; *half-trained-like* = 0.7 x ground truth "
        "+ 0.05 m bias in x on moving points + 0.05 m Gaussian noise; on av2-demo also "
        "*estimate0*. Synthetic scenes: `rvloss::make_scene` seeds "
        + ", ".join(map(str, SEEDS))
        + " (ground removed, metrics pooled over the scenes).",
        "",
    ]
    summary = []
    variants = [("single stage", ["--single-stage"])] + [(f"k = {k}", ["--k", str(k)]) for k in KS]
    for data_name, frames in [("av2-demo", [real]), ("synthetic", scenes)]:
        guides = [("estimate0", "estimate0")] if data_name == "av2-demo" else []
        guides += [("untrained-like (zero)", "zero"), ("half-trained-like", "half")]
        for gname, flow in guides:
            lines += [f"### {data_name}, guidance {gname}", "", HEADER.format("variant")]
            means = {}
            for vname, extra in variants:
                if len(frames) == 1:
                    js = run.refine(
                        frames[0], f"abl_{data_name}_{flow}_{vname.replace(' ', '')}", flow, extra
                    )
                else:
                    js = pooled(
                        run, frames, f"abl_{data_name}_{flow}_{vname.replace(' ', '')}", flow, extra
                    )
                lines.append(row(vname, js["rigid"]))
                means[vname] = nanget(js, "rigid", "bucketed", "mean_dynamic")
            lines.append(row("(guidance itself)", js["input"]))
            lines.append("")
            lo = min(f3(v) for v in means.values() if not math.isnan(v))
            best = " and ".join(k for k, v in means.items() if f3(v) == lo)
            single = means["single stage"]
            worst_two = max(v for k, v in means.items() if k != "single stage")
            summary.append(
                f"- {data_name}, {gname}: single stage mean {f3(single)}, two-stage "
                f"{f3(min(v for k, v in means.items() if k != 'single stage'))}–{f3(worst_two)}; "
                "single stage is "
                + (
                    "the worst (**agrees**)"
                    if single > worst_two
                    else "not the worst (**does not agree**)"
                )
                + f"; best: {best} ("
                + ("**agrees** with k = 10" if "k = 10" in best else "paper: k = 10")
                + ")."
            )
    lines += (
        [
            "Paper's claims: single stage has the highest mean error, more than 10 p.p. above "
            "the two-stage variants; k = 10 is best. Here:",
            "",
        ]
        + summary
        + [""]
    )

    run.refine(scenes[0], "picture_scene", "half", png=ROOT / "docs" / "results_synthetic.png")
    lines += [
        "## 3. Pictures",
        "",
        f"Bird's-eye view of synthetic scene {SEEDS[0]} (ground removed), 0.2 m per pixel: "
        "half-trained-like guidance, refined rigid, refined free-form, ground truth. Hue = "
        "direction, saturation = magnitude (full at 2 m per frame), grey = static "
        "(< 0.05 m). The same figure for the av2-demo pair (guidance estimate0) is written "
        "to `BUILD/results/results_av2_demo.png`; it is not committed because it is drawn "
        "from the CC BY-NC-SA data.",
        "",
        "![synthetic scene flows](results_synthetic.png)",
        "",
    ]
    me = sys.modules[__name__]
    section, found = beyond.beyond_section(me, run, build, real, scenes, turning)
    lines += section + beyond.timing_section(me, run, build, real, turning)
    lines += beyond.why_static_section(
        me, run, build, real, js_estimate0, found[("av2-demo", "estimate0", beyond.COMBOS[1][0])]
    )
    lines += [
        f"_{run.checked} flow evaluations were recomputed with numpy and matched rvloss::metrics._",
        "",
    ]
    Path(a.out).write_text("\n".join(lines))
    print("\n".join(lines))
    print(f"results.py: wrote {a.out} ({run.checked} evaluations cross-checked with numpy)")


def pooled(run, frames, tag, flow, extra, png=None):
    """Refines `frames` (one: under work/TAG, several: work/TAG/0000, ...) and returns the
    metrics of the input and the refined flows pooled over them, each checked against numpy on
    the concatenated frames (pooled means are exact); `png`: a picture of the first frame."""
    out = run.work / tag
    outs = [out] if len(frames) == 1 else [out / f"{i:04d}" for i in range(len(frames))]
    for f, o in zip(frames, outs):
        run.refine_one(f, flow, o, extra)
    fl = {
        "input": [np.load(f / f"{flow}.npy") for f in frames],
        "rigid": [np.load(o / "rigid.npy") for o in outs],
        "free": [np.load(o / "free.npy") for o in outs],
    }
    js = {k: run.metrics(frames, v, out / k) for k, v in fl.items()}
    pc = np.vstack([np.load(f / "pc0.npy") for f in frames])
    gt = np.vstack([np.load(f / "flow0.npy") for f in frames])
    cls = np.concatenate([np.load(f / "class0.npy") for f in frames])
    valid = np.concatenate(
        [
            ~np.load(f / "ground0.npy").astype(bool)
            if (f / "ground0.npy").exists()
            else np.ones(len(np.load(f / "pc0.npy")), bool)
            for f in frames
        ]
    )
    for k in fl:
        ref = numpy_metrics(pc, np.vstack(fl[k]), gt, cls, valid)
        if not close(ref, js[k]):
            sys.exit(
                f"results.py: numpy and rvloss::metrics disagree on {tag}/{k}:\n{ref}\n{js[k]}"
            )
        run.checked += 1
    if png:
        png_args = [str(png), "0.2", str(frames[0]), flow, str(outs[0] / "rigid.npy")]
        png_args.append(str(outs[0] / "free.npy"))
        subprocess.run([str(run.tests / "png_frame"), *png_args], check=True)
    return js


if __name__ == "__main__":
    main()
