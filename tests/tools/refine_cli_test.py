#!/usr/bin/env python3
"""Command-line tests of rvloss-refine: one success case on a small synthetic pair and the bad
file cases (wrong dtype, wrong shape, truncated, missing, garbage, out-of-range classes, a bad
frame late in a list). Every failure must exit non-zero with exactly one line on stderr and
leave no output behind. Inputs are generated here at run time.

  refine_cli_test.py --tool build/examples/rvloss-refine [--work DIR]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def make_pair(d, seed=0):
    """Two boxes (a car moving 0.5 m in x, a static one) over scattered background points."""
    rng = np.random.default_rng(seed)
    d.mkdir(parents=True, exist_ok=True)
    car = rng.uniform([-2, -1, 0.2], [2, 1, 1.6], (300, 3)) + [10, 5, 0]
    box = rng.uniform([-1, -1, 0.2], [1, 1, 2.0], (200, 3)) + [-8, -6, 0]
    bg = rng.uniform([-30, -30, 0], [30, 30, 3], (400, 3))
    ground = np.c_[rng.uniform(-30, 30, (100, 2)), np.zeros(100)]
    pc0 = np.vstack([car, box, bg, ground]).astype(np.float32)
    motion = np.zeros_like(pc0)
    motion[:300] = [0.5, 0.0, 0.0]
    pc1 = (pc0 + motion + rng.normal(scale=0.005, size=pc0.shape)).astype(np.float32)
    est = (motion + rng.normal(scale=0.08, size=pc0.shape)).astype(np.float32)
    classes = np.full(len(pc0), -1, np.int32)
    classes[:300] = 18
    labels = np.full(len(pc0), -1, np.int32)
    labels[:300], labels[300:500] = 0, 1
    ground_mask = np.zeros(len(pc0), np.uint8)
    ground_mask[900:] = 1
    for name, a in [
        ("pc0", pc0),
        ("pc1", pc1),
        ("estimate0", est),
        ("flow0", motion),
        ("class0", classes),
        ("labels0", labels),
        ("ground0", ground_mask),
        ("ground1", ground_mask),
    ]:
        np.save(d / f"{name}.npy", a)
    return pc0, motion, est


def run(tool, args):
    return subprocess.run([tool, "--quiet", *args], capture_output=True, text=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tool", required=True)
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="refine_cli_"))
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    failures = []

    def check(cond, what):
        print(("ok   " if cond else "FAIL ") + what)
        if not cond:
            failures.append(what)

    good = work / "good"
    pc0, motion, est = make_pair(good)

    # Success: labels from the folder, ground removed, metrics JSON, PNG.
    out = work / "out_ok"
    r = run(
        a.tool,
        [
            "--dir",
            str(good),
            "--out",
            str(out),
            "--json",
            str(work / "ok.json"),
            "--png",
            str(work / "ok.png"),
            "--threads",
            "2",
        ],
    )
    check(r.returncode == 0, f"success case exits 0 (stderr: {r.stderr.strip()})")
    if r.returncode == 0:
        rigid, free = np.load(out / "rigid.npy"), np.load(out / "free.npy")
        check(rigid.dtype == np.float32 and rigid.shape == pc0.shape, "rigid.npy is float32 (N, 3)")
        check(free.dtype == np.float32 and free.shape == pc0.shape, "free.npy is float32 (N, 3)")
        check(np.allclose(rigid[:300], [0.5, 0, 0], atol=0.011), "car rigid flow is (0.5, 0, 0)")
        check(np.all(rigid[900:] == 0) and np.all(free[900:] == 0), "ground rows are zero")
        js = json.loads((work / "ok.json").read_text())
        check(sorted(js) == ["free", "input", "rigid"], "JSON top-level keys")
        for k in js:
            check(sorted(js[k]) == ["bucketed", "three_way"], f"JSON {k} keys")
            check(
                sorted(js[k]["three_way"])
                == ["background_static", "foreground_dynamic", "foreground_static", "mean"],
                f"{k} three_way keys",
            )
            check(
                sorted(js[k]["bucketed"])
                == [
                    "BACKGROUND",
                    "CAR",
                    "OTHER_VEHICLES",
                    "PEDESTRIAN",
                    "WHEELED_VRU",
                    "mean_dynamic",
                ],
                f"{k} bucketed keys",
            )
            check(js[k]["bucketed"]["PEDESTRIAN"]["dynamic"] is None, f"{k} empty class is null")
        check(
            js["rigid"]["bucketed"]["CAR"]["dynamic"] < js["input"]["bucketed"]["CAR"]["dynamic"],
            "rigid flow improves the car",
        )
        check((work / "ok.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", "PNG written")
        check(not list(out.glob("*.tmp-*")), "no temporary files left")

    # Explicit files, clustering with DBSCAN, no labels.
    out = work / "out_files"
    r = run(
        a.tool,
        [
            "--source",
            str(good / "pc0.npy"),
            "--target",
            str(good / "pc1.npy"),
            "--flow",
            str(good / "estimate0.npy"),
            "--cluster",
            "dbscan",
            "--out",
            str(out),
            "--k",
            "5",
            "--step",
            "0.02",
        ],
    )
    check(r.returncode == 0 and (out / "rigid.npy").exists(), "explicit files with DBSCAN")

    def bad_case(name, mutate, extra=()):
        d = work / f"bad_{name}"
        shutil.copytree(good, d)
        mutate(d)
        out_dir = work / f"out_{name}"
        js = work / f"{name}.json"
        png = work / f"{name}.png"
        r = run(
            a.tool,
            [
                "--dir",
                str(good),
                "--dir",
                str(d),
                "--out",
                str(out_dir),
                "--json",
                str(js),
                "--png",
                str(png),
                *extra,
            ],
        )
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        ok = (
            r.returncode == 1
            and len(lines) == 1
            and lines[0].startswith("rvloss-refine: error:")
            and not out_dir.exists()
            and not js.exists()
            and not png.exists()
        )
        check(ok, f"{name}: exit {r.returncode}, stderr {lines}, nothing written")

    def save(d, name, a):
        np.save(d / f"{name}.npy", a)

    bad_case(
        "dtype_source_int32", lambda d: save(d, "pc0", np.load(d / "pc0.npy").astype(np.int32))
    )
    bad_case("dtype_flow_int64", lambda d: save(d, "estimate0", np.zeros((1000, 3), np.int64)))
    bad_case("dtype_classes_float", lambda d: save(d, "class0", np.zeros(1000, np.float32)))
    bad_case("shape_flow_cols", lambda d: save(d, "estimate0", np.zeros((1000, 2), np.float32)))
    bad_case("shape_flow_rows", lambda d: save(d, "estimate0", np.zeros((999, 3), np.float32)))
    bad_case("shape_gt_rows", lambda d: save(d, "flow0", np.zeros((10, 3), np.float32)))
    bad_case("shape_classes_2d", lambda d: save(d, "class0", np.zeros((1000, 2), np.int32)))
    bad_case("shape_ground_rows", lambda d: save(d, "ground1", np.zeros(5, np.uint8)))
    bad_case("shape_3d", lambda d: save(d, "pc1", np.zeros((10, 3, 1), np.float32)))

    def truncate(d):
        b = (d / "pc1.npy").read_bytes()
        (d / "pc1.npy").write_bytes(b[: len(b) // 2])

    bad_case("truncated_target", truncate)
    bad_case("truncated_header", lambda d: (d / "estimate0.npy").write_bytes(b"\x93NUMPY\x01\x00"))
    bad_case("missing_target", lambda d: (d / "pc1.npy").unlink())
    bad_case("garbage_labels", lambda d: (d / "labels0.npy").write_bytes(b"not a npy file"))
    bad_case("classes_out_of_range", lambda d: save(d, "class0", np.full(1000, 40, np.int32)))
    bad_case("nan_in_flow", lambda d: save(d, "estimate0", np.full((1000, 3), np.nan, np.float32)))

    # Usage errors exit 2.
    r = run(a.tool, ["--dir", str(good)])
    check(r.returncode == 2, "missing --out is a usage error (2)")
    r = run(a.tool, ["--dir", str(good), "--out", str(work / "x"), "--k", "abc"])
    check(r.returncode == 2 and not (work / "x").exists(), "--k abc is a usage error (2)")
    r = run(a.tool, ["--dir", str(good), "--out", str(work / "y"), "--k", "0"])
    check(r.returncode == 1 and not (work / "y").exists(), "--k 0 is rejected by refine")

    # --selection and --rigid-model (docs/semantics.md "Beyond the paper").
    for flags in (
        ["--selection", "consistency"],
        ["--rigid-model", "se2"],
        ["--selection", "consistency", "--rigid-model", "se2"],
    ):
        out = work / ("out_" + "_".join(flags[1::2]))
        r = run(a.tool, ["--dir", str(good), "--out", str(out), *flags])
        ok = r.returncode == 0 and (out / "rigid.npy").exists()
        if ok:
            ok = np.allclose(np.load(out / "rigid.npy")[:300], [0.5, 0, 0], atol=0.011)
        check(ok, f"{' '.join(flags)}: exits 0, car rigid flow (0.5, 0, 0)")
    for flags in (
        ["--selection", "vote"],
        ["--rigid-model", "rotation"],
        ["--single-stage", "--selection", "consistency"],
    ):
        r = run(a.tool, ["--dir", str(good), "--out", str(work / "z"), *flags])
        check(
            r.returncode == 2 and not (work / "z").exists(), f"{' '.join(flags)}: usage error (2)"
        )

    # Issue 16, finding 6: nothing left behind on failure, multi-file output all or nothing,
    # existing files at temporary names untouched.
    bad = work / "bad_truncated_target"  # made by bad_case above

    def content(path):
        return path.read_bytes() if path.is_file() else None

    def one_error_line(r):
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        return (
            r.returncode == 1 and len(lines) == 1 and lines[0].startswith("rvloss-refine: error:")
        )

    r = run(a.tool, ["--dir", str(bad), "--out", str(work / "n1" / "n2" / "n3")])
    check(
        one_error_line(r) and not (work / "n1").exists(),
        "finding 6: --out a/b/c with a bad input removes a/b/c and its created parents",
    )
    keep = work / "out_keep"
    keep.mkdir()
    (keep / "rigid.npy").write_bytes(b"OLD")
    (keep / "free.npy").mkdir()
    r = run(a.tool, ["--dir", str(good), "--out", str(keep), "--k", "3"])
    check(
        one_error_line(r)
        and content(keep / "rigid.npy") == b"OLD"
        and (keep / "free.npy").is_dir()
        and r.stdout == ""
        and sorted(p.name for p in keep.iterdir()) == ["free.npy", "rigid.npy"],
        "finding 6: a failing rename (free.npy is a folder) keeps rigid.npy and prints nothing",
    )
    for flag in ("--json", "--png"):
        target = work / f"existing_dir{flag}"
        target.mkdir()
        out_dir = work / f"out_existing{flag}"
        r = run(a.tool, ["--dir", str(good), "--out", str(out_dir), flag, str(target)])
        check(
            one_error_line(r)
            and not out_dir.exists()
            and target.is_dir()
            and not list(target.iterdir())
            and r.stdout == ""
            and not list(work.glob("existing_dir*.tmp-*")),
            f"finding 6: {flag} naming an existing folder writes nothing and prints nothing",
        )
    coll = work / "out_collision"
    coll.mkdir()
    (coll / "rigid.npy.tmp-rvloss-refine").write_bytes(b"MINE")
    r = run(a.tool, ["--dir", str(bad), "--out", str(coll)])
    r2 = run(a.tool, ["--dir", str(good), "--out", str(coll)])
    check(
        one_error_line(r)
        and r2.returncode == 0
        and content(coll / "rigid.npy.tmp-rvloss-refine") == b"MINE"
        and sorted(p.name for p in coll.iterdir())
        == ["free.npy", "rigid.npy", "rigid.npy.tmp-rvloss-refine"],
        "finding 6: an existing file at the old temporary name is neither used nor deleted",
    )

    # Finding 7: unreadable frame folders exit 1 with one line (once SIGABRT, exit 134).
    long_dir = work / ("x" * 300)
    r = run(a.tool, ["--dir", str(long_dir), "--out", str(work / "out_long")])
    check(
        one_error_line(r) and not (work / "out_long").exists(),
        f"finding 7: --dir with a 300-character component exits 1 (exit {r.returncode})",
    )
    (work / "long.txt").write_text(f"{good}\n{long_dir}\n")
    r = run(a.tool, ["--list", str(work / "long.txt"), "--out", str(work / "out_long_list")])
    check(
        one_error_line(r) and not (work / "out_long_list").exists(),
        f"finding 7: --list naming a 300-character component exits 1 (exit {r.returncode})",
    )
    loop = work / "loop"
    loop.symlink_to(loop)
    r = run(a.tool, ["--dir", str(loop / "frame"), "--out", str(work / "out_loop")])
    check(
        one_error_line(r) and not (work / "out_loop").exists(),
        f"finding 7: --dir below a symbolic link loop exits 1 (exit {r.returncode})",
    )
    if os.geteuid() != 0:  # root searches any folder; the link loop above covers the same path
        locked = work / "locked"
        shutil.copytree(good, locked / "frame")
        locked.chmod(0)
        r = run(a.tool, ["--dir", str(locked / "frame"), "--out", str(work / "out_locked")])
        locked.chmod(0o755)
        check(
            one_error_line(r) and not (work / "out_locked").exists(),
            f"finding 7: --dir below an unsearchable folder exits 1 (exit {r.returncode})",
        )

    # Finding 8: integer options out of the int range are usage errors (once undefined
    # behaviour); cluster counts for labels near INT_MAX and non-contiguous labels; ground
    # masks hold 0 or 1; usage errors are one line.
    def usage_line(r):
        lines = [l for l in r.stderr.splitlines() if l.strip()]
        return (
            r.returncode == 2 and len(lines) == 1 and lines[0].startswith("rvloss-refine: usage:")
        )

    for flag, value in [
        ("--k", "1e10"),
        ("--k", "nan"),
        ("--k", "2147483648"),
        ("--k", "-2147483649"),
        ("--k", "2.5"),
        ("--threads", "1e12"),
        ("--min-points", "1e10"),
        ("--png-radius", "inf"),
    ]:
        out_dir = work / "out_int"
        r = run(a.tool, ["--dir", str(good), "--out", str(out_dir), flag, value])
        check(
            usage_line(r) and not out_dir.exists(),
            f"finding 8: {flag} {value} is a one-line usage error (exit {r.returncode})",
        )
    for name, labels, want in [
        ("int_max", (2**31 - 1, 5), 2),
        ("gap", (0, 7), 2),
        ("one", (3, 3), 1),
    ]:
        d = work / f"labels_{name}"
        shutil.copytree(good, d)
        lab = np.full(len(pc0), -1, np.int32)
        lab[:300], lab[300:500] = labels
        np.save(d / "labels0.npy", lab)
        r = run(a.tool, ["--dir", str(d), "--out", str(work / f"out_labels_{name}")])
        check(
            r.returncode == 0 and f", {want} clusters" in r.stdout,
            f"finding 8: labels {labels} count {want} clusters ({r.stdout.splitlines()[:1]})",
        )
    for name, mask in [
        ("minus_one", np.r_[np.zeros(900), -np.ones(100)].astype(np.int32)),
        ("two", np.r_[np.zeros(900), np.full(100, 2)].astype(np.uint8)),
    ]:
        d = work / f"ground_{name}"
        shutil.copytree(good, d)
        np.save(d / "ground0.npy", mask)
        out_dir = work / f"out_ground_{name}"
        r = run(a.tool, ["--dir", str(d), "--out", str(out_dir)])
        check(
            one_error_line(r) and "expected 0 or 1" in r.stderr and not out_dir.exists(),
            f"finding 8: ground mask {name} is an error (exit {r.returncode})",
        )
    for args_ in (
        ["--dir", str(good)],
        ["--bogus"],
        ["--dir", str(good), "--out"],
        ["--out", str(work / "u"), "--cluster", "kmeans", "--dir", str(good)],
    ):
        r = run(a.tool, args_)
        check(usage_line(r) and not (work / "u").exists(), f"usage error {args_[-1]} is one line")
    r = run(a.tool, ["--help"])
    check(r.returncode == 0 and r.stdout.startswith("usage: rvloss-refine"), "--help prints usage")

    print(f"refine_cli_test: {len(failures)} failure(s)")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
