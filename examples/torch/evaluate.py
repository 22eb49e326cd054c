"""Evaluates a trained checkpoint (or the zero flow) on the frame pairs with ground truth of a
split folder with the official AV2 metrics (:mod:`rvloss.metrics`, pooled over all frames as the
official evaluator pools them).

    python examples/torch/evaluate.py --checkpoint RUN/model.pt --data DATA/val --json out.json
    python examples/torch/evaluate.py --zero --data DATA/val

Scored points: frame t's non-ground points inside the network's point range with
``flow_is_valid`` (and ``eval_mask`` where stored); prediction and ground truth both without
the ego-motion flow, as ``rvloss eval`` scores them (docs/datasets.md). The evaluation radius is
applied by the metrics to frame t's sensor coordinates.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rvloss.metrics
from dataset import ScenePairs, collate
from model import PillarFlowNet


def load_checkpoint(path: str | os.PathLike) -> tuple[PillarFlowNet, dict]:
    """The model of a checkpoint written by train.py (in eval mode) and the checkpoint dict."""
    ck = torch.load(path, map_location="cpu")
    if not isinstance(ck, dict) or "model" not in ck or "model_config" not in ck:
        raise ValueError(f"checkpoint: {path} is not a checkpoint written by train.py")
    model = PillarFlowNet(**ck["model_config"])
    model.load_state_dict(ck["model"])
    model.eval()
    return model, ck


def _summary(report: dict) -> dict:
    b, t = report["bucketed"], report["three_way"]
    out = {"dynamic_mean": b["mean_dynamic"]}
    for c in ("CAR", "OTHER_VEHICLES", "PEDESTRIAN"):
        out[f"dynamic_{c}"] = b[c]["dynamic"]
    out["static_BACKGROUND"] = b["BACKGROUND"]["static"]
    out.update({f"epe_{k}": v for k, v in t.items()})
    return out


@torch.no_grad()
def evaluate(model: PillarFlowNet | None, dataset: ScenePairs, *, workers: int = 0) -> dict:
    """Metrics of ``model`` (None: the zero residual flow) over ``dataset`` (built with
    ``need_flow=True``): ``report`` (rvloss.metrics' dict) and ``summary`` (the table's
    figures: dynamic bucket-normalised mean and per class, background static EPE, three-way
    EPE)."""
    if not dataset.need_flow:
        raise ValueError("dataset: build it with need_flow=True (evaluation needs ground truth)")
    if model is not None:
        model.eval()
    acc = rvloss.metrics.Accumulator()
    loader = DataLoader(dataset, batch_size=1, collate_fn=collate, num_workers=workers)
    for batch in loader:
        if model is None:
            flows = [torch.zeros_like(p) for p in batch["pc0"]]
        else:
            flows = model(batch["pc0"], batch["pc1"])
        for i, flow in enumerate(flows):
            acc.add(
                batch["lidar0"][i].numpy(),
                flow.numpy().astype(np.float32),
                batch["gt_flow"][i].numpy(),
                batch["classes"][i].numpy(),
                valid=batch["valid"][i].numpy(),
            )
    report = acc.report()
    return {"report": report, "summary": _summary(report), "frames": acc.frames}


def _json_value(v):
    return None if isinstance(v, float) and math.isnan(v) else v


def write_json(path: str | os.PathLike, obj: dict) -> None:
    """Writes ``obj`` as JSON all or nothing (NaN as null)."""

    def clean(o):
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        return _json_value(o)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(clean(obj), f, indent=1, sort_keys=True)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", help="model.pt written by train.py")
    src.add_argument("--zero", action="store_true", help="evaluate the zero residual flow")
    ap.add_argument("--data", required=True, help="split folder of h5 scenes with ground truth")
    ap.add_argument("--max-pairs", type=int, default=None, help="only the first N pairs")
    ap.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--json", help="write the metrics here")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    model, point_range = None, None
    if args.checkpoint:
        model, _ = load_checkpoint(args.checkpoint)
        point_range = model.config["point_range"]
    kwargs = {"point_range": point_range} if point_range else {}
    ds = ScenePairs(args.data, labels_key=None, need_flow=True, max_pairs=args.max_pairs, **kwargs)
    res = evaluate(model, ds, workers=args.workers)
    res["data"] = str(args.data)
    res["checkpoint"] = args.checkpoint or "zero"
    s = res["summary"]
    print(f"{res['checkpoint']} on {args.data} ({res['frames']} frames)")
    for k, v in s.items():
        print(f"  {k:24s} {v:.4f}")
    if args.json:
        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
