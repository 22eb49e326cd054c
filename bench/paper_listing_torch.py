#!/usr/bin/env python3
"""rvloss.torch.rvloss against a PyTorch port of the paper's appendix listing (Algorithms 1 and
2 of ../shared/spec/rvloss-paper.tex): the peer a PyTorch user would otherwise write.

The port keeps the listing's dense `c x m x n` vote grid over the global motion range, its
`bucketize` bins, 3 x 3 max-pool and `% m` / `// m % n` decoding, and changes only what keeps it
from running: `V[c, vx, vy] += 1` becomes an accumulating `index_put_` (with repeated indices
the listing counts each bin once), and the bin index of the largest motion, which `bucketize`
puts one past the last bin, is clamped into the grid. Its NN is exact: chunked `torch.cdist` +
`argmin` (blocks of at most --block-mib), or a scipy cKDTree with `--nn kdtree`. It keeps the
listing's other departures from the contract (docs/semantics.md), so its pseudo labels are not
rvloss's; only time and memory are compared.

For each of --sizes it writes the benchmark's synthetic pair (`rvloss_dump scene N 1`, DBSCAN
clusters, guidance = ground truth + 0.1 m noise) and, with --av2, a pair of N random points of
each ground-removed av2-demo cloud (ICP-Flow's estimate as guidance, HDBSCAN clusters of the
subsample with the OpenSceneFlow preset), and times one direction (forward loss,
`bidirectional=False`), forward and backward, float32, --threads threads for both (torch's
intra-op threads and rvloss's num_threads): rvloss, median of --repeat calls; the port, median
of --peer-repeat calls. Each measurement runs in a fresh process; its peak memory is the peak
resident set size during the calls less the resident size just before them (the peak is reset
through /proc/self/clear_refs), so imports and inputs are not counted. Prints a markdown table.

usage: paper_listing_torch.py --build BUILD_DIR [--sizes 10000,20000,38000] [--threads 2]
                              [--av2 ../shared/data/av2-demo] [--nn cdist|kdtree]
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

GRID_BYTES = []  # the size of each vote grid the port allocates, for the report


# ---- the port of the listing ----------------------------------------------------------------


def nn_points(x, q, block_mib=32, method="cdist"):
    """NN(x, Q): for each row of x the coordinates of its nearest row of q."""
    import torch

    if method == "kdtree":
        from scipy.spatial import cKDTree

        idx = cKDTree(q.numpy()).query(x.numpy(), workers=torch.get_num_threads())[1]
        return q[torch.from_numpy(idx)]
    rows = max(1, (block_mib << 20) // (q.shape[0] * q.element_size()))
    out = torch.empty_like(x)
    for s in range(0, x.shape[0], rows):
        out[s : s + rows] = q[torch.cdist(x[s : s + rows], q).argmin(1)]
    return out


def grf(P, Q, F, c, delta, k, nn):
    """Algorithm 1: top-k rigid flows per point, L x k x 3."""
    import torch
    import torch.nn.functional as Fn

    M = nn(P + F, Q) - P
    c_max = int(c.max()) + 1
    bx = torch.arange(M[:, 0].min().item(), M[:, 0].max().item(), delta, dtype=M.dtype)
    by = torch.arange(M[:, 1].min().item(), M[:, 1].max().item(), delta, dtype=M.dtype)
    m, n = bx.numel(), by.numel()
    V = torch.zeros(c_max, m, n)
    GRID_BYTES.append(V.numel() * V.element_size())
    vx = torch.bucketize(M[:, 0], bx).clamp_(max=m - 1)
    vy = torch.bucketize(M[:, 1], by).clamp_(max=n - 1)
    V.index_put_((c, vx, vy), torch.ones(c.shape[0]), accumulate=True)
    V = Fn.max_pool2d(V.unsqueeze(0), 3, 1, 1).squeeze(0)
    idx = torch.topk(V.view(c_max, -1), k, -1).indices
    D = torch.stack([bx[idx % m], by[idx // m % n], torch.zeros(c_max, k, dtype=M.dtype)], -1)
    return D[c]


def listing_loss(P0, P1, F0, c0, delta=0.01, k=10, nn=nn_points):
    """Algorithm 2 and the forward loss mean|T0'' - F0| + mean|F0'' - F0|."""
    import torch

    L0 = P0.shape[0]
    with torch.no_grad():
        T1 = grf(P0, P1, F0, c0, delta, k, nn)
        P0k = P0[:, None, :].expand(L0, k, 3).reshape(L0 * k, 3)
        c0k = c0.repeat_interleave(k)
        T2 = grf(P0k, P1, T1.reshape(L0 * k, 3), c0k, delta, 1, nn)[::k, 0]
        FF = nn(P0 + T2, P1) - P0
    return (F0 - T2).norm(dim=1).mean() + (F0 - FF).norm(dim=1).mean()


# ---- measurement ----------------------------------------------------------------------------


def _status_kib(field):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def child(args):
    import numpy as np
    import torch

    torch.set_num_threads(args.threads)
    d = args.child
    P0, P1, F0 = (
        torch.from_numpy(np.load(f"{d}/{n}.npy").astype(np.float32)) for n in ("P0", "P1", "F0")
    )
    c0, c1 = (torch.from_numpy(np.load(f"{d}/{n}.npy").astype(np.int64)) for n in ("c0", "c1"))
    if args.method == "rvloss":
        import rvloss.torch

        def call():
            f = F0.clone().requires_grad_()
            loss, _ = rvloss.torch.rvloss(
                P0, P1, f, c0, c1, bidirectional=False, num_threads=args.threads
            )
            loss.backward()
            return f.grad

    else:

        def nn(x, q):
            return nn_points(x, q, args.block_mib, args.nn)

        def call():
            f = F0.clone().requires_grad_()
            listing_loss(P0, P1, f, c0, nn=nn).backward()
            return f.grad

    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    rss0 = _status_kib("VmRSS")
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        call()
        times.append(time.perf_counter() - t0)
    peak = _status_kib("VmHWM") - rss0
    grid = max(GRID_BYTES, default=0) / 2**20
    out = {"seconds": statistics.median(times), "peak_mib": peak / 1024.0, "grid_mib": grid}
    print(json.dumps(dict(out, times=times)))


def measure(method, indir, args, repeat):
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        "--child",
        indir,
        "--method",
        method,
        "--threads",
        str(args.threads),
        "--repeat",
        str(repeat),
        "--nn",
        args.nn,
        "--block-mib",
        str(args.block_mib),
    ]
    res = subprocess.run(cmd, check=True, capture_output=True, text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def synthetic_pair(build, n, indir):
    subprocess.run(
        [os.path.join(build, "tests", "rvloss_dump"), "scene", str(n), "1", indir],
        check=True,
        stdout=subprocess.DEVNULL,
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", help="build folder with tests/rvloss_dump (and tests/hdbscan_dump)")
    ap.add_argument("--sizes", default="10000,20000,38000")
    ap.add_argument(
        "--av2", help="also subsamples of this pair (laid out like shared/data/av2-demo)"
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5, help="rvloss calls per size (median)")
    ap.add_argument("--peer-repeat", type=int, default=1, help="port calls per size (median)")
    ap.add_argument("--nn", choices=("cdist", "kdtree"), default="cdist", help="the port's NN")
    ap.add_argument("--block-mib", type=int, default=32, help="cdist block of the port's NN")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--method", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    if not args.build:
        ap.error("--build is required")
    import numpy as np
    import torch

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from compare_baseline import av2_pair

    print(
        f"threads={args.threads}, float32, one direction, forward + backward, port NN: {args.nn}"
        f" (blocks of {args.block_mib} MiB); torch {torch.__version__}"
    )
    print(
        "| pair | L0 | L1 | clusters of P0 | port vote grid, stage 2 (MiB) | rvloss (s) | port (s) | "
        "speed-up | rvloss peak (MiB) | port peak (MiB) | memory ratio |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    scenes = [("synthetic", None)] + ([("av2-demo subsample", args.av2)] if args.av2 else [])
    with tempfile.TemporaryDirectory(prefix="rvloss_listing_") as root:
        for scene, data in scenes:
            for n in (int(s) for s in args.sizes.split(",") if s):
                indir = os.path.join(root, f"{scene[:3]}{n}")
                os.mkdir(indir)
                if data:
                    av2_pair(args.build, data, indir, n)
                else:
                    synthetic_pair(args.build, n, indir)
                c0 = np.load(os.path.join(indir, "c0.npy"))
                L1 = np.load(os.path.join(indir, "P1.npy"), mmap_mode="r").shape[0]
                r = measure("rvloss", indir, args, args.repeat)
                p = measure("listing", indir, args, args.peer_repeat)
                print(
                    f"| {scene} | {c0.shape[0]} | {L1} | {int(c0.max()) + 1} | {p['grid_mib']:.0f} | "
                    f"{r['seconds']:.4f} | {p['seconds']:.2f} | {p['seconds'] / r['seconds']:.0f}x | "
                    f"{r['peak_mib']:.1f} | {p['peak_mib']:.0f} | "
                    f"{p['peak_mib'] / max(r['peak_mib'], 1e-9):.0f}x |",
                    flush=True,
                )


if __name__ == "__main__":
    sys.exit(main())
