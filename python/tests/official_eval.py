"""The official AV2 evaluator (bucketed-scene-flow-eval) on frames saved by test_datasets.py:

  python official_eval.py OUT_DIR FRAMES.npz [FRAMES.npz ...]

Prints {npz file stem: flattened report of tests/parity/metrics_parity.py's official_metrics()}
as JSON (NaN as NaN), one evaluation per file. Runs with the evaluator's own venv (build/venv-eval, numpy 2); exit 77 when the
evaluator cannot be imported."""

import contextlib
import importlib.util
import io
import json
import sys
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def main() -> int:
    spec = importlib.util.spec_from_file_location(
        "metrics_parity", REPO / "tests" / "parity" / "metrics_parity.py"
    )
    mp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mp)
    official, why = mp.import_official()
    if official is None:
        print(f"the official evaluator cannot be imported: {why}", file=sys.stderr)
        return 77
    out = {}
    for name in sys.argv[2:]:
        with np.load(name) as z:
            frames = [
                {k: z[f"{k}{i}"] for k in ("pc", "pred", "gt", "classes", "valid")}
                for i in range(int(z["n"]))
            ]
        stem = Path(name).stem
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            report = mp.official_metrics(official, frames, Path(sys.argv[1]) / stem)
        out[stem] = mp.flatten(report)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
