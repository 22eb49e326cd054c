#!/usr/bin/env python3
"""Parity of rvloss::hdbscan with the Python `hdbscan` package (exact minimum spanning tree).

For each case the package and the C++ driver (tests/tools/hdbscan_dump.cpp) cluster the same
float64 cloud with the same parameters; a case passes when the adjusted Rand index of the two
labelings is >= 0.99 and the cluster counts differ by at most 1%. Cases:

  (a) the non-ground points of both sweeps of ../shared/data/av2-demo (relative to the repo
      root) with the OpenSceneFlow preset (min_cluster_size=20, cluster_selection_epsilon=0.7);
      skipped with a message when the folder is absent;
  (b) synthetic clouds generated here with a fixed seed, with min_cluster_size=20 and
      otherwise default parameters, with leaf selection, and one alpha = 1.1 case.

Each case is compared with two exact-mode runs of the package, and both must pass (the av2
sweeps with both only under --full; the ctest case compares them with boruvka_kdtree):
`algorithm='prims_kdtree'` (exact Prim's) and `algorithm='boruvka_kdtree',
approx_min_span_tree=False` (what `algorithm='best'` picks in 3-D, and the fastest). The latter
is not always minimal: on av2 sweep 0 its tree weighs 14268.5726 where Prim's and rvloss find
14268.5511. For alpha != 1 only prims_kdtree is used, because the Boruvka path does not pass
`alpha` on. Finally both are timed on the first non-ground sweep (Python: boruvka_kdtree
exact, core_dist_n_jobs=1, and prims_kdtree; C++: --threads 1), best of --repeat runs, and the
ratio to the fastest Python setting is printed.

Mutual reachability has many equal edge weights (every edge within a point's core distance
weighs that core distance), and the package's result depends on the order in which it meets
them. With the library defaults (min_cluster_size=5) this order changes many tiny clusters: the
package's own exact algorithms (boruvka_kdtree and prims_kdtree) then agree only to ARI ~0.85-0.99
on these clouds, so no implementation can meet the 0.99 bar against either. Those runs are
printed as INFO lines (C++ against both, and the package against itself, with --full) and are
not gated.

Prints one line per case; exits 1 if any case fails. --self-test-divergence corrupts the C++
labels before comparing, to show that the script then fails.

  python3 scripts/hdbscan_parity.py --driver build/hdbscan_dump
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

# Without --full, clouds above this size are compared with boruvka_kdtree only.
PRIMS_MAX_POINTS = 20000

# Single-threaded Python for the timing (must be set before numpy is imported).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def ensure_packages():
    try:
        import hdbscan  # noqa: F401
        import numpy  # noqa: F401
        import scipy  # noqa: F401
        import sklearn  # noqa: F401
    except ImportError:
        subprocess.check_call(
            [sys.executable, "-m", "pip", "install", "--quiet", "hdbscan", "numpy", "scipy"]
        )


ensure_packages()

import hdbscan  # noqa: E402
import numpy as np  # noqa: E402
from sklearn.metrics import adjusted_rand_score  # noqa: E402


def package_version(name):
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:
        return "?"


REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
AV2 = os.path.normpath(os.path.join(REPO, "..", "shared", "data", "av2-demo"))


def python_hdbscan(X, params, algorithm="boruvka_kdtree", n_jobs=1):
    clusterer = hdbscan.HDBSCAN(
        min_cluster_size=params.get("min_cluster_size", 5),
        min_samples=params.get("min_samples"),
        cluster_selection_epsilon=float(params.get("cluster_selection_epsilon", 0.0)),
        alpha=float(params.get("alpha", 1.0)),
        cluster_selection_method=params.get("cluster_selection_method", "eom"),
        allow_single_cluster=params.get("allow_single_cluster", False),
        metric="euclidean",
        algorithm=algorithm,
        approx_min_span_tree=False,
        core_dist_n_jobs=n_jobs,
    )
    return clusterer.fit(X).labels_


def references(params, n, full):
    """Exact-mode package algorithms that honour `params` for a cloud of `n` points (Prim's
    on the av2 sweeps only with --full: it takes about 40 s per sweep)."""
    if params.get("alpha", 1.0) != 1.0:
        return ["prims_kdtree"]
    if n > PRIMS_MAX_POINTS and not full:
        return ["boruvka_kdtree"]
    return ["prims_kdtree", "boruvka_kdtree"]


def driver_args(params):
    args = [
        "--min-cluster-size",
        str(params.get("min_cluster_size", 5)),
        "--min-samples",
        str(params.get("min_samples") or 0),
        "--epsilon",
        repr(float(params.get("cluster_selection_epsilon", 0.0))),
        "--alpha",
        repr(float(params.get("alpha", 1.0))),
        "--method",
        params.get("cluster_selection_method", "eom"),
    ]
    if params.get("allow_single_cluster", False):
        args.append("--allow-single-cluster")
    return args


def cpp_hdbscan(driver, X, params, tmp, threads=1, repeat=1):
    src = os.path.join(tmp, "points.npy")
    dst = os.path.join(tmp, "labels.npy")
    np.save(src, np.ascontiguousarray(X, dtype=np.float64))
    cmd = [driver, src, dst] + driver_args(params)
    cmd += ["--threads", str(threads), "--repeat", str(repeat)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    seconds = float(out.split("seconds=")[1].split()[0])
    return np.load(dst).astype(np.int64), seconds


def num_clusters(labels):
    return int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0


def synthetic_clouds(seed=20240611):
    """A few clouds with clusters of different shapes and densities, noise and thin
    structures, in metres (roughly LiDAR-like spacing)."""
    rng = np.random.default_rng(seed)
    clouds = {}

    # Gaussian blobs of different sizes and spreads plus uniform background noise.
    centers = rng.uniform(-30, 30, size=(12, 3)) * np.array([1, 1, 0.1])
    parts = []
    for c in centers:
        m = int(rng.integers(80, 600))
        parts.append(c + rng.normal(size=(m, 3)) * rng.uniform(0.3, 1.2))
    parts.append(rng.uniform([-35, -35, -2], [35, 35, 3], size=(400, 3)))
    clouds["blobs"] = np.vstack(parts)

    # Car-sized boxes (surface samples), poles and a wall: thin, elongated structures.
    parts = []
    for _ in range(10):
        c = rng.uniform(-25, 25, size=3) * np.array([1, 1, 0]) + np.array([0, 0, 0.8])
        size = np.array([4.5, 1.9, 1.6]) * rng.uniform(0.8, 1.2)
        m = int(rng.integers(150, 500))
        u = rng.uniform(-0.5, 0.5, size=(m, 3))
        face = rng.integers(0, 3, size=m)
        u[np.arange(m), face] = np.sign(u[np.arange(m), face]) * 0.5
        parts.append(c + u * size + rng.normal(scale=0.02, size=(m, 3)))
    for _ in range(8):
        c = rng.uniform(-25, 25, size=2)
        z = rng.uniform(0, 4, size=60)
        x = c[0] + rng.normal(0, 0.05, 60)
        y = c[1] + rng.normal(0, 0.05, 60)
        parts.append(np.column_stack([x, y, z]))
    x = rng.uniform(-20, 20, size=1500)
    z = rng.uniform(0, 3, size=1500)
    parts.append(np.column_stack([x, np.full_like(x, 28.0) + rng.normal(0, 0.03, x.size), z]))
    parts.append(rng.uniform([-30, -30, 0], [30, 30, 4], size=(300, 3)))
    clouds["scene"] = np.vstack(parts)

    # Nested densities: dense cores inside wider halos, plus a lone sparse cluster.
    parts = []
    for c in rng.uniform(-15, 15, size=(5, 3)):
        parts.append(c + rng.normal(size=(500, 3)) * 2.0)
        for _ in range(2):
            parts.append(c + rng.normal(size=3) * 1.5 + rng.normal(size=(150, 3)) * 0.25)
    parts.append(np.array([40.0, 40.0, 0.0]) + rng.normal(size=(300, 3)) * 3.0)
    clouds["nested"] = np.vstack(parts)
    return clouds


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--driver", required=True, help="path of the built hdbscan_dump")
    parser.add_argument("--repeat", type=int, default=3, help="timing runs (best is kept)")
    parser.add_argument("--no-timing", action="store_true", help="skip the timing comparison")
    parser.add_argument(
        "--full",
        action="store_true",
        help="also compare the av2 sweeps with prims_kdtree and print the INFO runs",
    )
    parser.add_argument(
        "--self-test-divergence",
        action="store_true",
        help="corrupt the C++ labels before comparing (the script must fail)",
    )
    args = parser.parse_args()
    driver = os.path.abspath(args.driver)
    if not os.access(driver, os.X_OK):
        print(f"driver not found or not executable: {driver}")
        return 1
    print(f"hdbscan {package_version('hdbscan')}, numpy {np.__version__}")

    osf = dict(min_cluster_size=20, cluster_selection_epsilon=0.7)
    cases = []
    sweeps = []
    if os.path.isdir(AV2):
        for s in ("0", "1"):
            pc = np.load(os.path.join(AV2, f"pc{s}.npy"))
            ground = np.load(os.path.join(AV2, f"ground{s}.npy"))
            X = pc[ground == 0].astype(np.float64)
            sweeps.append(X)
            cases.append((f"av2 sweep {s} non-ground ({len(X)} pts), opensceneflow", X, osf))
    else:
        print(f"SKIP av2-demo cases: {AV2} not found")
    clouds = synthetic_clouds()
    for name, X in clouds.items():
        cases.append(
            (f"synthetic {name} ({len(X)} pts), min_cluster_size 20", X, dict(min_cluster_size=20))
        )
        cases.append(
            (
                f"synthetic {name} ({len(X)} pts), min_cluster_size 20, leaf",
                X,
                dict(min_cluster_size=20, cluster_selection_method="leaf"),
            )
        )
    small = clouds["blobs"][::3]
    cases.append(
        (
            f"synthetic blobs/3 ({len(small)} pts), min_cluster_size 20, alpha 1.1 "
            "(python prims_kdtree)",
            small,
            dict(min_cluster_size=20, alpha=1.1),
        )
    )

    failures = 0
    rng = np.random.default_rng(7)
    with tempfile.TemporaryDirectory() as tmp:
        for name, X, params in cases:
            got, _ = cpp_hdbscan(driver, X, params, tmp)
            if args.self_test_divergence:
                flip = rng.random(got.size) < 0.2
                got = np.where(flip, rng.integers(-1, max(1, num_clusters(got)), got.size), got)
            k_got = num_clusters(got)
            parts = []
            ok = True
            for algorithm in references(params, len(X), args.full):
                ref = python_hdbscan(X, params, algorithm)
                ari = adjusted_rand_score(ref, got)
                k_ref = num_clusters(ref)
                ok = ok and ari >= 0.99 and abs(k_ref - k_got) <= 0.01 * k_ref
                parts.append(
                    f"vs {algorithm}: ARI {ari:.5f}, clusters {k_ref}/{k_got}, "
                    f"noise {int((ref < 0).sum())}/{int((got < 0).sum())}"
                )
            failures += not ok
            print(f"{'PASS' if ok else 'FAIL'} {name}: " + "; ".join(parts) + " (python/c++)")

        if args.full and not args.self_test_divergence:
            for name, X in clouds.items():
                for method in ("eom", "leaf"):
                    params = dict(cluster_selection_method=method)
                    boruvka = python_hdbscan(X, params, "boruvka_kdtree")
                    prims = python_hdbscan(X, params, "prims_kdtree")
                    got, _ = cpp_hdbscan(driver, X, params, tmp)
                    print(
                        f"INFO synthetic {name}, library defaults, {method}: ARI c++/boruvka "
                        f"{adjusted_rand_score(boruvka, got):.4f}, c++/prims "
                        f"{adjusted_rand_score(prims, got):.4f}, python boruvka/prims "
                        f"{adjusted_rand_score(boruvka, prims):.4f}; clusters boruvka "
                        f"{num_clusters(boruvka)} prims {num_clusters(prims)} c++ "
                        f"{num_clusters(got)} (not gated)"
                    )

        if sweeps and not args.no_timing:
            X = sweeps[0]
            best = {}
            for algorithm in ("boruvka_kdtree", "prims_kdtree"):
                best[algorithm] = float("inf")
                for _ in range(args.repeat if algorithm == "boruvka_kdtree" else 1):
                    t0 = time.perf_counter()
                    python_hdbscan(X, osf, algorithm, n_jobs=1)
                    best[algorithm] = min(best[algorithm], time.perf_counter() - t0)
            _, best_cpp = cpp_hdbscan(driver, X, osf, tmp, threads=1, repeat=args.repeat)
            fastest = min(best.values())
            print(
                f"TIME av2 sweep 0 non-ground ({len(X)} pts), opensceneflow: python "
                f"boruvka_kdtree exact 1 job {best['boruvka_kdtree']:.3f} s (best of "
                f"{args.repeat}), prims_kdtree {best['prims_kdtree']:.3f} s (1 run); "
                f"c++ 1 thread {best_cpp:.3f} s (best of {args.repeat}); speedup over the "
                f"fastest python setting {fastest / best_cpp:.2f}x"
            )
    print(f"{len(cases) - failures}/{len(cases)} cases passed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
