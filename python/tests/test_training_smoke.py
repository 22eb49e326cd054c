"""Smoke test of examples/torch (docs/training.md): a few training steps of the pillar network
on a tiny synthetic set through the real Dataset, DataLoader, model, losses and optimiser; the
checkpoint reloads and evaluates. Also the turning cars of the synthetic scenes."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("h5py")
pytest.importorskip("scipy")

from rvloss import _core
from rvloss.datasets import synthetic

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "torch"
sys.path.insert(0, str(EXAMPLES))

import evaluate
import train
from dataset import ScenePairs
from model import PillarFlowNet

TINY = {
    "frames": 3,
    "beams": 16,
    "azimuth_steps": 360,
    "turning_fraction": 0.5,
    "max_yaw_rate": 0.6,
    "num_pedestrians": 2,
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("training")
    synthetic.write_dataset(root / "train", 2, synthetic.SceneSpec(seed=11, **TINY), predicted=())
    synthetic.write_dataset(root / "val", 1, synthetic.SceneSpec(seed=91, **TINY), predicted=())
    subprocess.run(
        [sys.executable, "-m", "rvloss", "cluster", str(root / "train"), "--quiet"], check=True
    )
    return root


def _train(data, out, loss, steps=3, seed=0):
    args = train.parse_args(
        ["--data", str(data / "train"), "--val", str(data / "val"), "--loss", loss,
         "--steps", str(steps), "--batch-size", "2", "--workers", "1", "--val-every", "2",
         "--val-pairs", "2", "--voxel-size", "2.0", "--seed", str(seed), "--threads", "1",
         "--loss-threads", "1", "--out", str(out), "--quiet"]
    )  # fmt: skip
    return train.train(args)


def test_rvloss_training_steps_checkpoint_and_evaluation(data, tmp_path):
    ck = _train(data, tmp_path / "a", "rvloss")
    recs = [json.loads(x) for x in (tmp_path / "a" / "log.jsonl").read_text().splitlines()]
    steps = [r for r in recs if "loss" in r]
    assert len(steps) == 3
    assert all(math.isfinite(r["loss"]) and r["loss"] > 0 for r in steps)
    assert all(set(r["terms"]) == {"rigid0", "free0", "rigid1", "free1"} for r in steps)
    assert all(r["t_loss"] > 0 and r["t_net"] > 0 and r["t_data"] >= 0 for r in steps)
    assert [r["step"] for r in recs if "val" in r] == [0, 2]
    # Every parameter moved from its initialisation (the same seed makes the same model).
    torch.manual_seed(0)
    init = PillarFlowNet(**ck["model_config"]).state_dict()
    moved = [
        k for k, v in init.items() if v.is_floating_point() and not torch.equal(v, ck["model"][k])
    ]
    params = {k for k, _ in PillarFlowNet(**ck["model_config"]).named_parameters()}
    assert params <= set(moved)
    # The saved checkpoint reloads and evaluates; the zero flow is the floor before training.
    model, loaded = evaluate.load_checkpoint(tmp_path / "a" / "model.pt")
    for k, v in ck["model"].items():
        assert torch.equal(model.state_dict()[k], v)
    ds = ScenePairs(data / "val", labels_key=None, need_flow=True)
    res = evaluate.evaluate(model, ds)
    zero = evaluate.evaluate(None, ds)
    assert res["frames"] == zero["frames"] == 2
    for s in (res["summary"], zero["summary"]):
        assert math.isfinite(s["dynamic_mean"]) and math.isfinite(s["epe_mean"])
    assert zero["summary"]["dynamic_mean"] == pytest.approx(1.0)  # zero flow: EPE = speed
    out = tmp_path / "eval.json"
    assert evaluate.main(["--checkpoint", str(tmp_path / "a" / "model.pt"),
                          "--data", str(data / "val"), "--json", str(out)]) == 0  # fmt: skip
    assert json.loads(out.read_text())["summary"]["dynamic_mean"] == pytest.approx(
        res["summary"]["dynamic_mean"]
    )
    # Same seed, same data, same threads: the same weights.
    again = _train(data, tmp_path / "b", "rvloss")
    for k, v in ck["model"].items():
        assert torch.equal(v, again["model"][k]), k


@pytest.mark.parametrize("loss", ["chamfer", "supervised", "rvloss_consistency_se2"])
def test_other_losses_train(data, tmp_path, loss):
    ck = _train(data, tmp_path, loss, steps=2)
    assert math.isfinite(ck["final_loss"]) and ck["final_loss"] > 0


def test_bad_arguments(data, tmp_path):
    with pytest.raises(SystemExit):
        train.parse_args(["--data", "x", "--loss", "nope", "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        train.parse_args(["--data", "x", "--loss", "rvloss", "--steps", "0", "--out", "y"])
    with pytest.raises(ValueError, match="labels_key"):
        ScenePairs(data / "val", labels_key="cluster")[0]
    with pytest.raises(ValueError, match="data_dir"):
        ScenePairs(tmp_path / "missing")
    with pytest.raises(ValueError, match="voxel_size"):
        PillarFlowNet(voxel_size=0.7)
    with pytest.raises(ValueError, match="checkpoint"):
        torch.save({"weights": 1}, tmp_path / "bad.pt")
        evaluate.load_checkpoint(tmp_path / "bad.pt")


def test_turning_cars_ground_truth_lands_on_the_box():
    kw = {
        "seed": 5,
        "beams": 16,
        "azimuth_steps": 360,
        "turning_fraction": 1.0,
        "max_yaw_rate": 0.6,
    }
    frames = synthetic.scene_frames(synthetic.SceneSpec(frames=3, **kw))
    seq = _core.synthetic_sequence(3, preset="drive", **kw)
    objects = seq["objects"]
    turning = np.flatnonzero(objects["arc"])
    rates = np.abs(objects["yaw_rate"][turning])
    assert len(turning) and np.all((rates > 0) & (rates <= 0.6))
    f0, f1 = frames[0], frames[1]
    np.testing.assert_array_equal(f0["flow"], seq["frames"][0]["flow"])  # the face is the core's
    checked = 0
    for i in turning:
        sel = f0["hit"] == i
        if sel.sum() < 5:
            continue
        at1 = f0["lidar"][sel] + f0["flow"][sel]  # in frame 1's sensor frame
        cx, cy, cz, yaw = f1["boxes"][i]
        hx, hy, hz = objects["half_extent"][i]
        dx, dy = at1[:, 0] - cx, at1[:, 1] - cy
        lx = math.cos(yaw) * dx + math.sin(yaw) * dy
        ly = -math.sin(yaw) * dx + math.cos(yaw) * dy
        on_face = np.maximum.reduce([np.abs(lx) / hx, np.abs(ly) / hy, np.abs(at1[:, 2] - cz) / hz])
        assert np.median(np.abs(on_face - 1)) < 0.01  # range noise 1 cm
        checked += 1
    assert checked
    straight = _core.synthetic_sequence(2, preset="drive", **kw, arcs=False)
    assert not straight["objects"]["arc"].any()
