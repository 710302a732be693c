"""Pose skills in JAX: a 6-D policy on the chart z = (p, r) and the goal orientation q* (docs/design/pose.md).

A :class:`PosePolicy` is an ordinary 6-D :class:`~sdsef.model.policy.Policy` learnt on chart
points z = (p, r), r the stretched Gibbs vector of q*⁻¹ ⊗ q (:mod:`sdsef.core.posechart`), together with the goal
quaternion q* (w, x, y, z). At a pose (p, q) it answers

    z = to_chart(p, q, q*),   ż = f(z),   v = ṗ,   ω = R(q*) ω'(r, ṙ)   (:func:`sdsef.core.posechart.pose_velocity`),

v in data units / s and ω in rad/s, world frame (q̇ = ½ ω ⊗ q). Because f is globally
asymptotically stable on R⁶ for any weights, every pose whose orientation is not exactly a
rotation by π from q* converges to (p*, q*), and the motion never reaches θ = π (V decreases,
so ‖r‖ = asinh(tan(θ/2)) stays bounded). q and −q give the same (v, ω). Near θ = π the chart
point is out of the data, where a learned field may be fast: :meth:`PosePolicy.with_max_speed` bounds ‖v‖
and ‖ω‖ by one positive factor, which keeps the field globally stable.

The chart policy's goal is (p*, 0): r = 0 is the goal orientation (:meth:`PosePolicy.from_policy`
makes it so). :func:`sdsef.model.io.save` writes a pose policy with a ``pose`` record in the header
(:func:`sdsef.core.modelspec.pose_record`) and :func:`sdsef.model.io.load` returns a PosePolicy for such a
file; :class:`sdsef.runtime.RuntimePosePolicy` is the same pose field in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.core import posechart, rotations
from sdsef.core.charts import ASINH_GIBBS, Chart, pose_formulas
from sdsef.core.errors import ConfigError, positive_finite
from sdsef.core.modelspec import GOAL_ORIENTATION_TOLERANCE, UNIT_QUATERNION_TOLERANCE
from sdsef.core.rotations import unit_quaternion
from sdsef.model.policy import Policy

__all__ = ["PosePolicy"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PosePolicy:
    """A globally stable pose field (position and orientation) learned from demonstrations.

    Its vocabulary is that of :class:`sdsef.runtime.RuntimePosePolicy`: :meth:`pose_velocity`,
    :meth:`potential`, :meth:`step`, :meth:`rollout`, :meth:`with_goal`, :meth:`with_speed`,
    :meth:`with_max_speed`, ``goal_position``, ``goal_quaternion`` and ``policy``. Positions ``[..., 3]`` and
    quaternions ``[..., 4]`` (w, x, y, z) with the same leading axes; the computation is in the
    chart policy's dtype (float32 as fitted or loaded; cast the whole tree to float64 under
    ``jax.enable_x64`` for double precision). Build it with :meth:`from_policy`.

    Attributes:
        policy: the 6-D field on z = (p, g); its goal is (p*, 0).
        goal_quaternion: q* (w, x, y, z) as a tuple of four Python floats, of unit norm
            (within 1e-9). Static, not a leaf: it is a fixed parameter of the skill, kept
            in float64 exactly as the model file holds it, so that a save/load round trip
            and the runtime see the same number bit for bit (the computation casts it to
            the policy's dtype). jit specialises on it.
        quaternion_order: the order of the quaternions in the data it was fitted on
            (``"wxyz"`` or ``"xyzw"``), recorded in the model file for reference: every
            method here takes w, x, y, z.
        max_linear_speed, max_angular_speed: the bounds of :meth:`with_max_speed`, or None
            (static; a model file does not record them, so :func:`sdsef.model.io.save` refuses them).
        chart: the pose chart z lives on (:mod:`sdsef.core.charts`; static): its formulas are the
            ones evaluated here, and its name the one the model file records.
    """

    policy: Policy
    goal_quaternion: tuple[float, float, float, float] = field(metadata=dict(static=True))
    quaternion_order: str = field(metadata=dict(static=True), default="wxyz")
    max_linear_speed: float | None = field(metadata=dict(static=True), default=None)
    max_angular_speed: float | None = field(metadata=dict(static=True), default=None)
    chart: Chart = field(metadata=dict(static=True), default=ASINH_GIBBS)

    def __post_init__(self):
        # Static fields only (the leaves may be tracers inside JAX transformations).
        q = tuple(float(v) for v in self.goal_quaternion)
        norm = float(np.linalg.norm(q))
        if len(q) != 4 or not (np.all(np.isfinite(q)) and abs(norm - 1.0) <= UNIT_QUATERNION_TOLERANCE):
            raise ConfigError(
                f"goal_quaternion must be 4 numbers of unit norm (within {UNIT_QUATERNION_TOLERANCE:g}), got {q}; "
                "PosePolicy.from_policy normalises one"
            )
        object.__setattr__(self, "goal_quaternion", q)
        if self.quaternion_order not in rotations.QUAT_ORDERS:
            raise ConfigError(
                f"quaternion_order must be one of {', '.join(rotations.QUAT_ORDERS)}, got {self.quaternion_order!r}"
            )
        pose_formulas(self.chart)  # ConfigError unless a pose chart

    @classmethod
    def from_policy(
        cls, policy: Policy, goal_quaternion, quaternion_order: str = "wxyz", *, chart: Chart = ASINH_GIBBS
    ) -> PosePolicy:
        """The pose policy of a 6-D chart ``policy`` and the goal orientation ``goal_quaternion`` (w, x, y, z).

        ``goal_quaternion`` is normalised; its norm must be within 1e-3 of 1 (as the data's
        quaternions must). The chart policy's goal must have orientation part g = 0: one whose
        ‖g‖ is at most ``GOAL_ORIENTATION_TOLERANCE`` (1e-6, about 2e-6 rad) is moved onto g = 0
        exactly (a rigid :meth:`~sdsef.model.policy.Policy.with_goal`, so that the field at
        (p*, q*) is exactly zero); a larger one is refused. Needs concrete values (not under jit).
        """
        pose_formulas(chart)  # ConfigError unless a pose chart
        if policy.n_dim != chart.field_dim:
            raise ConfigError(
                f"a pose policy needs a {chart.field_dim}-D chart policy (position and Gibbs vector), "
                f"got {policy.n_dim}-D"
            )
        goal = np.asarray(policy.goal, np.float64)
        offset = float(np.linalg.norm(goal[3:]))
        if not offset <= GOAL_ORIENTATION_TOLERANCE:
            raise ConfigError(
                f"the chart policy's goal must have orientation part g = 0 (the goal orientation), "
                f"got g = {goal[3:].tolist()}"
            )
        if offset > 0.0:
            policy = policy.with_goal(policy.goal.at[3:].set(0.0))
        q = unit_quaternion(goal_quaternion, "goal_quaternion")
        return cls(policy=policy, goal_quaternion=q, quaternion_order=quaternion_order, chart=chart)

    # -- properties --------------------------------------------------------
    @property
    def goal_position(self) -> jax.Array:
        """p*, data units."""
        return self.policy.goal[posechart.POSITION]

    @property
    def speed_factor(self) -> float:
        return self.policy.speed_factor

    def goal_quaternion_array(self) -> jax.Array:
        """q* as an array of the policy's dtype."""
        return jnp.asarray(self.goal_quaternion, self.policy.goal.dtype)

    # -- the field ---------------------------------------------------------
    def _inputs(self, p, q) -> tuple[jax.Array, jax.Array]:
        dtype = self.policy.goal.dtype
        return jnp.asarray(p, dtype), jnp.asarray(q, dtype)

    def to_chart(self, p, q) -> jax.Array:
        """z = (p, r) ``[..., 6]`` (:func:`sdsef.core.posechart.to_chart`): where the chart policy is evaluated; r = 0 exactly at q = ±q*.

        :func:`sdsef.core.rotations.relative` is written so that its terms cancel bit for bit at
        q = ±q*, but XLA may contract a·b − c·d into a fused multiply-add, which leaves the
        rounding of c·d: there g is set to zero explicitly (with the ``l2`` potential an ulp
        of g is a unit latent speed), as the numpy runtime and the C export get it.
        """
        p, q = self._inputs(p, q)
        goal_q = self.goal_quaternion_array()
        z = pose_formulas(self.chart).to_chart(p, q, goal_q, xp=jnp)
        at_goal = jnp.all(q == goal_q, axis=-1, keepdims=True) | jnp.all(q == -goal_q, axis=-1, keepdims=True)
        g = jnp.where(at_goal, 0.0, z[..., posechart.ORIENTATION])
        return jnp.concatenate([z[..., posechart.POSITION], g], axis=-1)

    def pose_velocity(self, p, q) -> tuple[jax.Array, jax.Array]:
        """``(v, ω)`` at positions ``[..., 3]`` and quaternions ``[..., 4]``: data units / s and rad/s, world frame.

        Exactly zero at the goal pose, in a batch too: the chart velocity is set to zero
        where z is the chart policy's goal (the JAX Policy alone is exact there only for a
        single state, docs/design/runtime-and-tables.md), as the runtime and the C export are.
        """
        z = self.to_chart(p, q)
        at_goal = jnp.all(z == self.policy.goal, axis=-1, keepdims=True)
        zdot = jnp.where(at_goal, 0.0, self.policy.velocity(z))
        v, omega = pose_formulas(self.chart).pose_velocity(z, zdot, self.goal_quaternion_array(), xp=jnp)
        if self.max_linear_speed is None and self.max_angular_speed is None:
            return v, omega
        c = jnp.ones_like(v[..., :1])
        for vector, limit in ((v, self.max_linear_speed), (omega, self.max_angular_speed)):
            if limit is not None:
                sq = jnp.sum(jnp.square(vector), axis=-1, keepdims=True)
                norm = jnp.sqrt(jnp.where(sq > 0.0, sq, 1.0))  # never sqrt(0): NaN gradients
                c = jnp.minimum(c, jnp.where(norm > limit, limit / norm, 1.0))
        return c * v, c * omega

    __call__ = pose_velocity

    def potential(self, p, q) -> jax.Array:
        """V(z) of the chart policy at the poses, ``[...]``: minimal at the goal pose, decreasing along the field."""
        return self.policy.potential(self.to_chart(p, q))

    # -- integration -------------------------------------------------------
    def step(self, p, q, dt) -> tuple[jax.Array, jax.Array]:
        """One step: p ← p + v dt (explicit Euler), q ← exp(½ ω dt) ⊗ q renormalised (:func:`sdsef.core.rotations.exp_step`)."""
        p, q = self._inputs(p, q)
        v, omega = self.pose_velocity(p, q)
        return p + dt * v, rotations.exp_step(q, omega, dt, xp=jnp)

    def rollout(self, p0, q0, dt: float, steps: int) -> tuple[jax.Array, jax.Array]:
        """``steps`` steps of :meth:`step` from ``(p0, q0)`` (jit-compiled once per shape and ``steps``).

        Returns the positions ``[steps + 1, ..., 3]`` and quaternions ``[steps + 1, ..., 4]``,
        the start first (the layout of :meth:`sdsef.runtime.RuntimePosePolicy.rollout`).
        """
        if not (dt > 0 and steps >= 0):
            raise ConfigError(f"rollout needs dt > 0 and steps >= 0, got dt={dt}, steps={steps}")
        p0, q0 = self._inputs(p0, q0)
        return _rollout(self, p0, q0, float(dt), int(steps))

    # -- derived policies --------------------------------------------------
    def with_goal(self, p=None, q=None, preserve: str = "shape") -> PosePolicy:
        """A pose policy whose goal is position ``p`` (data units) and orientation ``q`` (None: keep each).

        The position goal moves as :meth:`Policy.with_goal <sdsef.model.policy.Policy.with_goal>`
        moves it (``preserve="shape"`` translates the field rigidly, ``"field"`` moves only the
        potential's minimum), on the chart point (p, 0). A new q* keeps the learned field on the
        chart: every motion turns by the same rotations *relative to the goal*, so an
        orientation path is the old one turned by Δ = q*_new ⊗ q*⁻¹ in the world frame,
        q_new(t) = Δ ⊗ q(t) (positions are not turned). Globally stable either way. q is
        normalised; its norm must be within 1e-3 of 1 (a concrete value: q* is static).
        """
        policy = self.policy
        if p is not None:
            p = jnp.asarray(p, policy.goal.dtype)
            if p.shape != (3,):
                raise ConfigError(f"the goal position has shape {p.shape}; a pose policy needs (3,)")
            policy = policy.with_goal(jnp.concatenate([p, policy.goal[posechart.ORIENTATION]]), preserve)
        elif preserve not in ("shape", "field"):
            raise ConfigError(f"preserve must be 'shape' or 'field', got {preserve!r}")
        goal_q = self.goal_quaternion if q is None else unit_quaternion(q, "the goal quaternion")
        return replace(self, policy=policy, goal_quaternion=goal_q)

    def with_speed(self, factor: float) -> PosePolicy:
        """The field times ``factor`` > 0: the same paths in position and orientation, ``factor`` times faster."""
        return replace(self, policy=self.policy.with_speed(factor))

    def with_max_speed(self, linear: float | None = None, angular: float | None = None) -> PosePolicy:
        """Bound ‖v‖ by ``linear`` (data units / s) and ‖ω‖ by ``angular`` (rad/s); None: no bound (replaces any set).

        Where a bound is exceeded both v and ω are scaled by the one factor
        c = min(1, v_max / ‖v‖, ω_max / ‖ω‖) > 0, which is the chart velocity times c: V still
        decreases along every path, the field stays globally stable, and the paths are the
        same, traversed more slowly where the field is fast. As the runtime's.
        """
        v_max = None if linear is None else positive_finite(linear, "the linear speed limit")
        w_max = None if angular is None else positive_finite(angular, "the angular speed limit")
        return replace(self, max_linear_speed=v_max, max_angular_speed=w_max)


@partial(jax.jit, static_argnames=("steps",))
def _rollout(policy: PosePolicy, p0: jax.Array, q0: jax.Array, dt, steps: int) -> tuple[jax.Array, jax.Array]:
    def body(state, _):
        p, q = state
        state = policy.step(p, q, dt)
        return state, state

    _, (ps, qs) = jax.lax.scan(body, (p0, q0), None, length=steps)
    return jnp.concatenate([p0[None], ps], axis=0), jnp.concatenate([q0[None], qs], axis=0)
