#!/usr/bin/env python3
"""Kill and full-disk sweep of ``rvloss cluster`` and ``rvloss refine`` (docs/datasets.md,
"What the dataset tools promise"). Not part of the test suite: a reviewer runs it.

    build/venv/bin/python scripts/dataset_sweep.py [--kills 12] [--limits 8] [--tmpfs]

On a synthetic dataset (3 scenes of 6 frames) it

- kills runs (serial and ``--workers 2``; SIGKILL, SIGTERM or SIGINT of the main process) at
  times spread over a run, and checks that every scene file opens and is byte for byte either
  as before or as after an uninterrupted run, and that a second run then gives the
  uninterrupted result with no temporary copy left;
- runs with too little room to write: a file size limit (RLIMIT_FSIZE, any user) of the
  largest scene plus 0 to 280 KB, and with ``--tmpfs`` (root) tmpfs mounts that hold the
  dataset plus a little, and checks the same, that the run does not end by a signal and that a
  run that could not write exits 1 naming the scene and the cause.

Prints one line per trial and a summary; exits 1 if any promise was broken.
"""

from __future__ import annotations

import argparse
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FLOW = "flow_est"


def cmd(*args) -> list[str]:
    return [sys.executable, "-m", "rvloss", *map(str, args)]


def scenes(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.suffix == ".h5" and not p.name.startswith("."))


def temps(d: Path) -> list[Path]:
    return [p for p in d.iterdir() if ".rvloss-" in p.name]


def snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in scenes(d)}


def readable(path: Path) -> bool:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            f.visititems(lambda n, o: o[()] if isinstance(o, h5py.Dataset) else None)
        return True
    except Exception:  # noqa: BLE001 - any failure to read is what this looks for
        return False


def same_datasets(a: Path, b: Path) -> bool:
    import h5py
    import numpy as np

    def load(p):
        out = {}
        with h5py.File(p, "r") as f:
            f.visititems(
                lambda n, o: (
                    out.__setitem__(n, np.asarray(o[()]).tobytes())
                    if isinstance(o, h5py.Dataset)
                    else None
                )
            )
        return out

    return load(a) == load(b)


def args_of(command: str) -> list[str]:
    return [command] + (["--flow-key", FLOW] if command == "refine" else [])


def check(d: Path, before: dict, after: dict) -> list[str]:
    bad = []
    for p in scenes(d):
        b = p.read_bytes()
        if not readable(p):
            bad.append(f"{p.name} does not open")
        elif b != before[p.name] and b != after[p.name]:
            bad.append(f"{p.name} is neither as before nor complete")
    return bad


def resume_check(d: Path, command: str, after_dir: Path) -> list[str]:
    p = subprocess.run(cmd(*args_of(command), d, "--quiet"), capture_output=True, text=True)
    bad = [] if p.returncode == 0 else [f"rerun exit {p.returncode}: {p.stderr[-300:]}"]
    for s in scenes(d):
        if not same_datasets(s, after_dir / s.name):
            bad.append(f"{s.name} differs from an uninterrupted run after the rerun")
    if temps(d):
        bad.append(f"temporary copies left: {[t.name for t in temps(d)]}")
    return bad


def kill_trial(src, after_dir, work, command, workers, sig, delay) -> list[str]:
    d = work / "k"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(src, d)
    before, after = snapshot(d), snapshot(after_dir)
    extra = ["--workers", "2", "--threads", "1"] if workers else []
    proc = subprocess.Popen(
        cmd(*args_of(command), d, "--quiet", *extra),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    time.sleep(delay)
    if proc.poll() is None:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    deadline = time.monotonic() + 60  # orphaned workers of a SIGKILL drop their copies
    while workers and sig == signal.SIGKILL and time.monotonic() < deadline:
        if not any(".rvloss-" in p.name for p in d.iterdir()):
            break
        time.sleep(0.1)
    bad = check(d, before, after)
    if "Traceback" in err:
        bad.append("a traceback: " + err[-300:])
    return bad + resume_check(d, command, after_dir)


def full_trial(src, after_dir, work, command, limit=None, tmpfs=None) -> tuple[str, list[str]]:
    if tmpfs is not None:
        d = work / "mnt"
        d.mkdir(exist_ok=True)
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={tmpfs}", "tmpfs", str(d)], check=True)
        for p in scenes(src):
            shutil.copyfile(p, d / p.name)
    else:
        d = work / "f"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(src, d)
    try:
        before, after = snapshot(d), snapshot(after_dir)

        def preexec():
            if limit is not None:
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
                resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        p = subprocess.run(
            cmd(*args_of(command), d, "--quiet"),
            capture_output=True,
            text=True,
            preexec_fn=preexec,
            timeout=300,
        )
        bad = check(d, before, after)
        if p.returncode < 0:
            bad.append(f"ended by signal {-p.returncode}")
        unchanged = snapshot(d) == before
        if unchanged and p.returncode == 0:
            bad.append("exit 0 with nothing written")
        if p.returncode == 1 and "WriteError" not in p.stderr:
            bad.append("exit 1 without a write error named: " + p.stderr[-300:])
        written = sum(1 for k, v in snapshot(d).items() if v != before[k])
        if tmpfs is None:
            bad += resume_check(d, command, after_dir)
        return f"exit {p.returncode}, {written} scenes written", bad
    finally:
        if tmpfs is not None:
            subprocess.run(["umount", str(d)], check=False)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=12, help="kill trials per command (12)")
    ap.add_argument("--limits", type=int, default=8, help="file size limits per command (8)")
    ap.add_argument("--tmpfs", action="store_true", help="also small tmpfs mounts (root)")
    ap.add_argument("--work", default=None, help="work folder (default: a temporary one)")
    a = ap.parse_args()
    from rvloss.datasets import synthetic
    from rvloss.datasets.synthetic import SceneSpec

    work = Path(a.work or tempfile.mkdtemp(prefix="rvloss-sweep-"))
    work.mkdir(parents=True, exist_ok=True)
    data, clustered, refined = work / "data", work / "clustered", work / "refined"
    if not data.exists():
        synthetic.write_dataset(data, 3, SceneSpec(frames=6))
        shutil.copytree(data, clustered)
        subprocess.run(cmd("cluster", clustered, "--quiet"), check=True)
        shutil.copytree(clustered, refined)
        subprocess.run(cmd("refine", refined, "--flow-key", FLOW, "--quiet"), check=True)
    shutil.rmtree(work / "timing", ignore_errors=True)
    shutil.copytree(data, work / "timing")
    t0 = time.monotonic()
    subprocess.run(cmd("cluster", work / "timing", "--quiet"), check=True)
    run_time = time.monotonic() - t0
    failures = trials = 0
    sigs = [signal.SIGKILL, signal.SIGTERM, signal.SIGINT]
    for command, src, after_dir in (("cluster", data, clustered), ("refine", clustered, refined)):
        for i in range(a.kills):
            workers = i % 2 == 1
            sig = sigs[i % 3]
            delay = run_time * (0.15 + 1.1 * i / max(1, a.kills))
            bad = kill_trial(src, after_dir, work, command, workers, sig, delay)
            trials += 1
            failures += bool(bad)
            mode = "--workers 2" if workers else "serial"
            print(
                f"kill  {command:7s} {mode:11s} {sig.name:7s} at {delay:5.2f} s: "
                + ("ok" if not bad else "BROKEN: " + "; ".join(bad)),
                flush=True,
            )
        largest = max(p.stat().st_size for p in scenes(src))
        for i in range(a.limits):
            extra = i * 280_000 // max(1, a.limits - 1)
            what, bad = full_trial(src, after_dir, work, command, limit=largest + extra)
            trials += 1
            failures += bool(bad)
            print(
                f"full  {command:7s} RLIMIT_FSIZE scene+{extra // 1000:3d} KB: {what}: "
                + ("ok" if not bad else "BROKEN: " + "; ".join(bad)),
                flush=True,
            )
        if a.tmpfs:
            total = sum(p.stat().st_size for p in scenes(src))
            for extra in (4096, 100_000, largest // 2, largest):
                size = total + largest + extra
                size = (size + 4095) // 4096 * 4096
                what, bad = full_trial(src, after_dir, work, command, tmpfs=size)
                trials += 1
                failures += bool(bad)
                print(
                    f"full  {command:7s} tmpfs data+scene+{extra // 1000:3d} KB: {what}: "
                    + ("ok" if not bad else "BROKEN: " + "; ".join(bad)),
                    flush=True,
                )
    print(f"{trials} trials, {failures} broke a promise (work folder {work})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
