"""Helpers of the dataset-tool tests (test_datasets*.py): synthetic datasets written once per
session, running ``python -m rvloss``, reading every dataset of a scene file, and stopping a
run in the middle of a scene."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"
AV2_DEMO = SHARED / "data" / "av2-demo"

#: The session's synthetic dataset: 3 scenes of 6 frames, the sensor driving and turning.
SCENES, FRAMES = 3, 6


def spec(**kw):
    from rvloss.datasets.synthetic import SceneSpec

    return SceneSpec(**{"frames": FRAMES, **kw})


def pristine(base: Path, name: str = "pristine", scenes: int = SCENES, **kw) -> Path:
    """A synthetic dataset written once under ``base`` (the session's temporary folder);
    never modified by tests: copy() it."""
    from rvloss.datasets import synthetic

    d = base / name
    done = d / ".complete"
    if not done.exists():
        shutil.rmtree(d, ignore_errors=True)
        synthetic.write_dataset(d, scenes, spec(**kw))
        done.touch()
    return d


def clustered(base: Path, data: Path) -> Path:
    """``data`` after a serial ``cluster``. Written once per session under ``base``."""
    d = base / f"{data.name}_clustered"
    done = d / ".complete"
    if not done.exists():
        shutil.rmtree(d, ignore_errors=True)
        copy(data, d)
        run_cli("cluster", d, "--quiet")
        done.touch()
    return d


def reference(base: Path, data: Path, flow_key: str = "flow_est") -> Path:
    """``data`` after a serial ``cluster`` then ``refine``: what every other run must equal.
    Written once per session under ``base``."""
    d = base / f"{data.name}_reference"
    done = d / ".complete"
    if not done.exists():
        shutil.rmtree(d, ignore_errors=True)
        copy(clustered(base, data), d)
        run_cli("refine", d, "--flow-key", flow_key, "--quiet")
        done.touch()
    return d


def copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".complete"))
    return dst


def rvloss_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "rvloss", *map(str, args)]


class Completed:
    def __init__(self, returncode: int, stdout: str, stderr: str):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def run_cli(*args, check_rc: int | None = 0, subprocess_: bool = False, timeout: float = 300):
    """``rvloss ARGS``, in this process (``rvloss.datasets.cli.main``, as the console script
    calls it) or, with ``subprocess_``, as ``python -m rvloss ARGS``."""
    if subprocess_:
        p = subprocess.run(
            rvloss_cmd(*args),
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=REPO,
            check=False,
        )
        res = Completed(p.returncode, p.stdout, p.stderr)
    else:
        import contextlib
        import io

        from rvloss.datasets.cli import main

        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main([str(a) for a in args])
            except SystemExit as e:  # argparse
                rc = e.code if isinstance(e.code, int) else 2
        res = Completed(rc, out.getvalue(), err.getvalue())
    if check_rc is not None:
        assert res.returncode == check_rc, (
            f"rvloss {' '.join(map(str, args))}: exit {res.returncode}\n"
            f"stdout:\n{res.stdout}\nstderr:\n{res.stderr}"
        )
    return res


def scene_files(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.suffix == ".h5" and not p.name.startswith("."))


def temp_files(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if ".rvloss-" in p.name)


def read_all(path: Path) -> dict:
    """{frame/name: array} of every dataset of a scene file (and its attributes)."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                out[name] = obj[()]
                for k, v in obj.attrs.items():
                    out[f"{name}@{k}"] = v

        f.visititems(visit)
    return out


def same_bytes(a: Path, b: Path) -> bool:
    return a.read_bytes() == b.read_bytes()


def assert_same_datasets(a: Path, b: Path) -> None:
    da, db = read_all(a), read_all(b)
    assert sorted(da) == sorted(db), f"{a} vs {b}: datasets differ"
    for k in da:
        x, y = np.asarray(da[k]), np.asarray(db[k])
        assert x.dtype == y.dtype and x.shape == y.shape, k
        assert x.tobytes() == y.tobytes(), f"{a.name}:{k} differs"


def frame_keys(path: Path) -> list[str]:
    import h5py

    with h5py.File(path, "r") as f:
        return sorted((k for k in f), key=int)


def default_sigint():
    """``preexec_fn`` for a CLI run that a test interrupts with SIGINT: a shell without job
    control starts background jobs (and so this test run) with SIGINT ignored, the child would
    inherit that, and Python then installs no KeyboardInterrupt handler."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def stop_mid_scene(proc: subprocess.Popen, d: Path, timeout: float = 120):
    """Waits until some process of the run works on a scene of ``d`` (its temporary copy
    exists), freezes that process with SIGSTOP and returns (pid, temp file) once the copy is
    confirmed to still exist while it is frozen: the process is then between the copy and the
    swap of that scene. The caller sends its signal and SIGCONT."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(
                f"the run ended (exit {proc.returncode}) before a scene could be interrupted"
            )
        for t in temp_files(d):
            try:
                pid = int(t.name.rsplit("-", 2)[-2])
            except ValueError:
                continue
            try:
                os.kill(pid, signal.SIGSTOP)
            except ProcessLookupError:
                continue
            if t.exists():
                return pid, t
            os.kill(pid, signal.SIGCONT)
        time.sleep(0.002)
    raise AssertionError("no scene was worked on in time")
