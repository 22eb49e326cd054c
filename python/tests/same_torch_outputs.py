"""Outputs of the installed rvloss on fixed pairs, to compare two builds to the bit.

``python same_torch_outputs.py dump OUT.npz`` writes, for the synthetic pairs of
``torch_scenes.py`` (float32 and float64, several option sets, a batch) and the av2-demo pair
(``../shared/data/av2-demo``, clustered with rvloss.hdbscan at OpenSceneFlow's settings): the
outputs of ``rvloss.compute`` (loss, grad, pseudo labels, nn), of ``rvloss.torch.rvloss`` (loss,
the gradient of the loss, the four terms, the gradient of a weighted sum of the terms, the
pseudo labels) and of ``rvloss.torch.pseudo_label_loss``.
``python same_torch_outputs.py compare A.npz B.npz`` prints how many arrays of A and B are
equal byte for byte and names the others (exit status 1 if any differs).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

AV2 = Path(__file__).resolve().parents[3] / "shared" / "data" / "av2-demo"

OPTION_SETS = {
    "default": {},
    "oneway": {"bidirectional": False},
    "weights": {"rigid_weight": 0.7, "free_weight": 1.3},
    "se2": {"rigid_model": "se2", "selection": "consistency"},
    "k3": {"k": 3, "voting_step": 0.02},
}


def pairs():
    """(name, (P0, P1, F0, c0, c1) numpy arrays)."""
    from torch_scenes import make_pair

    for n, seed in ((1500, 1), (4000, 2), (300, 3)):
        yield f"syn{n}s{seed}", make_pair(n, seed)
    if (AV2 / "pc0.npy").exists():
        import rvloss

        g0 = np.load(AV2 / "ground0.npy").astype(bool)
        g1 = np.load(AV2 / "ground1.npy").astype(bool)
        p0 = np.load(AV2 / "pc0.npy")[~g0]
        p1 = np.load(AV2 / "pc1.npy")[~g1]
        f0 = np.load(AV2 / "estimate0.npy")[~g0]
        kw = {"min_cluster_size": 20, "cluster_selection_epsilon": 0.7}
        yield "av2", (p0, p1, f0, rvloss.hdbscan(p0, **kw), rvloss.hdbscan(p1, **kw))


def dump(path: str) -> None:
    import rvloss
    import rvloss.torch as rt
    import torch

    out: dict[str, np.ndarray] = {}
    for name, (P0, P1, F0, c0, c1) in pairs():
        for dt in (np.float32, np.float64):
            p0, p1, f0 = (np.ascontiguousarray(a, dtype=dt) for a in (P0, P1, F0))
            for oname, opt in OPTION_SETS.items():
                key = f"{name}/{np.dtype(dt).name}/{oname}"
                r = rvloss.compute(p0, p1, f0, c0, c1, **opt)
                out[f"{key}/core/loss"] = np.array(r.loss)
                for a in ("grad", "rigid0", "free0", "flow1", "rigid1", "free1", "nn"):
                    out[f"{key}/core/{a}"] = np.asarray(getattr(r, a))
                t = [torch.from_numpy(a) for a in (p0, p1, f0, c0, c1)]
                f = t[2].clone().requires_grad_()
                loss, aux = rt.rvloss(t[0], t[1], f, t[3], t[4], **opt)
                loss.backward()
                out[f"{key}/torch/loss"] = loss.detach().numpy()
                out[f"{key}/torch/grad"] = f.grad.numpy()
                names = [n for n in ("rigid0", "free0", "rigid1", "free1") if n in aux]
                for n in names:
                    out[f"{key}/torch/{n}"] = aux[n].detach().numpy()
                for n, v in zip(aux["pseudo_labels"]._fields, aux["pseudo_labels"]):
                    if v is not None:
                        out[f"{key}/torch/pl_{n}"] = v.numpy()
                f = t[2].clone().requires_grad_()
                _, aux = rt.rvloss(t[0], t[1], f, t[3], t[4], **opt)
                sum(w * aux[n] for w, n in zip((0.3, 1.7, 0.9, 1.1), names)).backward()
                out[f"{key}/torch/terms_grad"] = f.grad.numpy()
                f = t[2].clone().requires_grad_()
                pll, plt = rt.pseudo_label_loss(f, aux["pseudo_labels"], rigid_weight=0.6)
                (pll + 0.5 * plt["free0"]).backward()
                out[f"{key}/pll/loss"] = pll.detach().numpy()
                out[f"{key}/pll/grad"] = f.grad.numpy()
                for n, v in plt.items():
                    out[f"{key}/pll/{n}"] = v.detach().numpy()
    # A batch of the synthetic pairs.
    from torch_scenes import torch_pair

    batch = [torch_pair(n, s) for n, s in ((800, 4), (1200, 5), (500, 6))]
    args = [list(x) for x in zip(*batch)]
    args[2] = [f.clone().requires_grad_() for f in args[2]]
    loss, aux = rt.rvloss(*args)
    (loss + 0.25 * aux["free1"]).backward()
    out["batch/loss"] = loss.detach().numpy()
    for i, f in enumerate(args[2]):
        out[f"batch/grad{i}"] = f.grad.numpy()
    for n in ("rigid0", "free0", "rigid1", "free1"):
        out[f"batch/{n}"] = aux[n].detach().numpy()
    tmp = path + ".part.npz"
    np.savez(tmp, **out)
    os.replace(tmp, path)
    print(f"{len(out)} arrays written to {path}")


def compare(a: str, b: str) -> int:
    A, B = np.load(a), np.load(b)
    keys = sorted(set(A.files) | set(B.files))
    differ = []
    for k in keys:
        if k not in A.files or k not in B.files:
            differ.append(f"{k} (only in {'A' if k in A.files else 'B'})")
            continue
        x, y = A[k], B[k]
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            diff = ""
            if x.shape == y.shape and x.dtype.kind == "f":
                diff = f": max |A - B| = {np.max(np.abs(x.astype(float) - y.astype(float))):.3g}"
            differ.append(k + diff)
    print(f"{len(keys) - len(differ)} of {len(keys)} arrays equal byte for byte")
    for d in differ:
        print("  differs:", d)
    return 1 if differ else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "dump":
        dump(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    else:
        sys.exit(__doc__)
