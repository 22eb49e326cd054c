"""HDBSCAN as a drop-in for ``hdbscan.HDBSCAN``: ``hdbscan.HDBSCAN(min_cluster_size=20,
cluster_selection_epsilon=0.7).fit_predict(pc)`` becomes ``rvloss.HDBSCAN(...)`` with the same
arguments (Euclidean metric, exact minimum spanning tree)."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from . import _core

#: The defaults of the HDBSCAN options as the C++ core declares them (HdbscanOptions{}: those
#: of the ``hdbscan`` package).
_DEFAULTS = {o["name"]: o["default"] for o in _core.options_schema("hdbscan")}


class HDBSCAN:
    """HDBSCAN clustering of 3-D points, an estimator shaped like ``hdbscan.HDBSCAN``.

    Parameters are those of :func:`rvloss.hdbscan` (``rvloss.options_schema("hdbscan")``), with
    its defaults, which are those of the ``hdbscan`` package. They are checked by :meth:`fit`.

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
        min_cluster_size: int = _DEFAULTS["min_cluster_size"],
        min_samples: int | None = _DEFAULTS["min_samples"],
        cluster_selection_epsilon: float = _DEFAULTS["cluster_selection_epsilon"],
        alpha: float = _DEFAULTS["alpha"],
        cluster_selection_method: str = _DEFAULTS["cluster_selection_method"],
        allow_single_cluster: bool = _DEFAULTS["allow_single_cluster"],
        num_threads: int = _DEFAULTS["num_threads"],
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
        return {name: getattr(self, name) for name in _PARAMS}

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


#: The constructor's parameters, in order.
_PARAMS = tuple(inspect.signature(HDBSCAN.__init__).parameters)[1:]
