"""RVLoss for OpenSceneFlow's trainer (https://github.com/KTH-RPL/OpenSceneFlow).

Its self-supervised losses take the ``res_dict`` that ``ssl_loss_calculator`` builds (per
sample: ``pc0_list``, ``pc1_list``, ``est_flow_list``, ``pc0_labels_list``,
``pc1_labels_list``, and ``batch_size``) and return a dict of named scalar terms, which the
trainer weights by ``add_seloss``. Two lines at the end of their ``src/lossfuncs/selfsupervise.py``
make ``loss_fn=rvLoss`` work::

    from rvloss.opensceneflow import make_loss
    rvLoss = make_loss(noise_labels=(0, 1))  # seflow_auto labels; (0,) where only 0 is noise

and ``"+add_seloss={rvloss: 1.0}"`` (or weights of the single terms) on the command line.

OpenSceneFlow stores labels with 0 = background/noise and clusters >= 1; its ``seflow_auto``
labels shift clusters to >= 2 and keep 1 for "dynamic, no cluster". ``noise_labels`` names the
labels that are no cluster: their points become clusters of their own (rvloss's negative
labels); every other value names a cluster.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import torch
from torch import Tensor

from . import torch as rvtorch

__all__ = ["make_loss", "rvLoss", "to_rvloss_labels"]

_KEYS = ("pc0_list", "pc1_list", "est_flow_list", "pc0_labels_list", "pc1_labels_list")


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


def rvLoss(
    res_dict: Mapping, timer: Any = None, *, noise_labels: Any = (0,), **options
) -> dict[str, Tensor]:
    """RVLoss of a batch as OpenSceneFlow's trainer passes it.

    Parameters
    ----------
    res_dict : mapping
        ``pc0_list``, ``pc1_list``: lists of (N_i, 3) clouds; ``est_flow_list``: the predicted
        flows of pc0 (N_i, 3); ``pc0_labels_list``, ``pc1_labels_list``: 1-D integer labels;
        ``batch_size``: the number of samples (optional; checked when present). Other keys
        (``loss_weights_dict``, ``cluster_loss_args``, further frames) are ignored.
    timer : ignored
        Accepted for the trainer's loss signature.
    noise_labels : int or sequence of ints
        Labels that are no cluster: ``(0,)`` for labels with 0 = background/noise, ``(0, 1)``
        for ``seflow_auto`` labels.
    **options
        Options of :func:`rvloss.torch.rvloss` (``voting_step``, ``k``, ``bidirectional``,
        ``rigid_weight``, ``free_weight``, ``num_threads``).

    Returns
    -------
    dict
        ``rvloss``: the batch loss, ``rigid0``, ``free0`` (and ``rigid1``, ``free1`` when
        bidirectional): the unweighted terms, 0-dim tensors differentiable in the flows; means
        over the samples.
    """
    del timer
    noise = _noise_values(noise_labels)
    if not isinstance(res_dict, Mapping):
        raise TypeError(f"res_dict: expected a dict, got {type(res_dict).__name__}")
    missing = [k for k in _KEYS if k not in res_dict]
    if missing:
        raise ValueError(f"res_dict: missing {', '.join(repr(k) for k in missing)}")
    lists = []
    for key in _KEYS:
        v = res_dict[key]
        if not isinstance(v, (list, tuple)):
            raise TypeError(
                f"res_dict['{key}']: expected a list of tensors, got {type(v).__name__}"
            )
        lists.append(list(v))
    if "batch_size" in res_dict:
        b = res_dict["batch_size"]
        if isinstance(b, bool) or not isinstance(b, numbers.Integral):
            raise TypeError(f"res_dict['batch_size']: expected an int, got {type(b).__name__}")
        if b != len(lists[0]):
            raise ValueError(
                f"res_dict['batch_size']: is {b}, res_dict['pc0_list'] has {len(lists[0])} samples"
            )
    names = tuple(f"res_dict['{k}']" for k in _KEYS)
    for i in (3, 4):
        lists[i] = [
            to_rvloss_labels(t, noise, name=f"{names[i]}[{j}]") if isinstance(t, Tensor) else t
            for j, t in enumerate(lists[i])
        ]
    opts = _options(options)
    samples, _ = rvtorch._samples(*lists, names)
    loss, aux = rvtorch._run(samples, True, opts)
    out = {"rvloss": loss}
    out.update((k, aux[k]) for k in ("rigid0", "free0", "rigid1", "free1") if k in aux)
    return out


def _options(options: dict) -> dict:
    unknown = sorted(set(options) - set(rvtorch.DEFAULTS))
    if unknown:
        raise TypeError(
            f"{unknown[0]}: not an option of rvLoss (options: {', '.join(rvtorch.DEFAULTS)})"
        )
    return rvtorch._check_options(**{**rvtorch.DEFAULTS, **options})


def make_loss(*, noise_labels: Any = (0,), **options) -> Callable[..., dict[str, Tensor]]:
    """``rvLoss`` with fixed ``noise_labels`` and options, for ``src/lossfuncs/``:
    ``rvLoss = make_loss(noise_labels=(0, 1), k=10)``. Checks them now."""
    noise = _noise_values(noise_labels)
    _options(options)

    def rvLoss_(res_dict: Mapping, timer: Any = None) -> dict[str, Tensor]:
        return rvLoss(res_dict, timer, noise_labels=noise, **options)

    rvLoss_.__name__ = rvLoss_.__qualname__ = "rvLoss"
    rvLoss_.__doc__ = f"rvloss.opensceneflow.rvLoss with noise_labels={noise}, options {options}."
    return rvLoss_
