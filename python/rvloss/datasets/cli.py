"""``rvloss cluster|refine|eval DATA_DIR ...`` (also ``python -m rvloss``): whole-dataset tools
for OpenSceneFlow's preprocessed scenes. See docs/datasets.md.

Exit status: 0 when every frame worked, 1 when a frame or scene failed (each is reported with
its file and frame), 2 for bad usage, 130 after Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading

from . import commands

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return v


#: Flags of the schemas' options beyond ``--name-with-dashes``.
ALIASES = {"voting_step": ("--step",)}

#: What the command line adds to an option's schema doc.
NOTES = {
    "voting_step": "--step: the same.",
    "min_samples": "none: unset.",
    "alpha": "OpenSceneFlow passes alpha=1.1, but the hdbscan package's default algorithm "
    "ignores it: the default 1.0 reproduces what their step writes; 1.1 applies it.",
}

#: Options of the schemas that are not flags of their own, and why. ``num_threads`` of both is
#: ``--threads`` (per worker, its default depends on the workers); the loss-only compute options
#: do not change what ``refine`` writes.
NOT_FLAGS = {
    "num_threads": "--threads",
    **{name: "shapes only the loss, not refine" for name in commands.LOSS_ONLY},
}


def _parse_text(row: dict, text: str):
    """The value of schema row ``row`` written as ``text`` on the command line."""
    if row["none_is_unset"] and text.lower() == "none":
        return None
    if row["type"].startswith("int"):
        return int(text)
    if row["type"] == "float":
        return float(text)
    return text


class _Checked:
    """argparse ``type`` of a schema option: the text parsed and checked by
    rvloss.check_options, so that a bad value is reported as the API reports it."""

    def __init__(self, kind: str, preset: str | None, row: dict):
        self.kind, self.preset, self.row = kind, preset, row
        self.__name__ = row["type"]

    def __call__(self, text: str):
        import rvloss

        name = self.row["name"]
        try:
            value = _parse_text(self.row, text)
        except ValueError:
            what = "an integer" if self.row["type"].startswith("int") else "a number"
            raise argparse.ArgumentTypeError(f"{name}: expected {what}, got {text!r}") from None
        try:
            rvloss.check_options(self.kind, preset=self.preset, **{name: value})
        except (TypeError, ValueError) as e:
            raise argparse.ArgumentTypeError(str(e)) from None
        return value


def _text(value) -> str:
    return (
        "none" if value is None else str(value).lower() if isinstance(value, bool) else str(value)
    )


def schema_flags(
    group, kind: str, preset: str | None = None, exclude=NOT_FLAGS
) -> list[argparse.Action]:
    """Declares one flag per option of ``rvloss.options_schema(kind, preset=preset)`` but those
    in ``exclude``: ``--name-with-dashes`` (and its ALIASES), the schema's default, doc and
    checks; a bool is ``--name``/``--no-name``."""
    import rvloss

    actions = []
    for row in rvloss.options_schema(kind, preset=preset):
        name = row["name"]
        if name in exclude:
            continue
        flags = ["--" + name.replace("_", "-"), *ALIASES.get(name, ())]
        help_ = (
            " ".join(t for t in (row["doc"], NOTES.get(name)) if t)
            + f" ({row['requirement']}; default {_text(row['default'])})"
        )
        help_ = help_.replace("%", "%%")
        if row["type"] == "bool":
            a = group.add_argument(
                *flags,
                dest=name,
                action=argparse.BooleanOptionalAction,
                default=row["default"],
                help=help_,
            )
        else:
            choices = row["choices"]
            a = group.add_argument(
                *flags,
                dest=name,
                type=_Checked(kind, preset, row),
                default=row["default"],
                metavar="{" + ",".join(choices) + "}" if choices else name.split("_")[-1].upper(),
                help=help_,
            )
        actions.append(a)
    return actions


def _common(p: argparse.ArgumentParser, writes: bool) -> None:
    p.add_argument("data_dir", metavar="DATA_DIR", help="folder of {scene_id}.h5 files")
    p.add_argument("--scenes", nargs="+", metavar="ID", help="only these scene ids")
    run = p.add_mutually_exclusive_group()
    run.add_argument(
        "--workers",
        type=_positive_int,
        default=1,
        metavar="N",
        help="local worker processes, one scene each at a time (default 1: this process)",
    )
    run.add_argument(
        "--ray",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run one Ray task per scene on the cluster at ADDRESS "
        "(ray.init(address=...)); without ADDRESS a local Ray instance",
    )
    p.add_argument(
        "--threads",
        type=_Checked("compute", None, _row("compute", "num_threads")),
        default=None,
        metavar="T",
        help="threads per worker (default: the cores divided by the workers; 1 per "
        "Ray task; 0 = all cores)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    if writes:
        p.add_argument(
            "--overwrite", action="store_true", help="recompute frames that already have the output"
        )


def _row(kind: str, name: str) -> dict:
    import rvloss

    return next(o for o in rvloss.options_schema(kind) if o["name"] == name)


def _cluster_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("HDBSCAN (OpenSceneFlow's settings by default)")
    schema_flags(g, "hdbscan", commands.CLUSTER_PRESET)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="rvloss",
        description="Whole-dataset tools for OpenSceneFlow's preprocessed scenes "
        "(one {scene_id}.h5 per scene). See docs/datasets.md.",
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser(
        "cluster",
        help="write 'cluster' (int16, HDBSCAN of the non-ground "
        "points + 1; noise and ground 0) for every frame",
    )
    _common(c, writes=True)
    _cluster_args(c)

    r = sub.add_parser(
        "refine",
        help="refine a stored flow NAME with the runoff vote: writes "
        "NAME_rvloss_rigid and NAME_rvloss_free (float32)",
    )
    _common(r, writes=True)
    r.add_argument("--flow-key", required=True, metavar="NAME", help="the stored flow to refine")
    schema_flags(r.add_argument_group("the runoff vote (the options of rvloss.refine)"), "compute")
    r.add_argument(
        "--cluster-key",
        default="cluster",
        metavar="NAME",
        help="clusters to use (default 'cluster'; computed on the fly with the "
        "HDBSCAN options below where a frame has none)",
    )
    _cluster_args(r)

    e = sub.add_parser(
        "eval",
        help="official AV2 metrics of a stored flow NAME and of its "
        "refined versions, pooled over all frames with ground truth",
    )
    _common(e, writes=False)
    e.add_argument("--flow-key", required=True, metavar="NAME", help="the stored flow")
    e.add_argument(
        "--json",
        metavar="FILE",
        help="also write the results as JSON to FILE ('-': to stdout, and the table to stderr)",
    )
    e.add_argument(
        "--index",
        metavar="FILE",
        help="evaluate exactly the frames of OpenSceneFlow's index pickle FILE "
        "(index_eval.pkl, assets/docs/index_eval_v2.pkl: (scene_id, timestamp) pairs); the "
        "report lists the frames it names that could not be evaluated",
    )
    e.add_argument(
        "--strict",
        action="store_true",
        help="with --index: fail before any work if a frame of the index cannot be evaluated",
    )
    e.add_argument(
        "--convention",
        choices=("official", "opensceneflow"),
        default="official",
        help="metric definitions (docs/metrics.md); default official",
    )
    return ap


def _options(args) -> dict:
    """The command's options: its flags (those of the schemas by the schemas' names), the
    schema options checked together as rvloss.check_options checks them."""
    import rvloss

    o = {"overwrite": getattr(args, "overwrite", False)}
    for name in ("flow_key", "cluster_key"):
        if hasattr(args, name):
            o[name] = getattr(args, name)
    for kind, preset in (("hdbscan", commands.CLUSTER_PRESET), ("compute", None)):
        given = {
            r["name"]: getattr(args, r["name"])
            for r in rvloss.options_schema(kind, preset=preset)
            if r["name"] not in NOT_FLAGS and hasattr(args, r["name"])
        }
        rvloss.check_options(kind, preset=preset, **given)
        o.update(given)
    if args.threads is not None:
        o["threads"] = args.threads
    return o


class _Run:
    """Counts frame events, prints failures, pools the metrics of eval."""

    def __init__(self, command: str, options: dict, progress):
        self.command = command
        self.options = options
        self.progress = progress
        self.ok: dict[str, set] = {}
        self.finished: set[str] = set()  # scenes whose outcome was success
        self.failed: list[tuple[str, str | None, str]] = []  # file, frame, message
        self.seen: dict[str, set] = {}
        #: eval: one Accumulator per scene file and flow key, filled in the scene's frame order
        #: and merged in file order (pooled()), so that the sums do not depend on the order in
        #: which workers finish their scenes.
        self.accumulators: dict[str, dict] | None = None
        self.frames_with: dict[str, int] = {}
        if command == "eval":
            k = options["flow_key"]
            self.keys = [k, f"{k}_rvloss_rigid", f"{k}_rvloss_free"]
            self.accumulators = {}
            self.frames_with = {key: 0 for key in self.keys}

    def _scene_accumulators(self, path: str) -> dict:
        import rvloss.metrics

        accs = self.accumulators.get(path)
        if accs is None:
            conv = self.options["convention"]
            accs = self.accumulators[path] = {
                k: rvloss.metrics.Accumulator(conv) for k in self.keys
            }
        return accs

    def pooled(self, key: str):
        """The metrics Accumulator of flow `key` over every scene, merged in file order."""
        import rvloss.metrics

        total = rvloss.metrics.Accumulator(self.options["convention"])
        for path in sorted(self.accumulators):
            total.merge(self.accumulators[path][key])
        return total

    def fail(self, path: str, frame: str | None, message: str) -> None:
        self.failed.append((path, frame, message))
        where = f"{path}" + (f" frame {frame}" if frame is not None else "")
        self.progress.message(f"rvloss {self.command}: FAILED {where}: {message}")

    def on_frame(self, path: str, key: str, error: str | None, payload) -> None:
        seen = self.seen.setdefault(path, set())
        if key in seen:  # a retried task (Ray) reports its frames again
            return
        seen.add(key)
        if error is not None:
            self.progress.update(1, failed=1)
            self.fail(path, key, error)
            return
        if payload is not None and self.accumulators is not None:
            try:  # inputs are checked in the worker; whatever add() still rejects fails the frame
                scene = self._scene_accumulators(path)
                added = {k: scene[k] for k in payload.preds}
                for k, acc in added.items():
                    acc.add(payload.points, payload.preds[k], payload.gt, payload.classes)
            except (ValueError, TypeError) as e:
                self.progress.update(1, failed=1)
                self.fail(path, key, f"metrics: {e}")
                return
            for k in added:
                self.frames_with[k] += 1
        self.ok.setdefault(path, set()).add(key)
        self.progress.update(1)

    def on_outcome(self, task_keys: dict, outcome) -> None:
        if outcome.error is None:
            self.finished.add(outcome.path)
            missing = [
                k for k in task_keys[outcome.path] if k not in self.seen.get(outcome.path, ())
            ]
            for k in missing:
                self.on_frame(outcome.path, k, "no result came back for this frame", None)
            return
        lost = len(self.ok.pop(outcome.path, ())) if self.command != "eval" else 0
        unreported = [
            k for k in task_keys[outcome.path] if k not in self.seen.get(outcome.path, ())
        ]
        self.seen.setdefault(outcome.path, set()).update(unreported)
        self.progress.update(len(unreported), failed=len(unreported))
        note = f" ({lost} processed frames not written)" if lost else ""
        self.fail(outcome.path, None, outcome.error + note)


def _fmt(v) -> str:
    return "     n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:8.4f}"


def _json_safe(v):
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def eval_report(run: _Run, data_dir: str, convention: str, index: dict | None = None) -> dict:
    results = {}
    for k in run.keys:
        if run.frames_with[k] == 0:
            continue
        results[k] = {"frames": run.frames_with[k], **run.pooled(k).report()}
    rep = {
        "data_dir": str(data_dir),
        "convention": convention,
        "flow_key": run.options["flow_key"],
        "results": results,
        "failed": [{"file": f, "frame": fr, "error": m} for f, fr, m in run.failed],
    }
    if index is not None:
        rep["index"] = index
    return rep


def print_eval_table(report: dict, out=sys.stdout) -> None:
    cols = ("frames", "dyn.mean", "CAR", "O.V.", "PED", "VRU", "3way", "FD", "FS", "BS")
    width = max([len(k) for k in report["results"]] + [4])
    print(f"{'flow':<{width}} " + " ".join(f"{c:>8}" for c in cols), file=out)
    for k, r in report["results"].items():
        b, t = r["bucketed"], r["three_way"]
        vals = (
            b["mean_dynamic"],
            b["CAR"]["dynamic"],
            b["OTHER_VEHICLES"]["dynamic"],
            b["PEDESTRIAN"]["dynamic"],
            b["WHEELED_VRU"]["dynamic"],
            t["mean"],
            t["foreground_dynamic"],
            t["foreground_static"],
            t["background_static"],
        )
        print(f"{k:<{width}} {r['frames']:>8d} " + " ".join(_fmt(v) for v in vals), file=out)


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        import h5py
    except ImportError:
        print(
            "rvloss: the dataset tools need h5py: pip install 'rvloss[datasets]' (or Debian's "
            "python3-h5py)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    from . import atomic, layout, runner
    from .progress import Progress

    try:
        options = _options(args)
    except (TypeError, ValueError) as e:
        print(f"rvloss {args.command}: {e}", file=sys.stderr)
        return EXIT_USAGE
    if args.command == "eval":
        options["convention"] = args.convention
    index_pairs = None
    try:
        if getattr(args, "strict", False) and not args.index:
            raise ValueError("--strict: goes with --index")
        if getattr(args, "index", None):
            index_pairs = layout.read_index(args.index)
        paths = layout.list_scenes(args.data_dir, args.scenes)
        json_out = getattr(args, "json", None)
        if json_out and json_out != "-":
            atomic.check_output(json_out, "--json", inputs=paths)
    except ValueError as e:
        print(f"rvloss {args.command}: {e}", file=sys.stderr)
        return EXIT_USAGE
    wanted: dict[str, set[str]] | None = None
    index_missing: list[tuple[str, str, str]] = []  # scene id, frame, why
    if index_pairs is not None:
        by_stem = {p.stem: p for p in paths}
        wanted = {}
        for scene, key in index_pairs:
            if scene in by_stem:
                wanted.setdefault(scene, set()).add(key)
            elif args.scenes is None:
                index_missing.append((scene, key, f"no scene file {scene}.h5"))
        paths = [p for p in paths if p.stem in wanted]
    use_ray = args.ray is not None
    workers = args.workers
    if "threads" not in options:
        options["threads"] = (
            1 if use_ray else (0 if workers == 1 else runner.default_threads(workers))
        )

    # Plan: which frames of which scenes need work (files opened read-only).
    import h5py

    cmd = commands.make(args.command, options)
    tasks, plan_failures = [], []
    done = not_applicable = has_input = 0
    for p in paths:
        try:
            with h5py.File(p, "r") as f:
                pl = cmd.plan(f) if wanted is None else cmd.plan(f, wanted[p.stem])
        except Exception as e:  # noqa: BLE001 - an unreadable file is one failed scene
            plan_failures.append((str(p), f"cannot read the file: {type(e).__name__}: {e}"))
            if wanted is not None:
                index_missing += [(p.stem, k, "the file cannot be read") for k in wanted[p.stem]]
            continue
        done += pl.done
        not_applicable += pl.not_applicable
        has_input += pl.has_input
        index_missing += [(p.stem, k, why) for k, why in pl.missing]
        if pl.keys:
            tasks.append(runner.Task(str(p), pl.keys))
    if index_pairs is not None:
        in_scenes = sum(len(v) for v in wanted.values())
        print(
            f"rvloss eval: --index {args.index}: {len(index_pairs)} frames listed"
            + (f" ({in_scenes} of them in --scenes)" if args.scenes is not None else "")
            + f", {len(index_missing)} of them cannot be evaluated",
            file=sys.stderr,
        )
        for scene, key, why in index_missing[:20]:
            print(f"rvloss eval: --index: frame {scene}/{key}: {why}", file=sys.stderr)
        if len(index_missing) > 20:
            print(
                f"rvloss eval: --index: ... and {len(index_missing) - 20} more (--json lists "
                "them all)",
                file=sys.stderr,
            )
        if args.strict and index_missing:
            scene, key, why = index_missing[0]
            print(
                f"rvloss eval: --strict: frame {scene}/{key} of the index cannot be evaluated "
                f"({why}); nothing was evaluated",
                file=sys.stderr,
            )
            return EXIT_FAILED
    nothing = None
    if not plan_failures and not tasks and not done:
        if args.command == "cluster":
            nothing = "no frame found in the scenes"
        elif args.command == "refine" and has_input == 0:
            nothing = f"no frame has the dataset {options['flow_key']!r} (--flow-key)"
    if nothing is not None:
        print(f"rvloss {args.command}: {nothing}; nothing was done", file=sys.stderr)
        return EXIT_FAILED
    total = sum(len(t.keys) for t in tasks)
    progress = Progress(total, f"rvloss {args.command}", quiet=args.quiet or total == 0)
    run = _Run(args.command, options, progress)
    for path, msg in plan_failures:
        run.fail(path, None, msg)
    task_keys = {t.path: t.keys for t in tasks}

    def on_outcome(o):
        run.on_outcome(task_keys, o)

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt  # a scheduler's SIGTERM stops the run as Ctrl-C does

    in_main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, on_sigterm) if in_main else None
    try:
        if not tasks:
            result = runner.RunResult()
        elif use_ray:
            result = runner.run_ray(
                args.command,
                options,
                tasks,
                run.on_frame,
                on_outcome,
                args.ray or None,
                max(1, options["threads"]),
                None,
                args.quiet,
            )
        elif workers > 1 and len(tasks) > 1:
            result = runner.run_processes(
                args.command, options, tasks, run.on_frame, on_outcome, workers
            )
        else:
            result = runner.run_serial(args.command, options, tasks, run.on_frame, on_outcome)
    except RuntimeError as e:
        progress.close()
        print(f"rvloss {args.command}: {e}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, old_term)
    progress.close()

    failed_frames = sum(1 for _, fr, _ in run.failed if fr is not None)
    ok_frames = sum(len(v) for p, v in run.ok.items() if p in run.finished)
    summary = (
        f"rvloss {args.command}: {len(paths)} scenes, {ok_frames} frames "
        f"{'evaluated' if args.command == 'eval' else 'written'}"
    )
    if done:
        summary += f", {done} skipped (already done; --overwrite recomputes them)"
    if not_applicable:
        why = {
            "cluster": "",
            "refine": f"without {options.get('flow_key')!r} or last of a scene",
            "eval": f"without ground truth or {options.get('flow_key')!r}, or last of a scene",
        }[args.command]
        summary += f", {not_applicable} frames {why}"
    if run.failed:
        summary += (
            f", {failed_frames} frames failed"
            f", {sum(1 for _, fr, _ in run.failed if fr is None)} scenes failed"
        )
    if result.interrupted:
        summary += ", INTERRUPTED (run again to resume)"
    print(summary, file=sys.stderr)

    if args.command == "eval" and not result.interrupted:
        index_report = None
        if index_pairs is not None:
            index_report = {
                "file": str(args.index),
                "frames": len(index_pairs),
                "evaluated": sum(len(v) for p, v in run.ok.items()),
                "missing": [{"scene": s_, "frame": k, "why": w} for s_, k, w in index_missing],
            }
        rep = eval_report(run, args.data_dir, args.convention, index_report)
        table_out = sys.stderr if args.json == "-" else sys.stdout
        if rep["results"]:
            print_eval_table(rep, table_out)
            k = options["flow_key"]
            for name, r in rep["results"].items():
                if name != k and k in rep["results"] and r["frames"] != rep["results"][k]["frames"]:
                    print(
                        f"rvloss eval: note: {name} is in {r['frames']} of the "
                        f"{rep['results'][k]['frames']} evaluated frames",
                        file=sys.stderr,
                    )
        else:
            print("rvloss eval: no frame was evaluated", file=sys.stderr)
        text = json.dumps(_json_safe(rep), indent=2)
        if args.json == "-":
            print(text)
        elif args.json:
            try:
                atomic.write_text(args.json, text + "\n")
            except atomic.WriteError as e:
                print(f"rvloss eval: --json: {e}", file=sys.stderr)
                return EXIT_FAILED
        if not rep["results"] and not run.failed:
            return EXIT_FAILED
    if result.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_FAILED if run.failed else EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
