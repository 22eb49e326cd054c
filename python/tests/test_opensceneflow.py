"""rvloss.opensceneflow.rvLoss on res_dicts built the way OpenSceneFlow's trainer builds them."""

from __future__ import annotations

import importlib
import os
import re

import pytest
import rvloss.opensceneflow as osf
import rvloss.torch as rt
import torch
from opensceneflow_trainers import fake_tree, loss_dict, trainer_inputs

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TERMS = ("rigid0", "free0", "rigid1", "free1")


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


def docs_block(marker: str) -> str:
    """The python block after <!-- MARKER --> in docs/opensceneflow.md."""
    path = os.path.join(ROOT, "docs", "opensceneflow.md")
    with open(path) as f:
        text = f.read()
    m = re.search(rf"<!-- {marker} -->\s*```python\n(.*?)```", text, re.DOTALL)
    assert m, f"{path}: no python block after <!-- {marker} -->"
    return m.group(1)


@pytest.mark.parametrize("package", [True, False])
def test_documented_lines_make_loss_fn_rvLoss_work(tmp_path, monkeypatch, package):
    import_func = fake_tree(tmp_path, monkeypatch, docs_block("osf-lossfuncs"), package=package)
    if package:
        assert "rvLoss" in importlib.import_module("src.lossfuncs").SSL_LOSSES_FN
    loss_fn = import_func("src.lossfuncs.rvLoss")

    batch, res, _ = trainer_inputs((400, 600), "plain", seed=3)
    add = {"rvloss": 1.0}
    _out, total = trainer_total(loss_fn, loss_dict(batch, res, add), add)
    ref = osf.rvLoss(loss_dict(batch, res, add))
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
