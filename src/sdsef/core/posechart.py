"""The chart a pose skill is learnt in: z = (p, r) ∈ R⁶, r the stretched Gibbs vector of q*⁻¹ ⊗ q.

A pose (p, q) — position p ∈ R³, unit quaternion q (w, x, y, z) — is mapped to

    z = (p, r),   r = asinh(‖g‖) g / ‖g‖ = ρ n,   ρ = asinh(tan(θ/2)) = artanh(sin(θ/2)),

where q* is the goal orientation, θ, n the angle and axis of the rotation from q* to q, and
g = tan(θ/2) n its Gibbs vector (:func:`sdsef.core.rotations.gibbs_from_quat`). g is a
diffeomorphism from SO(3) minus the rotations by π from q* onto R³, and so is r (ρ(‖g‖) =
asinh ‖g‖ is smooth, odd and strictly increasing from R onto R, so g ↦ r is a diffeomorphism of
R³). The map is a diffeomorphism from R³ × (SO(3) minus the rotations by π from q*) onto R⁶
with the goal at r = 0, so an SDS-EF field ż = f(z), globally asymptotically stable on R⁶,
makes every pose with θ < π converge to (p*, q*) (docs/design/pose.md).

Why the stretch: near θ = π, ‖g‖ = tan(θ/2) ≈ 2/(π − θ) puts a rotation by π − 10⁻³ at
‖g‖ ≈ 2000, far outside the data, where the learnt flow's Jacobian grows with the distance and
its field is numerically meaningless even in float64 (openbox, session 9). ρ = asinh ‖g‖ grows
only logarithmically: π − 10⁻³ is at ρ ≈ 8.3, while near the goal r = g (1 − ‖g‖²/6 + …).

Inverse and kinematics, overflow-free for any ρ:

    q*⁻¹ ⊗ q = (sech ρ, (tanh ρ / ρ) r),
    ω' = 2 sech ρ (a ṙ + b r (r·ṙ)) + 2 a² r × ṙ,   a = tanh ρ / ρ,  b = (1 − a) / ρ²,

ω' the world-frame angular velocity in goal axes (q̇ = ½ ω ⊗ q, ω = R(q*) ω'): it is
ω' = 2 (ġ + g × ġ) / (1 + ‖g‖²) (:func:`sdsef.core.rotations.omega_from_gibbs_rate`) with
g = sinh ρ n and ġ its rate, written in r. A chart velocity ż = (ṗ, ṙ) is the pose velocity
(v, ω) = (ṗ, R(q*) ω').

Like :mod:`sdsef.core.rotations`, every function works on numpy and JAX arrays with leading batch
axes and imports no JAX.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

from sdsef.core import rotations

__all__ = [
    "CHART",
    "ORIENTATION",
    "POSITION",
    "angle_of_chart",
    "chart_radius_of_angle",
    "from_chart",
    "pose_velocity",
    "stretch",
    "to_chart",
]

Array = Any

#: The chart's name in a model file's ``pose`` record.
CHART = "asinh_gibbs"
#: Where the position and the stretched Gibbs vector sit in z.
POSITION = slice(0, 3)
ORIENTATION = slice(3, 6)


def _radius2(v: Array, xp: ModuleType) -> tuple[Array, Array, Array]:
    """(s = ‖v‖² kept, whether s is below the Taylor threshold, √s floored at 1 there) for double-where math."""
    s = xp.sum(v * v, axis=-1, keepdims=True)
    small = s <= rotations.SMALL_ANGLE2
    return s, small, xp.sqrt(xp.where(small, 1.0, s))


def stretch(g: Array, *, xp: ModuleType | None = None) -> Array:
    """r = asinh(‖g‖) g / ‖g‖ of Gibbs vectors ``[..., 3]`` (Taylor series 1 − s/6 + 3s²/40 for s = ‖g‖² ≤ 10⁻⁸)."""
    xp = rotations.namespace(g, xp=xp)
    g = xp.asarray(g)
    s, small, norm = _radius2(g, xp)
    return g * xp.where(small, 1.0 - s / 6.0 + 3.0 * s * s / 40.0, xp.arcsinh(norm) / norm)


def _tanhc(s: Array, small: Array, rho: Array, xp: ModuleType) -> tuple[Array, Array, Array]:
    """(a = tanh ρ / ρ, b = (1 − a) / ρ², sech ρ) for ρ² = s (Taylor series where ``small``)."""
    a = xp.where(small, 1.0 - s / 3.0 + 2.0 * s * s / 15.0, xp.tanh(rho) / rho)
    b = xp.where(small, 1.0 / 3.0 - 2.0 * s / 15.0 + 17.0 * s * s / 315.0, (1.0 - a) / xp.where(small, 1.0, s))
    sech = xp.where(small, 1.0 - s / 2.0 + 5.0 * s * s / 24.0, 1.0 / xp.cosh(rho))
    return a, b, sech


def to_chart(p: Array, q: Array, goal_quat: Array, *, xp: ModuleType | None = None) -> Array:
    """z = (p, stretch(gibbs(q*⁻¹ ⊗ q))), ``[..., 6]``, for positions ``[..., 3]`` and quaternions ``[..., 4]``."""
    r = stretch(rotations.gibbs_from_quat(rotations.relative(q, goal_quat, xp=xp), xp=xp), xp=xp)
    xp = rotations.namespace(p, r, xp=xp)
    return xp.concatenate([xp.asarray(p, dtype=r.dtype), r], axis=-1)


def from_chart(z: Array, goal_quat: Array, *, xp: ModuleType | None = None) -> tuple[Array, Array]:
    """(p, q) of chart points ``[..., 6]``; q on the goal's hemisphere (⟨q, q*⟩ ≥ 0)."""
    xp = rotations.namespace(z, goal_quat, xp=xp)
    r = z[..., ORIENTATION]
    s, small, rho = _radius2(r, xp)
    a, _, sech = _tanhc(s, small, rho, xp)
    q_rel = xp.concatenate([sech, a * r], axis=-1)
    return z[..., POSITION], rotations.absolute(q_rel, goal_quat, xp=xp)


def pose_velocity(z: Array, zdot: Array, goal_quat: Array, *, xp: ModuleType | None = None) -> tuple[Array, Array]:
    """(v, ω) of a chart velocity ``zdot`` at ``z``: v = ṗ, ω world-frame (q̇ = ½ ω ⊗ q)."""
    xp = rotations.namespace(z, zdot, goal_quat, xp=xp)
    r, rdot = z[..., ORIENTATION], zdot[..., ORIENTATION]
    s, small, rho = _radius2(r, xp)
    a, b, sech = _tanhc(s, small, rho, xp)
    radial = xp.sum(r * rdot, axis=-1, keepdims=True)
    omega_goal = 2.0 * sech * (a * rdot + b * r * radial) + 2.0 * a * a * rotations.cross(r, rdot, xp)
    return zdot[..., POSITION], rotations.omega_in_world_frame(omega_goal, goal_quat, xp=xp)


def angle_of_chart(r: Array, *, xp: ModuleType | None = None) -> Array:
    """θ ∈ [0, π) of stretched Gibbs vectors ``[...,3]`` → ``[...]``: 2 atan(sinh ‖r‖)."""
    xp = rotations.namespace(r, xp=xp)
    return 2.0 * xp.arctan(xp.sinh(xp.linalg.norm(r, axis=-1)))


def chart_radius_of_angle(theta: Array, *, xp: ModuleType | None = None) -> Array:
    """‖r‖ = asinh(tan(θ/2)) of rotations by ``theta`` (radians, < π)."""
    xp = rotations.namespace(theta, xp=xp)
    return xp.arcsinh(xp.tan(0.5 * xp.asarray(theta)))
