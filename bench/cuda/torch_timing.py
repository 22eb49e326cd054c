"""Per-call time of rvloss.torch.rvloss, forward + backward, on CUDA tensors (the device path,
rvloss._cuda) against the host path on all cores of the same machine, and whether their outputs
are identical. Run by bench/cuda/gpu_check.sh.

    python bench/cuda/torch_timing.py [--sizes 40000 80000] [--repeats 20] [--device cuda]

Pairs: python/tests/torch_scenes.make_pair(n, seed=1) (rigid boxes over a static background,
L1 = n + n // 7), float32, bidirectional, k = 10. CUDA calls are timed with CUDA events on the
current stream after 3 warm-up calls; the host path with time.perf_counter. ``--device cpu``
runs both on the CPU (the host path twice; a dry run of this script without a GPU).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "python" / "tests"))
import rvloss.torch as rvt  # noqa: E402
from rvloss import _device  # noqa: E402
from torch_scenes import make_pair  # noqa: E402


def step(p0, p1, f0, c0, c1):
    f = f0.clone().requires_grad_(True)
    loss, aux = rvt.rvloss(p0, p1, f, c0, c1)
    loss.backward()
    return loss.detach(), aux["pseudo_labels"], f.grad


def time_device(args, tensors):
    cuda = tensors[0].device.type == "cuda"
    for _ in range(3):
        step(*tensors)
    seconds = []
    for _ in range(args.repeats):
        if cuda:
            start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
            start.record()
            step(*tensors)
            end.record()
            end.synchronize()
            seconds.append(start.elapsed_time(end) / 1000)
        else:
            t = time.perf_counter()
            step(*tensors)
            seconds.append(time.perf_counter() - t)
    return seconds


def identical(a, b):
    (la, pa, ga), (lb, pb, gb) = a, b
    same = {"loss": torch.equal(la.cpu(), lb.cpu()), "grad": torch.equal(ga.cpu(), gb.cpu())}
    for name in ("rigid0", "free0", "rigid1", "free1", "nn"):
        same[name] = torch.equal(getattr(pa, name).cpu(), getattr(pb, name).cpu())
    return same


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[40000, 80000])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--device", default="cuda")
    args = ap.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            print("torch_timing: torch has no CUDA device; nothing measured")
            return 1
        print(f"device: {torch.cuda.get_device_name(device)}, torch {torch.__version__}")
        print(
            f"device path: {'rvloss._cuda' if _device.available() else 'NOT BUILT (host copies)'}"
        )
    print(f"host: {rvt._cpu_count()} cores for the host path")
    status = 0
    for n in args.sizes:
        arrays = make_pair(n, 1)
        host = [torch.from_numpy(a) for a in arrays]
        host[:3] = [t.to(torch.float32) for t in host[:3]]
        dev = [t.to(device) for t in host]
        t_dev = time_device(args, dev)
        t_host = time_device(args, host)
        same = identical(step(*dev), step(*host))
        if not all(same.values()):
            status = 1
        print(
            f"L0 {host[0].shape[0]}, L1 {host[1].shape[0]}: rvloss.torch.rvloss forward + backward"
            f" on {device}: median {statistics.median(t_dev) * 1e3:.2f} ms (min {min(t_dev) * 1e3:.2f});"
            f" host path on the CPU: median {statistics.median(t_host) * 1e3:.1f} ms"
            f" (min {min(t_host) * 1e3:.1f}); outputs identical: "
            + (
                "yes"
                if all(same.values())
                else "NO: " + ", ".join(k for k, v in same.items() if not v)
            )
        )
    return status


if __name__ == "__main__":
    sys.exit(main())
