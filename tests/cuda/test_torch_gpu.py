"""rvloss.torch on CUDA tensors through rvloss._cuda against the host path, on a GPU (run by
bench/cuda/gpu_check.sh; not part of the CPU suite). Outputs must be identical, the kernels
ordered on torch's current stream (a side stream included), one DeviceWorkspace per device and
stream, and bad inputs refused with the host path's messages.

    python -m pytest -q tests/cuda/test_torch_gpu.py
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python" / "tests"))
import rvloss  # noqa: E402
import rvloss.torch as rvt  # noqa: E402
from rvloss import _device  # noqa: E402
from torch_scenes import make_pair  # noqa: E402

if not torch.cuda.is_available():
    pytest.fail("torch has no CUDA device", pytrace=False)
if not _device.available():
    pytest.fail(f"rvloss._cuda is not built: {_device._cuda_error}", pytrace=False)
cuda = _device._cuda_module()
SHARED = (
    Path(os.environ.get("RVLOSS_SHARED_DIR", Path(__file__).resolve().parents[3] / "shared"))
    / "data"
    / "av2-demo"
)


def pair(n, seed):
    P0, P1, F0, c0, c1 = make_pair(n, seed)
    return [torch.from_numpy(a.astype(np.float32)) for a in (P0, P1, F0)] + [
        torch.from_numpy(c0),
        torch.from_numpy(c1),
    ]


def av2_pair():
    if not (SHARED / "pc0.npy").is_file():
        pytest.skip(f"{SHARED} not found")
    g0, g1 = np.load(SHARED / "ground0.npy") == 0, np.load(SHARED / "ground1.npy") == 0
    P0 = np.ascontiguousarray(np.load(SHARED / "pc0.npy")[g0])
    P1 = np.ascontiguousarray(np.load(SHARED / "pc1.npy")[g1])
    F0 = np.ascontiguousarray(np.load(SHARED / "estimate0.npy")[g0])
    c0, c1 = rvloss.dbscan(P0, 0.5, 5), rvloss.dbscan(P1, 0.5, 5)
    return [torch.from_numpy(a) for a in (P0, P1, F0, c0, c1)]


def run(tensors, **kw):
    f = tensors[2].clone().requires_grad_(True)
    loss, aux = rvt.rvloss(tensors[0], tensors[1], f, tensors[3], tensors[4], **kw)
    loss.backward()
    return loss.detach(), aux, f.grad


def check_identical(host, dev):
    (lh, ah, gh), (ld, ad, gd) = host, dev
    assert ld.device.type == "cuda" and gd.device.type == "cuda"
    assert torch.equal(lh, ld.cpu())
    assert torch.equal(gh, gd.cpu())
    for name in ("rigid0", "free0", "rigid1", "free1", "nn"):
        a, b = getattr(ah["pseudo_labels"], name), getattr(ad["pseudo_labels"], name)
        assert b.device.type == "cuda" and torch.equal(a, b.cpu()), name


@pytest.mark.parametrize("n,seed", [(3000, 1), (40000, 2), (80000, 3)])
def test_synthetic_pairs_identical_to_the_host_path(n, seed):
    t = pair(n, seed)
    check_identical(run(t), run([x.cuda() for x in t]))


def test_av2_demo_identical_to_the_host_path():
    t = av2_pair()
    check_identical(run(t), run([x.cuda() for x in t]))


def test_consistency_and_one_direction():
    t = pair(5000, 4)
    for kw in ({"selection": "consistency"}, {"bidirectional": False}):
        host, dev = run(t, **kw), run([x.cuda() for x in t], **kw)
        assert torch.equal(host[0], dev[0].cpu()) and torch.equal(host[2], dev[2].cpu())


def test_side_stream_orders_the_kernels():
    t = [x.cuda() for x in pair(20000, 5)]
    ref = run(t)
    side = torch.cuda.Stream()
    before = cuda.workspaces()
    with torch.cuda.stream(side):
        # the flow is written on the side stream right before the call: the kernels must see it
        f = torch.empty_like(t[2])
        f.copy_(t[2])
        out = run([t[0], t[1], f, t[3], t[4]])
    side.synchronize()
    assert cuda.workspaces() == before + 1
    assert torch.equal(ref[0], out[0]) and torch.equal(ref[2], out[2])


def test_bad_inputs_give_the_host_path_errors():
    t = pair(2000, 6)
    bad = [x.clone() for x in t]
    bad[0][7, 1] = float("nan")
    for inputs in (bad, [t[0][:0], t[1], t[2][:0], t[3][:0], t[4]]):
        with pytest.raises(ValueError) as host:
            run(inputs)
        with pytest.raises(ValueError) as dev:
            run([x.cuda() for x in inputs])
        assert str(dev.value) == str(host.value)
    with pytest.raises(ValueError, match="^rigid_model: "):
        run([x.cuda() for x in t], rigid_model="se2")
