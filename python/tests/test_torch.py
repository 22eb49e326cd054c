"""rvloss.torch: the autograd gradient against the C++ core, finite differences, batches,
devices, zero copies and errors."""

from __future__ import annotations

import copy
import importlib
import pickle
import threading

import numpy as np
import pytest
import rvloss
import rvloss.torch as rt
import torch
from torch_scenes import make_pair, torch_pair


def _devices():
    """Every device this torch can make tensors on, each computing for real: the CPU, CUDA when
    present, and torch's lazy-tensor device (TorchScript backend, part of CPU builds too) — a
    device that is not the CPU, so its tensors take the copy-to-host path."""
    devs = ["cpu"]
    if torch.cuda.is_available():
        devs.append("cuda")
    try:
        importlib.import_module("torch._lazy.ts_backend").init()
    except (ImportError, RuntimeError):  # a torch build without lazy tensors
        return devs
    devs.append("lazy")
    return devs


DEVICES = _devices()


def grad_of(pc0, pc1, f0, c0, c1, **opt):
    f = f0.clone().requires_grad_()
    loss, aux = rt.rvloss(pc0, pc1, f, c0, c1, **opt)
    loss.backward()
    return loss, aux, f.grad


def terms_grad_of(pc0, pc1, f0, c0, c1, **opt):
    """The gradient through aux's terms (formed in torch from the pseudo labels) instead of
    through the loss (the core's gradient)."""
    f = f0.clone().requires_grad_()
    _, aux = rt.rvloss(pc0, pc1, f, c0, c1, **opt)
    w_r, w_f = opt.get("rigid_weight", 1.0), opt.get("free_weight", 1.0)
    total = w_r * aux["rigid0"] + w_f * aux["free0"]
    if opt.get("bidirectional", True):
        total = total + (w_r * aux["rigid1"] + w_f * aux["free1"])
    total.backward()
    return f.grad


def core(pc0, pc1, f0, c0, c1, **opt):
    return rvloss.compute(*(t.numpy() for t in (pc0, pc1, f0, c0, c1)), **opt)


# ------------------------------------------------------------------ gradient = the C++ grad


@pytest.mark.parametrize("bidirectional", [True, False])
@pytest.mark.parametrize("weights", [(1.0, 1.0), (0.7, 1.3)])
def test_grad_equals_compute_grad(bidirectional, weights):
    pair = torch_pair(1500, 1)
    opt = {"bidirectional": bidirectional, "rigid_weight": weights[0], "free_weight": weights[1]}
    loss, aux, g = grad_of(*pair, **opt)
    r = core(*pair, **opt)
    assert np.array_equal(g.numpy(), r.grad)  # the loss's gradient is the core's
    # The terms' gradient, formed in torch: the same float64 operations in the same order.
    gt = terms_grad_of(*pair, **opt)
    assert np.max(np.abs(gt.numpy() - r.grad)) <= 1e-6
    assert np.array_equal(gt.numpy(), r.grad)
    assert loss.dtype == torch.float64
    assert loss.item() == pytest.approx(r.loss, rel=1e-12, abs=1e-15)
    pl = aux["pseudo_labels"]
    assert np.array_equal(pl.rigid0.numpy(), r.rigid0)
    assert np.array_equal(pl.free0.numpy(), r.free0)
    if bidirectional:
        assert np.array_equal(pl.rigid1.numpy(), r.rigid1)
        assert np.array_equal(pl.free1.numpy(), r.free1)
        assert np.array_equal(pl.nn.numpy(), r.nn)
        assert set(aux) >= {"rigid0", "free0", "rigid1", "free1"}
    else:
        assert pl.rigid1 is None and pl.nn is None
        assert "rigid1" not in aux and "free1" not in aux
    w_r, w_f = weights
    expect = w_r * aux["rigid0"] + w_f * aux["free0"]
    if bidirectional:
        expect = expect + w_r * aux["rigid1"] + w_f * aux["free1"]
    assert loss.item() == pytest.approx(expect.item(), rel=1e-15)


@pytest.mark.parametrize(
    "variant",
    [
        {"selection": "consistency"},
        {"rigid_model": "se2"},
        {"selection": "consistency", "rigid_model": "se2", "yaw_step": 0.01},
    ],
)
def test_variants_reach_the_core(variant):
    """The opt-in selection and rigid model give the core's pseudo labels and gradient."""
    pair = torch_pair(1500, 1)
    loss, aux, g = grad_of(*pair, **variant)
    r = core(*pair, **variant)
    assert np.array_equal(g.numpy(), r.grad)
    assert np.array_equal(aux["pseudo_labels"].rigid0.numpy(), r.rigid0)
    assert np.array_equal(aux["pseudo_labels"].rigid1.numpy(), r.rigid1)
    module_loss, _ = rt.RVLoss(**variant)(*pair)
    assert module_loss.item() == loss.item()


def test_grad_equals_compute_grad_float32():
    pair = torch_pair(1200, 2, dtype=torch.float32)
    loss, aux, g = grad_of(*pair)
    r = core(*pair)
    assert g.dtype == torch.float32 and loss.dtype == torch.float32
    assert r.grad.dtype == np.float32
    assert np.array_equal(g.numpy(), r.grad)
    assert np.max(np.abs(terms_grad_of(*pair).numpy() - r.grad)) <= 1e-6
    assert loss.item() == pytest.approx(r.loss, rel=1e-6)
    assert np.array_equal(aux["pseudo_labels"].rigid0.numpy(), r.rigid0)


@pytest.mark.parametrize("scene", ["objects", "bench"])
def test_grad_equals_rvloss_dump(scene, tools, synthetic, tmp_path):
    """Against the C++ tool tests/tools/rvloss_dump on the test scene of torch_scenes.py and on
    the benchmark's synthetic scene (rvloss_dump scene)."""
    if scene == "bench":
        indir = synthetic(3000, 5)
        P0, P1, F0, c0, c1 = (np.load(indir / f"{n}.npy") for n in ("P0", "P1", "F0", "c0", "c1"))
    else:
        indir = tmp_path
        P0, P1, F0, c0, c1 = make_pair(2000, 3)
        for name, a in {"P0": P0, "P1": P1, "F0": F0, "c0": c0, "c1": c1}.items():
            np.save(indir / f"{name}.npy", a)
    out = tmp_path / "out"
    out.mkdir()
    tools.run("rvloss_dump", "compute", indir, out)
    pair = [torch.from_numpy(a) for a in (P0, P1, F0, c0, c1)]
    loss, aux, g = grad_of(*pair)
    grad = np.load(out / "grad.npy")
    for gg in (g, terms_grad_of(*pair)):
        assert np.max(np.abs(gg.numpy() - grad)) <= 1e-6
        assert np.array_equal(gg.numpy(), grad)
    assert loss.item() == pytest.approx(float(np.load(out / "loss.npy")[0]), rel=1e-12)
    pl = aux["pseudo_labels"]
    for name in ("rigid0", "free0", "rigid1", "free1"):
        assert np.array_equal(getattr(pl, name).numpy(), np.load(out / f"{name}.npy")), name
    assert np.array_equal(pl.nn.numpy(), np.load(out / "nn.npy").ravel())


# ------------------------------------------------------------------ finite differences


@pytest.mark.parametrize("bidirectional", [True, False])
def test_grad_matches_central_differences(bidirectional):
    pc0, pc1, f0, c0, c1 = torch_pair(600, 4)
    w = {"rigid_weight": 0.8, "free_weight": 1.1}
    _, aux, g = grad_of(pc0, pc1, f0, c0, c1, bidirectional=bidirectional, **w)
    gt = terms_grad_of(pc0, pc1, f0, c0, c1, bidirectional=bidirectional, **w)
    pl = aux["pseudo_labels"]

    def loss_at(f):
        with torch.no_grad():
            return rt.pseudo_label_loss(f, pl, **w)[0].item()

    rng = np.random.default_rng(0)
    rows = list(rng.choice(pc0.shape[0], 25, replace=False))
    if bidirectional:  # rows that carry points of pc1 back, so the backward term moves too
        rows += list(np.unique(pl.nn.numpy())[:10])
    h = 1e-6
    checked = 0
    for i in rows:
        d = [(f0[i] - pl.rigid0[i]).norm(), (f0[i] - pl.free0[i]).norm()]
        if bidirectional:
            j = pl.nn == i
            f1 = -f0[i]
            d += [(f1 - pl.rigid1[j]).norm(dim=1), (f1 - pl.free1[j]).norm(dim=1)]
        if min(float(x.min()) if x.dim() else float(x) for x in d if x.numel()) < 1e-4:
            continue  # |.| is not differentiable at 0: stay away from it
        for a in range(3):
            fp, fm = f0.clone(), f0.clone()
            fp[i, a] += h
            fm[i, a] -= h
            fd = (loss_at(fp) - loss_at(fm)) / (2 * h)
            assert fd == pytest.approx(g[i, a].item(), abs=1e-7), (i, a)
            assert fd == pytest.approx(gt[i, a].item(), abs=1e-7), (i, a)
            checked += 1
    assert checked >= 60


# ------------------------------------------------------------------ zero residuals


def _exact_translation_pair(bidirectional_labels=True):
    """P1 = P0 + t with dyadic coordinates, t a multiple of the step: every pseudo label is
    exactly t and every residual exactly 0."""
    rng = np.random.default_rng(5)
    P0 = rng.integers(-4000, 4000, size=(400, 3)) / 64.0
    P0 = np.unique(P0, axis=0)
    t = np.array([0.5, -0.25, 0.0])
    P1 = P0 + t
    c = np.zeros(len(P0), np.int32)
    c[::7] = -1
    F0 = np.tile(t, (len(P0), 1))
    return [torch.from_numpy(a) for a in (P0, P1, F0, c, c.copy())]


def test_zero_residual_gives_zero_grad_not_nan():
    pc0, pc1, f0, c0, c1 = _exact_translation_pair()
    opt = {"voting_step": 0.25}
    loss, aux, g = grad_of(pc0, pc1, f0, c0, c1, **opt)
    assert loss.item() == 0.0
    assert all(aux[k].item() == 0.0 for k in ("rigid0", "free0", "rigid1", "free1"))
    assert torch.isfinite(g).all() and (g == 0).all()
    assert np.array_equal(g.numpy(), core(pc0, pc1, f0, c0, c1, **opt).grad)
    gt = terms_grad_of(pc0, pc1, f0, c0, c1, **opt)
    assert torch.isfinite(gt).all() and (gt == 0).all()


def test_some_zero_residuals_fixed_labels():
    pc0, pc1, f0, c0, c1 = torch_pair(500, 6)
    _, aux, _ = grad_of(pc0, pc1, f0, c0, c1)
    pl = aux["pseudo_labels"]
    f = f0.clone()
    f[::2] = pl.rigid0[::2]  # rigid residual exactly 0 on even rows
    f[1::4] = pl.free0[1::4]  # free-form residual exactly 0 on some odd rows
    f.requires_grad_()
    loss, terms = rt.pseudo_label_loss(f, pl)
    loss.backward()
    assert torch.isfinite(f.grad).all()

    def unit(v):
        n = np.sqrt((v * v).sum(1, keepdims=True))
        return np.where(n > 0, v / np.where(n > 0, n, 1), 0.0)

    F = f.detach().numpy()
    expect = (unit(F - pl.rigid0.numpy()) + unit(F - pl.free0.numpy())) / len(F)
    F1 = -F[pl.nn.numpy()]
    g1 = (unit(F1 - pl.rigid1.numpy()) + unit(F1 - pl.free1.numpy())) / len(F1)
    for d in range(3):
        expect[:, d] -= np.bincount(pl.nn.numpy(), weights=g1[:, d], minlength=len(F))
    assert np.allclose(f.grad.numpy(), expect, rtol=1e-12, atol=1e-15)
    assert terms["rigid0"].item() == pytest.approx(
        np.sqrt(((F - pl.rigid0.numpy()) ** 2).sum(1)).mean(), rel=1e-12
    )


# ------------------------------------------------------------------ batches


def test_batch_is_the_mean_of_single_calls():
    samples = [torch_pair(n, 10 + n) for n in (700, 1100, 400)]
    singles = [grad_of(*s) for s in samples]
    flows = [s[2].clone().requires_grad_() for s in samples]
    cols = [list(x) for x in zip(*samples)]
    loss, aux = rt.rvloss(cols[0], cols[1], flows, cols[3], cols[4], num_threads=3)
    loss.backward()
    assert loss.item() == pytest.approx(np.mean([s[0].item() for s in singles]), rel=1e-14)
    for name in ("rigid0", "free0", "rigid1", "free1"):
        assert aux[name].item() == pytest.approx(
            np.mean([s[1][name].item() for s in singles]), rel=1e-14
        )
    for f, (_, _, g) in zip(flows, singles):
        assert torch.max(torch.abs(f.grad - g / 3)).item() <= 1e-15 * torch.max(torch.abs(g)).item()
    for pl, (_, a, _) in zip(aux["pseudo_labels"], singles):
        for x, y in zip(pl, a["pseudo_labels"]):
            assert torch.equal(x, y)
    assert len(aux["timings"]) == 3


def test_batch_does_not_depend_on_threads():
    samples = [torch_pair(n, 20 + n) for n in (300, 500, 450, 350)]
    cols = [list(x) for x in zip(*samples)]
    results = []
    for threads in (1, 2, 0):
        flows = [f.clone().requires_grad_() for f in cols[2]]
        loss, _ = rt.rvloss(cols[0], cols[1], flows, cols[3], cols[4], num_threads=threads)
        loss.backward()
        results.append((loss.item(), [f.grad for f in flows]))
    for loss, grads in results[1:]:
        assert loss == results[0][0]
        assert all(torch.equal(a, b) for a, b in zip(grads, results[0][1]))


def test_batch_samples_run_in_parallel_threads(monkeypatch):
    # The first sample's call waits until a second one has started: that happens only when
    # the samples run at once, in other threads (on a loaded machine one pool thread could
    # otherwise take every sample before the next thread starts).
    seen, calls, lock = set(), [], threading.Lock()
    second, overlapped = threading.Event(), []
    real = rt._core.compute

    def spy(*args, **kw):
        with lock:
            seen.add(threading.get_ident())
            calls.append(None)
            n = len(calls)
        if n == 1:
            overlapped.append(second.wait(timeout=120))
        elif n == 2:
            second.set()
        return real(*args, **kw)

    monkeypatch.setattr(rt._core, "compute", spy)
    samples = [torch_pair(n, 30 + n) for n in (300, 400, 500)]
    cols = [list(x) for x in zip(*samples)]
    rt.rvloss(*cols, num_threads=3)
    assert overlapped == [True]
    assert threading.get_ident() not in seen and len(seen) >= 2


def test_tuple_batch_and_module():
    samples = [torch_pair(n, 40 + n) for n in (300, 420)]
    cols = [tuple(x) for x in zip(*samples)]
    module = rt.RVLoss(k=5, rigid_weight=0.5)
    assert "k=5" in repr(module) and "rigid_weight=0.5" in repr(module)
    a, _ = module(*cols)
    b, _ = rt.rvloss(*[list(c) for c in cols], k=5, rigid_weight=0.5)
    assert a.item() == b.item()
    c, _ = module(*samples[0])
    d, _ = rt.rvloss(*samples[0], k=5, rigid_weight=0.5)
    assert c.item() == d.item()


def test_module_keeps_workspaces_with_the_same_results():
    module = rt.RVLoss()
    batches = [
        [torch_pair(n, 60 + n + i) for n in sizes]
        for i, sizes in enumerate([(500, 800), (900, 300, 400), (200,), (700, 650)])
    ]
    for samples in batches:
        cols = [list(x) for x in zip(*samples)]
        flows = [f.clone().requires_grad_() for f in cols[2]]
        a, aux_a = module(cols[0], cols[1], flows, cols[3], cols[4])
        a.backward()
        ref_flows = [f.clone().requires_grad_() for f in cols[2]]
        b, aux_b = rt.rvloss(cols[0], cols[1], ref_flows, cols[3], cols[4])
        b.backward()
        assert a.item() == b.item()
        assert all(torch.equal(f.grad, g.grad) for f, g in zip(flows, ref_flows))
        for x, y in zip(aux_a["pseudo_labels"], aux_b["pseudo_labels"]):
            assert all(torch.equal(u, v) for u, v in zip(x, y))
    assert len(module._workspaces) == 3
    assert module.state_dict() == {}
    clone = pickle.loads(pickle.dumps(module))
    assert clone.options == module.options and clone._workspaces == []
    assert copy.deepcopy(module)._workspaces == []


# ------------------------------------------------------------------ devices and copies


@pytest.mark.parametrize("path", DEVICES + ["forced-host-copy"])
def test_devices(path, monkeypatch):
    pair = torch_pair(800, 7)
    loss_cpu, _aux_cpu, g_cpu = grad_of(*pair)
    if path == "forced-host-copy":
        monkeypatch.setattr(rt, "_force_host_copy", True)
        device = "cpu"
    else:
        device = path
    copies = []
    real = rt._core.compute

    def spy(p0, p1, f0, c0, c1, **kw):
        copies.append([a.data_ptr() for a in (p0, p1, f0)])
        assert all(a.device.type == "cpu" for a in (p0, p1, f0, c0, c1))
        return real(p0, p1, f0, c0, c1, **kw)

    monkeypatch.setattr(rt._core, "compute", spy)
    pc0, pc1, f0, c0, c1 = (t.to(device) for t in pair)
    f = f0.clone().requires_grad_()
    loss, aux = rt.rvloss(pc0, pc1, f, c0, c1)
    loss.backward()
    assert loss.device.type == f.grad.device.type == torch.device(device).type
    assert all(t.device.type == torch.device(device).type for t in aux["pseudo_labels"])
    assert torch.equal(f.grad.cpu(), g_cpu)
    assert loss.item() == loss_cpu.item()
    inputs = [pc0, pc1, f]
    if path == "cpu":  # read in place: the core sees the caller's memory
        assert copies == [[t.data_ptr() for t in inputs]]
    elif path == "forced-host-copy":
        assert all(a != t.data_ptr() for a, t in zip(copies[0], inputs))


def test_cpu_inputs_are_not_copied():
    if not hasattr(rvloss._core, "_input_copies"):
        pytest.fail("rvloss._core._input_copies (the zero-copy debug hook) is missing")
    pair = torch_pair(500, 8)
    before = rvloss._core._input_copies()
    grad_of(*pair)
    grad_of(*(t.to(torch.float32) if t.is_floating_point() else t for t in pair))
    assert rvloss._core._input_copies() == before


def test_half_precision_flow():
    pc0, pc1, f0, c0, c1 = torch_pair(600, 9, dtype=torch.float32)
    f16 = f0.to(torch.float16)
    loss, _, g = grad_of(pc0, pc1, f16, c0, c1)
    ref_loss, _, ref_g = grad_of(pc0, pc1, f16.to(torch.float32), c0, c1)
    assert loss.dtype == torch.float32 and g.dtype == torch.float16
    assert loss.item() == ref_loss.item()
    assert torch.equal(g, ref_g.to(torch.float16))


def test_no_grad_and_flow_without_grad():
    pair = torch_pair(300, 11)
    loss, _ = rt.rvloss(*pair)
    assert not loss.requires_grad
    with torch.no_grad():
        f = pair[2].clone().requires_grad_()
        loss2, _ = rt.rvloss(*pair[:2], f, *pair[3:])
    assert loss2.item() == loss.item() and not loss2.requires_grad


# ------------------------------------------------------------------ errors


def _bad(**changes):
    pc0, pc1, f0, c0, c1 = torch_pair(200, 12)
    args = {"pc0": pc0, "pc1": pc1, "est_flow": f0, "labels0": c0, "labels1": c1}
    opts = {}
    for k, v in changes.items():
        (args if k in args else opts)[k] = v(args[k]) if callable(v) and k in args else v
    return args, opts


def _nan_row(t):
    t = t.clone()
    t[5, 1] = float("nan")
    return t


def _inf_row(t):
    t = t.clone()
    t[3, 0] = float("inf")
    return t


ERRORS = [
    ({"pc0": lambda t: t.numpy()}, TypeError, "P0"),
    ({"pc0": lambda t: t[:, :2]}, TypeError, "P0"),
    ({"pc1": lambda t: t[None]}, TypeError, "P1"),
    ({"pc0": lambda t: t.to(torch.int64)}, TypeError, "P0"),
    ({"pc1": lambda t: t.to(torch.float32)}, TypeError, "P0, P1"),
    ({"est_flow": lambda t: t.to(torch.float32)}, TypeError, "F0"),
    ({"est_flow": lambda t: t[:-1]}, ValueError, "F0"),
    ({"est_flow": lambda t: t.tolist()}, TypeError, "F0"),
    ({"labels0": lambda t: t.to(torch.float32)}, TypeError, "c0"),
    ({"labels0": lambda t: t.to(torch.bool)}, TypeError, "c0"),
    ({"labels0": lambda t: t[:, None]}, TypeError, "c0"),
    ({"labels1": lambda t: t[1:]}, ValueError, "c1"),
    ({"labels1": lambda t: t.to(torch.int64) * 2**40}, ValueError, "c1"),
    ({"pc0": _nan_row}, ValueError, "P0"),
    ({"est_flow": _inf_row}, ValueError, "F0"),
    ({"pc1": lambda t: t[:0], "labels1": lambda t: t[:0]}, ValueError, "P1"),
    ({"pc0": lambda t: t.to("meta")}, TypeError, "P0"),
    (
        {
            "pc0": lambda t: t.to("meta"),
            "pc1": lambda t: t.to("meta"),
            "est_flow": lambda t: t.to("meta"),
            "labels0": lambda t: t.to("meta"),
            "labels1": lambda t: t.to("meta"),
        },
        TypeError,
        "P0",
    ),
    ({"max_votes": 10}, ValueError, "k"),
    ({"bidirectional": np.array([True])}, TypeError, "bidirectional"),
    ({"voting_step": 10**400}, ValueError, "voting_step"),
    ({"voting_step": 0.0}, ValueError, "voting_step"),
    ({"voting_step": float("nan")}, ValueError, "voting_step"),
    ({"voting_step": "0.01"}, TypeError, "voting_step"),
    ({"voting_step": 1e-12}, ValueError, "voting_step"),
    ({"k": 0}, ValueError, "k"),
    ({"k": -3}, ValueError, "k"),
    ({"k": 2.5}, TypeError, "k"),
    ({"bidirectional": "yes"}, TypeError, "bidirectional"),
    ({"rigid_weight": -1.0}, ValueError, "rigid_weight"),
    ({"free_weight": float("inf")}, ValueError, "free_weight"),
    ({"num_threads": -1}, ValueError, "num_threads"),
    ({"num_threads": True}, TypeError, "num_threads"),
    ({"selection": "crowd"}, ValueError, "selection"),
    ({"selection": 1}, TypeError, "selection"),
    ({"rigid_model": "se3"}, ValueError, "rigid_model"),
    ({"yaw_step": 0.0}, ValueError, "yaw_step"),
    ({"se2_iterations": 0}, ValueError, "se2_iterations"),
]


@pytest.mark.parametrize("changes, error, name", ERRORS)
def test_bad_input_is_a_named_error(changes, error, name):
    args, opts = _bad(**changes)
    with pytest.raises(error) as e:
        rt.rvloss(**args, **opts)
    assert str(e.value).startswith(name + ":"), str(e.value)


BATCH_ERRORS = [
    (lambda c: [c[0], c[1], c[2], c[3], c[4][0]], TypeError, "c1"),
    (lambda c: [c[0], c[1][:2], c[2], c[3], c[4]], ValueError, "P1"),
    (lambda c: [[], [], [], [], []], ValueError, "P0"),
    (
        lambda c: [c[0], c[1], [c[2][0], c[2][1][:-1], c[2][2]], c[3], c[4]],
        ValueError,
        "F0[1]",
    ),
    (
        lambda c: [c[0], c[1], c[2], c[3], [c[4][0], c[4][1], c[4][2].float()]],
        TypeError,
        "c1[2]",
    ),
    (lambda c: [[c[0][0], _nan_row(c[0][1]), c[0][2]], *c[1:]], ValueError, "P0[1]"),
    (
        lambda c: [[t.float() if i == 1 else t for i, t in enumerate(x)] for x in c[:3]] + c[3:],
        TypeError,
        "P0[1]",
    ),
]


@pytest.mark.parametrize("make, error, name", BATCH_ERRORS)
def test_bad_batch_is_a_named_error(make, error, name):
    samples = [torch_pair(n, 50 + n) for n in (200, 300, 250)]
    cols = [list(x) for x in zip(*samples)]
    with pytest.raises(error) as e:
        rt.rvloss(*make(cols))
    assert str(e.value).startswith(name), str(e.value)


def test_module_checks_options_when_built():
    with pytest.raises(ValueError, match="^k:"):
        rt.RVLoss(k=0)
    with pytest.raises(TypeError, match="^voting_step:"):
        rt.RVLoss(voting_step=None)
    with pytest.raises(TypeError):
        rt.RVLoss(step=0.1)


def test_pseudo_label_loss_errors():
    pair = torch_pair(200, 13)
    _, aux, _ = grad_of(*pair)
    pl = aux["pseudo_labels"]
    with pytest.raises(TypeError, match="^pseudo_labels:"):
        rt.pseudo_label_loss(pair[2], tuple(pl))
    with pytest.raises(ValueError, match="^est_flow:"):
        rt.pseudo_label_loss(pair[2][:-1], pl)
    with pytest.raises(ValueError, match="^est_flow:"):
        rt.pseudo_label_loss(pair[2].to("meta"), pl)
    with pytest.raises(ValueError, match="^free_weight:"):
        rt.pseudo_label_loss(pair[2], pl, free_weight=-2)


def test_adam_steps_move_the_flow_towards_the_motion(synthetic):
    """Training steps of a per-point flow from zero with RVLoss alone (as examples/train does
    in C++) on the benchmark's scene: the loss and the end-point error of the moving points
    against the scene's flow (its F0: ground truth + 0.1 m noise) go down."""
    d = synthetic(8000, 1)
    pc0, pc1, gt, l0, l1 = (
        torch.from_numpy(np.load(d / f"{n}.npy")) for n in ("P0", "P1", "F0", "c0", "c1")
    )
    moving = gt.norm(dim=1) > 0.3
    flow = torch.zeros_like(pc0, requires_grad=True)
    opt = torch.optim.Adam([flow], lr=0.05)
    criterion = rt.RVLoss()
    losses, epe = [], []
    for _ in range(40):
        loss, _ = criterion(pc0, pc1, flow, l0, l1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        epe.append((flow.detach() - gt)[moving].norm(dim=1).mean().item())
    assert moving.sum() > 500
    assert losses[-1] < 0.25 * losses[0]
    assert epe[-1] < 0.5 * epe[0]


# ------------------------------------------------------------------ what autograd cannot give


def test_create_graph_is_refused_instead_of_a_silent_constant_gradient():
    pc0, pc1, f0, c0, c1 = torch_pair(300, 21)
    for use in ("loss", "rigid0", "pseudo_label_loss"):
        f = f0.clone().requires_grad_()
        loss, aux = rt.rvloss(pc0, pc1, f, c0, c1)
        if use == "rigid0":
            loss = aux["rigid0"]
        if use == "pseudo_label_loss":
            loss, _ = rt.pseudo_label_loss(f, aux["pseudo_labels"])
        with pytest.raises(RuntimeError, match="create_graph=True"):
            torch.autograd.grad(loss, f, create_graph=True)
        (g,) = torch.autograd.grad(loss, f)  # a plain gradient still works
        assert torch.isfinite(g).all()


def test_numpy_bool_options():
    pair = torch_pair(300, 22)
    a, _ = rt.rvloss(*pair, bidirectional=np.bool_(False))
    b, _ = rt.rvloss(*pair, bidirectional=False)
    assert a.item() == b.item()
    assert rt.RVLoss(bidirectional=np.bool_(False)).options["bidirectional"] is False


def test_terms_and_their_gradient_are_the_cores():
    pair = torch_pair(1200, 23)
    f = pair[2].clone().requires_grad_()
    loss, aux = rt.rvloss(pair[0], pair[1], f, pair[3], pair[4], rigid_weight=0.6)
    (0.3 * aux["rigid0"] + 1.7 * aux["free1"]).backward()
    r = core(*pair, rigid_weight=0.6)
    for name in ("rigid0", "free0", "rigid1", "free1"):
        assert aux[name].item() == r.terms[name]
    want = rvloss.terms_gradient(pair[2].numpy(), r, rigid0=0.3, free1=1.7)
    assert np.array_equal(f.grad.numpy(), want)
