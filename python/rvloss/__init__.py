"""rvloss: the runoff vote loss (RVLoss) for self-supervised LiDAR scene flow.

numpy in, numpy out; every call releases the GIL. Clouds and flows are ``(N, 3)`` float32 or
float64 arrays (numpy, torch CPU tensors, anything with the DLPack or buffer protocol), read in
place when C- or F-contiguous; labels are 1-D integer arrays, negative = unclustered.

- :func:`compute`: the loss, its gradient and the pseudo labels of both directions
- :func:`refine`: the runoff vote as offline refinement of a predicted flow
- :class:`Workspace`: ``compute``/``refine`` keeping their trees and buffers across calls
- :func:`terms_gradient`: the core's gradient of weighted loss terms of a :class:`Result`
- :func:`options_schema`, :func:`check_options`: the options as the C++ core declares them
  (names, types, defaults, ranges, docs) and their checks
- :func:`hdbscan`, :class:`HDBSCAN`, :func:`dbscan`: clustering
- :mod:`rvloss.metrics`: the AV2 scene flow metrics
"""

from . import metrics
from ._core import (
    RefineResult,
    Result,
    Workspace,
    check_options,
    compute,
    dbscan,
    hdbscan,
    options_schema,
    refine,
    terms_gradient,
)
from .clustering import HDBSCAN

__version__ = "0.1.0"

__all__ = [
    "HDBSCAN",
    "RefineResult",
    "Result",
    "Workspace",
    "check_options",
    "compute",
    "dbscan",
    "hdbscan",
    "metrics",
    "options_schema",
    "refine",
    "terms_gradient",
]
