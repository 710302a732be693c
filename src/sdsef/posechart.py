"""The chart a pose skill is learnt in: z = (p, g) ∈ R⁶, g the Gibbs vector of q*⁻¹ ⊗ q.

A pose (p, q) — position p ∈ R³, unit quaternion q (w, x, y, z) — is mapped to

    z = (p, g),   g = gibbs(q*⁻¹ ⊗ q) = tan(θ/2) n,

where q* is the goal orientation and θ, n the angle and axis of the rotation from q* to q
(:func:`sdsef.rotations.gibbs_from_quat`). The map is a diffeomorphism from
R³ × (SO(3) minus the rotations by π from q*) onto R⁶ with the goal at g = 0, so an SDS-EF
field ż = f(z), globally asymptotically stable on R⁶, makes every pose with θ < π converge
to (p*, q*) (docs/pose.md). A chart velocity ż = (ṗ, ġ) is a pose velocity

    v = ṗ,   ω = R(q*) · 2 (ġ + g × ġ) / (1 + ‖g‖²)        (world-frame ω, q̇ = ½ ω ⊗ q).

Like :mod:`sdsef.rotations`, every function works on numpy and JAX arrays with leading batch
axes and imports no JAX.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

from sdsef import rotations

__all__ = ["ORIENTATION", "POSITION", "from_chart", "pose_velocity", "to_chart"]

Array = Any

#: Where the position and the Gibbs vector sit in z.
POSITION = slice(0, 3)
ORIENTATION = slice(3, 6)


def to_chart(p: Array, q: Array, goal_quat: Array, *, xp: ModuleType | None = None) -> Array:
    """z = (p, gibbs(q*⁻¹ ⊗ q)), ``[..., 6]``, for positions ``[..., 3]`` and quaternions ``[..., 4]``."""
    g = rotations.gibbs_from_quat(rotations.relative(q, goal_quat, xp=xp), xp=xp)
    xp = rotations.namespace(p, g, xp=xp)
    return xp.concatenate([xp.asarray(p, dtype=g.dtype), g], axis=-1)


def from_chart(z: Array, goal_quat: Array, *, xp: ModuleType | None = None) -> tuple[Array, Array]:
    """(p, q) of chart points ``[..., 6]``; q on the goal's hemisphere (⟨q, q*⟩ ≥ 0)."""
    q = rotations.absolute(rotations.quat_from_gibbs(z[..., ORIENTATION], xp=xp), goal_quat, xp=xp)
    return z[..., POSITION], q


def pose_velocity(z: Array, zdot: Array, goal_quat: Array, *, xp: ModuleType | None = None) -> tuple[Array, Array]:
    """(v, ω) of a chart velocity ``zdot`` at ``z``: v = ṗ, ω world-frame (q̇ = ½ ω ⊗ q)."""
    omega_goal = rotations.omega_from_gibbs_rate(z[..., ORIENTATION], zdot[..., ORIENTATION], "world", xp=xp)
    return zdot[..., POSITION], rotations.omega_in_world_frame(omega_goal, goal_quat, xp=xp)
