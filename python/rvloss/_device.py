"""The device path of :mod:`rvloss.torch`: CUDA tensors voted by the CUDA backend on the device.

:func:`routes` tells :func:`rvloss.torch.rvloss` (and :class:`rvloss.torch.RVLoss`,
:func:`rvloss.opensceneflow.rvLoss`) whether a batch goes here; :func:`run` votes it. The
extension ``rvloss._cuda`` (built with ``pip install . -Ccmake.define.RVLOSS_CUDA=ON``) runs the
backend on the tensors' memory (DLPack, no copy), ordered on torch's current stream of their
device, with one DeviceWorkspace per device and stream kept across calls; the loss, the gradient
and the pseudo labels stay on the device. Without the extension, CUDA tensors take the host
path of :mod:`rvloss.torch` and a one-time warning says why.

Inputs: float32 clouds and flows and int32 labels are read in place; other dtypes are converted
on the device (float64 clouds and float16/bfloat16 flows to float32, integer labels to int32;
int64 labels are range-checked, one synchronisation each). The pseudo labels come back in the
clouds' dtype, the gradient in the flow's.

``_test_module``: a test hook. Set to ``rvloss._cuda_omp`` (the same bindings built on Thrust's
OMP system, ``-Ccmake.define.RVLOSS_CUDA_OMP_MODULE=ON``), CPU tensors take this path, so that
it is exercised without a GPU.
"""

from __future__ import annotations

import importlib
import time
import warnings

import torch
from torch import Tensor
from torch.autograd.function import once_differentiable

__all__ = ["available", "routes", "run"]

_test_module = None  # test hook (see the module's docstring)

_cuda = None
_cuda_error: str | None = None
_warned = False
_INT32 = (-(2**31), 2**31 - 1)
_TERMS = ("rigid0", "free0", "rigid1", "free1")


def _cuda_module():
    """rvloss._cuda, or None with the reason in _cuda_error."""
    global _cuda, _cuda_error
    if _cuda is None and _cuda_error is None:
        try:
            _cuda = importlib.import_module("rvloss._cuda")
        except ImportError as e:
            _cuda_error = f"rvloss._cuda is not built ({e})"
    return _cuda


def available() -> bool:
    """Whether CUDA tensors are voted on the device (the extension rvloss._cuda is built)."""
    return _cuda_module() is not None


def routes(samples) -> bool:
    """Whether the samples (one device, checked by rvloss.torch) are voted here."""
    device = samples[0].flow.device
    if device.type == "cpu":
        return _test_module is not None
    if device.type != "cuda":
        return False
    if _cuda_module() is not None:
        return True
    global _warned
    if not _warned:
        _warned = True
        warnings.warn(
            f"rvloss.torch: CUDA tensors are copied to the host for the vote and back: {_cuda_error}; "
            "build it with `pip install . -Ccmake.define.RVLOSS_CUDA=ON` (docs/cuda.md)",
            RuntimeWarning,
            stacklevel=4,
        )
    return False


def _module_for(device: torch.device):
    return _test_module if device.type == "cpu" else _cuda_module()


def _stream_of(device: torch.device) -> int:
    return torch.cuda.current_stream(device).cuda_stream if device.type == "cuda" else 0


def _f32(t: Tensor) -> Tensor:
    t = t.detach()
    return (t if t.dtype == torch.float32 else t.to(torch.float32)).contiguous()


def _i32(t: Tensor, name: str) -> Tensor:
    t = t.detach()
    if t.dtype == torch.int32:
        return t.contiguous()
    if t.dtype == torch.int64 and t.numel():
        bad = (t < _INT32[0]) | (t > _INT32[1])
        if bool(bad.any()):  # one synchronisation
            i = int(torch.nonzero(bad)[0, 0])
            raise ValueError(f"{name}: label at {i} does not fit in int32")
    return t.to(torch.int32).contiguous()


class _DeviceVoted:
    """One sample voted on the device: pseudo labels, loss (1,) and gradient (L0, 3) float32,
    the unweighted terms (float64 0-dim: rigid0, free0[, rigid1, free1], the backend's), all on
    the sample's device."""

    __slots__ = ("grad", "loss", "pseudo_labels", "terms", "timings")

    def __init__(self, pseudo_labels, loss, grad, terms, timings):
        self.pseudo_labels, self.loss, self.grad = pseudo_labels, loss, grad
        self.terms, self.timings = terms, timings


def _vote(s, opts: dict) -> _DeviceVoted:
    from .torch import PseudoLabels

    start = time.perf_counter()
    device = s.flow.device
    module = _module_for(device)
    names = s.names
    p0, p1, f0 = _f32(s.pc0), _f32(s.pc1), _f32(s.flow)
    c0, c1 = _i32(s.labels0, names[3]), _i32(s.labels1, names[4])
    l0, l1 = p0.shape[0], p1.shape[0]
    bidirectional = opts["bidirectional"]
    new = lambda *shape, dtype=torch.float32: torch.empty(shape, dtype=dtype, device=device)
    loss, grad, rigid0, free0 = new(1), new(l0, 3), new(l0, 3), new(l0, 3)
    terms = new(4, dtype=torch.float64)
    flow1 = rigid1 = free1 = nn = None
    if bidirectional:
        flow1, rigid1, free1 = new(l1, 3), new(l1, 3), new(l1, 3)
        nn = new(l1, dtype=torch.int32)
    try:
        module.compute(
            p0, p1, f0, c0, c1, loss, grad, terms, rigid0, free0, flow1, rigid1, free1, nn,
            stream=_stream_of(device), **opts
        )  # fmt: skip
    except (ValueError, TypeError) as e:
        raise s._named(e) from None
    dtype = s.pc0.dtype
    cast = (lambda t: t) if dtype == torch.float32 else (lambda t: t.to(dtype))
    r0, fr0 = cast(rigid0), cast(free0)
    if bidirectional:
        pl = PseudoLabels(r0, fr0, cast(rigid1), cast(free1), nn.to(torch.int64))
    else:
        pl = PseudoLabels(r0, fr0, None, None, None)
    timings = {"total": time.perf_counter() - start}
    return _DeviceVoted(pl, loss, grad, list(terms.unbind())[: 4 if bidirectional else 2], timings)


class _DeviceLoss(torch.autograd.Function):
    """(loss, rigid0, free0[, rigid1, free1]) of a sample voted on the device; the loss's
    gradient is the backend's, the terms' are formed from the pseudo labels where used."""

    @staticmethod
    def forward(ctx, flow, voted):
        dtype = voted.pseudo_labels.rigid0.dtype
        ctx.set_materialize_grads(False)
        ctx.voted = voted
        ctx.save_for_backward(flow)
        loss = voted.loss.reshape(()).to(dtype, copy=True)
        return (loss, *(t.to(dtype, copy=True) for t in voted.terms))

    @staticmethod
    @once_differentiable
    def backward(ctx, g_loss, *g_terms):
        from .torch import _terms_grad

        if not ctx.needs_input_grad[0]:
            return None, None
        (flow,) = ctx.saved_tensors
        grad = None
        if g_loss is not None:
            grad = ctx.voted.grad * g_loss.to(torch.float32)
        if any(g is not None for g in g_terms):
            t = _terms_grad(
                flow, ctx.voted.pseudo_labels, list(g_terms) + [None] * (4 - len(g_terms))
            )
            grad = t if grad is None else grad.to(torch.float64) + t
        return (None if grad is None else grad.to(flow.dtype)), None


def run(samples, opts: dict) -> tuple[list, list, list]:
    """Each sample voted on its device, one after another on the device's current stream: the
    per-sample losses, terms (dicts) and votes that rvloss.torch gathers into (loss, aux)."""
    losses, terms, voted = [], [], []
    for s in samples:
        v = _vote(s, opts)
        loss, *values = _DeviceLoss.apply(s.flow, v)
        voted.append(v)
        losses.append(loss)
        terms.append(dict(zip(_TERMS, values)))
    return losses, terms, voted
