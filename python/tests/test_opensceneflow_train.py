"""Training through the drop-in as a user would: a synthetic scene in OpenSceneFlow's layout,
``python -m rvloss cluster`` over it, labels read by ``+ssl_label=cluster_auto`` (the documented
line in their src/autolabel.py), ``loss_fn=rvLoss`` (the documented lines in their losses), a
tiny model and three optimizer steps in each trainer generation."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
from datasets_util import run_cli
from opensceneflow_trainers import current_step, fake_tree, lightning_loss, older_step
from rvloss.datasets import synthetic
from test_opensceneflow import docs_block


def load_pairs(path, ssl_label):
    """[(pc0, pc1, labels0, labels1, pose0, pose1)] of a scene file as their HDF5Dataset and
    collate give them: lidar[:, :3], ground removed, labels from ssl_label(f[key])."""
    out = []
    with h5py.File(path, "r") as f:
        keys = sorted(f.keys(), key=int)
        for a, b in zip(keys, keys[1:]):
            fa, fb = f[a], f[b]
            ga, gb = fa["ground_mask"][:], fb["ground_mask"][:]
            out.append(
                (
                    fa["lidar"][:][:, :3][~ga],
                    fb["lidar"][:][:, :3][~gb],
                    ssl_label(fa)[~ga],
                    ssl_label(fb)[~gb],
                    fa["pose"][:],
                    fb["pose"][:],
                )
            )
    return out


class TinyFlow(torch.nn.Module):
    """A per-point MLP standing in for a scene-flow network."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(0)
        self.net = torch.nn.Sequential(
            torch.nn.Linear(3, 16), torch.nn.ReLU(), torch.nn.Linear(16, 3)
        )

    def forward(self, pairs):
        """batch and res_dict as their collate and model produce them (pc0 moved into pc1's
        frame by the ego motion inv(pose1) @ pose0; points within 50 m kept)."""
        pc0s, pc1s, l0s, l1s, idx0, idx1, flows = [], [], [], [], [], [], []
        for pc0, pc1, lab0, lab1, pose0, pose1 in pairs:
            t = np.linalg.inv(pose1.astype(np.float64)) @ pose0.astype(np.float64)
            p0 = torch.from_numpy((pc0 @ t[:3, :3].T + t[:3, 3]).astype(np.float32))
            p1 = torch.from_numpy(pc1)
            v0 = torch.nonzero(p0[:, :2].abs().amax(1) < 50).squeeze(1)
            v1 = torch.nonzero(p1[:, :2].abs().amax(1) < 50).squeeze(1)
            pc0s.append(p0)
            pc1s.append(p1)
            l0s.append(torch.from_numpy(lab0))
            l1s.append(torch.from_numpy(lab1))
            idx0.append(v0)
            idx1.append(v1)
            flows.append(self.net(p0[v0] / 50.0))
        pad = torch.nn.utils.rnn.pad_sequence
        batch = {
            "pose0": [torch.from_numpy(p[4]) for p in pairs],
            "pc0_dynamic": pad(l0s, batch_first=True, padding_value=0),
            "pc1_dynamic": pad(l1s, batch_first=True, padding_value=0),
        }
        res = {
            "pc0_points_lst": [p[i] for p, i in zip(pc0s, idx0)],
            "pc1_points_lst": [p[i] for p, i in zip(pc1s, idx1)],
            "pc0_valid_point_idxes": idx0,
            "pc1_valid_point_idxes": idx1,
            "flow": flows,
        }
        return batch, res


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("osf_train")
    synthetic.write_dataset(d, 1, synthetic.SceneSpec(frames=3, seed=7))
    run_cli("cluster", d, "--quiet", subprocess_=True)
    return d / "scene_000.h5"


@pytest.mark.parametrize("generation", ["current", "older"])
def test_three_steps_through_the_drop_in(scene, tmp_path, monkeypatch, generation):
    import_func = fake_tree(
        tmp_path,
        monkeypatch,
        docs_block("osf-lossfuncs"),
        docs_block("osf-autolabel"),
    )
    ssl_label = import_func("src.autolabel.cluster_auto")
    loss_fn = import_func("src.lossfuncs.rvLoss")
    pairs = load_pairs(scene, ssl_label)
    assert len(pairs) == 2
    for pair in pairs:  # HDBSCAN clusters of all non-ground points, not only moving ones
        assert pair[2].dtype == np.int16 and (pair[2] > 0).mean() > 0.9

    model = TinyFlow()
    start = [p.detach().clone() for p in model.parameters()]
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(3):
        batch, res = model(pairs)
        if generation == "current":
            _, total = current_step(loss_fn, batch, res, {"rvloss": 1.0})
            loss = lightning_loss(total)
        else:
            loss, _ = older_step(loss_fn, batch, res)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert all(np.isfinite(losses)) and losses[0] > 0, losses
    moved = [not torch.equal(a, b.detach()) for a, b in zip(start, model.parameters())]
    assert all(moved)
