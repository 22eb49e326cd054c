"""RVLoss for OpenSceneFlow's trainer (https://github.com/KTH-RPL/OpenSceneFlow) and its forks.

The whole recipe (``rvloss cluster``, the labels, the training command lines of both trainer
generations, evaluation) is in docs/opensceneflow.md. In short:

- :func:`cluster_auto` is an ``ssl_label`` function (``src/autolabel.py``): the frame's
  ``cluster`` dataset, HDBSCAN of all non-ground points + 1 as ``rvloss cluster`` and
  OpenSceneFlow's ``process.py`` write it, 0 = noise (and ground). These are the paper's labels.
- :func:`rvLoss` (and :func:`make_loss`, which fixes its settings) is a self-supervised loss
  function. It takes either generation of the trainer's ``res_dict``:

  * the list form of OpenSceneFlow's ``ssl_loss_calculator`` (since March 2026): ``pc0_list``,
    ``pc1_list``, ``est_flow_list``, ``pc0_labels_list``, ``pc1_labels_list`` (one tensor per
    sample), ``batch_size``, ``loss_weights_dict``, ``cluster_loss_args``; it returns the terms
    ``rvloss``, ``rigid0``, ``free0``, ``rigid1``, ``free1`` (means over the samples), which the
    trainer weights by ``add_seloss``;
  * the per-sample form of the older trainers (OpenSceneFlow before March 2026, SeFlow, DeFlow,
    VoteFlow, DeltaFlow), called once per sample of the batch: ``pc0``, ``pc1``, ``est_flow``,
    ``pc0_labels``, ``pc1_labels``; it returns ``{"loss": ...}``, the one key their loop uses
    (it adds every returned key into a dict that holds only ``loss``).

Options come from the keywords of :func:`make_loss` (defaults) and, per call, from
``res_dict['cluster_loss_args']`` (Hydra's ``+cluster_loss_args.k=20``), which overrides them.
"""

from __future__ import annotations

import math
import numbers
import re
import warnings
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
import torch
from torch import Tensor

from . import torch as rvtorch

__all__ = [
    "NOISE_WARNING_FRACTION",
    "ON_INVALID",
    "cluster_auto",
    "make_loss",
    "rvLoss",
    "to_rvloss_labels",
]

_LIST_KEYS = ("pc0_list", "pc1_list", "est_flow_list", "pc0_labels_list", "pc1_labels_list")
_SAMPLE_KEYS = ("pc0", "pc1", "est_flow", "pc0_labels", "pc1_labels")
_TERMS = ("rigid0", "free0", "rigid1", "free1")
_LABEL_HINT = (
    " (the trainer passes labels when trained with +ssl_label=cluster_auto; docs/opensceneflow.md)"
)

#: What rvLoss does with a sample the vote refuses (a ValueError of the core naming an input of
#: that sample: NaN or inf, an empty cloud): ``"raise"``; ``"nan"``: the sample contributes no terms, and when every
#: sample of the call is refused the terms are NaN; ``"zero"``: the same, but when every sample
#: is refused the terms are 0 with a zero gradient (see docs/opensceneflow.md for the choice).
ON_INVALID = ("raise", "nan", "zero")

#: rvLoss warns once per process when more than this fraction of a call's pc0 points have no
#: cluster (noise labels): RVLoss then degenerates to a per-point term.
NOISE_WARNING_FRACTION = 0.8

# Reasons already warned about in this process (refused samples; "noise" for the labels).
_warned: set[str] = set()


# ---------------------------------------------------------------------------------- labels


def _frame_name(input_data: Any) -> str:
    name = getattr(input_data, "name", None)
    filename = getattr(getattr(input_data, "file", None), "filename", None)
    if isinstance(name, str) and isinstance(filename, str):
        return f"{filename} frame {name.lstrip('/')}"
    return "input_data"


def cluster_auto(input_data: Any) -> np.ndarray:
    """The paper's labels as an OpenSceneFlow ``ssl_label`` function.

    Parameters
    ----------
    input_data : h5py.Group (or a mapping of arrays)
        One frame of a scene file, as their ``HDF5Dataset`` passes it (``f[str(timestamp)]``).

    Returns
    -------
    (N,) integer array
        The frame's ``cluster`` dataset as stored (int16): HDBSCAN of the non-ground points + 1,
        0 = noise and ground. :func:`rvLoss` with ``noise_labels=(0,)`` (its default) makes each
        noise point a cluster of its own; ground points are removed by their loader.

    Raises
    ------
    ValueError
        The frame has no ``cluster`` (run ``rvloss cluster DATA_DIR``), or it is not one integer
        label per point of ``lidar``; the message names the file and the frame.
    TypeError
        ``input_data`` is not a group or mapping.
    """
    where = _frame_name(input_data)
    if not hasattr(input_data, "__getitem__") or not hasattr(input_data, "__contains__"):
        raise TypeError(
            f"input_data: expected the h5py group of one frame, got {type(input_data).__name__}"
        )
    if "cluster" not in input_data:
        raise ValueError(
            f"{where}: no 'cluster' labels; run `rvloss cluster DATA_DIR` over this split first "
            "(docs/opensceneflow.md)"
        )
    labels = np.asarray(input_data["cluster"][()])
    if labels.ndim != 1 or labels.dtype.kind not in "iu":
        raise ValueError(
            f"{where}: 'cluster' must be one integer label per point (int16, N), got "
            f"{labels.dtype} {labels.shape}; rewrite it with `rvloss cluster --overwrite DATA_DIR`"
        )
    if "lidar" in input_data:
        n = input_data["lidar"].shape[0]
        if labels.shape[0] != n:
            raise ValueError(
                f"{where}: 'cluster' has {labels.shape[0]} labels, 'lidar' has {n} points; "
                "rewrite it with `rvloss cluster --overwrite DATA_DIR`"
            )
    return labels


def _noise_values(noise_labels: Any) -> tuple[int, ...]:
    if isinstance(noise_labels, numbers.Integral) and not isinstance(noise_labels, bool):
        noise_labels = (noise_labels,)
    if isinstance(noise_labels, (str, bytes)) or not isinstance(noise_labels, Iterable):
        raise TypeError(
            f"noise_labels: expected an int or a sequence of ints, got {type(noise_labels).__name__}"
        )
    values = tuple(noise_labels)
    for v in values:
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            raise TypeError(f"noise_labels: expected ints, got {type(v).__name__} {v!r}")
    return tuple(int(v) for v in values)


def to_rvloss_labels(labels: Tensor, noise_labels: Any = (0,), *, name: str = "labels") -> Tensor:
    """OpenSceneFlow labels as rvloss labels: int32 on the same device, -1 where the label is one
    of ``noise_labels`` (no cluster), the label itself elsewhere."""
    noise = _noise_values(noise_labels)
    if not isinstance(labels, Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(labels).__name__}")
    if labels.dtype.is_floating_point or labels.dtype.is_complex or labels.dtype == torch.bool:
        raise TypeError(f"{name}: expected integer labels, got {labels.dtype}")
    if labels.dim() != 1:
        raise TypeError(f"{name}: expected a 1-D integer tensor, got shape {tuple(labels.shape)}")
    if labels.numel() and labels.dtype == torch.int64:
        lo, hi = int(labels.min()), int(labels.max())
        if lo < -(2**31) or hi >= 2**31:
            raise ValueError(f"{name}: labels must fit in int32, got values in [{lo}, {hi}]")
    noisy = torch.zeros(labels.shape, dtype=torch.bool, device=labels.device)
    for v in noise:
        noisy |= labels == v
    return labels.to(torch.int32).masked_fill(noisy, -1)


# ---------------------------------------------------------------------------------- settings


class _Settings:
    __slots__ = ("noise", "on_invalid", "opts")

    def __init__(self, raw: Mapping):
        names = (*rvtorch.DEFAULTS, "noise_labels", "on_invalid")
        for key in raw:
            if not isinstance(key, str):
                raise TypeError(f"{key!r}: option names must be strings")
        unknown = sorted(set(raw) - set(names))
        if unknown:
            raise TypeError(f"{unknown[0]}: not an option of rvLoss (options: {', '.join(names)})")
        self.noise = _noise_values(raw.get("noise_labels", (0,)))
        on_invalid = raw.get("on_invalid", "zero")
        if not isinstance(on_invalid, str) or on_invalid not in ON_INVALID:
            raise (ValueError if isinstance(on_invalid, str) else TypeError)(
                f"on_invalid: expected one of {', '.join(ON_INVALID)}, got {on_invalid!r}"
            )
        self.on_invalid = on_invalid
        options = {k: v for k, v in raw.items() if k in rvtorch.DEFAULTS}
        self.opts = rvtorch._check_options(**{**rvtorch.DEFAULTS, **options})


def _settings_for(res_dict: Mapping, kwargs: dict, base: _Settings) -> _Settings:
    """The settings of one call: `kwargs` overridden by res_dict['cluster_loss_args']."""
    args = res_dict.get("cluster_loss_args")
    if args is None or (isinstance(args, Mapping) and len(args) == 0):
        return base
    if not isinstance(args, Mapping):
        raise TypeError(
            f"res_dict['cluster_loss_args']: expected a dict of rvLoss options, got {type(args).__name__}"
        )
    return _Settings({**kwargs, **dict(args.items())})


# ---------------------------------------------------------------------------------- the loss


def _warn_once(key: str, message: str) -> None:
    if key not in _warned:
        _warned.add(key)
        warnings.warn(message, RuntimeWarning, stacklevel=5)  # the caller of rvLoss


def _check_noise(labels0: list, noise: tuple[int, ...]) -> None:
    if "noise" in _warned:
        return
    total = sum(t.numel() for t in labels0 if isinstance(t, Tensor))
    if total == 0:
        return
    noisy = sum(int((t < 0).sum()) for t in labels0 if isinstance(t, Tensor))
    if noisy > NOISE_WARNING_FRACTION * total:
        _warn_once(
            "noise",
            f"rvLoss: {100.0 * noisy / total:.1f}% of the pc0 points have no cluster (labels "
            f"{', '.join(map(str, noise))} and negative ones); each is a cluster of its own, so "
            "the rigid term acts point by point. RVLoss expects HDBSCAN clusters of all "
            "non-ground points: `rvloss cluster DATA_DIR`, then +ssl_label=cluster_auto "
            "(docs/opensceneflow.md).",
        )


def _refused(mode: str, where: str, e: Exception) -> None:
    msg = str(e)
    _warn_once(
        "refused: " + re.sub(r"\d+", "#", f"{type(e).__name__}: {msg}"),
        f"rvLoss: {where} refused, it contributes no terms (on_invalid={mode!r}): {msg}",
    )


def _of_a_sample(e: ValueError) -> bool:
    """Whether the error names an input of a sample (not an option, e.g. a voting_step too fine
    for float32 clouds, which no sample would pass)."""
    return str(e).startswith("res_dict[")


def _vote(args: list, names: tuple, batched: bool, opts: dict, lenient: bool):
    """((loss, aux) of the samples the loss accepts, or None when it accepts none; [(index,
    error)] of those it refuses). Inputs of the wrong type, shape, dtype, rows or device always
    raise, and so do errors of an option; a ValueError of the vote naming a sample's input (NaN
    or inf, an empty cloud) is refused when `lenient`: the batch is voted again sample by
    sample, then without the samples refused."""
    samples, _ = rvtorch._samples(*args, names)
    try:
        return rvtorch._run(samples, batched, opts), []
    except ValueError as e:
        if not lenient or not _of_a_sample(e):
            raise
        if not batched:
            return None, [(None, e)]
    refused, keep = [], []
    for i, s in enumerate(samples):
        try:
            rvtorch._run([s], False, opts)
        except ValueError as e:
            if not _of_a_sample(e):
                raise
            refused.append((i, e))
            continue
        keep.append(s)
    if not keep:
        return None, refused
    return rvtorch._run(keep, True, opts), refused


def _no_terms(flows: list, pc0: Any, mode: str) -> Tensor:
    """The terms of a call whose every sample is refused: NaN ("nan"), or 0 with a zero
    gradient in every flow ("zero": sums of slices of no rows, so NaN in a flow stays out)."""
    flow = flows[0]
    dtype = pc0.dtype if isinstance(pc0, Tensor) and pc0.dtype.is_floating_point else None
    dtype = dtype or (flow.dtype if flow.dtype.is_floating_point else torch.float32)
    if mode == "nan":
        return torch.full((), math.nan, dtype=dtype, device=flow.device)
    return torch.stack([f[:0].sum().to(dtype) for f in flows]).sum()


def _loss(res_dict: Any, kwargs: dict, base: _Settings) -> dict[str, Tensor]:
    if not isinstance(res_dict, Mapping):
        raise TypeError(f"res_dict: expected a dict, got {type(res_dict).__name__}")
    settings = _settings_for(res_dict, kwargs, base)
    per_sample = "pc0_list" not in res_dict and "est_flow" in res_dict
    keys = _SAMPLE_KEYS if per_sample else _LIST_KEYS
    missing = [k for k in keys if k not in res_dict]
    if missing:
        hint = _LABEL_HINT if any("labels" in k for k in missing) else ""
        form = " (per-sample form)" if per_sample else ""
        raise ValueError(f"res_dict: missing {', '.join(repr(k) for k in missing)}{form}{hint}")
    names = tuple(f"res_dict['{k}']" for k in keys)
    if per_sample:
        args = [res_dict[k] for k in keys]
        for a, name in zip(args, names):
            if not isinstance(a, Tensor):
                raise TypeError(
                    f"{name}: expected a torch.Tensor (one sample), got {type(a).__name__}"
                )
        for j in (3, 4):
            args[j] = to_rvloss_labels(args[j], settings.noise, name=names[j])
        labels0 = [args[3]]
    else:
        args = []
        for key, name in zip(keys, names):
            v = res_dict[key]
            if not isinstance(v, (list, tuple)):
                raise TypeError(f"{name}: expected a list of tensors, got {type(v).__name__}")
            args.append(list(v))
        b = len(args[0])
        if b == 0:
            raise ValueError(f"{names[0]}: the batch is empty")
        for a, name in zip(args, names):
            if len(a) != b:
                raise ValueError(f"{name}: has {len(a)} samples, {names[0]} has {b}")
        if "batch_size" in res_dict:
            bs = res_dict["batch_size"]
            if isinstance(bs, bool) or not isinstance(bs, numbers.Integral):
                raise TypeError(f"res_dict['batch_size']: expected an int, got {type(bs).__name__}")
            if bs != b:
                raise ValueError(f"res_dict['batch_size']: is {bs}, {names[0]} has {b} samples")
        for j in (3, 4):
            args[j] = [
                to_rvloss_labels(t, settings.noise, name=f"{names[j]}[{i}]")
                if isinstance(t, Tensor)
                else t
                for i, t in enumerate(args[j])
            ]
        labels0 = args[3]
    _check_noise(labels0, settings.noise)

    mode = settings.on_invalid
    result, refused = _vote(args, names, not per_sample, settings.opts, mode != "raise")
    for i, e in refused:
        _refused(mode, "the sample" if i is None else f"sample {i} of the batch", e)
    terms = _TERMS if settings.opts["bidirectional"] else _TERMS[:2]
    if result is None:
        flows = [args[2]] if per_sample else args[2]
        v = _no_terms(flows, args[0] if per_sample else args[0][0], mode)
        out = {"rvloss": v, **{t: v for t in terms}}
    else:
        loss, aux = result
        out = {"rvloss": loss, **{t: aux[t] for t in terms}}
    return {"loss": out["rvloss"]} if per_sample else out


def rvLoss(
    res_dict: Mapping,
    timer: Any = None,
    *,
    noise_labels: Any = (0,),
    on_invalid: str = "zero",
    **options,
) -> dict[str, Tensor]:
    """RVLoss of what OpenSceneFlow's trainer passes its self-supervised loss.

    Parameters
    ----------
    res_dict : mapping
        List form (one call per batch): ``pc0_list``, ``pc1_list``: lists of (N_i, 3) clouds,
        metres; ``est_flow_list``: the predicted flows of pc0, (N_i, 3); ``pc0_labels_list``,
        ``pc1_labels_list``: 1-D integer labels; ``batch_size`` (checked when present);
        ``cluster_loss_args`` (options, below). Per-sample form (one call per sample):
        ``pc0``, ``pc1``, ``est_flow``, ``pc0_labels``, ``pc1_labels``, one tensor each. Other
        keys (``loss_weights_dict``, ``gt_flow``, further frames) are ignored.
    timer : ignored
        Accepted for the trainer's loss signature.
    noise_labels : int or sequence of ints
        Labels that are no cluster (each point becomes a cluster of its own): ``(0,)`` for
        :func:`cluster_auto` labels, ``(0, 1)`` for ``seflow_auto`` labels.
    on_invalid : {"zero", "nan", "raise"}
        What a sample the vote refuses does (a ValueError of the core naming an input of that
        sample: NaN or inf, an empty cloud): see :data:`ON_INVALID`. One warning per distinct
        reason names the sample and the argument. Wrong types, shapes, dtypes, row counts or
        devices, and bad options (a voting_step too fine for float32 clouds) always raise.
    **options
        Options of :func:`rvloss.torch.rvloss` (``voting_step``, ``k``, ``selection``,
        ``rigid_model``, ``bidirectional``, ``rigid_weight``, ``free_weight``, ``num_threads``,
        ...). ``res_dict['cluster_loss_args']`` (a dict or Hydra DictConfig) may hold any of
        these and ``noise_labels``, ``on_invalid``; its values override the keywords.

    Returns
    -------
    dict
        List form: ``rvloss``, the batch loss, and ``rigid0``, ``free0`` (and ``rigid1``,
        ``free1`` when bidirectional), the unweighted terms; 0-dim tensors differentiable in the
        flows, means over the samples the loss accepts. Per-sample form: ``{"loss": rvloss}``.
    """
    del timer
    kwargs = {"noise_labels": noise_labels, "on_invalid": on_invalid, **options}
    return _loss(res_dict, kwargs, _Settings(kwargs))


def make_loss(**kwargs) -> Callable[..., dict[str, Tensor]]:
    """:func:`rvLoss` with fixed defaults, for their ``src/lossfuncs/``:
    ``rvLoss = make_loss(k=10)``. Takes :func:`rvLoss`'s keywords (``noise_labels``,
    ``on_invalid``, the options) and checks them now; ``res_dict['cluster_loss_args']``
    overrides them per call."""
    base = _Settings(kwargs)
    fixed = dict(kwargs)

    def rvLoss_(res_dict: Mapping, timer: Any = None) -> dict[str, Tensor]:
        del timer
        return _loss(res_dict, fixed, base)

    rvLoss_.__name__ = rvLoss_.__qualname__ = "rvLoss"
    rvLoss_.__doc__ = f"rvloss.opensceneflow.rvLoss with defaults {fixed}."
    return rvLoss_
