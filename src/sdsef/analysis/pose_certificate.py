"""The certificate of a pose skill: do poses from all over R³ × SO(3) reach the goal pose?

A pose policy (:class:`sdsef.model.pose.PosePolicy`) is a 6-D field ż = f(z) on the chart
z = (p, r), r = asinh(tan(θ/2)) n the stretched Gibbs vector of q*⁻¹ ⊗ q (:mod:`sdsef.core.posechart`),
with V = Φ(ψ(z) − ψ(z*)) its
Lyapunov function; every pose whose orientation is not a rotation by exactly π from q*
converges (docs/design/pose.md). :func:`certify_pose` checks, on one model and the chart box of its
training data (the file's data region, whose first three axes are the position box):

``equilibrium``
    v = ω = 0 exactly at the goal pose (p*, q*) and at (p*, −q*), the same pose.
``convergence``
    ``n_starts`` starts: orientations uniform on SO(3) (uniform unit quaternions, the angle
    θ from q* then has the density (2/π) sin²(θ/2) on [0, π]; any with θ > π − 10⁻³ is drawn
    again) of which 1 % sit exactly at θ = π − 10⁻³ about uniformly random axes, where
    ‖r‖ = asinh(tan(θ/2)) ≈ 8.3; positions uniform in the position box grown 3× about its centre.
    Each is integrated on the manifold, p ← p + h v, q ← exp(½ ω h) ⊗ q
    (:func:`sdsef.core.rotations.exp_step`), with h = min(dt, Δp / ‖v‖, Δθ / ‖ω‖) (:class:`PoseStep`):
    plain steps of the data's dt wherever the field is slow, the speed clamped where a step
    would move more than Δp = 5 % of the largest position range or turn by more than
    Δθ = min(2°, a_edge), a_edge the half-angle of the turn about ω that would first reach
    θ = π. h/dt ∈ (0, 1] scales v and ω by one factor, so the steps are those of a positive
    rescaling of the field and V stays its Lyapunov function; the a_edge bound keeps every
    step inside the chart (half way to where the turn would cross θ = π), as the continuous
    motion is, while a swing of the axis near π, which does not approach π, is not slowed.
    (A bound on the turn by (π − θ)/2, tried first, made steps near π vanish: rollouts that
    swung past 179.9° stalled there, 7 of 10⁴ on openbox.) All must come
    within 1 % of the largest position range of p* *and* within ``ANGLE_RADIUS`` = 1° of q*
    in at most 20 × the longest demo's length of steps (the budget of the position certificate), and end with V below their start's.
``lyapunov``
    As for position models (:func:`sdsef.analysis.certificate.lyapunov_check`): V̇ = ∇V·ż < 0 in the
    chart (forward-mode autodiff) at every start and every 8th visited state of every path
    (the far ones included), ż and V finite.
``far_field`` (advisory)
    ``convergence`` for ``n_far`` starts whose positions are in the 10× position box
    (orientations as above): a warning, as for position models.
``jacobian``, ``speed_near_goal``, ``precision``
    Those of :func:`sdsef.analysis.certificate.field_checks`, on the chart policy over the chart data
    box (the precision check's points in the box and the 3× box).
``angle_precision`` (advisory)
    The float32 velocity against float64 (:func:`sdsef.analysis.certificate.float32_error`) at 64
    orientations θ from q* for each θ of ``NEAR_PI_ANGLES`` (90° … π − 10⁻³, random axes,
    positions in the data box): where it exceeds 1e-3 the float32 field that the rollouts
    follow is not the model's (the numpy runtime and the C export compute in float64). It
    explains failures near π; it fails nothing by itself.

The rollouts run in float32, as the position certificate's do (``precision`` and
``angle_precision`` say how far that is from float64). The chart's stretch is what makes that
possible: with the unstretched Gibbs vector, ‖g‖ = tan(θ/2) put π − 10⁻³ some 10³ normalised
units out, where float32 lost the phase of the features (openbox, session 9: relative error 10
at 179°) and even float64 rollouts failed from 178–179.9°; on the stretched chart float32 stays
within ~10⁻³ of float64 up to π − 10⁻³ and gives the same verdict at a third of the cost
(openbox, 500 starts: all reached in both, 28 s against 98 s).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.analysis.certificate import (
    MAX_STEP_FRACTION,
    PRECISION_BOUND,
    Budget,
    Certificate,
    Check,
    field_checks,
    float32_error,
    lyapunov_check,
    rollout_budget,
)
from sdsef.analysis.stability import MonitoredRollouts, goal_radius_for, monitored_rollouts, random_starts
from sdsef.core import posechart, rotations
from sdsef.core.region import DataRegion
from sdsef.model.pose import PosePolicy

__all__ = [
    "ANGLE_RADIUS",
    "EDGE_ANGLE",
    "MAX_ANGLE_STEP",
    "NEAR_PI_ANGLES",
    "PoseStep",
    "certify_pose",
    "edge_count",
    "pose_starts",
    "uniform_orientations",
]

#: Arrival in orientation: within 1° of q* (about 0.5 cm at a 30 cm lever arm, the size of
#: the position radius on RoboTasks; the fits reproduce orientations to 2.5–5°).
ANGLE_RADIUS = math.radians(1.0)
#: The largest turn of one step (the demos turn ~0.1° per step).
MAX_ANGLE_STEP = math.radians(2.0)
#: The farthest start from q*, π − 10⁻³: also where the 1 % deliberate edge starts sit.
EDGE_ANGLE = math.pi - 1e-3
EDGE_FRACTION = 0.01
#: Where ``angle_precision`` compares float32 with float64, radians from q*.
NEAR_PI_ANGLES = tuple(math.radians(d) for d in (90.0, 150.0, 170.0, 175.0, 178.0, 179.0, 179.9)) + (EDGE_ANGLE,)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PoseStep:
    """One step on R³ × SO(3) of a chart state z = (p, r), for :func:`sdsef.analysis.stability.monitored_rollouts`.

    With (v, ω) the pose velocity of ż = (ṗ, ṙ) = f(z) (:func:`sdsef.core.posechart.pose_velocity`)
    and a_edge = atan2(c, ω̂'·u) (∞ where ω̂'·u ≤ 0) the half-angle of the turn about ω that
    would first reach θ = π, for q*⁻¹ ⊗ q = (c, u) and ω̂' the axis of ω in goal axes,

        h = min(dt, max_step / ‖v‖, min(max_angle_step, a_edge) / ‖ω‖),
        p' = p + h v,   q' = exp(½ ω h) ⊗ q,   z' = to_chart(p', q').

    Arrived: ‖p − p*‖ ≤ radius and θ ≤ ``angle_radius``.
    """

    goal_quaternion: tuple[float, float, float, float] = field(metadata=dict(static=True))
    max_angle_step: float = MAX_ANGLE_STEP
    angle_radius: float = ANGLE_RADIUS

    def advance(self, x: jax.Array, f: jax.Array, dt, max_step) -> tuple[jax.Array, jax.Array]:
        goal_q = jnp.asarray(self.goal_quaternion, x.dtype)
        v, omega = posechart.pose_velocity(x, f, goal_q, xp=jnp)
        tiny = 1e-30
        speed = jnp.maximum(jnp.linalg.norm(omega, axis=-1), tiny)
        # q_rel' = exp(½ ω' h) ⊗ q_rel has scalar part c cos a − (ω̂'·u) sin a, a = ‖ω‖h/2, for
        # q_rel = (c, u), ω' = ω in goal axes: it first reaches 0 (θ = π) at a = atan2(c, ω̂'·u)
        # when ω̂'·u > 0, never within a turn of 180° otherwise; ‖ω‖h is kept to that a, half the way.
        _, q_rel = posechart.from_chart(x, jnp.asarray([1.0, 0.0, 0.0, 0.0], x.dtype), xp=jnp)
        toward = jnp.sum(rotations.omega_in_goal_frame(omega, goal_q, xp=jnp) * q_rel[:, 1:], axis=-1) / speed
        edge = jnp.arctan2(q_rel[:, 0], jnp.maximum(toward, 0.0))
        turn = jnp.minimum(self.max_angle_step, edge)
        h = jnp.minimum(dt, max_step / jnp.maximum(jnp.linalg.norm(v, axis=-1), tiny))
        h = jnp.minimum(h, turn / speed)
        p, q = posechart.from_chart(x, goal_q, xp=jnp)
        q = rotations.exp_step(q, omega, h, xp=jnp)
        return posechart.to_chart(p + h[:, None] * v, q, goal_q, xp=jnp), h

    def arrived(self, x, goal, radius, xp) -> jax.Array:
        near = xp.linalg.norm(x[..., posechart.POSITION] - goal[posechart.POSITION], axis=-1) <= radius
        turned = xp.linalg.norm(x[..., posechart.ORIENTATION], axis=-1) <= posechart.chart_radius_of_angle(
            self.angle_radius, xp=xp
        )
        return near & turned


def uniform_orientations(
    goal_quaternion, n: int, rng: np.random.Generator, max_angle: float = EDGE_ANGLE
) -> np.ndarray:
    """``n`` unit quaternions ``[n, 4]`` uniform on SO(3) (Haar) restricted to θ ≤ ``max_angle`` from the goal.

    A normal 4-vector divided by its norm is uniform on S³, a uniform rotation; those farther than
    ``max_angle`` from the goal are drawn again.
    """
    out = np.empty((0, 4))
    while len(out) < n:
        q = rng.standard_normal((n - len(out), 4))
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        out = np.concatenate([out, q[rotations.rotation_angle(q) <= max_angle]])
    return rotations.absolute(out, np.asarray(goal_quaternion, np.float64))


def _at_angle(goal_quaternion, n: int, rng: np.random.Generator, angle: float) -> np.ndarray:
    """``n`` rotations by exactly ``angle`` from the goal about uniformly random axes."""
    axis = rng.standard_normal((n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    q_rel = np.concatenate([np.full((n, 1), math.cos(angle / 2)), math.sin(angle / 2) * axis], axis=-1)
    return rotations.absolute(q_rel, np.asarray(goal_quaternion, np.float64))


def edge_count(n: int) -> int:
    """How many of ``n`` starts :func:`pose_starts` puts at exactly :data:`EDGE_ANGLE`: 1 %, at least one."""
    return min(n, max(1, round(EDGE_FRACTION * n)))


def pose_starts(
    goal_quaternion, region: DataRegion, n: int, box_factor: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """``(p [n, 3], q [n, 4])``: the certificate's starts (module docstring), the edge starts first.

    ``max(1, n // 100)`` orientations at exactly :data:`EDGE_ANGLE` from the goal, the rest uniform on
    SO(3) up to it; positions uniform in the region's position box grown ``box_factor`` times.
    """
    rng = np.random.default_rng(seed)
    n_edge = edge_count(n)
    q = np.concatenate(
        [_at_angle(goal_quaternion, n_edge, rng, EDGE_ANGLE), uniform_orientations(goal_quaternion, n - n_edge, rng)]
    )
    lo, hi = region.lo[posechart.POSITION], region.hi[posechart.POSITION]
    return random_starts(lo, hi, n, box_factor, seed + 1), q


def _equilibrium(pose: PosePolicy) -> Check:
    at_goal = jax.jit(lambda pose, q: pose.pose_velocity(pose.goal_position, q))
    goal_q = pose.goal_quaternion_array()
    velocities = [np.asarray(a, np.float64) for q in (goal_q, -goal_q) for a in at_goal(pose, q)]
    norm = max(float(np.linalg.norm(a)) for a in velocities)
    ok = bool(all(np.all(np.isfinite(a)) for a in velocities) and norm == 0.0)
    text = f"|v|, |omega| at (p*, q*) and (p*, -q*): max {norm:.3g} (must be 0)"
    return Check("equilibrium", ok, text, values={"norm": norm})


def _start_angles(starts: np.ndarray, which: np.ndarray) -> str:
    """Where the starts ``which`` (a mask) began: their count and angles from q*, for a failure's line."""
    angles = _degrees(starts[which])
    return f"{len(angles)} starts, {angles.min():.4g}-{angles.max():.4g} deg from q*" if len(angles) else ""


def _degrees(z: np.ndarray) -> np.ndarray:
    """θ of chart points ``[..., 6]`` in degrees: 2 atan(sinh ‖r‖)."""
    return np.degrees(posechart.angle_of_chart(z[..., posechart.ORIENTATION], xp=np))


def _arrival(run: MonitoredRollouts, starts: np.ndarray, goal, label: str, limits: dict) -> tuple[bool, str, dict]:
    """Did every rollout of ``run`` reach the goal pose and end below its start's V?"""
    no_drop_mask = (run.steps > 0) & ~(run.v_end < run.v_start)
    no_drop = int(np.sum(no_drop_mask))
    failed = ~run.reached | run.nonfinite | no_drop_mask
    ok = not failed.any()
    distance = float(np.max(np.linalg.norm(run.final[:, posechart.POSITION] - goal[posechart.POSITION], axis=-1)))
    angle = float(np.max(_degrees(run.final)))
    text = (
        f"{run.reached.mean():.2%} of {len(run.reached)} starts (orientations uniform on SO(3), "
        f"{limits['n_edge']} at pi - 1e-3; positions in the {label} box) reached the goal pose "
        f"(radius {limits['radius']:.3g}, {math.degrees(ANGLE_RADIUS):g} deg) within {limits['max_steps']} steps "
        f"(max final distance {distance:.3g}, angle {angle:.3g} deg; {run.capped.sum() / max(run.steps.sum(), 1):.1%} "
        f"of steps speed-clamped); {no_drop} rollouts did not end below their start's V"
    )
    if run.nonfinite.any():
        text += f"; {int(run.nonfinite.sum())} met a non-finite field"
    if not ok:
        text += "; failed: " + _start_angles(starts, failed)
    values = {
        "n_starts": len(run.reached),
        "n_edge_starts": limits["n_edge"],
        "fraction_reached": float(run.reached.mean()),
        "max_final_distance": distance,
        "max_final_angle_deg": angle,
        "rollouts_without_decrease": no_drop,
        "n_nonfinite": int(run.nonfinite.sum()),
        "max_steps_taken": int(run.steps.max()),
        "capped_steps": int(run.capped.sum()),
        "min_failed_start_angle_deg": float(_degrees(starts[failed]).min()) if not ok else None,
    }
    return ok, text, values


def _rollout_checks(pose: PosePolicy, region: DataRegion, budget: Budget, seed: int) -> list[Check]:
    lo, hi = region.lo[posechart.POSITION], region.hi[posechart.POSITION]
    limits = {"radius": goal_radius_for(lo, hi), "max_steps": budget.max_steps_per_start}
    n_starts, n_far = budget.starts, budget.far
    max_step = MAX_STEP_FRACTION * float(np.max(hi - lo))
    step = PoseStep(pose.goal_quaternion)
    goal = np.asarray(pose.policy.goal, np.float64)
    checks, runs, all_starts = [], [], []
    for name, box, n in (("convergence", 3.0, n_starts), ("far_field", 10.0, n_far)):
        if n <= 0:
            continue
        p, q = pose_starts(pose.goal_quaternion, region, n, box, seed)
        starts = posechart.to_chart(p, q, np.asarray(pose.goal_quaternion), xp=np)
        run = monitored_rollouts(
            pose.policy, starts, region.dt, limits["max_steps"], limits["radius"], max_step, step=step
        )
        runs.append(run)
        all_starts.append(starts)
        ok, text, values = _arrival(run, starts, goal, f"{box:g}x", {**limits, "n_edge": edge_count(n)})
        checks.append(Check(name, ok, text, advisory=name == "far_field", values=values))
    if runs:
        lyapunov = lyapunov_check(runs)
        if not lyapunov.passed:  # where the paths that broke it began
            broke = np.concatenate([~(r.worst_vdot < 0) | r.nonfinite for r in runs])
            where = _start_angles(np.concatenate(all_starts), broke)
            lyapunov = replace(lyapunov, summary=f"{lyapunov.summary}; on paths from {where}")
        checks.insert(1 if n_starts > 0 else 0, lyapunov)
    return checks


def _angle_precision(pose: PosePolicy, region: DataRegion, seed: int) -> Check:
    rng = np.random.default_rng(seed + 5)
    lo, hi = region.lo[posechart.POSITION], region.hi[posechart.POSITION]
    errors = []
    for angle in NEAR_PI_ANGLES:
        axes = rng.standard_normal((64, 3))
        r = posechart.chart_radius_of_angle(angle, xp=np) * axes / np.linalg.norm(axes, axis=-1, keepdims=True)
        errors.append(float32_error(pose.policy, np.concatenate([random_starts(lo, hi, 64, 1.0, seed + 6), r], -1)))
    degrees = [math.degrees(a) for a in NEAR_PI_ANGLES]
    beyond = [d for d, e in zip(degrees, errors) if not e <= PRECISION_BOUND]
    listed = ", ".join(f"{e:.2g} at {d:.5g}" for d, e in zip(degrees, errors))
    text = f"float32 vs float64 velocity, max relative error {listed} deg from q* (<= {PRECISION_BOUND:g})"
    if beyond:
        text += f"; exceeded from {beyond[0]:.5g} deg: there float32 does not compute the model's field"
    values = {"angles_deg": degrees, "max_relative_error": errors, "bound": PRECISION_BOUND}
    return Check("angle_precision", not beyond, text, advisory=True, values=values)


def certify_pose(
    pose: PosePolicy,
    region: DataRegion,
    n_starts: int = 10_000,
    n_far: int = 1000,
    n_jacobian: int = 1000,
    seed: int = 0,
    where: str = "pose policy",
) -> Certificate:
    """Run every check of the module docstring on ``pose``; a failed check is a line of the certificate.

    The rollouts' budget is that of the position certificate (:func:`sdsef.analysis.certificate.rollout_budget`,
    on the chart policy), checked before anything runs: beyond it a one-line ConfigError naming ``where``.

    Args:
        region: the chart box of the training data (6-D: position, then g), time step and
            longest demo, as the model file records it.
        n_starts: starts in the 3× position box; n_far: in the 10× box (advisory).
    """
    budget = rollout_budget(pose.policy, region, n_starts, n_far, where)
    start = time.perf_counter()
    checks = [_equilibrium(pose)]
    checks += _rollout_checks(pose, region, budget, seed)
    checks += field_checks(pose.policy, region, n_jacobian, seed)
    checks.append(_angle_precision(pose, region, seed))
    return Certificate(checks=tuple(checks), seconds=time.perf_counter() - start, budget=budget)
