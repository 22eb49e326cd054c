"""rvloss.metrics.evaluate and rvloss.metrics.Accumulator: bit-identical to the C++ tool
(metrics_dump, the report as JSON) for one frame and pooled over several."""

import json
import math

import numpy as np
import pytest
import rvloss

CLASSES = ["CAR", "OTHER_VEHICLES", "PEDESTRIAN", "WHEELED_VRU", "BACKGROUND"]


def random_frame(rng, n, dtype=np.float32):
    points = rng.uniform(-50, 50, (n, 3))
    points[:, 2] = rng.uniform(-2, 4, n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    gt = direction * (rng.uniform(0, 3, n) * (rng.uniform(size=n) < 0.6))[:, None]
    flow = gt + rng.normal(scale=0.1, size=(n, 3))
    classes = rng.integers(-1, 30, n).astype(np.int32)
    return points.astype(dtype), flow.astype(dtype), gt.astype(dtype), classes


def write_frame(d, points, flow, gt, classes, valid=None):
    d.mkdir(parents=True)
    np.save(d / "pc.npy", points)
    np.save(d / "pred.npy", flow)
    np.save(d / "gt.npy", gt)
    np.save(d / "classes.npy", classes.astype(np.int32))
    if valid is not None:
        np.save(d / "valid.npy", valid.astype(bool))
    return d


def dumped(tools, tmp_path, frames, convention):
    out = tmp_path / "metrics.json"
    tools.run("metrics_dump", out, *frames, "--preset", convention)
    return json.loads(out.read_text())


def assert_same_report(got, want):
    """Same keys; every value equal to the JSON's 17 digits (NaN where the JSON has null)."""
    assert set(got) == set(want) == {"three_way", "bucketed"}
    assert set(got["three_way"]) == set(want["three_way"])
    assert set(got["bucketed"]) == set(want["bucketed"]) == {*CLASSES, "mean_dynamic"}

    def same(a, b):
        return math.isnan(a) if b is None else a == b

    for key, value in want["three_way"].items():
        assert same(got["three_way"][key], value), key
    for cls in CLASSES:
        for key in ("static", "dynamic"):
            assert same(got["bucketed"][cls][key], want["bucketed"][cls][key]), (cls, key)
    assert same(got["bucketed"]["mean_dynamic"], want["bucketed"]["mean_dynamic"])


@pytest.mark.parametrize("convention", ["official", "opensceneflow"])
def test_evaluate_bit_identical_to_cpp(tools, tmp_path, convention):
    rng = np.random.default_rng(1)
    frame = random_frame(rng, 5000)
    want = dumped(tools, tmp_path, [write_frame(tmp_path / "f0", *frame)], convention)
    assert_same_report(rvloss.metrics.evaluate(*frame, convention=convention), want)
    assert_same_report(rvloss.metrics.evaluate(*frame, convention), want)


@pytest.mark.parametrize("convention", ["official", "opensceneflow"])
def test_accumulator_pools_frames_as_cpp(tools, tmp_path, convention):
    rng = np.random.default_rng(2)
    frames = [random_frame(rng, n) for n in (3000, 500, 4000)]
    valid = rng.uniform(size=500) < 0.7
    dirs = [
        write_frame(tmp_path / f"f{i}", *f, valid if i == 1 else None) for i, f in enumerate(frames)
    ]
    want = dumped(tools, tmp_path, dirs, convention)
    acc = rvloss.metrics.Accumulator(convention)
    for i, f in enumerate(frames):
        acc.add(*f, valid=valid if i == 1 else None)
    assert acc.frames == 3
    assert_same_report(acc.report(), want)
    assert_same_report(acc.report(), want)  # report() does not change the sums


def test_evaluate_bit_identical_on_av2(tools, tmp_path, av2):
    raw = av2["raw"]
    ground = raw["ground0"].astype(bool)
    frame = (raw["pc0"], raw["estimate0"], raw["flow0"], raw["class0"])
    for convention in ("official", "opensceneflow"):
        d = write_frame(tmp_path / convention / "all", *frame)
        assert_same_report(
            rvloss.metrics.evaluate(*frame, convention=convention),
            dumped(tools, tmp_path / convention, [d], convention),
        )
    d = write_frame(tmp_path / "nonground", *frame, ~ground)
    assert_same_report(
        rvloss.metrics.evaluate(*frame, valid=~ground), dumped(tools, tmp_path, [d], "official")
    )


def test_float64_and_layouts():
    rng = np.random.default_rng(3)
    points, flow, gt, classes = random_frame(rng, 2000, np.float64)
    base = rvloss.metrics.evaluate(points, flow, gt, classes)
    strided = rvloss.metrics.evaluate(
        np.asfortranarray(points), np.hstack([flow, gt])[:, :3], gt, classes.astype(np.int64)
    )
    assert json.dumps(strided) == json.dumps(base)
    mixed = rvloss.metrics.evaluate(points.astype(np.float32), flow, gt, classes)
    assert set(mixed) == set(base)


def test_empty_accumulator_reports_nan():
    report = rvloss.metrics.Accumulator().report()
    assert math.isnan(report["three_way"]["mean"])
    assert math.isnan(report["bucketed"]["CAR"]["dynamic"])


@pytest.mark.parametrize("convention", ["official", "opensceneflow"])
def test_merged_accumulators_pool_as_one(convention):
    rng = np.random.default_rng(4)
    frames = [random_frame(rng, n) for n in (2000, 700, 3000, 1500)]
    one = rvloss.metrics.Accumulator(convention)
    for f in frames:
        one.add(*f)
    parts = [rvloss.metrics.Accumulator(convention) for _ in range(2)]
    for i, f in enumerate(frames):
        parts[i // 2].add(*f)

    def merged(order):
        total = rvloss.metrics.Accumulator(convention)
        for i in order:
            total.merge(parts[i])
        return total

    a, b = merged([0, 1]), merged([0, 1])
    assert a.frames == one.frames == 4
    assert json.dumps(a.report()) == json.dumps(b.report())  # a fixed order: identical
    got, want = a.report(), one.report()
    for key, value in want["three_way"].items():
        assert got["three_way"][key] == pytest.approx(value, rel=1e-12, nan_ok=True), key
    for cls in CLASSES:
        for key in ("static", "dynamic"):
            w = want["bucketed"][cls][key]
            assert got["bucketed"][cls][key] == pytest.approx(w, rel=1e-12, nan_ok=True)
    double = merged([0])
    double.merge(double)  # itself: every frame twice
    assert double.frames == 4
    assert double.report()["three_way"]["mean"] == pytest.approx(
        parts[0].report()["three_way"]["mean"], rel=1e-12
    )


def test_merge_refuses_another_convention():
    a, b = rvloss.metrics.Accumulator("official"), rvloss.metrics.Accumulator("opensceneflow")
    with pytest.raises(ValueError, match="^other: has convention 'opensceneflow'") as e:
        a.merge(b)
    assert e.value.argument == "other"
    with pytest.raises(TypeError):
        a.merge(None)
