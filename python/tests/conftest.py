"""Shared fixtures of the rvloss Python tests.

- ``tools``: the C++ dump executables (tests/tools/*_dump) that the bit-identity tests compare
  against, from ``$RVLOSS_TOOLS_DIR`` (scripts/test.sh sets it) or ``build/release/tests``;
- ``av2``: the real pair of ``../shared/data/av2-demo`` (non-ground points);
- ``synthetic``: synthetic pairs written by ``rvloss_dump scene``.

In CI (``CI=true``) a skipped test fails: nothing may skip for a missing install or data set.
"""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("RVLOSS_SHARED_DIR", REPO.parent / "shared"))
AV2 = SHARED / "data" / "av2-demo"


def in_ci():
    return os.environ.get("CI", "").lower() == "true"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if in_ci() and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped in CI (CI=true), which counts as a failure: {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """A module skipped at collection (pytest.importorskip) fails in CI too."""
    outcome = yield
    report = outcome.get_result()
    if in_ci() and report.skipped:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped in CI (CI=true), which counts as a failure: {reason}"


# The dataset tools' tests (test_datasets*.py): one pristine OpenSceneFlow-layout dataset per
# session, and the same after a serial `cluster` then `refine`.
@pytest.fixture(scope="session")
def base(tmp_path_factory) -> Path:
    return tmp_path_factory.getbasetemp()


@pytest.fixture(scope="session")
def data(base) -> Path:
    import datasets_util

    return datasets_util.pristine(base)


@pytest.fixture(scope="session")
def reference(base, data) -> Path:
    """The pristine dataset after a serial ``cluster`` then ``refine``."""
    import datasets_util

    return datasets_util.reference(base, data)


class Tools:
    """Runs the C++ dump executables in a folder of the test's own."""

    def __init__(self, directory):
        self.dir = Path(directory)

    def path(self, name):
        exe = self.dir / name
        if not exe.is_file():
            pytest.skip(f"{exe} not built (cmake --build <build> --target {name})")
        return str(exe)

    def run(self, name, *args):
        cmd = [self.path(name), *map(str, args)]
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stdout}{done.stderr}"
        return done.stdout


@pytest.fixture(scope="session")
def tools():
    return Tools(os.environ.get("RVLOSS_TOOLS_DIR", REPO / "build" / "release" / "tests"))


def load_pair(directory, dtype=np.float64):
    """(P0, P1, F0, c0, c1) of a folder written by rvloss_dump scene (clouds cast to dtype)."""
    d = Path(directory)
    clouds = [np.load(d / f"{n}.npy").astype(dtype) for n in ("P0", "P1", "F0")]
    return (*clouds, np.load(d / "c0.npy"), np.load(d / "c1.npy"))


@pytest.fixture(scope="session")
def synthetic(tools, tmp_path_factory):
    """Folder maker: synthetic(n, seed) -> Path of P0/P1/F0/c0/c1 .npy (made once per pair)."""
    made = {}

    def make(n=5000, seed=3):
        if (n, seed) not in made:
            d = tmp_path_factory.mktemp(f"scene{n}_{seed}")
            tools.run("rvloss_dump", "scene", n, seed, d)
            made[(n, seed)] = d
        return made[(n, seed)]

    return make


@pytest.fixture(scope="session")
def av2():
    """The av2-demo pair: dict of float32 arrays (non-ground points) and the raw files."""
    if not (AV2 / "pc0.npy").is_file():
        pytest.skip(f"{AV2} not found (the real-data tests need ../shared/data/av2-demo)")
    raw = {p.stem: np.load(p) for p in AV2.glob("*.npy")}
    keep0, keep1 = raw["ground0"] == 0, raw["ground1"] == 0
    return {
        "raw": raw,
        "P0": raw["pc0"][keep0],
        "P1": raw["pc1"][keep1],
        "F0": raw["estimate0"][keep0],
        "gt0": raw["flow0"][keep0],
        "class0": raw["class0"][keep0],
    }


@pytest.fixture(scope="session")
def av2_pair(av2, tools, tmp_path_factory):
    """Folder with the av2-demo pair as run_parity.py builds it: float64 non-ground clouds,
    estimate0 as F0, DBSCAN(0.5 m, 5) clusters from the C++ tool."""
    d = tmp_path_factory.mktemp("av2")
    for name in ("P0", "P1", "F0"):
        np.save(d / f"{name}.npy", av2[name].astype(np.float64))
    for c, name in ((0, "P0"), (1, "P1")):
        tools.run("rvloss_dump", "dbscan", d / f"{name}.npy", d / f"c{c}.npy", 0.5, 5)
    return d
