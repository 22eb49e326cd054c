"""AV2 scene flow metrics (three-way EPE, dynamic bucket-normalized EPE per class), the C++
``rvloss::metrics`` with the definitions of the official evaluator (``convention="official"``)
or of OpenSceneFlow (``convention="opensceneflow"``). See docs/metrics.md.

>>> report = rvloss.metrics.evaluate(points, flow, gt, classes)
>>> report["bucketed"]["CAR"]["dynamic"], report["three_way"]["mean"]
"""

from ._core import Accumulator, evaluate

__all__ = ["Accumulator", "evaluate"]
