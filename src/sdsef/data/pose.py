"""Pose demonstrations: positions and orientations, checked, and the 6-D chart demos a pose skill is fitted on.

A pose sample is ``[x, y, z, quaternion]``, seven numbers; the quaternion's order is never
guessed: ``quat="wxyz"`` (scalar first) or ``"xyzw"`` must be given (``--quat``). Inside
sdsef every quaternion is w, x, y, z (:mod:`sdsef.core.rotations`). What happens to the data,
in order (docs/design/pose.md, "Data"):

1. **Read** like positions (:func:`sdsef.data.files.load_demos`: ``.npy``, ``.npz``, CSV,
   ``columns``, ``dt``, time stamps, ``max_samples``), the seven columns picked by
   ``columns`` where a file holds more.
2. **Unit norm:** a quaternion whose norm differs from 1 by more than
   :data:`QUATERNION_NORM_TOLERANCE` (10⁻³) is refused, naming the file, the demo and the
   sample as read (``"pouring.npy: demo 3: quaternion at sample 17 has norm 0.9731; ..."``);
   within it, it is normalised.
3. **Continuity and hemisphere:** each demo's signs are made continuous
   (:func:`sdsef.core.rotations.continuous`), before any resampling, so a recording that jumps
   from q to −q midway loads like the unflipped one; then each demo is flipped as a whole
   onto the goal's hemisphere (⟨q_end, q*⟩ ≥ 0). Time stamps that are not uniform are
   resampled as positions are, linearly, which for quaternions is nlerp (renormalised).
4. **One goal:** positions must end at one point as :func:`sdsef.data.demos.check_common_goal`
   states; the goal orientation q* is Markley's mean of the final orientations
   (:func:`sdsef.core.rotations.markley_mean`), and a demo whose final orientation lies farther
   than :data:`ORIENTATION_GOAL_TOLERANCE_DEG` (25°, geodesic) from it is refused in one line.

:class:`PoseDemonstrations` holds the result, as recorded. :func:`chart_demos` turns it into
the :class:`~sdsef.data.demos.Demonstrations` the field is learnt on, z = (p, r) ∈ R⁶
(:mod:`sdsef.core.posechart`: r the stretched Gibbs vector), each demo blended onto the goal: positions by
:func:`~sdsef.data.demos.blend_onto_goal`, orientations in the chart with the same ramp,
r̃(t_k) = r(t_k) − w(k / (T − 1)) r(t_{T−1}), w(s) = s² (3 − 2s), so every chart demo ends
exactly at r = 0 and starts where it was recorded. The three orientation components share one
normalisation scale (``axis_groups=((3, 4, 5),)``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sdsef.core import rotations
from sdsef.core.charts import ASINH_GIBBS, Chart, pose_formulas
from sdsef.core.errors import ConfigError, DataError
from sdsef.core.rotations import QUATERNION_NORM_TOLERANCE
from sdsef.data.assemble import MAX_SAMPLES, Columns, RawDemo, ReadHook, assemble, check_demo_count, check_max_samples
from sdsef.data.demos import Demonstrations, blend_onto_goal, check_dt
from sdsef.data.files import load_demos

__all__ = [
    "GIBBS_AXES",
    "MAX_ANGLE_FROM_GOAL_DEG",
    "ORIENTATION_GOAL_TOLERANCE_DEG",
    "POSE_COLUMNS",
    "QUATERNION_NORM_TOLERANCE",
    "PoseDemonstrations",
    "chart_demos",
    "load_pose_demos",
    "pose_demos_from_arrays",
]

#: How far (degrees, geodesic) a demo's final orientation may lie from the goal orientation
#: (Markley's mean of the final orientations) before it is refused.
ORIENTATION_GOAL_TOLERANCE_DEG = 25.0

#: How far a recorded quaternion's norm may differ from 1 before it is refused.
_NORM_TOLERANCE_TEXT = f"{QUATERNION_NORM_TOLERANCE:.0e}".replace("e-0", "e-")  # "1e-3"

#: The largest angle (degrees) a demo sample may lie from the goal orientation: the chart
#: vector asinh(tan(θ/2)) n grows without bound as θ → 180° (3.8 at 175°, 8.3 at π − 10⁻³).
MAX_ANGLE_FROM_GOAL_DEG = 175.0

#: Columns of a pose sample: x, y, z and a quaternion (those the pose chart reads).
POSE_COLUMNS = ASINH_GIBBS.columns

#: The chart axes of the Gibbs vector, which share one normalisation scale.
GIBBS_AXES = (3, 4, 5)


def _check_order(quat: object) -> rotations.QuatOrder:
    if quat == "wxyz":
        return "wxyz"
    if quat == "xyzw":
        return "xyzw"
    raise ConfigError(
        f"quat must be 'wxyz' or 'xyzw' (the order of the quaternion columns; never guessed), got {quat!r}"
    )


def _check_tolerance(tolerance_deg: object) -> float:
    try:
        value = float(tolerance_deg)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"orientation_tolerance_deg must be a number, got {tolerance_deg!r}") from None
    if not (math.isfinite(value) and 0.0 < value <= 180.0):
        raise ConfigError(f"orientation_tolerance_deg must lie in (0, 180] degrees, got {tolerance_deg!r}")
    return value


def _check_unit(q: np.ndarray, label: str) -> None:
    """Refuse quaternions ``[T, 4]`` whose norm is not 1 within :data:`QUATERNION_NORM_TOLERANCE`."""
    norms = np.sqrt(np.sum(q * q, axis=1))
    bad = np.flatnonzero(~(np.abs(norms - 1.0) <= QUATERNION_NORM_TOLERANCE))
    if bad.size:
        k = int(bad[0])
        raise DataError(
            f"{label}: quaternion at sample {k} has norm {norms[k]:.4f}; "
            f"expected unit quaternions (tolerance {_NORM_TOLERANCE_TEXT})"
        )


def _pose_hook(order: rotations.QuatOrder) -> ReadHook:
    """The :class:`ReadHook` that checks each demo's quaternions as read and stores them w, x, y, z, signs continuous."""

    def prepare(demo: RawDemo) -> None:
        arr = demo.positions
        if arr.shape[1] != POSE_COLUMNS:
            raise DataError(
                f"{demo.label}: has {arr.shape[1]} columns; a pose sample is {POSE_COLUMNS}: x, y, z and a "
                f"quaternion ({order}); pick them with columns=... (--columns)"
            )
        q = rotations.to_wxyz(arr[:, 3:], order)
        _check_unit(q, demo.label)
        # Continuous before any resampling interpolates between samples; normalised once, by PoseDemonstrations.
        demo.positions = np.concatenate([arr[:, :3], rotations.continuous(q)], axis=1)

    return ReadHook(prepare=prepare, goal_columns=3)


def _as_tuple(arrays: object, what: str, where: str) -> tuple[np.ndarray, ...]:
    try:
        return tuple(np.asarray(a, dtype=np.float64) for a in arrays)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise DataError(f"{where}{what} must be a sequence of numeric arrays") from None


@dataclass(frozen=True)
class PoseDemonstrations:
    """A set of demonstrated poses sampled at one uniform time step, as recorded.

    Attributes:
        positions: one array ``[T_i, 3]`` per demonstration, in data units.
        quaternions: one array ``[T_i, 4]`` per demonstration, w, x, y, z. On construction
            they are normalised, made continuous along each demo and each demo is flipped
            as a whole onto the goal's hemisphere (same rotations).
        dt: the time step between samples, in seconds.
        name: a label for reports (a file name, ...).
        units: the positions' unit, for reports (``"cm"``).
        orientation_tolerance_deg: how far (degrees) a demo's final orientation may lie from
            :attr:`goal_quaternion`; farther, and the set is refused (:class:`DataError`).
        quaternion_order: the order of the quaternion columns as recorded (``"wxyz"`` or
            ``"xyzw"``), which a model fitted on them records; :attr:`quaternions` are w, x, y, z.
        chart: the chart the skill's field is learnt on (:mod:`sdsef.core.charts`, a pose chart):
            :meth:`field_demos` maps the poses onto it, and the fitted policy carries it.
    """

    positions: tuple[np.ndarray, ...]
    quaternions: tuple[np.ndarray, ...]
    dt: float
    name: str = ""
    units: str = "data units"
    orientation_tolerance_deg: float = ORIENTATION_GOAL_TOLERANCE_DEG
    quaternion_order: str = "wxyz"
    chart: Chart = ASINH_GIBBS

    def __post_init__(self) -> None:
        where = f"{self.name}: " if self.name else ""
        _check_order(self.quaternion_order)
        pose_formulas(self.chart)  # ConfigError unless a pose chart
        positions = _as_tuple(self.positions, "positions", where)
        quats = _as_tuple(self.quaternions, "quaternions", where)
        tolerance = _check_tolerance(self.orientation_tolerance_deg)
        if not positions:
            raise DataError(f"{where}no demonstrations given")
        if len(quats) != len(positions):
            raise DataError(f"{where}{len(positions)} position arrays but {len(quats)} quaternion arrays")
        check_dt(self.dt, where)
        out = []
        for i, (p, q) in enumerate(zip(positions, quats)):
            label = f"{where}demo {i}"
            if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
                raise DataError(f"{label}: expected positions [T, 3] with T >= 3, got shape {p.shape}")
            if q.shape != (p.shape[0], 4):
                raise DataError(f"{label}: expected quaternions [{p.shape[0]}, 4], got shape {q.shape}")
            for what, a in (("position", p), ("quaternion", q)):
                bad = ~np.isfinite(a)
                if bad.any():
                    raise DataError(f"{label}: non-finite {what} (NaN or inf) at sample {int(np.argwhere(bad)[0][0])}")
            norms = np.sqrt(np.sum(q * q, axis=1))
            if not np.all(norms > 0.0):
                raise DataError(f"{label}: quaternion at sample {int(np.argmin(norms))} is zero, no rotation")
            out.append(rotations.continuous(q / norms[:, None]))
        goal = rotations.markley_mean(np.stack([q[-1] for q in out]))
        quats = tuple(-q if float(np.dot(q[-1], goal)) < 0.0 else q for q in out)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "quaternions", quats)
        object.__setattr__(self, "orientation_tolerance_deg", tolerance)
        self._check_common_orientation(where)

    def _check_common_orientation(self, where: str) -> None:
        angles = np.degrees(self.final_angles())
        worst = int(np.argmax(angles))
        tol = self.orientation_tolerance_deg
        if angles[worst] > tol:
            raise DataError(
                f"{where}demo {worst}: final orientation lies {angles[worst]:.1f}° from the mean final orientation "
                f"of all demos, more than the tolerance of {tol:g}° (orientation_tolerance_deg); "
                "demos of one skill must end at one orientation"
            )

    @property
    def n_demos(self) -> int:
        return len(self.positions)

    def field_demos(self) -> Demonstrations:
        """The demonstrations the field is learnt on: the chart demos, z = (p, r) (:func:`chart_demos`)."""
        return chart_demos(self)

    @property
    def lengths(self) -> tuple[int, ...]:
        return tuple(p.shape[0] for p in self.positions)

    @property
    def goal_position(self) -> np.ndarray:
        """The goal position p*: the mean of the final positions (as :attr:`Demonstrations.goal`)."""
        return np.mean([p[-1] for p in self.positions], axis=0)

    @property
    def goal_quaternion(self) -> np.ndarray:
        """The goal orientation q*, w ≥ 0: Markley's mean of the final orientations."""
        return rotations.markley_mean(np.stack([q[-1] for q in self.quaternions]))

    def final_angles(self) -> np.ndarray:
        """Each demo's final orientation's geodesic angle from :attr:`goal_quaternion`, radians ``[n_demos]``."""
        ends = np.stack([q[-1] for q in self.quaternions])
        return rotations.geodesic_angle(ends, self.goal_quaternion[None])


def pose_demos_from_arrays(
    arrays: Sequence[np.ndarray] | np.ndarray,
    quat: rotations.QuatOrder,
    *,
    dt: float,
    name: str = "",
    units: str = "data units",
    orientation_tolerance_deg: float = ORIENTATION_GOAL_TOLERANCE_DEG,
) -> PoseDemonstrations:
    """Pose demonstrations from arrays ``[T_i, 7]`` (x, y, z, quaternion in the order ``quat``), or one ``[D, T, 7]``.

    Checked as a file's are (module doc): shapes, finite values, unit quaternions (naming
    ``name``, the demo and the sample), one goal position and one goal orientation.
    """
    order = _check_order(quat)
    prefix = f"{name}: " if name else ""
    if isinstance(arrays, np.ndarray) and arrays.ndim != 3:
        raise DataError(f"{prefix}expected arrays [T_i, 7] or one array [D, T, 7], got one of shape {arrays.shape}")
    if hasattr(arrays, "__len__"):  # before the loop: an array [D, 0, 7] holds no bytes, whatever D
        check_demo_count(len(arrays), f"{name or 'pose arrays'}: the arrays given make")
    raw = [RawDemo(f"{prefix}demo {i}", a) for i, a in enumerate(_as_tuple(arrays, "arrays", prefix))]
    demos = assemble(name or "pose arrays", raw, dt, None, hook=_pose_hook(order))
    return _from_assembled(demos, name, units, orientation_tolerance_deg, order)


def load_pose_demos(
    spec: str | os.PathLike,
    quat: rotations.QuatOrder,
    columns: Columns = None,
    dt: float | None = None,
    *,
    max_samples: int = MAX_SAMPLES,
    units: str = "data units",
    orientation_tolerance_deg: float = ORIENTATION_GOAL_TOLERANCE_DEG,
) -> PoseDemonstrations:
    """Pose demonstrations from a ``.npy``, ``.npz`` or ``.csv`` file or a folder of CSV files.

    The formats, ``columns`` (they must pick 7: x, y, z, quaternion), ``dt``, time stamps and
    ``max_samples`` are those of :func:`sdsef.data.files.load_demos`; ``quat`` ("wxyz" or
    "xyzw") is the order of the quaternion columns, required. ``units`` names the positions'
    unit for reports (files do not record it).
    """
    order = _check_order(quat)
    text = os.fspath(spec)
    text = os.fsdecode(text) if isinstance(text, bytes) else text
    if text.startswith("lasa:"):
        raise DataError(f"{text}: LASA shapes are 2-D positions; a pose skill needs [x, y, z, quaternion] samples")
    demos = load_demos(text, dt=dt, columns=columns, max_samples=check_max_samples(max_samples), hook=_pose_hook(order))
    return _from_assembled(demos, demos.name, units, orientation_tolerance_deg, order)


def _from_assembled(
    demos: Demonstrations, name: str, units: str, tolerance_deg: float, order: str
) -> PoseDemonstrations:
    """The 7-column demos :func:`assemble` made with the pose hook (quaternions w, x, y, z) as poses."""
    return PoseDemonstrations(
        tuple(t[:, :3] for t in demos.trajectories),
        tuple(t[:, 3:] for t in demos.trajectories),
        dt=demos.dt,
        name=name,
        units=units,
        orientation_tolerance_deg=tolerance_deg,
        quaternion_order=order,
    )


def _ramp(length: int) -> np.ndarray:
    """w(s) = s² (3 − 2s) at s = k / (length − 1), ``[length, 1]``: 0 at the start, exactly 1 at the end."""
    s = np.linspace(0.0, 1.0, length)[:, None]
    return s**2 * (3.0 - 2.0 * s)


def chart_demos(demos: PoseDemonstrations) -> Demonstrations:
    """The 6-D demonstrations z = (p, r) a pose skill is fitted on, each blended onto the goal.

    z = ``to_chart`` (p̃, q, q*) of ``demos.chart`` (:func:`sdsef.core.posechart.to_chart` on the ``asinh_gibbs``
    chart) with q* = :attr:`~PoseDemonstrations.goal_quaternion`;
    p̃ = :func:`~sdsef.data.demos.blend_onto_goal` (p) (refusing positions that end far apart),
    its last sample set to :attr:`~PoseDemonstrations.goal_position` exactly; r blended in the
    chart, r̃(t_k) = r(t_k) − w(k / (T − 1)) r(t_{T−1}), so every demo ends exactly at r = 0
    and keeps its start. The orientation axes share one normalisation scale
    (``axis_groups=((3, 4, 5),)``); dt and name are kept, units read ``"<units> | Gibbs"``.

    Raises:
        DataError: positions ending far apart, or a sample lying more than
            :data:`MAX_ANGLE_FROM_GOAL_DEG` from the goal orientation (near 180° the chart
            diverges), naming the demo and sample.
    """
    goal_q, to_chart = demos.goal_quaternion, pose_formulas(demos.chart).to_chart
    where = f"{demos.name}: " if demos.name else ""
    positions = blend_onto_goal(demos.positions, demos.name)
    # x + (p* − x) may miss p* by a rounding error; demos that already shared their end keep it.
    shared = all(np.array_equal(p[-1], positions[0][-1]) for p in positions)
    goal_p = positions[0][-1] if shared else demos.goal_position
    trajectories = []
    for i, (p, q) in enumerate(zip(positions, demos.quaternions)):
        angles = np.degrees(rotations.geodesic_angle(q, goal_q[None]))
        k = int(np.argmax(angles))
        if angles[k] > MAX_ANGLE_FROM_GOAL_DEG:
            raise DataError(
                f"{where}demo {i}: sample {k} lies {angles[k]:.1f}° from the goal orientation, more than "
                f"{MAX_ANGLE_FROM_GOAL_DEG:g}°; the chart diverges at 180°"
            )
        z = to_chart(p, q, goal_q)
        g = z[:, 3:]
        z[:, 3:] = g - _ramp(len(z)) * g[-1]
        z[-1, :3] = goal_p
        trajectories.append(z)
    return Demonstrations(
        tuple(trajectories),
        dt=demos.dt,
        name=demos.name,
        units=f"{demos.units} | Gibbs",
        axis_groups=(GIBBS_AXES,),
    )
