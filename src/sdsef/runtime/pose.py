"""Pose skills in numpy: :class:`RuntimePosePolicy`, a saved pose model evaluated and integrated in float64.

A pose model file (:func:`sdsef.core.modelspec.pose_record`) holds a 6-D policy on the chart
z = (p, r), r = asinh(‖g‖) g/‖g‖ with g = gibbs(q*⁻¹ ⊗ q), and the goal quaternion q*
(docs/design/pose.md). At a pose (p, q) — position ``[3]``, unit quaternion ``[4]`` stored w, x, y, z —
the policy answers

    z = to_chart(p, q, q*),   ż = f(z),   v = ṗ,   ω = R(q*) ω'(r, ṙ)   (:func:`sdsef.core.posechart.pose_velocity`),

v in data units / s, ω in rad/s in the world frame (q̇ = ½ ω ⊗ q), exactly as
:class:`sdsef.model.pose.PosePolicy` does in JAX (:mod:`sdsef.core.posechart`). One pose is computed
on Python floats (:mod:`~sdsef.runtime.posemath`: the rotation algebra costs a few µs, the
chart field's single-state path dominates), a batch ``[B, 3]`` / ``[B, 4]`` with whole-array
numpy (:mod:`sdsef.core.rotations`). At the goal pose the velocity is exactly zero; q and −q give
the same (v, ω); a quaternion whose norm is not within 1e-3 of 1 (or any non-finite number)
is refused with a ValueError, as a NaN state is.

Near θ = π the chart point is out of the data (‖r‖ = asinh(tan(θ/2)), 8.3 at π − 10⁻³), where a
learned field may be fast: (v, ω) stay finite but can be large. :meth:`RuntimePosePolicy.with_max_speed` bounds ‖v‖ and ‖ω‖ by
one positive factor (the field stays globally stable), and ``monotone=True`` steps are halved
until they decrease V.

:func:`load` (``sdsef.runtime.load``) loads any model file as the policy its chart calls for
(:data:`_KINDS`, by :attr:`sdsef.core.charts.Chart.kind`): a :class:`RuntimePolicy` for a plain file,
a :class:`RuntimePosePolicy` for a pose file. :func:`load_pose` is the strict variant, which
refuses a file without a ``pose`` record. (The two classes answer different calls, ``velocity(x)``
and ``pose_velocity(p, q)``, so a pose file is never used as a position field unawares.)

The chart's formulas come from its record (:mod:`sdsef.core.charts`): the batch path uses its
xp formulas, the one-state path the functions of :mod:`~sdsef.runtime.posemath` that the record names.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import numpy as np

from sdsef.core import rotations
from sdsef.core.charts import ASINH_GIBBS, CHARTS, IDENTITY, Chart, pose_formulas
from sdsef.core.errors import ConfigError, ModelFileError, positive_finite
from sdsef.core.modelspec import GOAL_ORIENTATION_TOLERANCE, pose_record
from sdsef.runtime.checks import as_point, path_steps, step_overflow
from sdsef.runtime.policy import RuntimePolicy
from sdsef.runtime.posemath import (
    ChartOne,
    Limits,
    OmegaOne,
    Quat,
    as_poses,
    clamp_batch,
    clamp_one,
    exp_step_one,
    one_state,
    unit_quaternion,
)
from sdsef.runtime.stepping import monotone_steps

__all__ = ["RuntimePosePolicy", "load", "load_pose"]


class RuntimePosePolicy:
    """A saved pose skill evaluated with numpy in float64.

    Build it with :func:`load_pose`, or ``RuntimePosePolicy(policy, goal_quaternion)`` from a
    6-D :class:`~sdsef.runtime.RuntimePolicy` on the chart. Its vocabulary is that of the JAX
    :class:`~sdsef.model.pose.PosePolicy`: :meth:`pose_velocity`, :meth:`potential`, :meth:`step`,
    :meth:`rollout`, :meth:`with_goal`, :meth:`with_speed`, :meth:`with_max_speed`,
    ``goal_position``, ``goal_quaternion``, ``policy`` (the wrapped chart policy),
    ``quaternion_order`` and ``chart``. Immutable, and thread-safe like the RuntimePolicy it wraps.
    """

    __slots__ = ("_chart", "_goal_q", "_goal_q_array", "_limits", "_one", "_order", "_policy")
    _policy: RuntimePolicy
    _goal_q: Quat
    _goal_q_array: np.ndarray
    _order: str
    _limits: Limits
    _chart: Chart
    _one: tuple[ChartOne, OmegaOne]

    def __init__(
        self, policy: RuntimePolicy, goal_quaternion, quaternion_order: str = "wxyz", *, chart: Chart = ASINH_GIBBS
    ):
        """The pose policy of a 6-D chart ``policy`` and goal orientation ``goal_quaternion`` (w, x, y, z).

        The quaternion's norm must be within 1e-3 of 1 (it is normalised). The chart policy's
        goal must have orientation part g = 0; one within ``GOAL_ORIENTATION_TOLERANCE``
        (1e-6) of it is moved there exactly (a rigid ``with_goal``), a larger one is refused:
        the rules of :meth:`sdsef.model.pose.PosePolicy.from_policy`. ``chart`` is the pose chart
        (:mod:`sdsef.core.charts`) the field lives on.
        """
        one_state(chart)  # ConfigError unless a pose chart
        if not isinstance(policy, RuntimePolicy) or policy.n_dim != chart.field_dim:
            raise ConfigError("a pose policy needs a 6-D chart RuntimePolicy (position and Gibbs vector)")
        if quaternion_order not in rotations.QUAT_ORDERS:
            raise ConfigError(
                f"quaternion_order must be one of {', '.join(rotations.QUAT_ORDERS)}, got {quaternion_order!r}"
            )
        goal = policy.goal
        offset = float(np.linalg.norm(goal[3:]))
        if not offset <= GOAL_ORIENTATION_TOLERANCE:
            raise ConfigError(
                "the chart policy's goal must have orientation part g = 0 (the goal orientation), "
                f"got g = {goal[3:].tolist()}"
            )
        if offset > 0.0:
            policy = policy.with_goal(np.concatenate([goal[:3], np.zeros(3)]))
        self._init(policy, unit_quaternion(goal_quaternion, "goal_quaternion"), quaternion_order, (None, None), chart)

    def _init(self, policy: RuntimePolicy, goal_q: Quat, order: str, limits: Limits, chart: Chart) -> None:
        # The one place the attributes are set (__setattr__ refuses everyone else).
        array = np.array(goal_q)
        array.flags.writeable = False
        attributes = {
            "_policy": policy,
            "_goal_q": goal_q,
            "_goal_q_array": array,
            "_order": order,
            "_limits": limits,
            "_chart": chart,
            "_one": one_state(chart),
        }
        for name, value in attributes.items():
            object.__setattr__(self, name, value)

    def _with(
        self, policy: RuntimePolicy | None = None, goal_q: Quat | None = None, limits: Limits | None = None
    ) -> RuntimePosePolicy:
        new = object.__new__(RuntimePosePolicy)
        new._init(
            self._policy if policy is None else policy,
            self._goal_q if goal_q is None else goal_q,
            self._order,
            self._limits if limits is None else limits,
            self._chart,
        )
        return new

    @classmethod
    def from_file(cls, path: str | os.PathLike, *, tables: bool = True) -> RuntimePosePolicy:
        """The pose model in ``path``; ModelFileError for a file without a ``pose`` record (or a bad one)."""
        policy = RuntimePolicy.from_file(path, tables=tables)
        record = pose_record(policy.header, policy.n_dim, policy.goal, str(path))
        if record is None:
            raise ModelFileError(f"{path}: not a pose model (no 'pose' record); load it with sdsef.runtime.load")
        return cls._of_record(policy, record)

    @classmethod
    def _of_record(cls, policy: RuntimePolicy, record: dict) -> RuntimePosePolicy:
        """The pose policy of a file's chart ``policy`` and its checked ``pose`` record (:func:`pose_record`)."""
        w, x, y, z = record["goal_quaternion"]  # as stored, as the JAX loader takes it
        new = object.__new__(cls)
        new._init(policy, (w, x, y, z), record["quaternion_order"], (None, None), CHARTS[record["chart"]])
        return new

    def __setattr__(self, name, value):
        raise AttributeError("RuntimePosePolicy is immutable; use with_goal / with_speed / with_max_speed")

    def __repr__(self) -> str:
        limits = "".join(f", {k}={x:g}" for k, x in zip(("max_linear_speed", "max_angular_speed"), self._limits) if x)
        return (
            f"RuntimePosePolicy(goal_position={self.goal_position.tolist()}, "
            f"goal_quaternion={list(self._goal_q)}{limits}, policy={self._policy!r})"
        )

    # -- properties -----------------------------------------------------------
    @property
    def policy(self) -> RuntimePolicy:
        """The 6-D chart policy on z = (p, g), goal (p*, 0)."""
        return self._policy

    @property
    def goal_position(self) -> np.ndarray:
        """p*, data units."""
        return self._policy.goal[:3]

    @property
    def goal_quaternion(self) -> np.ndarray:
        """q* (w, x, y, z), unit norm."""
        return self._goal_q_array.copy()

    @property
    def chart(self) -> Chart:
        """The pose chart the field lives on (:mod:`sdsef.core.charts`)."""
        return self._chart

    @property
    def quaternion_order(self) -> str:
        """The quaternion order of the data the model was fitted on (for reference; every method takes w, x, y, z)."""
        return self._order

    @property
    def speed_factor(self) -> float:
        return self._policy.speed_factor

    @property
    def max_linear_speed(self) -> float | None:
        return self._limits[0]

    @property
    def max_angular_speed(self) -> float | None:
        return self._limits[1]

    @property
    def header(self) -> dict:
        return self._policy.header

    # -- derived policies -----------------------------------------------------
    def with_goal(self, p=None, q=None, preserve: str = "shape") -> RuntimePosePolicy:
        """A pose policy whose goal is position ``p`` and orientation ``q`` (None: keep each).

        As :meth:`sdsef.model.pose.PosePolicy.with_goal`: the position goal moves as
        :meth:`RuntimePolicy.with_goal <sdsef.runtime.RuntimePolicy.with_goal>` moves it (on the
        chart point (p, 0), ``preserve`` "shape" or "field"); a new q* turns every orientation
        path by Δ = q*_new ⊗ q*⁻¹ in the world frame. Globally stable either way.
        """
        policy = self._policy
        if p is not None:
            goal = as_point(p, "the goal position", 3)
            policy = policy.with_goal(np.concatenate([goal, np.zeros(3)]), preserve)
        elif preserve not in ("shape", "field"):
            raise ConfigError(f"preserve must be 'shape' or 'field', got {preserve!r}")
        return self._with(policy, None if q is None else unit_quaternion(q, "the goal quaternion"))

    def with_speed(self, factor: float) -> RuntimePosePolicy:
        """The field times ``factor`` > 0: the same paths in position and orientation, ``factor`` times faster."""
        return self._with(self._policy.with_speed(factor))

    def with_max_speed(self, linear: float | None = None, angular: float | None = None) -> RuntimePosePolicy:
        """Bound ‖v‖ by ``linear`` (data units / s) and ‖ω‖ by ``angular`` (rad/s); None: no bound (replaces any set).

        Where a bound is exceeded both v and ω are scaled by the one factor
        c = min(1, v_max / ‖v‖, ω_max / ‖ω‖) > 0: the chart velocity ż times c, so V still
        decreases along every path and the field stays globally stable; the paths are the
        same, traversed more slowly where the field is fast (near θ = π, say).
        """
        v_max = None if linear is None else positive_finite(linear, "the linear speed limit")
        w_max = None if angular is None else positive_finite(angular, "the angular speed limit")
        return self._with(limits=(v_max, w_max))

    # -- evaluation -----------------------------------------------------------
    def to_chart(self, p, q) -> np.ndarray:
        """z = (p, r) of a pose (``[6]``) or a batch (``[B, 6]``), r the stretched Gibbs vector of q*⁻¹ ⊗ q."""
        p, q, single = as_poses(p, q)
        if single:
            return np.array(self._one[0](p.tolist(), q.tolist(), self._goal_q))
        return pose_formulas(self._chart).to_chart(p, q, self._goal_q_array, xp=np)

    def pose_velocity(self, p, q) -> tuple[np.ndarray, np.ndarray]:
        """``(v, ω)`` at a pose ``[3]``, ``[4]`` or a batch ``[B, 3]``, ``[B, 4]``: data units / s, rad/s (world frame)."""
        p, q, single = as_poses(p, q)
        if single:
            v, omega = self._velocity_one(p.tolist(), q.tolist())
            return np.array(v), np.array(omega)
        return self._velocity_batch(p, q)

    __call__ = pose_velocity

    def potential(self, p, q) -> np.ndarray | float:
        """V of the chart policy at a pose (a float) or a batch (``[B]``): minimal at the goal, decreasing along the field."""
        return self._policy.potential(self.to_chart(p, q))

    def _velocity_one(self, p: list[float], q: list[float]) -> tuple[list[float], list[float]]:
        chart_one, omega_one = self._one
        z = chart_one(p, q, self._goal_q)
        zdot = self._policy.velocity(np.array(z)).tolist()
        v, omega = zdot[:3], omega_one(z[3:], zdot[3:], self._goal_q)
        return (v, omega) if self._limits == (None, None) else clamp_one(v, omega, self._limits)

    def _velocity_batch(self, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        formulas = pose_formulas(self._chart)
        z = formulas.to_chart(p, q, self._goal_q_array, xp=np)
        v, omega = formulas.pose_velocity(z, self._policy.velocity(z), self._goal_q_array, xp=np)
        return (v, omega) if self._limits == (None, None) else clamp_batch(v, omega, self._limits)

    # -- integration ----------------------------------------------------------
    def step(self, p, q, dt: float, *, monotone: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """One step from a pose or a batch: p ← p + v dt (explicit Euler), q ← exp(½ ω dt) ⊗ q, renormalised.

        With ``monotone=True`` the step is halved, per pose, until it decreases V (at most
        ``MAX_HALVINGS`` times; a pose no step of which decreases V stays put), as
        :meth:`RuntimePolicy.step <sdsef.runtime.RuntimePolicy.step>` does.
        """
        p, q, single = as_poses(p, q)
        dt = positive_finite(dt, "dt")
        if monotone:
            p1, q1, _ = self._monotone(np.atleast_2d(p), np.atleast_2d(q), np.full(1 if single else len(p), dt))
            return (p1[0], q1[0]) if single else (p1, q1)
        if single:
            p_new, q_new = self._step_one(p.tolist(), q.tolist(), dt)
            return np.array(p_new), np.array(q_new)
        return self._step_batch(p, q, dt)

    # A step whose new pose is not finite raises ValueError (the C pose step's ERR_OVERFLOW).
    def _step_one(self, p: list[float], q: list[float], dt: float) -> tuple[list[float], list[float]]:
        v, omega = self._velocity_one(p, q)
        p_new = [pi + dt * vi for pi, vi in zip(p, v)]
        try:
            q_new = exp_step_one(q, omega, dt)
        except (ValueError, ZeroDivisionError):  # math.cos(inf), or a zero norm
            q_new = [math.nan]
        if not all(map(math.isfinite, p_new + q_new)):
            raise step_overflow(p + q, dt)
        return p_new, q_new

    def _step_batch(self, p: np.ndarray, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        v, omega = self._velocity_batch(p, q)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # checked below
            p_new, q_new = p + dt * v, rotations.exp_step(q, omega, dt, xp=np)
        bad = ~(np.isfinite(p_new).all(axis=1) & np.isfinite(q_new).all(axis=1))
        if bad.any():
            row = int(np.argmax(bad))
            raise step_overflow(p[row].tolist() + q[row].tolist(), dt)
        return p_new, q_new

    def _monotone(self, p: np.ndarray, q: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steps of lengths ``h`` ``[B]`` from ``p``, ``q``, each halved until it decreases V; also the lengths used."""

        def step(rows: np.ndarray, hs: np.ndarray) -> np.ndarray:
            v, omega = self._velocity_batch(rows[:, :3], rows[:, 3:])
            new_q = rotations.exp_step(rows[:, 3:], omega, hs, xp=np)
            return np.concatenate([rows[:, :3] + hs[:, None] * v, new_q], axis=1)

        def potential(rows: np.ndarray) -> np.ndarray:
            return np.asarray(self.potential(rows[:, :3], rows[:, 3:]))

        states = np.concatenate([p, q], axis=1)
        out, _, used = monotone_steps(step, potential, states, h, potential(states))
        return out[:, :3], out[:, 3:], used

    def rollout(
        self,
        p0,
        q0,
        dt: float,
        steps: int | None = None,
        *,
        until_goal: float | None = None,
        until_angle: float | None = None,
        max_steps: int = 100_000,
        monotone: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Integrate from a pose (or a batch of poses) with :meth:`step`; returns ``(positions, quaternions)``.

        Args:
            p0, q0: the start ``[3]``, ``[4]`` (the paths are ``[T + 1, 3]``, ``[T + 1, 4]``) or
                starts ``[B, 3]``, ``[B, 4]`` (``[T + 1, B, 3]``, ``[T + 1, B, 4]``; a start that
                arrived stays where it arrived).
            dt: the time step, seconds.
            steps: the number of steps, an int in [0, 10**7]; None: as many as needed to arrive,
                at most ``max_steps``. The path, (steps + 1) × 7 numbers per start, may hold at
                most :data:`~sdsef.runtime.checks.MAX_PATH_VALUES` float64s (refused before
                anything is allocated).
            until_goal: arrived once within this distance of the goal position (data units).
            until_angle: arrived once within this geodesic angle of the goal orientation
                (radians). With both, a start has arrived when both hold; with neither, never.
            monotone: halve steps that would not decrease V (:meth:`step`), so that V decreases
                along the returned path; each start's step length then adapts (halved where
                needed, doubled back up to ``dt``).
        """
        p, q, single = as_poses(p0, q0)
        dt = positive_finite(dt, "dt")
        if steps is None and until_goal is None and until_angle is None:
            raise ConfigError("rollout needs steps, until_goal / until_angle, or both")
        n_steps = path_steps(steps, max_steps, p.size + q.size)
        radius = None if until_goal is None else positive_finite(until_goal, "until_goal")
        angle = None if until_angle is None else positive_finite(until_angle, "until_angle")
        if single and not monotone and radius is None and angle is None:
            return self._rollout_one(p.tolist(), q.tolist(), dt, n_steps)
        ps, qs = self._rollout_batch(np.atleast_2d(p), np.atleast_2d(q), dt, n_steps, (radius, angle), monotone)
        return (ps[:, 0], qs[:, 0]) if single else (ps, qs)

    def _rollout_one(self, p: list[float], q: list[float], dt: float, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
        ps, qs = np.empty((n_steps + 1, 3)), np.empty((n_steps + 1, 4))  # capped by path_steps
        ps[0], qs[0] = p, q
        for k in range(1, n_steps + 1):
            p, q = self._step_one(p, q, dt)
            ps[k], qs[k] = p, q
        return ps, qs

    def _rollout_batch(self, p, q, dt: float, n_steps: int, until: Limits, monotone: bool) -> tuple:
        ps, qs = np.empty((n_steps + 1, *p.shape)), np.empty((n_steps + 1, *q.shape))  # capped by path_steps
        ps[0], qs[0] = p, q
        active = np.ones(len(p), bool)
        h = np.full(len(p), dt)
        goal_p = self.goal_position
        for k in range(1, n_steps + 1):
            if until != (None, None):
                arrived = np.ones(len(p), bool)
                if until[0] is not None:
                    arrived &= np.linalg.norm(p - goal_p, axis=1) <= until[0]
                if until[1] is not None:
                    arrived &= rotations.geodesic_angle(q, self._goal_q_array, xp=np) <= until[1]
                active &= ~arrived
                if not active.any():
                    return ps[:k].copy(), qs[:k].copy()
            p, q = p.copy(), q.copy()
            if monotone:
                p[active], q[active], used = self._monotone(p[active], q[active], h[active])
                h[active] = np.minimum(dt, 2.0 * used)
            else:
                p[active], q[active] = self.step(p[active], q[active], dt)
            ps[k], qs[k] = p, q
        return ps, qs


def load_pose(path: str | os.PathLike, *, tables: bool = True) -> RuntimePosePolicy:
    """Load a pose model file (one with a ``pose`` record) for numpy inference; ModelFileError for any other."""
    return RuntimePosePolicy.from_file(path, tables=tables)


def _pose_of_record(policy: RuntimePolicy, record: dict | None) -> RuntimePosePolicy:
    assert record is not None, "a pose chart's file has a pose record"
    return RuntimePosePolicy._of_record(policy, record)


#: By chart kind (:attr:`sdsef.core.charts.Chart.kind`): the runtime policy of a file's chart
#: policy and its ``pose`` record (None for a plain file).
_KINDS: dict[str, Callable[[RuntimePolicy, dict | None], RuntimePolicy | RuntimePosePolicy]] = {
    "position": lambda policy, record: policy,
    "pose": _pose_of_record,
}


def load(path: str | os.PathLike, *, tables: bool = True) -> RuntimePolicy | RuntimePosePolicy:
    """Load any ``.sdsef`` model file for numpy inference (no JAX needed), as the policy its chart calls for.

    A plain file gives a :class:`RuntimePolicy` (``velocity(x)``), a pose file (one with a
    ``pose`` record) a :class:`RuntimePosePolicy` (``pose_velocity(p, q)``): the two classes of
    :func:`sdsef.load`'s ``Policy`` and ``PosePolicy``. Code that needs one kind says so:
    :func:`load_pose` refuses a plain file, and ``RuntimePolicy.from_file`` gives the field policy
    of any file (a pose file's 6-D chart field). ``tables=False`` evaluates every feature sum
    exactly instead of from the Chebyshev tables (slower; the two agree to ~1e-11 relative).
    """
    policy = RuntimePolicy.from_file(path, tables=tables)
    record = pose_record(policy.header, policy.n_dim, policy.goal, str(path))
    chart = IDENTITY if record is None else CHARTS[record["chart"]]
    return _KINDS[chart.kind](policy, record)
