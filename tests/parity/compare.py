#!/usr/bin/env python3
"""Parity check of the C++ library's outputs against the numpy reference.

usage: compare.py INPUT_DIR OUTPUT_DIR [--step S] [--k K] [--no-bidirectional] [--strict]

INPUT_DIR: P0.npy P1.npy F0.npy (N x 3), c0.npy c1.npy (int). OUTPUT_DIR: loss.npy (1,),
grad.npy rigid0.npy free0.npy flow1.npy rigid1.npy free1.npy (N x 3). Exits 1 on any FAIL.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import reference  # noqa: E402


def _verdict(ok):
    return "PASS" if ok else "FAIL"


def _load_output(directory, name):
    path = os.path.join(directory, name + ".npy")
    return np.load(path).astype(np.float64) if os.path.exists(path) else None


def _check_points(name, ref, lib, tol, need):
    """Fraction of rows with |lib - ref| <= tol; passes when >= need."""
    if lib is None or lib.shape != ref.shape:
        got = "missing" if lib is None else lib.shape
        print(f"{name:7s} shape {got}, expected {ref.shape}  FAIL")
        return False
    close = np.linalg.norm(lib - ref, axis=1) <= tol
    frac = close.mean() if len(close) else 1.0
    bad = np.flatnonzero(~close)
    first = f", first at row {bad[0]}" if len(bad) else ""
    print(
        f"{name:7s} within {tol:g}: fraction={frac:.6f} ({len(bad)} of {len(close)} differ{first})"
        f"  need>={need:g}  {_verdict(frac >= need)}"
    )
    return frac >= need


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("input_dir")
    ap.add_argument("output_dir")
    ap.add_argument("--step", type=float, default=0.01)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--no-bidirectional", action="store_true")
    ap.add_argument(
        "--tol",
        type=float,
        default=None,
        help="point tolerance in metres for rigid, free and flow1 (float outputs: 1e-5)",
    )
    ap.add_argument(
        "--strict",
        action="store_true",
        help="require every point to match and the loss to 1e-9 relative",
    )
    a = ap.parse_args()

    bidir = not a.no_bidirectional
    ref = reference.compute(
        *reference.load_inputs(a.input_dir), step=a.step, k=a.k, bidirectional=bidir
    )
    lib = {n: _load_output(a.output_dir, n) for n in ref}
    need = 1.0 if a.strict else 0.99
    free_tol, loss_tol = a.tol or 1e-6, (1e-9 if a.strict else 5e-3)
    rigid_tol = a.tol or 1e-9
    cos_need = 1.0 - 1e-9 if a.strict else 0.99

    ok = [
        _check_points("rigid0", ref["rigid0"], lib["rigid0"], rigid_tol, need),
        _check_points("free0", ref["free0"], lib["free0"], free_tol, need),
    ]
    if bidir:
        ok += [
            _check_points(
                "flow1", ref["flow1"], lib["flow1"], a.tol or (1e-9 if a.strict else 1e-6), need
            ),
            _check_points("rigid1", ref["rigid1"], lib["rigid1"], rigid_tol, need),
            _check_points("free1", ref["free1"], lib["free1"], free_tol, need),
        ]
    else:
        for n in ("flow1", "rigid1", "free1"):
            empty = lib[n] is None or lib[n].size == 0
            print(
                f"{n:7s} not computed (--no-bidirectional); library output "
                f"{'empty' if empty else 'NOT empty'}  {_verdict(empty)}"
            )
            ok.append(empty)

    if lib["loss"] is None or lib["loss"].size != 1:
        print("loss    missing or not one value  FAIL")
        ok.append(False)
    else:
        got, want = float(lib["loss"].reshape(-1)[0]), ref["loss"]
        rel = abs(got - want) / abs(want) if want != 0 else abs(got)
        print(
            f"loss    ref={want:.12g} lib={got:.12g} rel_err={rel:.3g}  need<={loss_tol:g}  "
            f"{_verdict(rel <= loss_tol)}"
        )
        ok.append(rel <= loss_tol)

    g_ref, g_lib = ref["grad"].reshape(-1), lib["grad"]
    if g_lib is None or g_lib.shape != ref["grad"].shape:
        print(
            f"grad    shape {'missing' if g_lib is None else g_lib.shape}, "
            f"expected {ref['grad'].shape}  FAIL"
        )
        ok.append(False)
    else:
        g_lib = g_lib.reshape(-1)
        den = np.linalg.norm(g_ref) * np.linalg.norm(g_lib)
        cos = g_ref @ g_lib / den if den > 0 else float(not g_ref.any() and not g_lib.any())
        print(
            f"grad    cosine={cos:.12f} max_abs_diff={np.abs(g_ref - g_lib).max():.3g}  "
            f"need>={cos_need:.12g}  {_verdict(cos >= cos_need)}"
        )
        ok.append(cos >= cos_need)

    print(f"parity: {_verdict(all(ok))} ({sum(ok)} of {len(ok)} checks)")
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
