"""Demonstration data: the container, its normalisation, and the loaders.

``load_demos(spec)`` is the one entry point: ``"lasa:NAME"`` for a LASA
handwriting shape, or a ``.npy`` / ``.npz`` / ``.csv`` file or a folder of CSV
files (formats in :mod:`sdsef.data.files`). ``load_demos(spec, quat="wxyz")``
reads pose demonstrations (position and orientation, :mod:`sdsef.data.pose`)
instead (:mod:`sdsef.data.loading`). Either kind knows its chart (``demos.chart``,
:mod:`sdsef.core.charts`) and the demos its field is learnt on (``demos.field_demos()``:
a pose set's 6-D chart demos, :func:`chart_demos`).
"""

from sdsef.core.normalization import Normalizer
from sdsef.data.demos import Demonstrations
from sdsef.data.lasa import LASA_SHAPES, load_lasa
from sdsef.data.loading import load_demos
from sdsef.data.pose import (
    ORIENTATION_GOAL_TOLERANCE_DEG,
    PoseDemonstrations,
    chart_demos,
    load_pose_demos,
    pose_demos_from_arrays,
)

__all__ = [
    "LASA_SHAPES",
    "ORIENTATION_GOAL_TOLERANCE_DEG",
    "Demonstrations",
    "Normalizer",
    "PoseDemonstrations",
    "chart_demos",
    "load_demos",
    "load_lasa",
    "load_pose_demos",
    "pose_demos_from_arrays",
]
