"""rvloss.opensceneflow with both generations of OpenSceneFlow's trainer: the list form and the
per-sample form, options from cluster_loss_args, on_invalid, the labels (cluster_auto) and the
threads of the torch op."""

from __future__ import annotations

import math
import warnings
from collections.abc import MutableMapping

import h5py
import numpy as np
import pytest
import rvloss.opensceneflow as osf
import rvloss.torch as rt
import torch
from opensceneflow_trainers import (
    current_step,
    lightning_loss,
    loss_dict,
    older_step,
    sample_dicts,
    trainer_inputs,
)

TERMS = ("rigid0", "free0", "rigid1", "free1")
ADD = {"rvloss": 1.0}


@pytest.fixture(autouse=True)
def fresh_warnings(monkeypatch):
    monkeypatch.setattr(osf, "_warned", set())


def bits(t: torch.Tensor) -> bytes:
    return t.detach().cpu().numpy().tobytes()


def fresh(res):
    """res with new leaf flows (so that each loss call gets its own gradients)."""
    out = dict(res)
    out["flow"] = [f.detach().clone().requires_grad_() for f in res["flow"]]
    return out


# ------------------------------------------------------------------ both forms


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_both_forms_give_bit_identical_terms(dtype):
    batch, res, _ = trainer_inputs((700, 1100, 500), seed=10, dtype=dtype)
    fn = osf.make_loss()

    # Older trainers: one call per sample, the sum of res_loss['loss'] over the batch.
    r_old = fresh(res)
    total_old, logger = older_step(fn, batch, r_old)
    assert set(logger) == {"loss"}
    per_sample = [fn(d)["loss"] for d in sample_dicts(batch, fresh(res))]
    total_old.backward()

    # The current trainer: one call per batch, the terms are means over the samples.
    r_new = fresh(res)
    out, total = current_step(fn, batch, r_new, ADD)
    assert bits(out["rvloss"]) == bits(torch.stack(per_sample).mean())
    total.backward()
    for a, b in zip(r_old["flow"], r_new["flow"]):  # sum over samples vs mean: x (1/3) * 3
        assert torch.allclose(a.grad, b.grad * 3, rtol=1e-6, atol=0)

    # Each sample alone: the per-sample form's loss is the list form's rvloss bit for bit, and
    # the terms of the list form are the per-sample terms of rvloss.torch.
    for b in range(3):
        sub_b = {k: v[b : b + 1] for k, v in batch.items()}
        sub_r = {k: v[b : b + 1] for k, v in res.items()}
        one = fn(loss_dict(sub_b, sub_r, ADD))
        (d,) = sample_dicts(sub_b, sub_r)
        assert bits(fn(d)["loss"]) == bits(one["rvloss"]) == bits(per_sample[b])
        l0 = osf.to_rvloss_labels(d["pc0_labels"])
        l1 = osf.to_rvloss_labels(d["pc1_labels"])
        _, aux = rt.rvloss(d["pc0"], d["pc1"], d["est_flow"], l0, l1)
        for t in TERMS:
            assert bits(one[t]) == bits(aux[t])


def test_per_sample_form_in_the_older_loop_returns_only_loss():
    batch, res, _ = trainer_inputs((300, 400), seed=11)
    d = sample_dicts(batch, res)[0]
    assert set(osf.rvLoss(d)) == {"loss"}
    assert set(osf.make_loss(bidirectional=False)(d)) == {"loss"}
    del d["pc0_labels"], d["pc1_labels"]  # trained without +ssl_label
    with pytest.raises(
        ValueError, match=r"^res_dict: missing 'pc0_labels', 'pc1_labels'.*ssl_label"
    ):
        osf.rvLoss(d)


def test_other_dicts_are_named_errors():
    with pytest.raises(ValueError, match=r"^res_dict: missing 'pc0_list'"):
        osf.rvLoss({"flow": torch.zeros(3, 3)})
    batch, res, _ = trainer_inputs((300,), seed=12)
    d = sample_dicts(batch, res)[0]
    d["pc0"] = [d["pc0"]]
    with pytest.raises(TypeError, match=r"^res_dict\['pc0'\]:"):
        osf.rvLoss(d)
    d = loss_dict(batch, res, ADD)
    d["cluster_loss_args"] = [("k", 3)]
    with pytest.raises(TypeError, match=r"^res_dict\['cluster_loss_args'\]:"):
        osf.rvLoss(d)


# ------------------------------------------------------------------ the labels


def test_cluster_labels_reach_the_loss_with_noise_as_singletons():
    batch, res, ref = trainer_inputs((800, 1200), seed=13)
    out = osf.rvLoss(loss_dict(batch, res, ADD))
    # The same clouds with every noise point (stored 0) given a cluster id of its own.
    cols = [list(x) for x in zip(*ref)]
    singles = []
    for c in cols[3] + cols[4]:
        c = c.clone().to(torch.int64)
        noise = c < 0
        c[noise] = 10_000 + torch.arange(int(noise.sum()))
        singles.append(c)
    flows = [f.detach().clone() for f in res["flow"]]
    loss, aux = rt.rvloss(cols[0], cols[1], flows, singles[:2], singles[2:])
    assert bits(out["rvloss"]) == bits(loss)
    for t in TERMS:
        assert bits(out[t]) == bits(aux[t])
    # ... which differs from treating the stored 0 as one cluster.
    whole = rt.rvloss(cols[0], cols[1], flows, [c.clamp(min=0) for c in cols[3]], cols[4])[0]
    assert bits(whole) != bits(loss)


def write_frames(path, frames):
    with h5py.File(path, "w") as f:
        for key, data in frames.items():
            g = f.create_group(key)
            for name, a in data.items():
                g.create_dataset(name, data=a)


def test_cluster_auto_reads_the_cluster_labels(tmp_path):
    lidar = np.zeros((6, 3), np.float32)
    cluster = np.array([0, 1, 1, 2, 0, 2], np.int16)
    write_frames(
        tmp_path / "s.h5",
        {
            "100": {"lidar": lidar, "cluster": cluster, "dufo": np.ones(6, np.uint8)},
            "200": {"lidar": lidar, "dufo": np.ones(6, np.uint8)},
            "300": {"lidar": lidar, "cluster": cluster[:5]},
            "400": {"lidar": lidar, "cluster": cluster.astype(np.float32)},
        },
    )
    with h5py.File(tmp_path / "s.h5", "r") as f:
        got = osf.cluster_auto(f["100"])
        assert got.dtype == np.int16 and got.tolist() == cluster.tolist()
        with pytest.raises(ValueError, match=r"s\.h5 frame 200: no 'cluster'.*rvloss cluster"):
            osf.cluster_auto(f["200"])
        with pytest.raises(ValueError, match=r"s\.h5 frame 300: 'cluster' has 5 labels"):
            osf.cluster_auto(f["300"])
        with pytest.raises(ValueError, match=r"s\.h5 frame 400: 'cluster' must be one integer"):
            osf.cluster_auto(f["400"])
    assert osf.cluster_auto({"cluster": cluster}).tolist() == cluster.tolist()
    with pytest.raises(TypeError, match="^input_data:"):
        osf.cluster_auto(3)


def test_mostly_noise_labels_warn_once_with_the_fraction():
    batch, res, _ = trainer_inputs((600, 700), "seflow_auto", seed=14)
    for k in ("pc0_dynamic", "pc1_dynamic"):  # DUFOMap-like: nearly every point static (0)
        lab = batch[k].clone()
        lab[:, 40:] = 0
        batch[k] = lab
    d = loss_dict(batch, res, ADD)
    with pytest.warns(RuntimeWarning, match=r"rvLoss: 9\d\.\d% of the pc0 points have no cluster"):
        osf.rvLoss(d, noise_labels=(0, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        osf.rvLoss(d, noise_labels=(0, 1))  # once per process
    osf._warned.clear()
    batch, res, _ = trainer_inputs((600, 700), "plain", seed=14)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        osf.rvLoss(loss_dict(batch, res, ADD))  # cluster labels: most points in clusters


# ------------------------------------------------------------------ options from the config


class DictConfig(MutableMapping):
    """A mapping that is not a dict, as Hydra's DictConfig is."""

    def __init__(self, **kw):
        self._d = dict(kw)

    def __getitem__(self, k):
        return self._d[k]

    def __setitem__(self, k, v):
        self._d[k] = v

    def __delitem__(self, k):
        del self._d[k]

    def __iter__(self):
        return iter(self._d)

    def __len__(self):
        return len(self._d)


OPTION_SETS = [
    {"k": 3},
    {"voting_step": 0.03},
    {"selection": "consistency"},
    {"rigid_model": "se2", "se2_iterations": 4},
    {"bidirectional": False},
    {"rigid_weight": 0.5, "free_weight": 2.0},
]


@pytest.mark.parametrize("options", OPTION_SETS)
def test_cluster_loss_args_change_the_result_as_the_same_keywords(options):
    batch, res, _ = trainer_inputs((700, 900), seed=15)
    default = osf.rvLoss(loss_dict(batch, res, ADD))
    from_config = osf.make_loss()(loss_dict(batch, res, ADD, DictConfig(**options)))
    from_keywords = osf.rvLoss(loss_dict(batch, res, ADD), **options)
    assert set(from_config) == set(from_keywords)
    for k in from_config:
        assert bits(from_config[k]) == bits(from_keywords[k])
    assert bits(from_config["rvloss"]) != bits(default["rvloss"])


def test_cluster_loss_args_override_the_make_loss_keywords():
    batch, res, _ = trainer_inputs((500, 600), seed=16)
    fn = osf.make_loss(k=5, voting_step=0.02)
    a = fn(loss_dict(batch, res, ADD, {"k": 7}))
    b = osf.rvLoss(loss_dict(batch, res, ADD), k=7, voting_step=0.02)
    assert bits(a["rvloss"]) == bits(b["rvloss"])
    noise = fn(loss_dict(batch, res, ADD, {"noise_labels": [0, 5]}))
    assert bits(noise["rvloss"]) == bits(
        osf.rvLoss(loss_dict(batch, res, ADD), noise_labels=(0, 5), k=5, voting_step=0.02)["rvloss"]
    )


@pytest.mark.parametrize(
    "args, error",
    [
        ({"k": 0}, ValueError),
        ({"k": 2.5}, TypeError),
        ({"voting_step": -1.0}, ValueError),
        ({"selection": "best"}, ValueError),
        ({"on_invalid": "skip"}, ValueError),
        ({"noise_labels": "0"}, TypeError),
        ({"top_k_candidates": 5}, TypeError),  # a teflowLoss option
    ],
)
def test_cluster_loss_args_are_checked_with_the_keyword_messages(args, error):
    batch, res, _ = trainer_inputs((200, 300), seed=17)
    with pytest.raises(error) as from_config:
        osf.rvLoss(loss_dict(batch, res, ADD, args))
    with pytest.raises(error) as from_keyword:
        osf.make_loss(**args)
    assert str(from_config.value) == str(from_keyword.value)
    assert str(from_config.value).startswith(f"{next(iter(args))}:")


# ------------------------------------------------------------------ on_invalid


def spoil(res, b, how):
    res = fresh(res)
    if how == "nan":
        f = res["flow"][b].detach().clone()
        f[3, 1] = math.nan
        res["flow"][b] = f.requires_grad_()
    elif how == "inf":
        f = res["flow"][b].detach().clone()
        f[0, 0] = math.inf
        res["flow"][b] = f.requires_grad_()
    elif how == "empty":  # the model kept no point of pc1
        res["pc1_points_lst"] = list(res["pc1_points_lst"])
        res["pc1_points_lst"][b] = res["pc1_points_lst"][b][:0]
        res["pc1_valid_point_idxes"] = list(res["pc1_valid_point_idxes"])
        res["pc1_valid_point_idxes"][b] = res["pc1_valid_point_idxes"][b][:0]
    return res


def only(batch, res, keep):
    sub_b = {k: [v[i] for i in keep] if isinstance(v, list) else v[keep] for k, v in batch.items()}
    sub_r = {k: [v[i] for i in keep] for k, v in res.items()}
    return sub_b, sub_r


@pytest.mark.parametrize("mode", ["nan", "zero"])
@pytest.mark.parametrize("how", ["nan", "inf", "empty"])
def test_a_refused_sample_contributes_no_terms(mode, how):
    batch, res, _ = trainer_inputs((600, 800, 700), seed=18)
    bad = spoil(res, 1, how)
    fn = osf.make_loss(on_invalid=mode)
    with pytest.warns(RuntimeWarning) as record:
        out, total = current_step(fn, batch, bad, ADD)
    (w,) = [str(r.message) for r in record]
    assert w.startswith("rvLoss: sample 1 of the batch refused")
    assert ("res_dict['est_flow_list'][1]" if how != "empty" else "res_dict['pc1_list'][1]") in w
    total.backward()
    keep_b, keep_r = only(batch, fresh(res), [0, 2])
    ref, ref_total = current_step(fn, keep_b, keep_r, ADD)
    ref_total.backward()
    assert set(out) == set(ref) == {"rvloss", *TERMS}
    for k in out:
        assert bits(out[k]) == bits(ref[k])
    assert torch.equal(bad["flow"][0].grad, keep_r["flow"][0].grad)
    assert torch.equal(bad["flow"][2].grad, keep_r["flow"][1].grad)
    assert bad["flow"][1].grad is None or not bad["flow"][1].grad.any()
    # One warning per distinct reason: the same reason in another sample says nothing more.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fn(loss_dict(batch, spoil(res, 2, how), ADD))


def test_only_refused_samples_give_nan_or_zero_terms():
    batch, res, _ = trainer_inputs((400, 500), seed=19)
    bad = spoil(spoil(res, 0, "nan"), 1, "nan")
    with pytest.warns(RuntimeWarning):
        nan, total = current_step(osf.make_loss(on_invalid="nan"), batch, bad, ADD)
    assert set(nan) == {"rvloss", *TERMS}
    assert all(torch.isnan(v) and v.dim() == 0 and v.dtype == torch.float32 for v in nan.values())
    # Their trainer skips NaN terms and is left with the float 0.0, which Lightning refuses.
    assert total == 0.0 and not isinstance(total, torch.Tensor)
    with pytest.raises(RuntimeError, match="must return a Tensor"):
        lightning_loss(total)

    zero, total = current_step(osf.make_loss(on_invalid="zero"), batch, bad, ADD)
    assert all(v.item() == 0.0 and v.requires_grad for v in zero.values())
    lightning_loss(total).backward()  # a Tensor: the step runs with a zero gradient
    for f in bad["flow"]:
        assert f.grad is not None and not f.grad.any()

    with pytest.raises(ValueError, match=r"^res_dict\['est_flow_list'\]\[\d\]:"):
        osf.rvLoss(loss_dict(batch, bad, ADD), on_invalid="raise")
    # The core API keeps raising.
    d = loss_dict(batch, bad, ADD)
    with pytest.raises(ValueError):
        rt.rvloss(
            d["pc0_list"],
            d["pc1_list"],
            d["est_flow_list"],
            [osf.to_rvloss_labels(t) for t in d["pc0_labels_list"]],
            [osf.to_rvloss_labels(t) for t in d["pc1_labels_list"]],
        )


def test_per_sample_form_with_a_refused_sample_in_the_older_loop():
    batch, res, _ = trainer_inputs((500, 600, 400), seed=20)
    bad = spoil(res, 1, "nan")
    with pytest.warns(RuntimeWarning, match=r"rvLoss: the sample refused.*res_dict\['est_flow'\]"):
        total, _ = older_step(osf.make_loss(), batch, bad)
    total.backward()
    keep_b, keep_r = only(batch, fresh(res), [0, 2])
    ref, _ = older_step(osf.make_loss(), keep_b, keep_r)
    assert bits(total) == bits(ref)
    assert not bad["flow"][1].grad.any()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same reason (a non-finite row) warns once only
        nan_total, _ = older_step(osf.make_loss(on_invalid="nan"), batch, spoil(res, 1, "inf"))
    assert torch.isnan(nan_total)  # what "nan" would feed an older trainer


def test_type_errors_always_raise():
    batch, res, _ = trainer_inputs((300, 400), seed=21)
    d = loss_dict(batch, res, ADD)
    d["est_flow_list"] = [d["est_flow_list"][0], d["est_flow_list"][1].double()]
    for mode in osf.ON_INVALID:
        with pytest.raises(TypeError, match=r"^res_dict\['est_flow_list'\]\[1\]:"):
            osf.rvLoss(d, on_invalid=mode)


# ------------------------------------------------------------------ threads


def test_default_threads_follow_torch(monkeypatch):
    seen = []
    real = rt._core

    class Core:
        def __getattr__(self, name):
            return getattr(real, name)

        @staticmethod
        def compute(*a, **kw):
            seen.append(kw["num_threads"])
            return real.compute(*a, **kw)

    monkeypatch.setattr(rt, "_core", Core())
    batch, res, _ = trainer_inputs((300, 400), seed=22)
    before = torch.get_num_threads()
    try:
        for n, batch_of in ((1, 1), (2, 1), (2, 2)):
            torch.set_num_threads(n)
            seen.clear()
            sub_b, sub_r = only(batch, res, list(range(batch_of)))
            osf.rvLoss(loss_dict(sub_b, sub_r, ADD))
            assert seen == [max(1, n // batch_of)] * batch_of
        seen.clear()
        osf.rvLoss(loss_dict(batch, res, ADD), num_threads=1)
        assert seen == [1, 1]
    finally:
        torch.set_num_threads(before)


def test_an_option_no_sample_passes_raises():
    batch, res, _ = trainer_inputs((300, 400), seed=23)
    for mode in osf.ON_INVALID:
        with pytest.raises(ValueError, match=r"^voting_step: too fine"):
            osf.rvLoss(loss_dict(batch, res, ADD, {"voting_step": 1e-7}), on_invalid=mode)
