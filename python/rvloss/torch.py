"""RVLoss as a differentiable PyTorch loss of the predicted flow.

The pseudo labels come from the C++ runoff vote (:func:`rvloss.compute`) and are constants for
differentiation, the paper's stop-gradient::

    loss = w_r * (rigid0 + rigid1) + w_f * (free0 + free1)
    rigid0 = mean_i |T0''_i - F0_i|     free0 = mean_i |F0''_i - F0_i|          (pc0, L0 rows)
    rigid1 = mean_j |T1''_j - F1_j|     free1 = mean_j |F1''_j - F1_j|          (pc1, L1 rows)

with the backward flow ``F1 = -F0[nn]``, ``nn_j = argmin_i |pc1_j - (pc0_i + F0_i)|``. The
loss, its terms and their gradients are the core's (``Result.loss``, ``Result.terms``,
``Result.grad`` and, where a term is used on its own, :func:`rvloss.terms_gradient`): this
module only wraps them (:func:`pseudo_label_loss`, which has no vote, forms its terms in torch
on the labels' device with the core's float64 operations). The gradient with respect to ``F0``
has ``u(0) = 0``: 0 where a residual is exactly 0, never NaN. It is not differentiable itself:
a backward pass with ``create_graph=True`` raises RuntimeError.

Options are the core's (:func:`rvloss.options_schema`): the same names, defaults and checks as
:func:`rvloss.compute`. Messages name the arguments as the core does: ``P0``, ``P1``, ``F0``,
``c0``, ``c1`` for ``pc0``, ``pc1``, ``est_flow``, ``labels0``, ``labels1`` (``P0[2]`` in a
batch); the exceptions carry the name in their ``argument`` attribute.

- :func:`rvloss`: one sample (tensors) or a batch (lists of tensors of different sizes, as
  OpenSceneFlow passes them; the batch loss is the mean of the samples', which are voted in
  parallel threads).
- :class:`RVLoss`: the same as an ``nn.Module`` holding the options.
- :func:`pseudo_label_loss`: the loss of a flow against pseudo labels held fixed.

Devices: CPU tensors are read in place by the core (no copy). Tensors on another device (CUDA)
are copied to the host for the vote; the pseudo labels are copied back, and the loss, the terms
and the gradient are on the tensors' own device.
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from . import _core, _device

__all__ = ["PseudoLabels", "RVLoss", "pseudo_label_loss", "rvloss"]

_CLOUD_DTYPES = (torch.float32, torch.float64)
# A flow in half precision (autocast) is promoted to the clouds' dtype; its gradient comes
# back in its own dtype.
_HALF_DTYPES = (torch.float16, torch.bfloat16)
_INT_DTYPES = (torch.int8, torch.int16, torch.int32, torch.int64, torch.uint8)
#: The names messages give the arguments of one sample (the core's).
_NAMES = ("P0", "P1", "F0", "c0", "c1")

# Test hook: when True, CPU tensors take the path of tensors on other devices (copied to the
# host for the vote, pseudo labels copied back), so that path is exercised without a GPU.
_force_host_copy = False


class PseudoLabels(NamedTuple):
    """Pseudo labels of one sample, on the flow's device, the clouds' dtype, no gradient.

    ``rigid1``, ``free1`` and ``nn`` are None when the loss is not bidirectional.
    """

    rigid0: Tensor  #: (L0, 3) rigid flow T0'' of pc0 (z = 0), metres
    free0: Tensor  #: (L0, 3) free-form flow F0'' of pc0, metres
    rigid1: Tensor | None  #: (L1, 3) rigid flow T1'' of pc1, metres
    free1: Tensor | None  #: (L1, 3) free-form flow F1'' of pc1, metres
    nn: Tensor | None  #: (L1,) int64: the row of pc0 whose flow carries pc1_j back


# ---------------------------------------------------------------------------------- options


def _real(name: str, v: Any, positive: bool) -> float:
    if type(v) is not float and (  # the common case without the slow ABC check
        isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real)
    ):
        raise TypeError(f"{name}: expected a real number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v) or (v <= 0 if positive else v < 0):
        raise ValueError(f"{name}: must be finite and {'> 0' if positive else '>= 0'}, got {v!r}")
    return v


#: The options of :func:`rvloss` and :class:`RVLoss` as the core declares them
#: (:func:`rvloss.options_schema`): one dict per option.
SCHEMA = _core.options_schema()

#: The options of :func:`rvloss` and their defaults (those of :func:`rvloss.compute`).
DEFAULTS = {o["name"]: o["default"] for o in SCHEMA}


def _check_options(**options) -> dict:
    """Every option as a dict of plain Python values, the defaults with `options` applied;
    TypeError/ValueError naming a bad one (the core's checks, :func:`rvloss.check_options`)."""
    return _core.check_options(**options)


def _options(function: str, options: dict) -> dict:
    for name in options:
        if name not in DEFAULTS:
            raise TypeError(f"{function}() got an unexpected keyword argument {name!r}")
    return _core.check_options(**options)


def _with_options(fn, doc_marker: str = "%(options)s"):
    """`fn` (whose options are ``**options``) with the schema's keyword options in its
    signature and docstring."""
    sig = inspect.signature(fn)
    params = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    types = {"float": float, "int": int, "bool": bool}
    for o in SCHEMA:
        ann = types.get(o["type"], str)
        params.append(
            inspect.Parameter(
                o["name"], inspect.Parameter.KEYWORD_ONLY, default=o["default"], annotation=ann
            )
        )
    fn.__signature__ = sig.replace(parameters=params)
    lines = []
    for o in SCHEMA:
        kind = o["type"] if o["choices"] is None else "{" + ", ".join(map(repr, o["choices"])) + "}"
        lines.append(f"    {o['name']} : {kind}, default {o['default']!r}")
        numeric = o["type"] in ("float", "int") and not o["none_is_unset"]
        req = o["requirement"]
        lines.append(f"        {o['doc']}" + (f" {req[0].upper()}{req[1:]}." if numeric else ""))
    if fn.__doc__:
        fn.__doc__ = fn.__doc__.replace(doc_marker, "\n".join(lines).strip())
    return fn


# ---------------------------------------------------------------------------------- inputs


class _Sample:
    """One validated sample: its tensors and the names errors give them."""

    __slots__ = ("flow", "labels0", "labels1", "names", "pc0", "pc1")

    def __init__(self, pc0, pc1, flow, labels0, labels1, names):
        args = (pc0, pc1, flow, labels0, labels1)
        for a, name in zip(args, names):
            if not isinstance(a, Tensor):
                raise TypeError(f"{name}: expected a torch.Tensor, got {type(a).__name__}")
            if a.is_meta:
                raise TypeError(f"{name}: is a tensor on the meta device, which has no data")
        n_pc0, n_pc1, n_flow, n_l0, n_l1 = names
        for a, name in ((pc0, n_pc0), (pc1, n_pc1), (flow, n_flow)):
            if a.dim() != 2 or a.shape[1] != 3:
                raise TypeError(f"{name}: expected shape (N, 3), got {tuple(a.shape)}")
        for a, name in ((labels0, n_l0), (labels1, n_l1)):
            if a.dim() != 1:
                raise TypeError(
                    f"{name}: expected a 1-D integer tensor, got shape {tuple(a.shape)}"
                )
            if a.dtype not in _INT_DTYPES:
                raise TypeError(f"{name}: expected integer labels, got {a.dtype}")
        if pc0.dtype not in _CLOUD_DTYPES:
            raise TypeError(f"{n_pc0}: expected float32 or float64, got {pc0.dtype}")
        if pc1.dtype != pc0.dtype:
            raise TypeError(
                f"{n_pc0}, {n_pc1}: must share one dtype, got {pc0.dtype} and {pc1.dtype}"
            )
        if flow.dtype != pc0.dtype and flow.dtype not in _HALF_DTYPES:
            raise TypeError(
                f"{n_flow}: expected {pc0.dtype} like {n_pc0} (or float16/bfloat16), got {flow.dtype}"
            )
        if flow.shape[0] != pc0.shape[0]:
            raise ValueError(f"{n_flow}: has {flow.shape[0]} rows, {n_pc0} has {pc0.shape[0]}")
        if labels0.shape[0] != pc0.shape[0]:
            raise ValueError(
                f"{n_l0}: has {labels0.shape[0]} labels, {n_pc0} has {pc0.shape[0]} points"
            )
        if labels1.shape[0] != pc1.shape[0]:
            raise ValueError(
                f"{n_l1}: has {labels1.shape[0]} labels, {n_pc1} has {pc1.shape[0]} points"
            )
        for a, name in zip(args, names):
            if a.device != flow.device:
                raise ValueError(
                    f"{name}: is on {a.device}, {n_flow} on {flow.device} (one device per sample)"
                )
        self.pc0, self.pc1, self.flow, self.labels0, self.labels1 = args
        self.names = names

    def vote(self, opts: dict, num_threads: int, workspace=None):
        """Runs the core on the host (through `workspace`, an rvloss.Workspace, when given)."""
        device = self.flow.device
        copy = device.type != "cpu" or _force_host_copy
        p0, p1, f0, c0, c1 = (
            _host(t, copy) for t in (self.pc0, self.pc1, self.flow, self.labels0, self.labels1)
        )
        if f0.dtype != p0.dtype:
            f0 = f0.to(p0.dtype)
        fn = _core.compute if workspace is None else workspace.compute
        try:
            r = fn(p0, p1, f0, c0, c1, **dict(opts, num_threads=num_threads))
        except (ValueError, TypeError) as e:
            raise self._named(e) from None

        def dev(a):
            t = torch.from_numpy(a)
            return t.to(device, copy=True) if copy else t

        t = r.terms
        terms = [t["rigid0"], t["free0"]]
        if opts["bidirectional"]:
            terms += [t["rigid1"], t["free1"]]
            nn = torch.from_numpy(r.nn.astype(np.int64))
            nn = nn.to(device) if copy else nn
            pl = PseudoLabels(dev(r.rigid0), dev(r.free0), dev(r.rigid1), dev(r.free1), nn)
        else:
            pl = PseudoLabels(dev(r.rigid0), dev(r.free0), None, None, None)
        return _Voted(pl, r, f0, terms)

    def _named(self, e: Exception) -> Exception:
        """The core's error `e` naming this sample's argument (``P0[2]``, or the caller's
        names) where they differ from the core's; `e` itself otherwise."""
        arg = getattr(e, "argument", None)
        if arg not in _NAMES or self.names == _NAMES:
            return e
        name = self.names[_NAMES.index(arg)]
        text = str(e)
        new = type(e)(name + text[len(arg) :] if text.startswith(arg) else text)
        new.argument = name
        return new


class _Voted:
    """What the vote of one sample gives the loss: pseudo labels on the flow's device, the
    core's result (loss, terms, gradient, timings) and the host flow it was computed from, and
    the term values in order."""

    __slots__ = ("flow", "pseudo_labels", "result", "terms")

    def __init__(self, pseudo_labels, result, flow, terms):
        self.pseudo_labels, self.result, self.flow, self.terms = pseudo_labels, result, flow, terms

    @property
    def timings(self):
        return self.result.timings


def _host(t: Tensor, copy: bool) -> Tensor:
    t = t.detach()
    return t.to("cpu", copy=True) if copy else t


def _samples(pc0, pc1, est_flow, labels0, labels1, names):
    """[_Sample], batched: a list/tuple of tensors per argument, or one tensor each."""
    args = (pc0, pc1, est_flow, labels0, labels1)
    if not isinstance(pc0, (list, tuple)):  # one sample: _Sample names any non-tensor
        return [_Sample(*args, names)], False
    for a, name in zip(args, names):
        if not isinstance(a, (list, tuple)):
            raise TypeError(
                f"{name}: expected a list of tensors like {names[0]}, got {type(a).__name__}"
            )
    b = len(pc0)
    if b == 0:
        raise ValueError(f"{names[0]}: the batch is empty")
    for a, name in zip(args, names):
        if len(a) != b:
            raise ValueError(f"{name}: has {len(a)} samples, {names[0]} has {b}")
    samples = [_Sample(*s, tuple(f"{n}[{i}]" for n in names)) for i, s in enumerate(zip(*args))]
    first = samples[0]
    for s in samples[1:]:
        if s.pc0.dtype != first.pc0.dtype:
            raise TypeError(
                f"{s.names[0]}: is {s.pc0.dtype}, {first.names[0]} {first.pc0.dtype} (one dtype per batch)"
            )
        if s.flow.device != first.flow.device:
            raise ValueError(
                f"{s.names[2]}: is on {s.flow.device}, {first.names[2]} on {first.flow.device} (one device per batch)"
            )
    return samples, True


def _vote_all(samples: Sequence[_Sample], opts: dict, workspaces=None):
    """Votes every sample; several at once on threads (the core releases the GIL) that share
    `num_threads` (0 = torch.get_num_threads(), torch's own intra-op threads, so that a DDP rank
    or a DataLoader worker uses what torch uses there). Results do not depend on how threads are
    shared. Sample i uses workspaces[i] when given."""
    ws = list(workspaces) if workspaces is not None else [None] * len(samples)
    total = opts["num_threads"] or max(1, torch.get_num_threads())
    if len(samples) == 1:
        return [samples[0].vote(opts, total, ws[0])]
    workers = min(len(samples), total)
    per_call = max(1, total // workers)
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="rvloss") as pool:
        return list(pool.map(lambda s, w: s.vote(opts, per_call, w), samples, ws))


# ---------------------------------------------------------------------------------- the loss


def _norm3(v: Tensor) -> Tensor:
    """Row norms of (N, 3) v summed as (x^2 + y^2) + z^2, as the C++ core sums them."""
    return (v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]).sqrt()


def _mean_norm(a: Tensor, b: Tensor) -> Tensor:
    """mean_i |a_i - b_i| of (N, 3) tensors as a float64 0-dim tensor, column by column (no
    reduction over rows of 3, no (N, 3) temporaries)."""
    s = None
    for c in range(3):
        d = a[:, c].to(torch.float64) - b[:, c].to(torch.float64)
        d.mul_(d)
        s = d if s is None else s.add_(d)
    return s.sqrt_().mean()


def _unit_sum(g_r: Tensor | None, d_r: Tensor, g_f: Tensor | None, d_f: Tensor, inv_n: float):
    """inv_n * ((g_r / |d_r|) d_r + (g_f / |d_f|) d_f), each part 0 where its norm is 0 (the
    core's u(0) = 0); float64 like d_r and d_f."""
    out = None
    for g, d in ((g_r, d_r), (g_f, d_f)):
        if g is not None:
            n = _norm3(d)
            coef = g.to(torch.float64) / n
            coef.masked_fill_(~(n > 0), 0.0)
            p = coef[:, None] * d
            out = p if out is None else out + p
    return torch.zeros_like(d_r) if out is None else out * inv_n


def _terms_grad(flow: Tensor, pl: PseudoLabels, g: Sequence[Tensor | None]) -> Tensor:
    """d/dflow of g . (rigid0, free0, rigid1, free1), float64, with the labels held fixed."""
    f = flow.detach().to(torch.float64)
    grad = _unit_sum(
        g[0],
        f - pl.rigid0.to(torch.float64),
        g[1],
        f - pl.free0.to(torch.float64),
        1.0 / f.shape[0],
    )
    if pl.nn is not None and (g[2] is not None or g[3] is not None):
        f1 = -f[pl.nn]
        g1 = _unit_sum(
            g[2],
            f1 - pl.rigid1.to(torch.float64),
            g[3],
            f1 - pl.free1.to(torch.float64),
            1.0 / f1.shape[0],
        )
        # F1_j = -F0[nn_j]: rows of the backward gradient are subtracted at nn, in j order.
        idx = (pl.nn[:, None] * 3 + torch.arange(3, device=pl.nn.device)).reshape(-1)
        grad = grad.contiguous()
        grad.view(-1).index_add_(0, idx, g1.reshape(-1), alpha=-1)
    return grad


def _scalars(values, like: Tensor, dtype) -> tuple[Tensor, ...]:
    return tuple(torch.tensor(v, dtype=dtype, device=like.device) for v in values)


class _Terms(torch.autograd.Function):
    """(rigid0, free0[, rigid1, free1]) of a flow against fixed pseudo labels."""

    @staticmethod
    def forward(ctx, flow, pl):
        f1 = None if pl.nn is None else -flow.detach()[pl.nn]
        values = [_mean_norm(flow.detach(), pl.rigid0), _mean_norm(flow.detach(), pl.free0)]
        if f1 is not None:
            values += [_mean_norm(f1, pl.rigid1), _mean_norm(f1, pl.free1)]
        ctx.set_materialize_grads(False)
        ctx.pl = pl
        ctx.save_for_backward(flow)
        return tuple(v.to(pl.rigid0.dtype) for v in values)

    @staticmethod
    def backward(ctx, *grads):
        _no_double_backward()
        if not ctx.needs_input_grad[0] or all(g is None for g in grads):
            return None, None
        (flow,) = ctx.saved_tensors
        return _terms_grad(flow, ctx.pl, list(grads) + [None] * (4 - len(grads))).to(
            flow.dtype
        ), None


def _no_double_backward():
    if torch.is_grad_enabled():
        raise RuntimeError(
            "rvloss.torch: create_graph=True: the gradient of RVLoss is not differentiable (it "
            "is the core's, with the pseudo labels held fixed), so a gradient penalty or double "
            "backward through it would miss its second-order term; take this gradient without "
            "create_graph"
        )


class _VotedLoss(torch.autograd.Function):
    """(loss, rigid0, free0[, rigid1, free1]) of a voted sample: the core's values, the core's
    gradient of the loss and, where terms are used on their own, the core's gradient of the
    weighted terms (rvloss.terms_gradient)."""

    @staticmethod
    def forward(ctx, flow, voted):
        dtype = voted.pseudo_labels.rigid0.dtype
        ctx.set_materialize_grads(False)
        ctx.voted, ctx.flow_dtype = voted, flow.dtype
        ctx.save_for_backward(flow)  # autograd's check that it is not modified before backward
        return _scalars([voted.result.loss, *voted.terms], flow, dtype)

    @staticmethod
    def backward(ctx, g_loss, *g_terms):
        _no_double_backward()
        if not ctx.needs_input_grad[0]:
            return None, None
        ctx.saved_tensors  # noqa: B018 (raises if the flow was modified in place)
        voted = ctx.voted
        device = voted.pseudo_labels.rigid0.device
        grad = None
        if g_loss is not None:
            # The core's gradient, C-ordered on the host (numpy: no torch thread pool), so that
            # autograd can keep it as est_flow.grad without another copy.
            scale = g_loss.item()
            g = voted.result.grad
            host = np.ascontiguousarray(g) if scale == 1.0 else np.multiply(g, scale, order="C")
            grad = torch.from_numpy(host).to(device)
        if any(g is not None for g in g_terms):
            w = dict(zip(_TERMS, (0.0 if g is None else g.item() for g in g_terms)))
            t = torch.from_numpy(_core.terms_gradient(voted.flow, voted.result, **w)).to(device)
            grad = t if grad is None else grad.to(torch.float64) + t
        return (None if grad is None else grad.to(ctx.flow_dtype)), None


def pseudo_label_loss(
    est_flow: Tensor,
    pseudo_labels: PseudoLabels,
    *,
    rigid_weight: float = 1.0,
    free_weight: float = 1.0,
) -> tuple[Tensor, dict[str, Tensor]]:
    """The loss of flow ``est_flow`` (L0, 3) against pseudo labels held fixed.

    Returns ``(loss, terms)``: ``loss = rigid_weight * (rigid0 + rigid1) + free_weight * (free0 +
    free1)``, a 0-dim tensor of the pseudo labels' dtype, and the terms (``rigid0``, ``free0``,
    and ``rigid1``, ``free1`` when the labels are bidirectional), differentiable in ``est_flow``.
    """
    if not isinstance(pseudo_labels, PseudoLabels):
        raise TypeError(
            f"pseudo_labels: expected rvloss.torch.PseudoLabels, got {type(pseudo_labels).__name__}"
        )
    if not isinstance(est_flow, Tensor):
        raise TypeError(f"est_flow: expected a torch.Tensor, got {type(est_flow).__name__}")
    if est_flow.shape != pseudo_labels.rigid0.shape:
        raise ValueError(
            f"est_flow: expected shape {tuple(pseudo_labels.rigid0.shape)}, got {tuple(est_flow.shape)}"
        )
    if est_flow.device != pseudo_labels.rigid0.device:
        raise ValueError(
            f"est_flow: is on {est_flow.device}, pseudo_labels on {pseudo_labels.rigid0.device}"
        )
    w_r, w_f = _real("rigid_weight", rigid_weight, False), _real("free_weight", free_weight, False)
    values = _Terms.apply(est_flow, pseudo_labels)
    terms = dict(zip(("rigid0", "free0", "rigid1", "free1"), values))
    loss = w_r * terms["rigid0"] + w_f * terms["free0"]
    if pseudo_labels.nn is not None:
        loss = loss + (w_r * terms["rigid1"] + w_f * terms["free1"])
    return loss, terms


_TERMS = ("rigid0", "free0", "rigid1", "free1")


def _run(samples: Sequence[_Sample], batched: bool, opts: dict, workspaces=None):
    if _device.routes(samples):  # CUDA tensors and the CUDA module built: vote on the device
        losses, terms, voted = _device.run(samples, opts)
    else:
        voted = _vote_all(samples, opts, workspaces)
        losses, terms = [], []
        for s, v in zip(samples, voted):
            loss, *values = _VotedLoss.apply(s.flow, v)
            losses.append(loss)
            terms.append(dict(zip(_TERMS, values)))
    if not batched:
        aux: dict[str, Any] = dict(terms[0])
        aux["pseudo_labels"], aux["timings"] = voted[0].pseudo_labels, voted[0].timings
        return losses[0], aux
    aux = {name: torch.stack([t[name] for t in terms]).mean() for name in terms[0]}
    aux["pseudo_labels"] = [v.pseudo_labels for v in voted]
    aux["timings"] = [v.timings for v in voted]
    return torch.stack(losses).mean(), aux


def rvloss(
    pc0: Tensor | Sequence[Tensor],
    pc1: Tensor | Sequence[Tensor],
    est_flow: Tensor | Sequence[Tensor],
    labels0: Tensor | Sequence[Tensor],
    labels1: Tensor | Sequence[Tensor],
    **options: Any,
) -> tuple[Tensor, dict]:
    """RVLoss of the predicted flow ``est_flow`` of ``pc0`` towards ``pc1``, differentiable in
    ``est_flow``.

    Parameters
    ----------
    pc0 : (L0, 3) float32 or float64 tensor, or a list of them (a batch)
        Source cloud ``P0`` in messages, metres (ego-motion compensated, ground removed). No
        gradient flows to it.
    pc1 : (L1, 3) tensor of pc0's dtype, or a list
        Target cloud ``P1``, metres. No gradient flows to it.
    est_flow : (L0, 3) tensor of pc0's dtype (float16/bfloat16 is promoted), or a list
        Predicted flow ``F0`` of pc0, metres.
    labels0, labels1 : (L0,) and (L1,) integer tensors, or lists
        Cluster labels ``c0``, ``c1`` of pc0 and pc1: a label >= 0 names a cluster, a negative
        label makes the point a cluster of its own (HDBSCAN noise). OpenSceneFlow's labels (0 =
        noise) are mapped by :func:`rvloss.opensceneflow.to_rvloss_labels`.

    Options (keyword-only; those of :func:`rvloss.compute`, from :func:`rvloss.options_schema`,
    except that ``num_threads=0`` means ``torch.get_num_threads()`` here, not all cores: set by
    ``torch.set_num_threads`` or ``OMP_NUM_THREADS``; a batch shares them among its samples):

    %(options)s

    All tensors of a sample must be on one device. A batch (lists of equal length B of tensors
    of different sizes) is voted in parallel threads; its loss and terms are the means of the
    samples'.

    Returns
    -------
    loss : 0-dim tensor of pc0's dtype on est_flow's device
        ``rigid_weight * (rigid0 + rigid1) + free_weight * (free0 + free1)``.
    aux : dict
        ``rigid0``, ``free0`` (and ``rigid1``, ``free1`` when bidirectional): the unweighted
        terms as 0-dim differentiable tensors; ``pseudo_labels``: :class:`PseudoLabels` (a list
        for a batch); ``timings``: the core's seconds per stage (a list for a batch).

    Raises
    ------
    TypeError
        A non-tensor, a wrong shape or dtype, clouds of different dtypes, a meta tensor; an
        option of the wrong type or an unknown one. The message starts with the argument's name
        (``P0``, ..., ``P0[2]`` in a batch; the option's), also in the exception's ``argument``.
    ValueError
        Mismatched rows, tensors on different devices, an empty cloud, NaN or inf, a bad option
        value; the message starts with the argument's name.
    RuntimeError
        A backward pass with ``create_graph=True`` (the gradient is not differentiable).
    """
    opts = _options("rvloss", options)
    samples, batched = _samples(pc0, pc1, est_flow, labels0, labels1, _NAMES)
    return _run(samples, batched, opts)


_with_options(rvloss)


class RVLoss(nn.Module):
    """:func:`rvloss` as a module holding its options.

    ``RVLoss(k=10)(pc0, pc1, est_flow, labels0, labels1) -> (loss, aux)``; options, arguments
    and results as in :func:`rvloss` (tensors of one sample, or lists of a batch); ``options``
    holds every option's value. The module keeps
    one :class:`rvloss.Workspace` per sample of a batch across calls, so that the core reuses its
    trees and vote buffers from one training step to the next (same results as :func:`rvloss`).
    Workspaces are not part of the state (``state_dict``, pickling and copies start afresh).
    """

    def __init__(self, **options: Any):
        super().__init__()
        self.options = _options("RVLoss", options)
        self._workspaces: list = []

    def forward(
        self,
        pc0: Tensor | Sequence[Tensor],
        pc1: Tensor | Sequence[Tensor],
        est_flow: Tensor | Sequence[Tensor],
        labels0: Tensor | Sequence[Tensor],
        labels1: Tensor | Sequence[Tensor],
    ) -> tuple[Tensor, dict]:
        samples, batched = _samples(pc0, pc1, est_flow, labels0, labels1, _NAMES)
        while len(self._workspaces) < len(samples):
            self._workspaces.append(_core.Workspace())
        return _run(samples, batched, self.options, self._workspaces[: len(samples)])

    def extra_repr(self) -> str:
        return ", ".join(f"{k}={v!r}" for k, v in self.options.items())

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_workspaces"] = []
        return state


_with_options(RVLoss.__init__)
