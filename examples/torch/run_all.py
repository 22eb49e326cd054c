"""Reproduces docs/training.md's table from scratch: writes the synthetic training and
held-out scenes, clusters the training scenes with ``rvloss cluster``, trains the network of
model.py once per loss (same data, steps, seed), evaluates every checkpoint and the zero flow on
the held-out scenes and on the av2-demo pair, and prints the table (also written to
``OUT/table.md``) and the training curves (``OUT/curves.png``, or ``--png``).

    python examples/torch/run_all.py --out build/training                # main rows
    python examples/torch/run_all.py --out build/training --rows all     # + the ablation rows

Resumable: data, clusters, checkpoints and evaluations already in OUT are kept (``--fresh``
starts over; ``--table-only`` only reprints the table and redraws the curves of the rows OUT
holds). The av2-demo data is CC BY-NC-SA: it is written under OUT only, at run time.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from losses import LOSSES
from rvloss.datasets import synthetic

MAIN_ROWS = ("zero", "chamfer", "rvloss", "supervised")
ALL_ROWS = ("zero", *LOSSES)
LABELS = {
    "zero": "zero flow (floor)",
    "chamfer": "(a) Chamfer, bidirectional",
    "rvloss": "(b) RVLoss rigid + free, bidirectional",
    "rvloss_rigid": "(c) RVLoss rigid only",
    "rvloss_free": "(c) RVLoss free-form only",
    "rvloss_forward": "(c) RVLoss one direction",
    "rvloss_consistency_se2": "(d) RVLoss consistency + se2",
    "supervised": "supervised (ceiling)",
}
#: Seeds of the first training and held-out scene (the others follow).
TRAIN_SEED, VAL_SEED = 100, 900


def default_av2() -> Path:
    return HERE.parents[1].parent / "shared" / "data" / "av2-demo"


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="working folder (data, runs, table)")
    ap.add_argument(
        "--rows",
        nargs="+",
        default=["main"],
        help="'main' (zero, chamfer, rvloss, supervised), 'all', or row names "
        f"({', '.join(ALL_ROWS)})",
    )
    ap.add_argument("--train-scenes", type=int, default=24)
    ap.add_argument("--val-scenes", type=int, default=6)
    ap.add_argument("--frames", type=int, default=11, help="frames per scene")
    ap.add_argument(
        "--max-yaw-rate",
        type=float,
        default=0.6,
        help="largest |yaw rate| of the turning vehicles, half of the moving ones (rad/s; "
        "SceneSpec.max_yaw_rate)",
    )
    ap.add_argument("--steps", type=int, default=1200)
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--val-every", type=int, default=100)
    ap.add_argument("--val-pairs", type=int, default=20)
    ap.add_argument("--workers", type=int, default=1, help="DataLoader workers of train.py")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    ap.add_argument("--loss-threads", type=int, default=0, help="rvloss threads (0: all cores)")
    ap.add_argument("--av2", default=str(default_av2()), help="av2-demo folder ('' to skip)")
    ap.add_argument("--png", help="write the curves here (default OUT/curves.png)")
    ap.add_argument("--fresh", action="store_true", help="delete OUT's data and runs first")
    ap.add_argument(
        "--table-only",
        action="store_true",
        help="only the table and curves of the rows already evaluated in OUT",
    )
    args = ap.parse_args(argv)
    rows: list[str] = []
    for r in args.rows:
        add = MAIN_ROWS if r == "main" else ALL_ROWS if r == "all" else (r,)
        for a in add:
            if a not in ALL_ROWS:
                ap.error(f"--rows: unknown row {a!r} (rows: main, all, {', '.join(ALL_ROWS)})")
            if a not in rows:
                rows.append(a)
    args.rows = rows
    for name in ("train_scenes", "val_scenes", "steps", "batch_size"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')}: must be >= 1")
    if args.frames < 2:
        ap.error("--frames: must be >= 2")
    return args


def _spec(args, seed: int) -> synthetic.SceneSpec:
    return synthetic.SceneSpec(
        seed=seed,
        frames=args.frames,
        num_pedestrians=4,
        turning_fraction=0.5,
        max_yaw_rate=args.max_yaw_rate,
    )


def write_split(folder: Path, scenes: int, spec: synthetic.SceneSpec) -> None:
    """The split's scenes, written into a temporary folder renamed into place at the end."""
    if (folder / ".complete").exists():
        return
    tmp = folder.with_name(folder.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    synthetic.write_dataset(tmp, scenes, spec, predicted=())
    (tmp / ".complete").write_text(json.dumps(spec.__dict__, default=str))
    shutil.rmtree(folder, ignore_errors=True)
    os.replace(tmp, folder)


def run(cmd: list[str]) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def prepare_data(args, out: Path) -> dict[str, Path]:
    data = out / "data"
    t = time.perf_counter()
    write_split(data / "train", args.train_scenes, _spec(args, TRAIN_SEED))
    write_split(data / "val", args.val_scenes, _spec(args, VAL_SEED))
    splits = {"train": data / "train", "val": data / "val"}
    if args.av2:
        av2 = data / "av2"
        if not (av2 / "av2-demo.h5").exists():
            av2.mkdir(parents=True, exist_ok=True)
            tmp = av2 / ".av2-demo.h5.partial"
            synthetic.write_av2_demo_scene(tmp, args.av2)
            os.replace(tmp, av2 / "av2-demo.h5")
        splits["av2"] = av2
    print(f"data ready in {time.perf_counter() - t:.1f} s", flush=True)
    t = time.perf_counter()
    run([sys.executable, "-m", "rvloss", "cluster", str(data / "train"), "--quiet"])
    print(f"clusters ready in {time.perf_counter() - t:.1f} s", flush=True)
    return splits


def train_row(args, name: str, splits: dict, runs: Path) -> None:
    d = runs / name
    if name != "zero" and not (d / "model.pt").exists():
        cmd = [
            sys.executable,
            str(HERE / "train.py"),
            "--data",
            str(splits["train"]),
            "--val",
            str(splits["val"]),
            "--loss",
            name,
            "--steps",
            str(args.steps),
            "--batch-size",
            str(args.batch_size),
            "--lr",
            str(args.lr),
            "--seed",
            str(args.seed),
            "--val-every",
            str(args.val_every),
            "--val-pairs",
            str(args.val_pairs),
            "--workers",
            str(args.workers),
            "--threads",
            str(args.threads),
            "--loss-threads",
            str(args.loss_threads),
            "--out",
            str(d),
        ]
        run(cmd)
    model = ["--zero"] if name == "zero" else ["--checkpoint", str(d / "model.pt")]
    for split in ("val", "av2"):
        if split in splits and not (d / f"eval_{split}.json").exists():
            run(
                [
                    sys.executable,
                    str(HERE / "evaluate.py"),
                    *model,
                    "--data",
                    str(splits[split]),
                    "--threads",
                    str(args.threads),
                    "--json",
                    str(d / f"eval_{split}.json"),
                ]
            )


def _fmt(v, scale=1.0) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * scale:.3f}"


def table(rows: list[str], runs: Path) -> str:
    head = (
        "| loss | dyn. mean | CAR | OTHER_VEH. | PED. | EPE FD | EPE FS | EPE BS | "
        "av2 dyn. mean | av2 EPE FD | av2 EPE BS | train wall s | train CPU s |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name in rows:
        d = runs / name
        val = json.loads((d / "eval_val.json").read_text())["summary"]
        av2p = d / "eval_av2.json"
        av2 = json.loads(av2p.read_text())["summary"] if av2p.exists() else {}
        secs = cpu = "-"
        if (d / "log.jsonl").exists():
            recs = [json.loads(x) for x in (d / "log.jsonl").read_text().splitlines()]
            steps = [r for r in recs if "loss" in r]
            secs = f"{sum(s['t_data'] + s['t_net'] + s['t_loss'] for s in steps):.0f}"
            if steps and all("cpu_net" in s for s in steps):
                cpu = f"{sum(s['cpu_net'] + s['cpu_loss'] for s in steps):.0f}"
        lines.append(
            f"| {LABELS[name]} | {_fmt(val['dynamic_mean'])} | {_fmt(val['dynamic_CAR'])} | "
            f"{_fmt(val['dynamic_OTHER_VEHICLES'])} | {_fmt(val['dynamic_PEDESTRIAN'])} | "
            f"{_fmt(val['epe_foreground_dynamic'])} | {_fmt(val['epe_foreground_static'])} | "
            f"{_fmt(val['epe_background_static'])} | {_fmt(av2.get('dynamic_mean'))} | "
            f"{_fmt(av2.get('epe_foreground_dynamic'))} | "
            f"{_fmt(av2.get('epe_background_static'))} | {secs} | {cpu} |"
        )
    return "\n".join(lines)


def plot(rows: list[str], runs: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    for name in rows:
        log = runs / name / "log.jsonl"
        if name == "zero":
            v = json.loads((runs / name / "eval_val.json").read_text())["summary"]
            ax1.axhline(v["dynamic_mean"], color="grey", ls="--", lw=1, label=LABELS[name])
            continue
        recs = [json.loads(x) for x in log.read_text().splitlines()]
        steps = [r["step"] for r in recs if "loss" in r]
        loss = [r["loss"] for r in recs if "loss" in r]
        w = max(1, len(loss) // 40)  # running mean over 1/40 of the run
        smooth = [
            sum(loss[max(0, i - w + 1) : i + 1]) / len(loss[max(0, i - w + 1) : i + 1])
            for i in range(len(loss))
        ]
        ax0.plot(steps, [s / smooth[0] for s in smooth], label=LABELS[name])
        vs = [(r["step"], r["val"]["dynamic_mean"]) for r in recs if "val" in r]
        ax1.plot([s for s, _ in vs], [v for _, v in vs], marker=".", label=LABELS[name])
    ax0.set_yscale("log")
    ax0.set_xlabel("step")
    ax0.set_ylabel("training loss / its first value (running mean)")
    ax1.set_xlabel("step")
    ax1.set_ylabel("held-out dynamic bucket-normalised mean EPE")
    ax1.legend(fontsize=7)
    ax0.legend(fontsize=7)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name("." + png.name + ".partial.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, png)


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    if args.fresh:
        shutil.rmtree(out / "data", ignore_errors=True)
        shutil.rmtree(out / "runs", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    runs = out / "runs"
    if args.table_only:
        args.rows = [r for r in args.rows if (runs / r / "eval_val.json").exists()]
        if not args.rows:
            print(f"run_all: no evaluated rows in {runs}", file=sys.stderr)
            return 1
    else:
        splits = prepare_data(args, out)
        for name in args.rows:
            t = time.perf_counter()
            train_row(args, name, splits, runs)
            print(f"row {name} done in {time.perf_counter() - t:.0f} s", flush=True)
    text = table(args.rows, runs)
    (out / "table.md").write_text(text + "\n")
    print(text)
    plot(args.rows, runs, Path(args.png) if args.png else out / "curves.png")
    print(f"run_all: {time.perf_counter() - started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
