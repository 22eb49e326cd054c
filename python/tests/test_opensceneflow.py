"""rvloss.opensceneflow.rvLoss on res_dicts built the way OpenSceneFlow's trainer builds them."""

from __future__ import annotations

import importlib
import os
import re
import sys

import numpy as np
import pytest
import rvloss.opensceneflow as osf
import rvloss.torch as rt
import torch
from torch_scenes import make_pair

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TERMS = ("rigid0", "free0", "rigid1", "free1")


def stored(c: np.ndarray, convention: str, rng) -> np.ndarray:
    """rvloss labels (-1 = noise, clusters >= 0) as OpenSceneFlow stores them: "plain" has 0 =
    noise and clusters from 1; "seflow_auto" has 0 = background, 1 = dynamic but no cluster and
    clusters from 2 (its shiftClusterid)."""
    if convention == "plain":
        return np.where(c >= 0, c + 1, 0).astype(np.int16)
    s = np.where(c >= 0, c + 2, 0)
    noise = np.flatnonzero(c < 0)
    s[noise[rng.random(noise.size) < 0.5]] = 1
    return s.astype(np.int16)


def trainer_inputs(sizes, convention="plain", seed=0):
    """What the trainer holds before its loss: the collated `batch` (clouds padded with NaN,
    labels padded with 0, as its collate function pads them) and the model's `res_dict`
    (valid points per sample, their indices into the padded rows, the predicted flows).
    Returns (batch, res, per-sample reference inputs with rvloss labels)."""
    rng = np.random.default_rng(seed)
    pcs0, pcs1, labs0, labs1, idx0, idx1, flows, ref = [], [], [], [], [], [], [], []
    for b, n in enumerate(sizes):
        P0, P1, F0, c0, c1 = make_pair(n, 100 + b)
        # Points the model drops (outside its range): the labels follow its valid indices.
        v0 = np.sort(rng.choice(len(P0), len(P0) - len(P0) // 20, replace=False))
        v1 = np.sort(rng.choice(len(P1), len(P1) - len(P1) // 20, replace=False))
        pcs0.append(torch.from_numpy(P0).float())
        pcs1.append(torch.from_numpy(P1).float())
        labs0.append(torch.from_numpy(stored(c0, convention, rng)))
        labs1.append(torch.from_numpy(stored(c1, convention, rng)))
        idx0.append(torch.from_numpy(v0))
        idx1.append(torch.from_numpy(v1))
        flows.append(torch.from_numpy(F0[v0]).float().requires_grad_())
        ref.append(
            (
                torch.from_numpy(P0[v0]).float(),
                torch.from_numpy(P1[v1]).float(),
                flows[-1],
                torch.from_numpy(c0[v0]),
                torch.from_numpy(c1[v1]),
            )
        )
    pad = torch.nn.utils.rnn.pad_sequence
    batch = {
        "pose0": [torch.eye(4) for _ in sizes],
        "pc0": pad(pcs0, batch_first=True, padding_value=float("nan")),
        "pc1": pad(pcs1, batch_first=True, padding_value=float("nan")),
        "pc0_dynamic": pad(labs0, batch_first=True, padding_value=0),
        "pc1_dynamic": pad(labs1, batch_first=True, padding_value=0),
    }
    res = {
        "pc0_points_lst": [batch["pc0"][i][idx0[i]] for i in range(len(sizes))],
        "pc1_points_lst": [batch["pc1"][i][idx1[i]] for i in range(len(sizes))],
        "pc0_valid_point_idxes": idx0,
        "pc1_valid_point_idxes": idx1,
        "flow": flows,
    }
    return batch, res, ref


def loss_dict(batch, res, add_seloss):
    """The dict the trainer's ssl_loss_calculator hands to its loss function."""
    bz = len(batch["pose0"])
    d = {
        "pc0_list": [res["pc0_points_lst"][i] for i in range(bz)],
        "est_flow_list": [res["flow"][i] for i in range(bz)],
        "pc0_labels_list": [
            batch["pc0_dynamic"][i][res["pc0_valid_point_idxes"][i]] for i in range(bz)
        ],
        "batch_size": bz,
    }
    frames = [
        k[: -len("_points_lst")] for k in res if k.startswith("pc") and k.endswith("_points_lst")
    ]
    frames.remove("pc0")
    for f in frames:
        d[f"{f}_list"] = [res[f"{f}_points_lst"][i] for i in range(bz)]
        d[f"{f}_labels_list"] = [
            batch[f"{f}_dynamic"][i][res[f"{f}_valid_point_idxes"][i]] for i in range(bz)
        ]
    d["loss_weights_dict"] = add_seloss
    d["cluster_loss_args"] = {}
    return d


def trainer_total(loss_fn, d, add_seloss):
    """The trainer's total: the add_seloss-weighted sum of the named terms that are not NaN."""
    out = loss_fn(d)
    total = 0.0
    for name, w in add_seloss.items():
        if not torch.isnan(out[name]):
            total = total + w * out[name]
    return out, total


@pytest.mark.parametrize("convention, noise", [("plain", (0,)), ("seflow_auto", (0, 1))])
def test_rvloss_on_a_trainer_res_dict(convention, noise):
    batch, res, ref = trainer_inputs((900, 1300, 600), convention)
    add = {"rvloss": 1.0}
    d = loss_dict(batch, res, add)
    out, total = trainer_total(lambda x: osf.rvLoss(x, noise_labels=noise), d, add)
    assert set(out) == {"rvloss", *TERMS}
    assert all(v.dim() == 0 and v.requires_grad for v in out.values())
    total.backward()
    got = [f.grad.clone() for f in res["flow"]]

    # The same batch through rvloss.torch with rvloss's labels (-1 = noise).
    flows = [f.detach().clone().requires_grad_() for f in res["flow"]]
    cols = [list(x) for x in zip(*ref)]
    loss, aux = rt.rvloss(cols[0], cols[1], flows, cols[3], cols[4])
    loss.backward()
    assert out["rvloss"].item() == loss.item()
    for t in TERMS:
        assert out[t].item() == aux[t].item()
    for a, b in zip(got, flows):
        assert torch.equal(a, b.grad)


def test_term_weights_in_add_seloss():
    batch, res, _ = trainer_inputs((500, 700), "plain", seed=1)
    add = {"rigid0": 0.5, "free0": 1.0, "rigid1": 0.5, "free1": 1.0}
    _out, total = trainer_total(osf.rvLoss, loss_dict(batch, res, add), add)
    _, ref = trainer_total(
        lambda x: osf.rvLoss(x, rigid_weight=0.5),
        loss_dict(batch, res, {"rvloss": 1.0}),
        {"rvloss": 1.0},
    )
    assert total.item() == pytest.approx(ref.item(), rel=1e-6)


def test_make_loss_and_options():
    batch, res, _ = trainer_inputs((400, 500), "seflow_auto", seed=2)
    d = loss_dict(batch, res, {"rvloss": 1.0})
    fn = osf.make_loss(noise_labels=(0, 1), k=5, bidirectional=False)
    assert fn.__name__ == "rvLoss" and callable(fn)
    a, b = fn(d), fn(d, None)
    c = osf.rvLoss(d, noise_labels=[0, 1], k=5, bidirectional=False)
    assert set(a) == {"rvloss", "rigid0", "free0"}
    assert a["rvloss"].item() == b["rvloss"].item() == c["rvloss"].item()


def test_to_rvloss_labels():
    lab = torch.tensor([0, 1, 2, 5, 0, 7], dtype=torch.int16)
    assert osf.to_rvloss_labels(lab).tolist() == [-1, 1, 2, 5, -1, 7]
    assert osf.to_rvloss_labels(lab, (0, 1)).tolist() == [-1, -1, 2, 5, -1, 7]
    assert osf.to_rvloss_labels(lab, 7).tolist() == [0, 1, 2, 5, 0, -1]
    assert osf.to_rvloss_labels(lab.to(torch.uint8)).dtype == torch.int32


def _docs_lines():
    """The lines docs/python.md tells OpenSceneFlow users to add to src/lossfuncs/."""
    path = os.path.join(ROOT, "docs", "python.md")
    with open(path) as f:
        text = f.read()
    m = re.search(r"<!-- opensceneflow-lines -->\s*```python\n(.*?)```", text, re.DOTALL)
    assert m, f"{path}: no python block after <!-- opensceneflow-lines -->"
    return m.group(1)


def test_documented_lines_make_loss_fn_rvLoss_work(tmp_path, monkeypatch):
    # A src/lossfuncs/ laid out like OpenSceneFlow's: the package collects the names of
    # selfsupervise.py ending in "Loss" as its self-supervised losses, and the trainer looks
    # loss_fn up as an attribute of src.lossfuncs.
    pkg = tmp_path / "src" / "lossfuncs"
    pkg.mkdir(parents=True)
    (tmp_path / "src" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text(
        "from .selfsupervise import *\n"
        "from . import selfsupervise as _s\n"
        "SSL_LOSSES_FN = {n for n in dir(_s) if n.endswith('Loss') and callable(getattr(_s, n))}\n"
    )
    (pkg / "selfsupervise.py").write_text(
        "import torch\n\n\ndef seflowLoss(res_dict, timer=None):\n"
        "    return {}\n\n\n" + _docs_lines()
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in [m for m in sys.modules if m == "src" or m.startswith("src.")]:
        monkeypatch.delitem(sys.modules, name)
    lossfuncs = importlib.import_module("src.lossfuncs")
    assert "rvLoss" in lossfuncs.SSL_LOSSES_FN
    loss_fn = importlib.import_module("src.lossfuncs").rvLoss

    batch, res, _ = trainer_inputs((400, 600), "seflow_auto", seed=3)
    add = {"rvloss": 1.0}
    _out, total = trainer_total(loss_fn, loss_dict(batch, res, add), add)
    ref = osf.rvLoss(loss_dict(batch, res, add), noise_labels=(0, 1))
    assert total.item() == ref["rvloss"].item()


# ------------------------------------------------------------------ errors


def _d():
    batch, res, _ = trainer_inputs((200, 300), seed=4)
    return loss_dict(batch, res, {"rvloss": 1.0})


def _set(key, fn):
    def change(d):
        d[key] = fn(d[key])
        return d

    return change


OSF_ERRORS = [
    (lambda d: [d], {}, TypeError, "res_dict:"),
    (
        lambda d: {k: v for k, v in d.items() if k != "pc1_list"},
        {},
        ValueError,
        "res_dict: missing 'pc1_list'",
    ),
    (_set("batch_size", lambda b: 3), {}, ValueError, "res_dict['batch_size']:"),
    (_set("pc0_list", lambda v: v[0]), {}, TypeError, "res_dict['pc0_list']:"),
    (_set("pc1_list", lambda v: v[:1]), {}, ValueError, "res_dict['pc1_list']:"),
    (
        _set("pc0_labels_list", lambda v: [v[0], v[1].float()]),
        {},
        TypeError,
        "res_dict['pc0_labels_list'][1]:",
    ),
    (
        _set("pc1_labels_list", lambda v: [v[0][1:], v[1]]),
        {},
        ValueError,
        "res_dict['pc1_labels_list'][0]:",
    ),
    (
        _set("est_flow_list", lambda v: [v[0], v[1].double()]),
        {},
        TypeError,
        "res_dict['est_flow_list'][1]:",
    ),
    (lambda d: d, {"noise_labels": "0"}, TypeError, "noise_labels:"),
    (lambda d: d, {"noise_labels": [0.5]}, TypeError, "noise_labels:"),
    (lambda d: d, {"k": 0}, ValueError, "k:"),
    (lambda d: d, {"step": 0.1}, TypeError, "step:"),
]


@pytest.mark.parametrize("make, kw, error, prefix", OSF_ERRORS)
def test_bad_res_dict_is_a_named_error(make, kw, error, prefix):
    with pytest.raises(error) as e:
        osf.rvLoss(make(_d()), **kw)
    assert str(e.value).startswith(prefix), str(e.value)


def test_make_loss_checks_options_now():
    with pytest.raises(TypeError, match="^step:"):
        osf.make_loss(step=0.1)
    with pytest.raises(ValueError, match="^voting_step:"):
        osf.make_loss(voting_step=-1)
