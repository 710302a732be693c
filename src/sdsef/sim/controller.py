"""The task-space velocity controller: an end-effector velocity to joint velocities, within the joint limits.

Numpy only (no simulator): the same arithmetic runs against PyBullet here and against a real
arm's Jacobian on hardware. For a commanded end-effector velocity v (m/s) at joint positions q,

    q̇ = J⁺ v + (I − J⁺ J) k_null (q_rest − q),       J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹,

damped least squares on the 3 × 7 positional Jacobian J, with the damping switched on only
near a singularity (Nakamura & Hanafusa 1986): λ² = λ_max² (1 − (σ_min / ε)²) where the
smallest singular value σ_min < ε, else 0, so that away from singularities J q̇ = v exactly.
The second term pulls the redundant degrees of freedom (7 joints, 3 task coordinates) towards a
rest posture without moving the end effector (to first order; exactly where λ = 0).

Limits: the whole vector q̇ is then multiplied by one factor s ∈ [0, 1], the largest that keeps

* every |q̇_i| ≤ v_max,i (the URDF's velocity limits times ``speed_fraction``), and
* every joint outside its position limits shrunk by ``margin``: a joint moving towards a limit
  may close at most the fraction ``gain · dt`` of its remaining distance per tick, so it
  slows exponentially and never reaches ``limit − margin`` (a velocity damper).

One factor for all joints keeps the commanded direction: J q̇ stays parallel to v, so the
end effector keeps to the policy's path and only slows down (the policy is a field of
positions, not of time, so a slower traversal leaves its convergence intact). Clipping each
joint separately would bend the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdsef.core.errors import ConfigError

__all__ = ["Command", "JointLimits", "TaskSpaceController", "damped_pseudoinverse", "limit_factor"]


@dataclass(frozen=True)
class JointLimits:
    """Position limits ``lower``/``upper`` (rad) and speed limits ``velocity`` (rad/s), one entry per joint."""

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray

    def __post_init__(self) -> None:
        lo, hi, v = (np.asarray(a, np.float64) for a in (self.lower, self.upper, self.velocity))
        if not (lo.shape == hi.shape == v.shape and lo.ndim == 1):
            raise ConfigError(
                f"joint limits need one lower, upper and velocity limit per joint, got {lo.shape}, "
                f"{hi.shape}, {v.shape}"
            )
        if not (np.all(lo < hi) and np.all(v > 0)):
            raise ConfigError("joint limits need lower < upper and velocity limits > 0")
        for name, a in (("lower", lo), ("upper", hi), ("velocity", v)):
            object.__setattr__(self, name, a)

    def margins(self, q: np.ndarray) -> np.ndarray:
        """Distance of each joint to its nearer position limit (rad; negative: violated)."""
        return np.minimum(q - self.lower, self.upper - q)


def damped_pseudoinverse(J: np.ndarray, epsilon: float, max_damping: float) -> np.ndarray:
    """J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹, λ² = max_damping² (1 − (σ_min/epsilon)²) below ``epsilon``, else 0."""
    JJt = J @ J.T
    sigma_min = math.sqrt(max(float(np.linalg.eigvalsh(JJt)[0]), 0.0))  # σ_min² is JJᵀ's smallest eigenvalue
    lam2 = 0.0 if sigma_min >= epsilon else max_damping**2 * (1.0 - (sigma_min / epsilon) ** 2)
    return np.linalg.solve(JJt + lam2 * np.eye(J.shape[0]), J).T  # (JJᵀ + λ²I) is symmetric


def limit_factor(
    q: np.ndarray,
    qdot: np.ndarray,
    limits: JointLimits,
    *,
    dt: float,
    margin: float,
    gain: float,
    speed_fraction: float,
) -> float:
    """The largest s ∈ [0, 1] with s·q̇ within the speed limits and the damped position limits (module docstring)."""
    s = 1.0
    vmax = speed_fraction * limits.velocity
    moving = np.abs(qdot) > 0.0
    if moving.any():
        s = min(s, float(np.min(vmax[moving] / np.abs(qdot[moving]))))
    # Room left before limit − margin; the joint may take gain·dt of it per tick.
    room_up = np.maximum(limits.upper - margin - q, 0.0) * min(gain, 1.0 / dt)
    room_down = np.maximum(q - (limits.lower + margin), 0.0) * min(gain, 1.0 / dt)
    up, down = qdot > 0.0, qdot < 0.0
    if up.any():
        s = min(s, float(np.min(room_up[up] / qdot[up])))
    if down.any():
        s = min(s, float(np.min(room_down[down] / -qdot[down])))
    return max(s, 0.0)


@dataclass(frozen=True)
class Command:
    """One tick's output: the joint velocities sent (after scaling), and the factor s applied."""

    qdot: np.ndarray
    scale: float


@dataclass(frozen=True)
class TaskSpaceController:
    """Damped least squares with a null-space pull to ``rest``, then one limit factor (module docstring).

    Args:
        limits: the arm's joint limits (the URDF's).
        rest: the rest posture the null space is pulled to (rad).
        null_gain: k_null, 1/s.
        epsilon, max_damping: where the damping starts (σ_min, m/rad) and its largest λ.
        margin: rad kept clear of each position limit.
        limit_gain: 1/s, how fast a joint may close its remaining distance to ``limit − margin``.
        speed_fraction: the fraction of the URDF speed limits commanded at most.
    """

    limits: JointLimits
    rest: np.ndarray
    null_gain: float = 1.0
    epsilon: float = 0.04
    max_damping: float = 0.04
    margin: float = 0.05
    limit_gain: float = 20.0
    speed_fraction: float = 0.9

    def __post_init__(self) -> None:
        rest = np.asarray(self.rest, np.float64)
        if rest.shape != self.limits.lower.shape:
            raise ConfigError(f"rest posture has {rest.shape} entries, the arm {self.limits.lower.shape[0]} joints")
        if not np.all(self.limits.margins(rest) > self.margin):
            raise ConfigError("the rest posture must lie inside the joint limits (less their margin)")
        object.__setattr__(self, "rest", rest)

    def unscaled(self, J: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """q̇ = J⁺ v + (I − J⁺ J) k_null (q_rest − q), before the limit factor."""
        pinv = damped_pseudoinverse(J, self.epsilon, self.max_damping)
        pull = self.null_gain * (self.rest - q)
        return pinv @ (v - J @ pull) + pull  # J⁺v + (I − J⁺J)·pull without forming the 7 × 7 projector

    def command(self, J: np.ndarray, q: np.ndarray, v: np.ndarray, dt: float) -> Command:
        """The joint velocities for end-effector velocity ``v`` at ``q`` (Jacobian ``J``), one tick of ``dt`` s."""
        qdot = self.unscaled(J, q, v)
        s = limit_factor(
            q, qdot, self.limits, dt=dt, margin=self.margin, gain=self.limit_gain, speed_fraction=self.speed_fraction
        )
        return Command(qdot=s * qdot, scale=s)
