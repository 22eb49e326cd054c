"""The dataset tools never cost data: a full disk, output paths (--json), name collisions with
a user's groups and datasets, broken links, long file names, concurrent runs, a killed main
process of a --workers run, mistyped keys, out-of-range cluster ids; and ``eval --index`` and
the refine options of the C++ tool (``--selection``, ``--rigid-model``, ``--step``)."""

from __future__ import annotations

import json
import os
import pickle
import resource
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import datasets_util
import h5py
import numpy as np
import pytest
import rvloss
from datasets_util import (
    REPO,
    copy,
    read_all,
    run_cli,
    rvloss_cmd,
    same_bytes,
    scene_files,
    temp_files,
)
from rvloss.datasets import atomic, commands, layout

FLOW = "flow_est"
RIGID, FREE = f"{FLOW}_rvloss_rigid", f"{FLOW}_rvloss_free"


@pytest.fixture(scope="session")
def clustered(base, data) -> Path:
    return datasets_util.clustered(base, data)


def _snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in scene_files(d)}


# --- a full disk -------------------------------------------------------------------------


def _file_size_limit(limit: int):
    def preexec():
        # Writes past `limit` bytes of any file fail with EFBIG (as ENOSPC on a full disk);
        # SIGXFSZ ignored so that the write returns the error instead of killing the process.
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def _run_limited(args, limit: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        rvloss_cmd(*args),
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
        check=False,
        preexec_fn=_file_size_limit(limit),
    )


@pytest.mark.parametrize("command", ["cluster", "refine"])
def test_full_disk_leaves_every_scene_as_it_was(command, data, clustered, reference, tmp_path):
    """Room for the scene's copy plus 100 KB: the outputs do not fit. Every scene stays as it
    was (byte for byte), the run exits 1 naming the scene and the cause, no segfault, no
    temporary copy left; a run with room then gives the uninterrupted result."""
    src = data if command == "cluster" else clustered
    after = clustered if command == "cluster" else reference
    d = copy(src, tmp_path / "d")
    before = _snapshot(d)
    limit = min(len(b) for b in before.values()) + 100_000  # no scene's outputs fit
    args = [command, d, "--quiet"] + (["--flow-key", FLOW] if command == "refine" else [])
    p = _run_limited(args, limit)
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert _snapshot(d) == before
    assert temp_files(d) == []
    for name in before:
        assert f"FAILED {d / name}: WriteError:" in p.stderr, p.stderr
    assert "File too large" in p.stderr and "was left as it was" in p.stderr
    run_cli(*args)
    for path in scene_files(d):
        assert same_bytes(path, after / path.name), path.name


_TMPFS_TRIAL = r"""
import hashlib, json, pathlib, shutil, subprocess, sys
src, mnt, size = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], check=True)
for p in sorted(src.glob("*.h5")):
    shutil.copyfile(p, mnt / p.name)
p = subprocess.run([sys.executable, "-m", "rvloss", *sys.argv[4:], str(mnt), "--quiet"],
                   capture_output=True, text=True)
digest = {q.name: hashlib.sha256(q.read_bytes()).hexdigest() for q in mnt.glob("*.h5")}
temps = [q.name for q in mnt.iterdir() if ".rvloss-" in q.name]
print(json.dumps({"rc": p.returncode, "stderr": p.stderr[-2000:], "files": digest,
                  "temps": temps}))
"""


def _tmpfs_trial(src: Path, size: int, args: list[str], tmp_path: Path) -> dict:
    """Runs ``rvloss ARGS`` on a copy of ``src`` on a tmpfs of ``size`` bytes, mounted in a
    mount namespace of its own (as root, or in a user namespace otherwise), and returns the
    exit status, stderr and the scene files' hashes."""
    mnt = tmp_path / "mnt"
    mnt.mkdir(exist_ok=True)
    ns = ["unshare", "-m"] if os.geteuid() == 0 else ["unshare", "-rm"]
    p = subprocess.run(
        [*ns, datasets_util.sys.executable, "-c", _TMPFS_TRIAL, str(src), str(mnt), str(size)]
        + args,
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=300,
        check=False,
    )
    if p.returncode != 0 and "mount" in p.stderr:
        pytest.skip(f"no tmpfs can be mounted here ({p.stderr.strip().splitlines()[-1]})")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def _sha(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("command", ["cluster", "refine"])
def test_full_tmpfs_never_swaps_in_a_corrupt_scene(command, data, clustered, reference, tmp_path):
    """A tmpfs that holds the scene, its temporary copy and part of the outputs (30% to 90%
    of them): HDF5's write errors come only where h5py frees its objects there, and the file
    is extended sparsely, so a writer that trusts HDF5 swaps in a scene with zeros. Each scene
    must end as it was or complete, the run must exit 1 naming the scene (or 0 where it fit),
    never end by a signal, and leave no temporary file."""
    src = (data if command == "cluster" else clustered) / "scene_000.h5"
    after = (clustered if command == "cluster" else reference) / "scene_000.h5"
    one = tmp_path / "src"
    one.mkdir()
    shutil.copyfile(src, one / src.name)
    before_sha, after_sha = _sha(src), _sha(after)
    growth = after.stat().st_size - src.stat().st_size
    args = [command] + (["--flow-key", FLOW] if command == "refine" else [])
    trials = []
    for part in (0.3, 0.6, 0.9):
        size = (2 * src.stat().st_size + int(part * growth) + 4095) // 4096 * 4096
        r = _tmpfs_trial(one, size, args, tmp_path)
        trials.append((f"tmpfs of {size} bytes: exit {r['rc']}\n{r['stderr']}", r))
    for where, r in trials:
        assert r["files"][src.name] in (before_sha, after_sha), "corrupt scene swapped in; " + where
    for where, r in trials:
        assert r["rc"] in (0, 1) and r["temps"] == [], where
        if r["files"][src.name] == before_sha:
            assert r["rc"] == 1, where
            assert f"FAILED {tmp_path / 'mnt' / src.name}: WriteError" in r["stderr"], where


def test_scene_update_verifies_what_was_written(data, tmp_path, monkeypatch):
    """A write that HDF5 reports as done but that did not reach the file (as on a full
    tmpfs) is caught by the read-back check: WriteError, original untouched, copy removed."""
    d = copy(data, tmp_path / "d")
    path = scene_files(d)[0]
    before = path.read_bytes()
    real = atomic.checksum
    calls = []

    def lying_checksum(value):
        calls.append(1)
        return real(value) if len(calls) % 2 else "0" * 32  # the read-back differs

    monkeypatch.setattr(atomic, "checksum", lying_checksum)
    update = atomic.SceneUpdate(path)
    with pytest.raises(atomic.WriteError, match="does not read back as written"):
        with update as f:
            key = layout.frame_keys(f)[0]
            update.put(f[key], "cluster", np.arange(5, dtype=np.int16), {"rvloss": "{}"})
            update.commit()
    assert path.read_bytes() == before
    assert temp_files(d) == []


# --- --json and other output paths ------------------------------------------------------


def _eval(d, *extra, rc=0):
    return run_cli("eval", d, "--flow-key", FLOW, "--quiet", *extra, check_rc=rc)


def test_json_never_replaces_an_input_a_device_or_a_folder(reference, tmp_path):
    d = copy(reference, tmp_path / "d")
    scene = scene_files(d)[0]
    before = _snapshot(d)
    p = _eval(d, "--json", scene, rc=2)
    assert "--json" in p.stderr and "input scene file" in p.stderr
    link = tmp_path / "link.json"
    link.symlink_to(scene)
    p = _eval(d, "--json", link, rc=2)
    assert "input scene file" in p.stderr
    other = tmp_path / "other.h5"
    other.write_bytes(scene.read_bytes())
    p = _eval(d, "--json", other, rc=2)
    assert "HDF5 file" in p.stderr
    assert other.read_bytes() == scene.read_bytes()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    p = _eval(d, "--json", fifo, rc=2)
    assert "not a regular file" in p.stderr
    assert fifo.is_fifo()
    p = _eval(d, "--json", "/dev/null", rc=2)
    assert "not a regular file" in p.stderr
    assert Path("/dev/null").is_char_device()
    # Refused before any work: no table, no summary line.
    p = _eval(d, "--json", tmp_path, rc=2)
    assert "is a folder" in p.stderr and "frames evaluated" not in p.stderr
    p = _eval(d, "--json", tmp_path / "nowhere" / "m.json", rc=2)
    assert "does not exist" in p.stderr
    assert _snapshot(d) == before


def test_json_unwritable_folder_refused_before_work(reference, tmp_path, monkeypatch):
    import tempfile

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    p = _eval(reference, "--json", tmp_path / "m.json", rc=2)
    assert "--json: cannot write in" in p.stderr and "Permission denied" in p.stderr
    assert "frames evaluated" not in p.stderr


def test_json_through_a_symlink_keeps_the_link_and_the_mode(reference, tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text("old")
    os.chmod(target, 0o640)
    link = tmp_path / "link.json"
    link.symlink_to(target)
    _eval(reference, "--json", link)
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert json.loads(target.read_text())["flow_key"] == FLOW
    assert (target.stat().st_mode & 0o777) == 0o640
    assert [p.name for p in tmp_path.iterdir() if ".rvloss-" in p.name] == []


def test_write_text_full_disk_keeps_the_old_file(tmp_path):
    target = tmp_path / "m.json"
    target.write_text("old")
    code = (
        "import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
        "resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100)); "
        "from rvloss.datasets import atomic\n"
        "try:\n    atomic.write_text(sys.argv[1], 'x' * 1000)\n"
        "except atomic.WriteError as e:\n    print(e); sys.exit(3)"
    )
    p = subprocess.run(
        [datasets_util.sys.executable, "-c", code, str(target)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert p.returncode == 3, p.stderr
    assert "File too large" in p.stdout
    assert target.read_text() == "old"
    assert [x.name for x in tmp_path.iterdir()] == ["m.json"]


# --- name collisions ---------------------------------------------------------------------


def test_outputs_never_replace_what_rvloss_did_not_write(clustered, tmp_path):
    d = copy(clustered, tmp_path / "d")
    path = scene_files(d)[0]
    keys = datasets_util.frame_keys(path)
    with h5py.File(path, "r+") as f:
        g = f[keys[0]].create_group(RIGID)  # a user's group named like refine's output
        g.create_dataset("mine", data=np.arange(3))
        del f[keys[1]]["cluster"]
        f[keys[1]].create_group("cluster").create_dataset("mine", data=np.arange(4))
        del f[keys[2]]["cluster"].attrs["rvloss"]  # as OpenSceneFlow's process.py writes it
        foreign = f[keys[2]]["cluster"][()]
    p = run_cli("refine", d, "--flow-key", FLOW, "--quiet", check_rc=1)
    assert f"FAILED {path} frame {keys[0]}: /{keys[0]}/{RIGID} exists and is not a dataset" in (
        p.stderr
    )
    p = run_cli("cluster", d, "--overwrite", "--quiet", check_rc=1)
    assert f"FAILED {path} frame {keys[1]}: /{keys[1]}/cluster exists and is not a dataset" in (
        p.stderr
    )
    assert f"frame {keys[2]}: dataset /{keys[2]}/cluster was not written by rvloss" in p.stderr
    with h5py.File(path, "r") as f:
        assert f[keys[0]][RIGID]["mine"][()].tolist() == [0, 1, 2]
        assert f[keys[1]]["cluster"]["mine"][()].tolist() == [0, 1, 2, 3]
        assert f[keys[2]]["cluster"][()].tobytes() == foreign.tobytes()
        assert "rvloss" in f[keys[3]]["cluster"].attrs  # rvloss's own: replaced
        assert FREE in f[keys[3]]  # the other frames were refined


# --- broken inputs, long names, concurrent runs ------------------------------------------


def test_dangling_links_fail_their_frame_only(data, tmp_path):
    d = copy(data, tmp_path / "d")
    path = scene_files(d)[0]
    keys = datasets_util.frame_keys(path)
    with h5py.File(path, "r+") as f:
        del f[keys[1]]["lidar"]
        f[keys[1]]["lidar"] = h5py.SoftLink("/nowhere/lidar")
        del f[keys[2]]["lidar"]
        f[keys[2]]["lidar"] = h5py.ExternalLink(str(tmp_path / "missing.h5"), "/lidar")
    p = run_cli("cluster", d, "--quiet", check_rc=1)
    assert f"FAILED {path} frame {keys[1]}: dataset 'lidar' cannot be opened (SoftLink" in (
        p.stderr
    )
    assert f"FAILED {path} frame {keys[2]}: dataset 'lidar' cannot be opened (ExternalLink" in (
        p.stderr
    )
    assert "KeyError" not in p.stderr
    with h5py.File(path, "r") as f:
        assert [k for k in keys if "cluster" in f[k]] == [keys[0]] + keys[3:]


def test_longest_legal_scene_name(data, clustered, tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    name = "s" * 252 + ".h5"  # 255 bytes: NAME_MAX
    (d / name).write_bytes((data / "scene_000.h5").read_bytes())
    run_cli("cluster", d, "--quiet")
    run_cli("refine", d, "--flow-key", FLOW, "--quiet")
    assert temp_files(d) == []
    a, b = read_all(d / name), read_all(clustered / "scene_000.h5")
    assert all(a[k].tobytes() == b[k].tobytes() for k in b if "@" not in k)


def test_live_temporary_copies_of_another_run_are_kept(data, tmp_path):
    d = copy(data, tmp_path / "d")
    path = scene_files(d)[0]
    sleeper = subprocess.Popen(["sleep", "60"])
    try:
        host = socket.gethostname().split(".")[0].replace("-", "_")[:32]
        live = path.with_name(f".{path.name}.rvloss-{host}-{sleeper.pid}-0000abcd.tmp")
        other_host = path.with_name(f".{path.name}.rvloss-elsewhere-1-0000abcd.tmp")
        dead = subprocess.Popen(["true"])
        dead.wait()
        stale = path.with_name(f".{path.name}.rvloss-{host}-{dead.pid}-0000abcd.tmp")
        for t in (live, other_host, stale):
            t.write_bytes(b"x")
        run_cli("cluster", d, "--quiet", "--scenes", path.stem)
        assert live.exists() and other_host.exists() and not stale.exists()
    finally:
        sleeper.kill()
        sleeper.wait()


def test_two_runs_at_once_lose_nothing(data, clustered, tmp_path):
    """Two cluster runs on one folder at the same time: every scene ends complete (one run's
    swap or the other's), whatever fails says so, and nothing is left behind."""
    d = copy(data, tmp_path / "d")
    procs = [
        subprocess.Popen(
            rvloss_cmd("cluster", d, "--quiet", "--threads", "1"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode in (0, 1), err
        if p.returncode:
            assert "was changed by someone else while this run worked on it" in err, err
    assert temp_files(d) == []
    for path in scene_files(d):
        datasets_util.assert_same_datasets(path, clustered / path.name)


def test_main_process_killed_with_workers_leaves_quiet_workers(data, clustered, tmp_path):
    d = copy(data, tmp_path / "d")
    log = tmp_path / "stderr.txt"
    with open(log, "w") as err:
        proc = subprocess.Popen(
            rvloss_cmd("cluster", d, "--workers", "2", "--threads", "1"),
            stdout=subprocess.DEVNULL,
            stderr=err,
            cwd=REPO,
        )
        pid, temp = datasets_util.stop_mid_scene(proc, d)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        os.kill(pid, signal.SIGCONT)
    deadline = time.monotonic() + 120
    while temp_files(d) and time.monotonic() < deadline:  # workers drop their copies, exit
        time.sleep(0.1)
    assert temp_files(d) == []
    text = log.read_text()
    assert "GeneratorExit" not in text and "Traceback" not in text, text
    for path in scene_files(d):
        read_all(path)
        assert same_bytes(path, data / path.name) or same_bytes(path, clustered / path.name)


# --- nothing done, out-of-range ids --------------------------------------------------------


def test_nothing_to_do_is_an_error(data, reference, tmp_path):
    p = run_cli("refine", data, "--flow-key", "flow_typo", check_rc=1)
    assert "no frame has the dataset 'flow_typo' (--flow-key)" in p.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    p = run_cli("cluster", empty, check_rc=1)
    assert "no frame found" in p.stderr
    run_cli("refine", reference, "--flow-key", FLOW, "--quiet")  # all done already: fine


def test_cluster_ids_beyond_int32_fail_the_frame(clustered, tmp_path):
    d = copy(clustered, tmp_path / "d")
    path = scene_files(d)[0]
    keys = datasets_util.frame_keys(path)
    with h5py.File(path, "r+") as f:
        c = f[keys[0]]["cluster"][()].astype(np.int64)
        c[c > 0] += 2**32  # would wrap to the original ids in int32
        f[keys[0]]["ids64"] = c
    p = run_cli("refine", d, "--flow-key", FLOW, "--cluster-key", "ids64", "--quiet", check_rc=1)
    assert f"frame {keys[0]}: dataset 'ids64' has label {int(c.max())}, beyond the int32" in (
        p.stderr
    )
    with h5py.File(path, "r") as f:
        assert RIGID not in f[keys[0]]


# --- eval --index ----------------------------------------------------------------------


def _index_frames(d: Path) -> list[tuple[str, int]]:
    out = []
    for p in scene_files(d):
        out += [(p.stem, int(k)) for k in datasets_util.frame_keys(p)]
    return out


def test_eval_index_evaluates_exactly_its_frames(reference, tmp_path):
    frames = _index_frames(reference)
    chosen = [frames[0], frames[2], frames[7]]  # frames with ground truth
    # index_eval.pkl as OpenSceneFlow's create_eval_pkl.py writes it: a list of lists.
    idx = tmp_path / "index_eval.pkl"
    idx.write_bytes(pickle.dumps([[s, t] for s, t in chosen]))
    p = _eval(reference, "--index", idx, "--json", "-")
    rep = json.loads(p.stdout)
    assert rep["results"][FLOW]["frames"] == 3
    assert rep["index"]["frames"] == 3 and rep["index"]["missing"] == []
    assert "3 frames listed, 0 of them cannot be evaluated" in p.stderr
    # A v2-style index: tuples with numpy integer timestamps, a last frame, an unknown frame
    # and an unknown scene; each missing one named with the reason, the rest evaluated.
    last = _index_frames(reference)[5]
    v2 = [(s, np.int64(t)) for s, t in chosen] + [last, ("scene_000", 1), ("nope", 5)]
    idx2 = tmp_path / "index_eval_v2.pkl"
    idx2.write_bytes(pickle.dumps(v2))
    rep2 = json.loads(_eval(reference, "--index", idx2, "--json", "-").stdout)
    assert rep2["results"] == rep["results"]
    missing = {(m["scene"], m["frame"]): m["why"] for m in rep2["index"]["missing"]}
    assert missing == {
        (last[0], str(last[1])): "the last frame of the scene (no following frame)",
        ("scene_000", "1"): "no such frame in the file",
        ("nope", "5"): "no scene file nope.h5",
    }
    p = _eval(reference, "--index", idx2, "--strict", rc=1)
    assert "--strict: frame" in p.stderr and "nothing was evaluated" in p.stderr


def test_eval_index_refuses_code_and_bad_layouts(reference, tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    bad = tmp_path / "evil.pkl"
    bad.write_bytes(pickle.dumps([Evil()]))
    p = _eval(reference, "--index", bad, rc=2)
    assert "is not an index pickle" in p.stderr and not (tmp_path / "pwned").exists()
    for obj in ({"a": 1}, [("s", -1)], [("s",)], [(1, 2)]):
        f = tmp_path / "bad.pkl"
        f.write_bytes(pickle.dumps(obj))
        p = _eval(reference, "--index", f, rc=2)
        assert "--index:" in p.stderr
    p = _eval(reference, "--strict", rc=2)
    assert "--strict: goes with --index" in p.stderr


# --- refine options --------------------------------------------------------------------


def test_refine_selection_rigid_model_and_step(clustered, tmp_path):
    d = copy(clustered, tmp_path / "d")
    d2 = copy(clustered, tmp_path / "d2")
    opts = ("--selection", "consistency", "--rigid-model", "se2", "--scenes", "scene_000")
    run_cli("refine", d, "--flow-key", FLOW, "--quiet", "--voting-step", "0.02", *opts)
    run_cli("refine", d2, "--flow-key", FLOW, "--quiet", "--step", "0.02", *opts)
    path = scene_files(d)[0]
    assert same_bytes(path, d2 / path.name)
    o = {"flow_key": FLOW, "voting_step": 0.02}
    with h5py.File(path, "r") as f:
        keys = layout.frame_keys(f)
        a = commands.refine_inputs(f, keys, 1, FLOW, "cluster", o)
        r, fr = rvloss.refine(
            a["p0"],
            a["p1"],
            a["f0"],
            a["c0"],
            voting_step=0.02,
            selection="consistency",
            rigid_model="se2",
        )
        ng = ~a["ground0"]
        want = a["flow"].copy()
        want[ng] = np.asarray(r) + a["ego_flow"][ng]
        assert f[keys[1]][RIGID][()].tobytes() == want.astype(np.float32).tobytes()
        prov = json.loads(f[keys[1]][RIGID].attrs["rvloss"])
        assert prov["selection"] == "consistency" and prov["rigid_model"] == "se2"
    plain = copy(clustered, tmp_path / "plain")
    run_cli("refine", plain, "--flow-key", FLOW, "--quiet", "--step", "0.02", *opts[-2:])
    assert not same_bytes(path, plain / path.name)
