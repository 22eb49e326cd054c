"""HDBSCAN as a drop-in for ``hdbscan.HDBSCAN``: ``hdbscan.HDBSCAN(min_cluster_size=20,
cluster_selection_epsilon=0.7).fit_predict(pc)`` becomes ``rvloss.HDBSCAN(...)`` with the same
arguments (Euclidean metric, exact minimum spanning tree)."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _core


class HDBSCAN:
    """HDBSCAN clustering of 3-D points, an estimator shaped like ``hdbscan.HDBSCAN``.

    Parameters are those of :func:`rvloss.hdbscan` (and of the ``hdbscan`` package, with the
    same defaults).

    Attributes
    ----------
    labels_ : (N,) int32 array
        Labels of the last :meth:`fit`: -1 = noise, clusters 0, 1, ...
    probabilities_ : (N,) float64 array
        Membership strength of each point in [0, 1]; 0 for noise.
    cluster_persistence_ : (C,) float64 array
        Persistence score of each cluster.
    """

    def __init__(
        self,
        min_cluster_size: int = 5,
        min_samples: int | None = None,
        cluster_selection_epsilon: float = 0.0,
        alpha: float = 1.0,
        cluster_selection_method: str = "eom",
        allow_single_cluster: bool = False,
        num_threads: int = 0,
    ):
        self.min_cluster_size = min_cluster_size
        self.min_samples = min_samples
        self.cluster_selection_epsilon = cluster_selection_epsilon
        self.alpha = alpha
        self.cluster_selection_method = cluster_selection_method
        self.allow_single_cluster = allow_single_cluster
        self.num_threads = num_threads

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor's parameters (as scikit-learn estimators have them)."""
        return {
            "min_cluster_size": self.min_cluster_size,
            "min_samples": self.min_samples,
            "cluster_selection_epsilon": self.cluster_selection_epsilon,
            "alpha": self.alpha,
            "cluster_selection_method": self.cluster_selection_method,
            "allow_single_cluster": self.allow_single_cluster,
            "num_threads": self.num_threads,
        }

    def set_params(self, **params: Any) -> HDBSCAN:
        """Sets constructor parameters; unknown names raise TypeError."""
        known = self.get_params()
        for name, value in params.items():
            if name not in known:
                raise TypeError(f"HDBSCAN.set_params() got an unexpected keyword argument {name!r}")
            setattr(self, name, value)
        return self

    def fit(self, X: Any, y: Any = None) -> HDBSCAN:
        """Clusters ``X``, an (N, 3) float32 or float64 array (metres); returns ``self``."""
        labels, probabilities, persistence = _core._hdbscan_full(X, **self.get_params())
        self.labels_ = labels
        self.probabilities_ = probabilities
        self.cluster_persistence_ = persistence
        return self

    def fit_predict(self, X: Any, y: Any = None) -> np.ndarray:
        """:meth:`fit` and return ``labels_``, (N,) int32, -1 = noise."""
        return self.fit(X).labels_

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"HDBSCAN({args})"
