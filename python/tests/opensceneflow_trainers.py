"""OpenSceneFlow's trainers, reduced to what their self-supervised loss sees, for the tests of
rvloss.opensceneflow. Written from their code's keys and layout:

- the collated ``batch`` (``src/dataset.py``'s collate: clouds of the batch padded with NaN,
  labels ``pc0_dynamic`` / ``pc1_dynamic`` padded with 0) and the model's ``res_dict``
  (``pc0_points_lst``, ``pc1_points_lst``: the points the model keeps; ``pc0_valid_point_idxes``,
  ``pc1_valid_point_idxes``: their rows in the padded clouds; ``flow``: predicted flows;
  ``pose_flow``);
- the current trainer (``src/trainer.py`` since March 2026): ``ssl_loss_calculator`` builds one
  dict of lists per batch, calls ``loss_fn`` once, sums ``add_seloss``-weighted terms that are
  not NaN, starting from the float 0.0, and ``training_step`` returns that sum to Lightning,
  which refuses anything but a Tensor, a dict or None;
- the older trainers (OpenSceneFlow before March 2026, SeFlow, DeFlow, VoteFlow, DeltaFlow):
  ``training_step`` loops over the batch, builds one dict per sample and sums
  ``res_loss['loss']`` (any loss other than seflowLoss / seflowppLoss); it adds every key of
  the returned dict into ``loss_logger = {'loss': 0.0}``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch_scenes import make_pair


def stored(c: np.ndarray, convention: str, rng) -> np.ndarray:
    """rvloss labels (-1 = noise, clusters >= 0) as OpenSceneFlow stores them: "plain" (the
    ``cluster`` of rvloss cluster / process.py) has 0 = noise and clusters from 1;
    "seflow_auto" has 0 = background, 1 = dynamic but no cluster and clusters from 2 (its
    shiftClusterid)."""
    if convention == "plain":
        return np.where(c >= 0, c + 1, 0).astype(np.int16)
    s = np.where(c >= 0, c + 2, 0)
    noise = np.flatnonzero(c < 0)
    s[noise[rng.random(noise.size) < 0.5]] = 1
    return s.astype(np.int16)


def trainer_inputs(sizes, convention="plain", seed=0, dtype=torch.float32):
    """(batch, res_dict, per-sample reference inputs with rvloss labels) of a batch of
    make_pair() samples of the given sizes; the model drops 5% of each cloud."""
    rng = np.random.default_rng(seed)
    pcs0, pcs1, labs0, labs1, idx0, idx1, flows, ref = [], [], [], [], [], [], [], []
    for b, n in enumerate(sizes):
        P0, P1, F0, c0, c1 = make_pair(n, 100 + b)
        v0 = np.sort(rng.choice(len(P0), len(P0) - len(P0) // 20, replace=False))
        v1 = np.sort(rng.choice(len(P1), len(P1) - len(P1) // 20, replace=False))
        pcs0.append(torch.from_numpy(P0).to(dtype))
        pcs1.append(torch.from_numpy(P1).to(dtype))
        labs0.append(torch.from_numpy(stored(c0, convention, rng)))
        labs1.append(torch.from_numpy(stored(c1, convention, rng)))
        idx0.append(torch.from_numpy(v0))
        idx1.append(torch.from_numpy(v1))
        flows.append(torch.from_numpy(F0[v0]).to(dtype).requires_grad_())
        ref.append(
            (
                torch.from_numpy(P0[v0]).to(dtype),
                torch.from_numpy(P1[v1]).to(dtype),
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
        "pose_flow": [torch.zeros_like(batch["pc0"][i]) for i in range(len(sizes))],
    }
    return batch, res, ref


# ------------------------------------------------------------------ the current trainer


def loss_dict(batch, res, add_seloss, cluster_loss_args=None):
    """The dict ssl_loss_calculator hands to its loss function."""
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
    d["cluster_loss_args"] = {} if cluster_loss_args is None else cluster_loss_args
    return d


def current_step(loss_fn, batch, res, add_seloss, cluster_loss_args=None):
    """(res_loss, total) of ssl_loss_calculator: the weighted sum of the terms that are not NaN,
    from the float 0.0 (still a float when every term is NaN)."""
    out = loss_fn(loss_dict(batch, res, add_seloss, cluster_loss_args))
    total = 0.0
    for name, w in add_seloss.items():
        if not torch.isnan(out[name]):
            total += w * out[name]
    return out, total


def lightning_loss(training_step_output):
    """What Lightning's automatic optimization does with training_step's return value: a Tensor
    is the loss; None skips the step; anything else (a float) is a MisconfigurationException."""
    if training_step_output is None or isinstance(training_step_output, torch.Tensor):
        return training_step_output
    raise RuntimeError(
        "In automatic optimization, `training_step` must return a Tensor, a dict, or None"
    )


# ------------------------------------------------------------------ the older trainers


def sample_dicts(batch, res):
    """The per-sample dicts the older training_step builds, in batch order."""
    out = []
    for b in range(len(batch["pose0"])):
        v0, v1 = res["pc0_valid_point_idxes"][b], res["pc1_valid_point_idxes"][b]
        d = {
            "est_flow": res["flow"][b],
            "gt_flow": None if "flow" not in batch else batch["flow"][b][v0],
            "gt_classes": None,
            "gt_instance": None,
        }
        if "pc0_dynamic" in batch:
            d["pc0_labels"] = batch["pc0_dynamic"][b][v0]
            d["pc1_labels"] = batch["pc1_dynamic"][b][v1]
        if "pc0_points_lst" in res and "pc1_points_lst" in res:
            d["pc0"] = res["pc0_points_lst"][b]
            d["pc1"] = res["pc1_points_lst"][b]
        out.append(d)
    return out


def older_step(loss_fn, batch, res):
    """(total, loss_logger) of the older training_step for a loss other than seflowLoss: the sum
    of res_loss['loss'] over the samples; every returned key is added into loss_logger."""
    total, logger = 0.0, {"loss": 0.0}
    for d in sample_dicts(batch, res):
        res_loss = loss_fn(d)
        total += 1.0 * res_loss["loss"]
        for key in res_loss:
            logger[key] += res_loss[key]
    return total, logger


# ------------------------------------------------------------------ their source tree


def fake_tree(root, monkeypatch, lossfuncs_lines: str, autolabel_lines: str = "", *, package=True):
    """A src/ laid out like OpenSceneFlow's, with `lossfuncs_lines` appended to its
    self-supervised losses and `autolabel_lines` to src/autolabel.py; imported fresh.

    ``package``: src/lossfuncs/ with selfsupervise.py, whose ``*Loss`` names the package
    collects as SSL_LOSSES_FN (OpenSceneFlow since August 2025); otherwise one module
    src/lossfuncs.py (before). The trainer resolves ``loss_fn=NAME`` as ``src.lossfuncs.NAME``
    and the dataset ``+ssl_label=NAME`` as ``src.autolabel.NAME``, both through import_func.
    Returns import_func."""
    import importlib
    import sys

    src = root / "src"
    src.mkdir(parents=True)
    (src / "__init__.py").write_text("")
    header = "import torch\n\n\ndef seflowLoss(res_dict, timer=None):\n    return {}\n\n\n"
    if package:
        pkg = src / "lossfuncs"
        pkg.mkdir()
        (pkg / "__init__.py").write_text(
            "from .selfsupervise import *\n"
            "from . import selfsupervise\n"
            "SSL_LOSSES_FN = {name for name in dir(selfsupervise) if name.endswith('Loss') "
            "and callable(getattr(selfsupervise, name))}\n"
        )
        (pkg / "selfsupervise.py").write_text(header + lossfuncs_lines)
    else:
        (src / "lossfuncs.py").write_text(header + lossfuncs_lines)
    (src / "autolabel.py").write_text(
        "import numpy as np\n\n\ndef seflow_auto(input_data):\n"
        "    return input_data['dufo'][:].astype(np.int16)\n\n\n" + autolabel_lines
    )
    monkeypatch.syspath_prepend(str(root))
    for name in [m for m in sys.modules if m == "src" or m.startswith("src.")]:
        monkeypatch.delitem(sys.modules, name)

    def import_func(path: str):
        mod_name, func_name = path.rsplit(".", 1)
        return getattr(importlib.import_module(mod_name), func_name)

    return import_func
