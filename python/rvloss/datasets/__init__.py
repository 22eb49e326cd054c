"""Whole-dataset tools for OpenSceneFlow's preprocessed scenes (one ``{scene_id}.h5`` per
scene): ``rvloss cluster``, ``rvloss refine`` and ``rvloss eval`` (``python -m rvloss ...``).

- :mod:`rvloss.datasets.layout`: reading the layout, frame pairs, the pose convention
- :mod:`rvloss.datasets.atomic`: all-or-nothing updates of scene files
- :mod:`rvloss.datasets.commands`: what each command does to one scene
- :mod:`rvloss.datasets.runner`: serial, ``--workers N`` and ``--ray`` runs
- :mod:`rvloss.datasets.synthetic`: synthetic scenes in the layout, for tests and benchmarks

See docs/datasets.md. Needs h5py (``pip install 'rvloss[datasets]'``); Ray is optional
(``pip install 'rvloss[ray]'``).
"""

from .cli import main

__all__ = ["main"]
