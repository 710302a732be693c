"""The demonstration set, the container every loader returns.

A :class:`Demonstrations` holds trajectories in the data's own units (LASA units,
centimetres, radians, ...), sampled at one uniform time step. Learning happens in
the normalised space of :class:`sdsef.core.normalization.Normalizer` (every axis spans
[-0.5, 0.5]; re-exported here, its old home), so every number reported to a user
is in data units.

One demonstrations type per chart kind (:mod:`sdsef.core.charts`), each knowing its chart
(``chart``) and the demonstrations its field is learnt on (:meth:`~Demonstrations.field_demos`):
a :class:`Demonstrations` is on the identity chart (positions are the field's states, it is its own
field demos); a :class:`~sdsef.data.pose.PoseDemonstrations` holds poses as recorded and maps them
onto its pose chart. They stay two types rather than one with optional quaternions: a pose
recording has invariants of its own (unit quaternions, one hemisphere, Markley's goal), and
everything that consumes field demos (training, metrics, plots) then never asks which kind it has.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from sdsef.core.charts import IDENTITY, Chart
from sdsef.core.errors import DataError
from sdsef.core.modelspec import MAX_DT, MIN_DT
from sdsef.core.normalization import Normalizer, check_groups

__all__ = ["GOAL_SPREAD_LIMIT", "Demonstrations", "Normalizer", "blend_onto_goal", "check_common_goal"]

#: How far (a fraction of the data's largest axis range) a demonstration's final
#: point may lie from the common goal before :func:`blend_onto_goal` refuses it.
GOAL_SPREAD_LIMIT = 0.05


def check_dt(dt: object, where: str = "") -> float:
    """``dt`` as a float; DataError (its text after ``where``) unless a number of seconds in MIN_DT..MAX_DT.

    The range a model file may record (:mod:`sdsef.core.modelspec`): a fit must write
    a file that loads, and a time step outside it is a unit mistake.
    """
    try:
        value = float(np.asarray(dt, dtype=np.float64).reshape(()))
    except (TypeError, ValueError):
        raise DataError(f"{where}time step dt must be a positive number, got {dt!r}") from None
    if not (np.isfinite(value) and MIN_DT <= value <= MAX_DT):
        raise DataError(
            f"{where}time step dt must be a positive number of seconds in {MIN_DT:g}..{MAX_DT:g}, got {value}"
        )
    return value


def _finite_difference(trajectory: np.ndarray, dt: float) -> np.ndarray:
    # Forward differences with a zero velocity on the last sample: an explicit
    # Euler step at dt from sample t then lands exactly on sample t+1, and the
    # final (goal) sample has the zero velocity every stable policy has there.
    v = np.zeros_like(trajectory)
    v[:-1] = np.diff(trajectory, axis=0) / dt
    return v


@dataclass(frozen=True)
class Demonstrations:
    """A set of demonstrated trajectories sampled at a uniform time step.

    Attributes:
        trajectories: one array ``[T_i, n]`` per demonstration, in data units;
            lengths may differ, the dimension may not.
        dt: the time step between samples, in seconds.
        name: a label for reports (``"lasa:Angle"``, a file name, ...).
        units: the positions' unit, for reports (``"LASA units"``, ``"cm"``).
        axis_groups: groups of axis indices (disjoint) whose axes share one normalisation
            scale (:meth:`Normalizer.fit`'s ``groups``), e.g. ``((3, 4, 5),)`` for the Gibbs
            components of a pose skill's chart; ``()``: every axis scaled on its own.
    """

    trajectories: tuple[np.ndarray, ...]
    dt: float
    name: str = ""
    units: str = "data units"
    axis_groups: tuple[tuple[int, ...], ...] = ()

    #: The chart of plain demonstrations: positions are the field's states.
    chart: ClassVar[Chart] = IDENTITY

    def __post_init__(self) -> None:
        trajs = tuple(np.asarray(t, dtype=np.float64) for t in self.trajectories)
        object.__setattr__(self, "trajectories", trajs)
        where = f"{self.name}: " if self.name else ""
        if len(trajs) == 0:
            raise DataError(f"{where}no demonstrations given")
        check_dt(self.dt, where)
        n_dim = None
        for i, t in enumerate(trajs):
            if t.ndim != 2:
                raise DataError(f"{where}demo {i}: expected an array [T, n], got shape {t.shape}")
            if t.shape[0] < 3:
                raise DataError(f"{where}demo {i}: has {t.shape[0]} point(s); at least 3 are needed")
            if t.shape[1] < 2:
                raise DataError(f"{where}demo {i}: dimension {t.shape[1]}; sdsef needs n >= 2")
            if n_dim is None:
                n_dim = t.shape[1]
            elif t.shape[1] != n_dim:
                raise DataError(f"{where}demo {i}: has dimension {t.shape[1]} but demo 0 has {n_dim}")
            bad = ~np.isfinite(t)
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                raise DataError(f"{where}demo {i}: non-finite value (NaN or inf) at sample {row}")
            if np.all(t == t[0]):
                raise DataError(f"{where}demo {i} does not move (all {t.shape[0]} samples equal)")
        try:
            groups = check_groups(self.axis_groups, trajs[0].shape[1])
        except DataError as exc:
            raise DataError(f"{where}{exc}") from None
        object.__setattr__(self, "axis_groups", groups)

    @property
    def n_demos(self) -> int:
        return len(self.trajectories)

    def field_demos(self) -> Demonstrations:
        """The demonstrations the field is learnt on: these, on the identity chart."""
        return self

    @property
    def n_dim(self) -> int:
        return self.trajectories[0].shape[1]

    @property
    def lengths(self) -> tuple[int, ...]:
        return tuple(t.shape[0] for t in self.trajectories)

    @property
    def goal(self) -> np.ndarray:
        """The common attractor x*: the mean of the demonstrations' final points.

        This is the authors' choice (their code takes the mean of the final
        points as the goal). Loaders of recorded data make every demonstration
        end exactly there (:func:`blend_onto_goal`).
        """
        return np.mean([t[-1] for t in self.trajectories], axis=0)

    @property
    def velocities(self) -> tuple[np.ndarray, ...]:
        """Finite-difference velocities, one ``[T_i, n]`` array per demonstration."""
        return tuple(_finite_difference(t, self.dt) for t in self.trajectories)

    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """All samples as ``(positions [N, n], velocities [N, n])``."""
        return np.concatenate(self.trajectories), np.concatenate(self.velocities)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis minimum and maximum over all samples."""
        x = np.concatenate(self.trajectories)
        return x.min(axis=0), x.max(axis=0)


def check_common_goal(trajectories, labels) -> None:
    """Refuse demonstrations that do not end at one common goal.

    The policy has one attractor, the mean of the final points; demonstrations
    ending apart would be bent towards it by an amount nobody chose. Within
    :data:`GOAL_SPREAD_LIMIT` of the data's largest axis range the spread is
    taken for recording noise (and :func:`blend_onto_goal` absorbs it); beyond
    it a :class:`DataError` names the farthest demo (``labels[i]``).
    """
    ends = np.stack([t[-1] for t in trajectories])
    points = np.concatenate(trajectories)
    limit = GOAL_SPREAD_LIMIT * float(np.max(points.max(axis=0) - points.min(axis=0)))
    distances = np.linalg.norm(ends - ends.mean(axis=0), axis=1)
    worst = int(np.argmax(distances))
    if distances[worst] > limit:
        raise DataError(
            f"{labels[worst]}: ends {distances[worst]:.4g} from the mean final point of all demos, more than "
            f"{GOAL_SPREAD_LIMIT:.0%} of the data's range ({limit:.4g}); demos of one skill must end at one goal"
        )


def blend_onto_goal(trajectories, where: str = "") -> tuple[np.ndarray, ...]:
    """Make demonstrations whose final points differ slightly all end at their mean.

    SDS-EF learns one attractor x* with f(x*) = 0, and the demonstrations are
    its solutions, so they should all end at x*. Recorded ones end a little
    apart (the robot stopped a few millimetres off). The goal is the mean of
    the final points, as in the authors' code (:attr:`Demonstrations.goal`),
    and each demonstration ``x_i`` of ``T_i`` samples is moved onto it by a
    correction that grows smoothly along it:

        x̃_i(t_k) = x_i(t_k) + w(k / (T_i − 1)) · (x* − x_i(t_{T_i−1})),
        w(s) = s² (3 − 2s).

    w(0) = 0 keeps the start, w(1) = 1 ends at x*, and w'(0) = w'(1) = 0 leaves
    the velocities at both ends as recorded; elsewhere a velocity changes by at
    most 1.5 ‖δ_i‖ / duration. A per-demo shift (the LASA preprocessing, which
    translates each demo to end at the origin) would move the start by the full
    offset δ_i instead. Demonstrations that already share their final point
    are returned unchanged.

    Raises:
        DataError: (naming the farthest demo) a final point lies farther than :data:`GOAL_SPREAD_LIMIT`
            of the data's largest axis range from the mean: such demos do not
            show one skill with one goal, and blending would distort them.
    """
    trajs = tuple(np.asarray(t, dtype=np.float64) for t in trajectories)
    ends = np.stack([t[-1] for t in trajs])
    if np.all(ends == ends[0]):
        return trajs
    prefix = f"{where}: " if where else ""
    check_common_goal(trajs, [f"{prefix}demo {i}" for i in range(len(trajs))])
    offsets = ends.mean(axis=0) - ends
    out = []
    for t, offset in zip(trajs, offsets):
        s = np.linspace(0.0, 1.0, len(t))[:, None]
        out.append(t + s**2 * (3.0 - 2.0 * s) * offset)
    return tuple(out)
