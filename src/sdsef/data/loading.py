"""``load_demos``: the one loader of demonstrations, positions or poses.

``quat`` says which: None (the default) reads positions into a
:class:`~sdsef.data.demos.Demonstrations` (:func:`sdsef.data.files.load_demos`, which has the
formats); ``"wxyz"`` or ``"xyzw"`` reads pose samples (x, y, z and a unit quaternion in that order,
never guessed) into a :class:`~sdsef.data.pose.PoseDemonstrations`
(:func:`sdsef.data.pose.load_pose_demos`, which has the checks). Either kind knows its chart and
the demonstrations its field is learnt on (``demos.chart``, ``demos.field_demos()``), so that
:func:`sdsef.fit` takes whatever this returns.
"""

from __future__ import annotations

import os
from typing import overload

from sdsef.core.errors import ConfigError
from sdsef.core.rotations import QuatOrder
from sdsef.data import files
from sdsef.data.assemble import MAX_SAMPLES, Columns, ReadHook
from sdsef.data.demos import Demonstrations
from sdsef.data.pose import PoseDemonstrations, load_pose_demos

__all__ = ["load_demos"]


@overload
def load_demos(
    spec: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    quat: None = None,
    max_samples: int = MAX_SAMPLES,
    hook: ReadHook | None = None,
) -> Demonstrations: ...
@overload
def load_demos(
    spec: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    quat: QuatOrder,
    max_samples: int = MAX_SAMPLES,
    hook: None = None,
) -> PoseDemonstrations: ...
def load_demos(
    spec: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    quat: QuatOrder | None = None,
    max_samples: int = MAX_SAMPLES,
    hook: ReadHook | None = None,
) -> Demonstrations | PoseDemonstrations:
    """Demonstrations from ``spec``: positions, or with ``quat`` poses.

    ``spec``, ``dt``, ``columns``, ``max_samples`` and ``hook`` are those of
    :func:`sdsef.data.files.load_demos` (``"lasa:NAME"``, a ``.npy`` / ``.npz`` / ``.csv`` file or a
    folder of CSV files). With ``quat`` (the quaternion columns' order, ``"wxyz"`` or ``"xyzw"``)
    the samples (after ``columns``) must be 7: x, y, z and a unit quaternion, and the result is a
    :class:`~sdsef.data.pose.PoseDemonstrations` (:func:`~sdsef.data.pose.load_pose_demos`, whose
    ``units`` and ``orientation_tolerance_deg`` keep their defaults here).
    """
    if quat is None:
        return files.load_demos(spec, dt, columns, max_samples=max_samples, hook=hook)
    if hook is not None:
        raise ConfigError("load_demos: a hook applies to position data; pose data (quat=...) has its own")
    return load_pose_demos(spec, quat, columns, dt, max_samples=max_samples)
