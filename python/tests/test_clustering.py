"""rvloss.hdbscan, rvloss.HDBSCAN and rvloss.dbscan: bit-identical to the C++ tools
(hdbscan_dump, rvloss_dump dbscan) and, for HDBSCAN, in agreement with the `hdbscan` package
(exact minimum spanning tree) to ARI >= 0.99."""

import numpy as np
import pytest
import rvloss

OSF = {"min_cluster_size": 20, "cluster_selection_epsilon": 0.7}  # OpenSceneFlow's settings


def lidar_scene(seed=7):
    """Car-sized boxes (surface samples), poles, a wall and sparse noise, metres."""
    rng = np.random.default_rng(seed)
    parts = []
    for _ in range(12):
        centre = np.r_[rng.uniform(-25, 25, 2), 0.8]
        size = np.array([4.5, 1.9, 1.6]) * rng.uniform(0.8, 1.2)
        m = int(rng.integers(150, 500))
        u = rng.uniform(-0.5, 0.5, (m, 3))
        face = rng.integers(0, 3, m)
        u[np.arange(m), face] = np.sign(u[np.arange(m), face]) * 0.5
        parts.append(centre + u * size + rng.normal(scale=0.02, size=(m, 3)))
    for _ in range(8):
        c = rng.uniform(-25, 25, 2)
        parts.append(np.column_stack([c + rng.normal(0, 0.05, (60, 2)), rng.uniform(0, 4, 60)]))
    x = rng.uniform(-20, 20, 1500)
    parts.append(np.column_stack([x, 28 + rng.normal(0, 0.03, x.size), rng.uniform(0, 3, x.size)]))
    parts.append(rng.uniform([-30, -30, 0], [30, 30, 4], (300, 3)))
    return np.vstack(parts)


HDBSCAN_CASES = [
    ({}, []),
    (OSF, ["--min-cluster-size", "20", "--epsilon", "0.7"]),
    (
        {"min_cluster_size": 10, "min_samples": 3, "cluster_selection_method": "leaf"},
        ["--min-cluster-size", "10", "--min-samples", "3", "--method", "leaf"],
    ),
    (
        {"min_cluster_size": 15, "alpha": 1.1, "allow_single_cluster": True},
        ["--min-cluster-size", "15", "--alpha", "1.1", "--allow-single-cluster"],
    ),
]


def dumped_hdbscan(tools, tmp_path, X, flags):
    np.save(tmp_path / "points.npy", np.asarray(X, np.float64))
    tools.run(
        "hdbscan_dump",
        tmp_path / "points.npy",
        tmp_path / "labels.npy",
        "--probabilities",
        tmp_path / "prob.npy",
        *flags,
    )
    return np.load(tmp_path / "labels.npy"), np.load(tmp_path / "prob.npy")


@pytest.mark.parametrize("params,flags", HDBSCAN_CASES, ids=["default", "osf", "leaf", "alpha"])
def test_hdbscan_bit_identical_to_cpp(tools, tmp_path, params, flags):
    X = lidar_scene()
    labels, prob = dumped_hdbscan(tools, tmp_path, X, flags)
    got = rvloss.hdbscan(X, **params)
    assert got.dtype == np.int32 and np.array_equal(got, labels)
    model = rvloss.HDBSCAN(**params).fit(X)
    assert np.array_equal(model.labels_, labels) and np.array_equal(model.probabilities_, prob)
    # float32 points are used in double precision, as the C++ does with any input.
    X32 = X.astype(np.float32)
    assert np.array_equal(
        rvloss.hdbscan(X32, **params), rvloss.hdbscan(X32.astype(np.float64), **params)
    )


def test_hdbscan_bit_identical_on_av2(tools, tmp_path, av2):
    labels, prob = dumped_hdbscan(tools, tmp_path, av2["P0"], ["--preset", "opensceneflow"])
    model = rvloss.HDBSCAN(**OSF).fit(av2["P0"])
    assert np.array_equal(model.labels_, labels) and np.array_equal(model.probabilities_, prob)


def test_dbscan_bit_identical_to_cpp(tools, tmp_path):
    X = lidar_scene(8)
    np.save(tmp_path / "points.npy", X)
    for eps, min_points in [(0.5, 5), (1.5, 1), (0.2, 12)]:
        tools.run(
            "rvloss_dump",
            "dbscan",
            tmp_path / "points.npy",
            tmp_path / "labels.npy",
            eps,
            min_points,
        )
        got = rvloss.dbscan(X, eps, min_points)
        assert got.dtype == np.int32 and np.array_equal(got, np.load(tmp_path / "labels.npy"))
        assert np.array_equal(rvloss.dbscan(X, eps, min_points, num_threads=1), got)


def ari(a, b):
    from sklearn.metrics import adjusted_rand_score

    return adjusted_rand_score(a, b)


def package_labels(X, params, algorithm="boruvka_kdtree"):
    hdbscan = pytest.importorskip("hdbscan")
    return hdbscan.HDBSCAN(
        metric="euclidean",
        algorithm=algorithm,
        approx_min_span_tree=False,
        core_dist_n_jobs=1,
        **params,
    ).fit_predict(np.asarray(X, np.float64))


def test_hdbscan_drop_in_matches_package_on_synthetic_scene():
    X = lidar_scene()
    for params in (
        OSF,
        {"min_cluster_size": 20},
        {"min_cluster_size": 20, "cluster_selection_method": "leaf"},
    ):
        ours = rvloss.HDBSCAN(**params).fit_predict(X)
        for algorithm in (
            ("boruvka_kdtree", "prims_kdtree") if params is OSF else ("boruvka_kdtree",)
        ):
            theirs = package_labels(X, params, algorithm)
            assert ari(ours, theirs) >= 0.99, (params, algorithm)


def test_hdbscan_drop_in_matches_package_on_av2(av2):
    ours = rvloss.HDBSCAN(**OSF).fit_predict(av2["P0"])
    assert ari(ours, package_labels(av2["P0"], OSF)) >= 0.99


def test_hdbscan_estimator_api():
    X = lidar_scene()
    model = rvloss.HDBSCAN(min_cluster_size=20, cluster_selection_epsilon=0.7)
    assert model.fit(X) is model
    assert np.array_equal(model.labels_, rvloss.hdbscan(X, **OSF))
    assert model.probabilities_.shape == (len(X),) and model.probabilities_.dtype == np.float64
    assert len(model.cluster_persistence_) == model.labels_.max() + 1
    assert np.all(model.probabilities_[model.labels_ < 0] == 0)
    assert np.array_equal(model.fit_predict(X), model.labels_)
    assert model.get_params()["min_cluster_size"] == 20
    assert model.set_params(min_cluster_size=30) is model and model.min_cluster_size == 30
    assert "min_cluster_size=30" in repr(model)
    with pytest.raises(TypeError, match="bogus"):
        model.set_params(bogus=1)
    with pytest.raises(ValueError, match="^min_cluster_size"):
        rvloss.HDBSCAN(min_cluster_size=1).fit(X)


def test_clustering_does_not_depend_on_threads():
    X = lidar_scene(9)
    assert np.array_equal(rvloss.hdbscan(X, num_threads=1), rvloss.hdbscan(X, num_threads=2))
    assert np.array_equal(rvloss.dbscan(X, 0.5, 5, num_threads=1), rvloss.dbscan(X, 0.5, 5))


def test_min_samples_none_is_min_cluster_size():
    X = lidar_scene(10)
    assert np.array_equal(
        rvloss.hdbscan(X, min_cluster_size=12, min_samples=None),
        rvloss.hdbscan(X, min_cluster_size=12, min_samples=12),
    )
