"""The device path of rvloss.torch (rvloss._device) through rvloss._cuda_omp: the bindings of the
CUDA module built on Thrust's OMP system, CPU tensors standing in for device memory. Outputs
are compared with the host path (rvloss._core) bit for bit; errors name the argument as the
host path does; a training step runs through it. Built by scripts/test.sh
(-Ccmake.define.RVLOSS_CUDA_OMP_MODULE=ON); skipped (a failure in CI) when the module is absent.
"""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest
import rvloss
import rvloss.opensceneflow as osf
import rvloss.torch as rvt
import torch
from rvloss import _device
from torch_scenes import torch_pair

omp = pytest.importorskip(
    "rvloss._cuda_omp",
    reason="rvloss._cuda_omp not built (pip install . -Ccmake.define.RVLOSS_CUDA_OMP_MODULE=ON)",
)


@pytest.fixture
def device_path(monkeypatch):
    """CPU tensors take the device path (through rvloss._cuda_omp) while the fixture is used."""
    monkeypatch.setattr(_device, "_test_module", omp)
    return omp


def both(fn, monkeypatch):
    """fn() on the host path, then on the device path (rvloss._cuda_omp)."""
    monkeypatch.setattr(_device, "_test_module", None)
    host = fn()
    monkeypatch.setattr(_device, "_test_module", omp)
    dev = fn()
    monkeypatch.setattr(_device, "_test_module", None)
    return host, dev


def equal_outputs(host, dev, *, bidirectional=True):
    (lh, ah), (ld, ad) = host, dev
    assert ld.dtype == lh.dtype and ld.shape == lh.shape
    assert torch.equal(ld, lh), (float(ld), float(lh))
    ph, pd = ah["pseudo_labels"], ad["pseudo_labels"]
    for name in ("rigid0", "free0") + (("rigid1", "free1", "nn") if bidirectional else ()):
        a, b = getattr(ph, name), getattr(pd, name)
        assert a.dtype == b.dtype and torch.equal(a, b), name
    # The device route's terms are the backend's (summed in blocks in index order), the host
    # path's the core's (numpy's pairwise order): equal to rounding, not to the bit.
    assert ad.keys() == ah.keys()
    for name in ("rigid0", "free0") + (("rigid1", "free1") if bidirectional else ()):
        a, b = ad[name], ah[name]
        assert a.shape == () and a.dtype == b.dtype and a.device == b.device, name
        assert torch.allclose(a, b, rtol=1e-12, atol=0), name


def grad_of(fn, flow):
    f = flow.clone().requires_grad_(True)
    loss, aux = fn(f)
    loss.backward()
    return loss, aux, f.grad


def av2_tensors(av2):
    P0, P1, F0 = (torch.from_numpy(np.ascontiguousarray(av2[n])) for n in ("P0", "P1", "F0"))
    c0 = torch.from_numpy(rvloss.dbscan(av2["P0"], 0.5, 5))
    c1 = torch.from_numpy(rvloss.dbscan(av2["P1"], 0.5, 5))
    return P0, P1, F0, c0, c1


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("bidirectional", [True, False])
def test_synthetic_pairs_equal_the_host_path(monkeypatch, seed, bidirectional):
    p0, p1, f0, c0, c1 = torch_pair(3000, seed, dtype=torch.float32)

    def run():
        return grad_of(lambda f: rvt.rvloss(p0, p1, f, c0, c1, bidirectional=bidirectional), f0)

    (lh, ah, gh), (ld, ad, gd) = both(run, monkeypatch)
    equal_outputs((lh, ah), (ld, ad), bidirectional=bidirectional)
    assert gd.dtype == torch.float32 and torch.equal(gd, gh)


def test_av2_demo_equals_the_host_path(monkeypatch, av2):
    p0, p1, f0, c0, c1 = av2_tensors(av2)

    def run():
        return grad_of(lambda f: rvt.rvloss(p0, p1, f, c0, c1), f0)

    (lh, ah, gh), (ld, ad, gd) = both(run, monkeypatch)
    equal_outputs((lh, ah), (ld, ad))
    assert torch.equal(gd, gh)


def test_consistency_selection_equals_the_host_path(monkeypatch):
    p0, p1, f0, c0, c1 = torch_pair(2000, 5, dtype=torch.float32)
    host, dev = both(
        lambda: rvt.rvloss(p0, p1, f0, c0, c1, selection="consistency", k=4), monkeypatch
    )
    equal_outputs(host, dev)


def test_batches_module_and_opensceneflow_route(monkeypatch):
    pairs = [torch_pair(n, s, dtype=torch.float32) for n, s in ((1500, 1), (2200, 2), (900, 3))]
    lists = [list(x) for x in zip(*pairs)]
    module = rvt.RVLoss(k=6)
    host, dev = both(lambda: module(*lists), monkeypatch)
    assert torch.equal(host[0], dev[0])
    for ph, pd in zip(host[1]["pseudo_labels"], dev[1]["pseudo_labels"]):
        assert torch.equal(ph.rigid0, pd.rigid0) and torch.equal(ph.nn, pd.nn)
    # OpenSceneFlow's batch dict (labels 0 = noise) goes through the same route.
    res = {
        "pc0_list": lists[0],
        "pc1_list": lists[1],
        "est_flow_list": lists[2],
        "pc0_labels_list": [c.to(torch.int64) + 1 for c in lists[3]],
        "pc1_labels_list": [c.to(torch.int64) + 1 for c in lists[4]],
    }
    osf_host, osf_dev = both(lambda: osf.rvLoss(res), monkeypatch)
    assert osf_host.keys() == osf_dev.keys()
    for key in osf_host:
        assert torch.equal(osf_host[key], osf_dev[key]), key


def test_other_dtypes_are_converted(device_path, monkeypatch):
    p0, p1, f0, c0, c1 = torch_pair(2000, 4, dtype=torch.float32)
    ref, ref_aux = rvt.rvloss(p0, p1, f0, c0, c1)
    # int64 labels, non-contiguous clouds, a float16 flow (promoted): converted on the device.
    loss, aux = rvt.rvloss(p0.t().contiguous().t(), p1, f0, c0.to(torch.int64), c1.to(torch.int16))
    assert torch.equal(loss, ref)
    assert torch.equal(aux["pseudo_labels"].rigid0, ref_aux["pseudo_labels"].rigid0)
    # float64 clouds: voted in float32, pseudo labels and loss in float64.
    loss64, aux64 = rvt.rvloss(p0.double(), p1.double(), f0.double(), c0, c1)
    assert loss64.dtype == torch.float64 and aux64["pseudo_labels"].rigid0.dtype == torch.float64
    assert torch.equal(aux64["pseudo_labels"].rigid0, ref_aux["pseudo_labels"].rigid0.double())
    assert float(loss64) == float(ref)
    for name in ("rigid0", "free0", "rigid1", "free1"):  # the backend's, in the clouds' dtype
        assert aux64[name].dtype == torch.float64 and aux64[name].shape == ()
        assert aux64[name].float() == ref_aux[name], name
    half = f0.half()
    f = half.clone().requires_grad_(True)
    rvt.rvloss(p0, p1, f, c0, c1)[0].backward()
    assert f.grad.dtype == torch.float16


def test_training_step_through_the_device_path(monkeypatch):
    p0, p1, f0, c0, c1 = torch_pair(1200, 7, dtype=torch.float32)

    def train():
        torch.manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(3, 16), torch.nn.ReLU(), torch.nn.Linear(16, 3))
        opt = torch.optim.SGD(net.parameters(), lr=0.1)
        losses = []
        for _ in range(3):
            opt.zero_grad()
            loss, aux = rvt.rvloss(p0, p1, net(p0) + f0, c0, c1)
            (loss + 0.5 * aux["rigid0"]).backward()  # the loss and a term of it
            opt.step()
            losses.append(float(loss))
        return losses, [p.detach().clone() for p in net.parameters()]

    (lh, ph), (ld, pd) = both(train, monkeypatch)
    assert lh == ld
    for a, b in zip(ph, pd):
        assert torch.allclose(a, b, rtol=1e-6, atol=1e-7)


def message(fn):
    with pytest.raises((ValueError, TypeError)) as e:
        fn()
    return e.type, str(e.value)


@pytest.mark.parametrize(
    "case",
    ["nan_pc0", "inf_pc1", "nan_flow", "empty_pc0", "empty_pc1", "label_range", "k", "batch_nan"],
)
def test_bad_inputs_give_the_host_path_errors(monkeypatch, case):
    p0, p1, f0, c0, c1 = torch_pair(800, 9, dtype=torch.float32)
    kw = {}
    if case == "nan_pc0":
        p0 = p0.clone()
        p0[17, 1] = float("nan")
    elif case == "inf_pc1":
        p1 = p1.clone()
        p1[5, 2] = float("inf")
    elif case == "nan_flow":
        f0 = f0.clone()
        f0[3, 0] = float("nan")
    elif case == "empty_pc0":
        p0, f0, c0 = p0[:0], f0[:0], c0[:0]
    elif case == "empty_pc1":
        p1, c1 = p1[:0], c1[:0]
    elif case == "label_range":
        c1 = c1.to(torch.int64)
        c1[11] = 2**40
    elif case == "k":
        kw["k"] = 0
    if case == "batch_nan":
        q0 = p0.clone()
        q0[2, 0] = float("nan")
        fn = lambda: rvt.rvloss([p0, q0], [p1, p1], [f0, f0], [c0, c0], [c1, c1])
    else:
        fn = lambda: rvt.rvloss(p0, p1, f0, c0, c1, **kw)
    host, dev = both(lambda: message(fn), monkeypatch)
    assert dev == host


def test_se2_is_refused_naming_rigid_model(device_path):
    p0, p1, f0, c0, c1 = torch_pair(500, 2, dtype=torch.float32)
    with pytest.raises(ValueError, match=r"^rigid_model: .*not supported by the CUDA backend"):
        rvt.rvloss(p0, p1, f0, c0, c1, rigid_model="se2")


def test_one_workspace_per_device_and_stream(device_path):
    p0, p1, f0, c0, c1 = torch_pair(1000, 3, dtype=torch.float32)
    for _ in range(3):
        rvt.rvloss(p0, p1, f0, c0, c1)
    assert omp.workspaces() == 1
    assert omp.workspace_bytes() > 0
    omp.release()


def test_the_module_checks_what_it_reads(device_path):
    p0, p1, f0, c0, c1 = torch_pair(300, 1, dtype=torch.float32)
    terms = torch.empty(4, dtype=torch.float64)
    out = [torch.empty(1), torch.empty(300, 3), terms, torch.empty(300, 3), torch.empty(300, 3)]
    kw = dict(stream=0, voting_step=0.01, k=10, selection="votes", rigid_model="translation",
              rigid_weight=1.0, free_weight=1.0)  # fmt: skip
    with pytest.raises(ValueError, match=r"^grad: expected shape \(300, 3\)"):
        omp.compute(p0, p1, f0, c0, c1, out[0], out[1][:7], *out[2:], None, None, None,
                    None, bidirectional=False, **kw)  # fmt: skip
    with pytest.raises(ValueError, match=r"^terms: expected shape \(4, 1\), got \(3, 1\)"):
        omp.compute(p0, p1, f0, c0, c1, *out[:2], terms[:3], *out[3:], None, None, None,
                    None, bidirectional=False, **kw)  # fmt: skip
    with pytest.raises(TypeError):  # float32 terms where float64 is written
        omp.compute(p0, p1, f0, c0, c1, *out[:2], terms.float(), *out[3:], None, None, None,
                    None, bidirectional=False, **kw)  # fmt: skip
    with pytest.raises(TypeError, match=r"^flow1: expected"):
        omp.compute(p0, p1, f0, c0, c1, *out, None, None, None, None, bidirectional=True, **kw)
    with pytest.raises(TypeError):  # float64 where float32 is read
        omp.compute(p0.double(), p1, f0, c0, c1, *out, None, None, None, None,
                    bidirectional=False, **kw)  # fmt: skip
    # The core's names and the core's option checks, with the `argument` attribute.
    with pytest.raises(ValueError, match=r"^P0: expected shape \(300, 3\)") as e:
        omp.compute(p0[:, :2].contiguous(), p1, f0, c0, c1, *out, None, None, None, None,
                    bidirectional=False, **kw)  # fmt: skip
    assert e.value.argument == "P0"
    with pytest.raises(ValueError, match=r"^voting_step: must be finite and > 0") as e:
        omp.compute(p0, p1, f0, c0, c1, *out, None, None, None, None,
                    bidirectional=False, **{**kw, "voting_step": 0.0})  # fmt: skip
    assert e.value.argument == "voting_step"
    with pytest.raises(TypeError, match="unexpected keyword argument 'step'"):
        omp.compute(p0, p1, f0, c0, c1, *out, None, None, None, None, step=0.1, **kw)


@pytest.mark.parametrize("bidirectional", [True, False])
@pytest.mark.parametrize("weights", [(1.0, 1.0), (0.4, 2.5), (0.0, 1.0)])
def test_the_module_writes_the_terms_of_its_loss(device_path, bidirectional, weights):
    p0, p1, f0, c0, c1 = torch_pair(5000, 6, dtype=torch.float32)
    w_r, w_f = weights
    l0, l1 = p0.shape[0], p1.shape[0]
    loss, grad = torch.empty(1), torch.empty(l0, 3)
    rigid0, free0 = torch.empty(l0, 3), torch.empty(l0, 3)
    terms = torch.full((4,), float("nan"), dtype=torch.float64)
    back = [torch.empty(l1, 3) for _ in range(3)] + [torch.empty(l1, dtype=torch.int32)]
    omp.compute(p0, p1, f0, c0, c1, loss, grad, terms, rigid0, free0,
                *(back if bidirectional else [None] * 4), stream=0, voting_step=0.01, k=10,
                selection="votes", rigid_model="translation", bidirectional=bidirectional,
                rigid_weight=w_r, free_weight=w_f)  # fmt: skip
    r = rvloss.compute(p0.numpy(), p1.numpy(), f0.numpy(), c0.numpy(), c1.numpy(),
                       bidirectional=bidirectional, rigid_weight=w_r, free_weight=w_f)  # fmt: skip
    assert float(loss) == float(r.loss)
    assert torch.equal(grad, torch.from_numpy(np.ascontiguousarray(r.grad)))
    t = terms.tolist()
    if not bidirectional:
        assert t[2:] == [0.0, 0.0]
    expected = [r.terms.get(n, 0.0) for n in ("rigid0", "free0", "rigid1", "free1")]
    assert np.allclose(t, expected, rtol=1e-12, atol=0), (t, expected)
    assert min(t[:2]) > 0 and (not bidirectional or min(t[2:]) > 0)
    # The loss is w_r (rigid0 + rigid1) + w_f (free0 + free1) up to its rounding to float32.
    assert float(loss) == pytest.approx(w_r * (t[0] + t[2]) + w_f * (t[1] + t[3]), rel=1e-6)


def test_cuda_tensors_without_the_cuda_module_warn_once(monkeypatch):
    monkeypatch.setattr(_device, "_cuda", None)
    monkeypatch.setattr(_device, "_cuda_error", "rvloss._cuda is not built (test)")
    monkeypatch.setattr(_device, "_warned", False)
    fake = [types.SimpleNamespace(flow=types.SimpleNamespace(device=torch.device("cuda", 0)))]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert not _device.routes(fake)
        assert not _device.routes(fake)
    assert len(caught) == 1
    assert "copied to the host" in str(caught[0].message)
    assert "rvloss._cuda is not built (test)" in str(caught[0].message)
    assert "RVLOSS_CUDA=ON" in str(caught[0].message)
