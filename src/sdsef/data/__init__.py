"""Demonstration data: the container, its normalisation, and the loaders.

``load_demos(spec)`` is the one entry point: ``"lasa:NAME"`` for a LASA
handwriting shape, or a ``.npy`` / ``.npz`` / ``.csv`` file or a folder of CSV
files (formats in :mod:`sdsef.data.files`). Pose demonstrations (position and
orientation) load with ``load_pose_demos(spec, quat=...)`` and become the 6-D
demos a pose skill is fitted on with ``chart_demos`` (:mod:`sdsef.data.pose`).
"""

from sdsef.core.normalization import Normalizer
from sdsef.data.demos import Demonstrations
from sdsef.data.files import load_demos
from sdsef.data.lasa import LASA_SHAPES, load_lasa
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
