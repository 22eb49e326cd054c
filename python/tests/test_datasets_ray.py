"""``--ray``: the dataset tools as Ray tasks, one per scene, on a local Ray cluster of 2 CPUs
started once for this file (``ray start --head --block``, stopped at the end by ending that
process, so that no other Ray on the machine is touched). The cluster is secured as Ray's
token authentication (on by default since Ray 2.5x) secures a cluster: a token made for it,
given to the head and to every client in ``RAY_AUTH_TOKEN`` (older Ray ignores it). Outputs
must be byte-identical to a serial run."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import datasets_util
import pytest
from datasets_util import REPO, copy, run_cli, same_bytes, scene_files, temp_files

FLOW = "flow_est"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_address():
    pytest.importorskip("ray", reason="Ray is not installed (scripts/setup.sh installs it)")
    exe = Path(sys.executable).parent / "ray"  # Ray's console script, or the same entry point
    ray_cli = (
        [str(exe)]
        if exe.exists()
        else [sys.executable, "-c", "import sys; from ray.scripts.scripts import main; main()"]
    )
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="rvr", dir="/tmp")  # short: Ray's socket paths
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")}
    os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)  # the clients (subprocesses) too
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    env.pop("RAY_ADDRESS", None)
    proc = subprocess.Popen(
        [
            *ray_cli,
            "start",
            "--head",
            "--block",
            "--num-cpus",
            "2",
            "--port",
            str(port),
            "--node-ip-address",
            "127.0.0.1",
            "--include-dashboard",
            "false",
            "--disable-usage-stats",
            "--temp-dir",
            temp,
            "--dashboard-agent-listen-port",
            str(_free_port()),
            "--dashboard-agent-grpc-port",
            str(_free_port()),
            "--runtime-env-agent-port",
            str(_free_port()),
            "--metrics-export-port",
            str(_free_port()),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        start_new_session=True,
    )
    lines = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if "Ray runtime started" in line:
            break
    else:
        line = ""
    if proc.poll() is not None or "Ray runtime started" not in "".join(lines):
        proc.kill()
        pytest.fail("ray start failed:\n" + "".join(lines))
    import threading

    threading.Thread(target=proc.stdout.read, daemon=True).start()  # keep its pipe drained
    yield f"127.0.0.1:{port}"
    os.killpg(proc.pid, signal.SIGTERM)  # its own session: the head and the Ray processes
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # what a graceful stop left (it can take 30 s)
    except ProcessLookupError:
        pass
    proc.wait()
    shutil.rmtree(temp, ignore_errors=True)
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def test_ray_byte_identical_to_serial_and_broken_frame_reported(
    ray_address, base, data, reference, tmp_path
):
    """cluster and refine as Ray tasks: the scenes equal a serial run byte for byte; one more
    scene with a broken frame is reported with its file and frame, its other frames done."""
    import h5py
    import numpy as np

    d = copy(data, tmp_path / "d")
    broken = d / "broken.h5"
    broken.write_bytes((data / "scene_001.h5").read_bytes())
    keys = datasets_util.frame_keys(broken)
    with h5py.File(broken, "r+") as f:
        f[keys[3]]["lidar"][5, 0] = np.inf
    p = run_cli("cluster", d, "--ray", ray_address, check_rc=1, subprocess_=True)
    assert f"FAILED {broken} frame {keys[3]}: dataset 'lidar' has a non-finite value" in p.stderr
    assert "23 frames written" in p.stderr
    p = run_cli(
        "refine",
        d,
        "--flow-key",
        FLOW,
        "--ray",
        ray_address,
        "--quiet",
        check_rc=1,
        subprocess_=True,
    )
    assert f"FAILED {broken} frame {keys[2]}: following frame {keys[3]}" in p.stderr
    assert "18 frames written" in p.stderr
    for a in scene_files(d):
        if a != broken:
            assert same_bytes(a, reference / a.name), a.name
    with h5py.File(broken, "r") as f, h5py.File(reference / "scene_001.h5", "r") as r:
        for k in f:
            if k == keys[3]:
                assert "cluster" not in f[k]
            else:
                assert f[k]["cluster"][()].tobytes() == r[k]["cluster"][()].tobytes()
    assert temp_files(d) == []


def test_ray_eval_equals_serial_eval(ray_address, reference, tmp_path):
    serial = json.loads(
        run_cli("eval", reference, "--flow-key", FLOW, "--json", "-", "--quiet").stdout
    )
    ray = json.loads(
        run_cli(
            "eval",
            reference,
            "--flow-key",
            FLOW,
            "--json",
            "-",
            "--ray",
            ray_address,
            "--quiet",
            subprocess_=True,
        ).stdout
    )
    assert ray == serial
    assert set(ray["results"]) == {FLOW, f"{FLOW}_rvloss_rigid", f"{FLOW}_rvloss_free"}


def _cluster_scene_000_with_ray(base, data, d, env) -> None:
    """`rvloss cluster d --ray --scenes scene_000` under `env`: exit 0 and scene_000 byte for
    byte as a serial run clusters it."""
    p = subprocess.run(
        datasets_util.rvloss_cmd("cluster", d, "--ray", "--scenes", "scene_000", "--quiet"),
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=300,
        check=False,
    )
    assert p.returncode == 0, p.stderr
    assert same_bytes(d / "scene_000.h5", datasets_util.clustered(base, data) / "scene_000.h5")


def test_ray_without_address_uses_ray_address(ray_address, base, data, tmp_path):
    """``--ray`` without an address calls ``ray.init()``: a local instance of its own, or, as
    Ray does, the cluster named by RAY_ADDRESS (used here, so that the tests start Ray once)."""
    d = copy(data, tmp_path / "d")
    env = {**os.environ, "RAY_ADDRESS": ray_address}
    _cluster_scene_000_with_ray(base, data, d, env)
    assert not same_bytes(
        d / "scene_001.h5", datasets_util.clustered(base, data) / "scene_001.h5"
    )  # not in --scenes


def test_ray_threads_beyond_the_cluster_fail_fast(ray_address, data, tmp_path):
    """Each task asks Ray for --threads CPUs: more than any node has fails at once, naming
    --threads and what the cluster offers (Ray itself would wait forever)."""
    d = copy(data, tmp_path / "d")
    t0 = time.monotonic()
    p = run_cli("cluster", d, "--ray", ray_address, "--threads", "3", check_rc=1, subprocess_=True)
    assert time.monotonic() - t0 < 120
    assert "--threads 3: each Ray task asks for 3 CPUs, but the largest node of the" in p.stderr
    assert "offers 2 (1 nodes, 2 CPUs in all)" in p.stderr
    for a in scene_files(d):
        assert same_bytes(a, data / a.name)


def test_ray_quiet_prints_only_its_summary(ray_address, data, tmp_path):
    d = copy(data, tmp_path / "d")
    p = run_cli(
        "cluster",
        d,
        "--ray",
        ray_address,
        "--scenes",
        "scene_000",
        "--quiet",
        subprocess_=True,
    )
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert lines == ["rvloss cluster: 1 scenes, 6 frames written"], p.stderr


def test_ray_local_instance_on_a_fresh_machine(base, data, tmp_path):
    """``--ray`` without an address and without RAY_ADDRESS starts a local Ray instance of its
    own: with a home folder that has no Ray token yet (a fresh machine), as Ray's token
    authentication creates one there for a local instance."""
    pytest.importorskip("ray", reason="Ray is not installed (scripts/setup.sh installs it)")
    d = copy(data, tmp_path / "d")
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update(HOME=str(home), RAY_USAGE_STATS_ENABLED="0")
    _cluster_scene_000_with_ray(base, data, d, env)
