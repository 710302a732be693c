"""Unit quaternions for pose skills: products, averages, angles and the Gibbs chart of SO(3).

Conventions, used everywhere in sdsef:

- A quaternion is stored **w, x, y, z** (scalar first) in the last axis, ``[..., 4]``;
  :func:`to_wxyz` / :func:`from_wxyz` convert from and to ``x, y, z, w`` files.
  q and −q are the same rotation; R(q) v = q ⊗ (0, v) ⊗ q⁻¹ (active rotation).
- The product is the Hamilton product
  (a_w, a) ⊗ (b_w, b) = (a_w b_w − a·b, a_w b + b_w a + a × b),
  so R(a ⊗ b) = R(a) R(b).
- Angular velocity ω is the **world-frame (spatial)** one, q̇ = ½ ω ⊗ q (ω as a pure
  quaternion, multiplied on the left), and a step is q ← exp(½ ω dt) ⊗ q
  (:func:`exp_step`). The body-frame ω_b = R(q)ᵀ ω obeys q̇ = ½ q ⊗ ω_b instead.
- An orientation relative to a goal q* is q_rel = q*⁻¹ ⊗ q (:func:`relative`): the
  identity at the goal. Its world-frame rate is q̇_rel = ½ ω' ⊗ q_rel with
  ω' = R(q*)ᵀ ω, the world ω expressed in the goal's axes (:func:`omega_in_goal_frame`);
  its body-frame ω_b is the same as q's.
- The Gibbs (Rodrigues) vector of q_rel = (w, v) is g = v / w = tan(θ/2) n, for the
  rotation by θ about the unit axis n: a diffeomorphism from SO(3) minus the rotations by
  π (w = 0) onto R³, with g = 0 at the goal. It is the same for q and −q. Its rate is

      world frame (q̇ = ½ ω ⊗ q):   ġ = ½ (I − [g]× + g gᵀ) ω,   ω = 2 (ġ + g × ġ) / (1 + ‖g‖²)
      body frame  (q̇ = ½ q ⊗ ω):   ġ = ½ (I + [g]× + g gᵀ) ω,   ω = 2 (ġ − g × ġ) / (1 + ‖g‖²)

  where [g]× ω = g × ω (derivation: ẇ = −½ ω·v and v̇ = ½ (w ω ± ω × v) with + for the
  world frame; ġ = v̇/w − v ẇ/w²). The second line is the formula usually quoted (issue 15
  quotes it): it belongs to the body frame. Both are checked against finite differences of
  quaternions in ``tests/test_rotations.py``.

Every function takes arrays with leading batch axes, ``[..., 4]`` quaternions and
``[..., 3]`` vectors (broadcasting between arguments), and works on numpy arrays and,
unchanged, on JAX arrays (jit, vmap and grad included): the array namespace is taken from
the arguments' ``__array_namespace__`` (a JAX argument wins over a numpy one), numpy for
lists and Python floats, or an explicit ``xp=`` keyword. This module imports no JAX: the
numpy-only runtime uses it. Operations stay in the inputs' floating dtype.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, Literal

import numpy as np

from sdsef.core.arrays import real_array
from sdsef.core.errors import ConfigError

__all__ = [
    "GIBBS_W_MIN",
    "QUATERNION_NORM_TOLERANCE",
    "QUAT_ORDERS",
    "SMALL_ANGLE2",
    "absolute",
    "continuous",
    "cross",
    "exp_step",
    "from_wxyz",
    "geodesic_angle",
    "gibbs_from_quat",
    "gibbs_rate_from_omega",
    "markley_mean",
    "matrix_from_quat",
    "namespace",
    "omega_from_gibbs_rate",
    "omega_in_goal_frame",
    "omega_in_world_frame",
    "onto_hemisphere",
    "quat_conjugate",
    "quat_from_gibbs",
    "quat_multiply",
    "quat_normalize",
    "relative",
    "rotate",
    "rotation_angle",
    "rotation_vector",
    "to_wxyz",
    "unit_quaternion",
]

Array = Any  # a numpy or JAX array (traced or not), or anything numpy.asarray takes
Frame = Literal["world", "body"]
QuatOrder = Literal["wxyz", "xyzw"]

QUAT_ORDERS: tuple[str, ...] = ("wxyz", "xyzw")

GIBBS_W_MIN = 1e-12
"""|w| is clipped at this value in :func:`gibbs_from_quat`: ‖g‖ ≤ ‖v‖ / 10⁻¹² ≈ 10¹², finite.

The rotations by θ ≥ π − 2·10⁻¹² (all of them in float32 arithmetic) map onto that sphere of
radius ≈ 10¹²; at exactly θ = π (w = 0) g = ±10¹² n, with the sign of the stored quaternion
(both signs are the same rotation: the chart's boundary).
"""

#: (‖ω‖ dt / 2)² below which :func:`exp_step` uses Taylor series (error < 1e-27); the runtime's
#: single-pose step and the C export branch at the same value.
SMALL_ANGLE2 = 1e-8
#: How far from 1 the norm of a quaternion handed to sdsef (data, runtime, metrics) may be.
QUATERNION_NORM_TOLERANCE = 1e-3
_ROUNDING = 4 * np.finfo(np.float64).eps  # a norm this close to 1 is unit already: the quaternion is kept as given


def namespace(*arrays: Array, xp: ModuleType | None = None) -> ModuleType:
    """The array namespace of the arguments: ``xp`` if given, else a non-numpy one (JAX) if any, else numpy."""
    if xp is not None:
        return xp
    for a in arrays:
        get = getattr(a, "__array_namespace__", None)
        if get is not None:
            found = get()
            if found.__name__ != "numpy":
                return found
    return np


def cross(a: Array, b: Array, xp: ModuleType) -> Array:
    """a × b over the last axis (length 3), broadcasting the batch axes (``xp``: numpy or jax.numpy)."""
    return xp.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def _dot(a: Array, b: Array, xp: ModuleType) -> Array:
    """⟨a, b⟩ over the last axis, keeping it (length 1)."""
    return xp.sum(a * b, axis=-1, keepdims=True)


def _safe_norm(v: Array, xp: ModuleType) -> Array:
    """‖v‖ over the last axis, kept; exactly 0 with gradient 0 (not NaN) at v = 0 (double where)."""
    s = _dot(v, v, xp)
    nonzero = s > 0.0
    return xp.where(nonzero, xp.sqrt(xp.where(nonzero, s, 1.0)), 0.0)


def to_wxyz(q: Array, order: QuatOrder, *, xp: ModuleType | None = None) -> Array:
    """Quaternions ``[..., 4]`` stored in ``order`` ("wxyz" or "xyzw") as w, x, y, z."""
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    if order == "wxyz":
        return q
    if order == "xyzw":
        return xp.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)
    raise ValueError(f"unknown quaternion order {order!r}; choose one of {', '.join(QUAT_ORDERS)}")


def from_wxyz(q: Array, order: QuatOrder, *, xp: ModuleType | None = None) -> Array:
    """Quaternions ``[..., 4]`` stored w, x, y, z, in ``order`` ("wxyz" or "xyzw"): the inverse of :func:`to_wxyz`."""
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    if order == "wxyz":
        return q
    if order == "xyzw":
        return xp.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)
    raise ValueError(f"unknown quaternion order {order!r}; choose one of {', '.join(QUAT_ORDERS)}")


def quat_multiply(a: Array, b: Array, *, xp: ModuleType | None = None) -> Array:
    """The Hamilton product a ⊗ b = (a_w b_w − a·b, a_w b + b_w a + a × b); R(a ⊗ b) = R(a) R(b)."""
    xp = namespace(a, b, xp=xp)
    a, b = xp.asarray(a), xp.asarray(b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conjugate(q: Array, *, xp: ModuleType | None = None) -> Array:
    """q* = (w, −v): the inverse of a unit quaternion."""
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    return xp.concatenate([q[..., 0:1], -q[..., 1:4]], axis=-1)


def quat_normalize(q: Array, *, xp: ModuleType | None = None) -> Array:
    """q / ‖q‖ (NaN for q = 0, which is no rotation)."""
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    return q / xp.sqrt(_dot(q, q, xp))


def onto_hemisphere(q: Array, ref: Array, *, xp: ModuleType | None = None) -> Array:
    """±q, whichever has ⟨±q, ref⟩ ≥ 0 (q itself on a tie): the same rotations, on ``ref``'s side.

    Applied sample by sample this can break a demo's continuity where it passes a rotation by
    π away from ``ref``; make a demo :func:`continuous` first and flip it as a whole instead.
    """
    xp = namespace(q, ref, xp=xp)
    q, ref = xp.asarray(q), xp.asarray(ref)
    return xp.where(_dot(q, ref, xp) < 0.0, -q, q)


def continuous(qs: Array, *, xp: ModuleType | None = None) -> Array:
    """A recording ``[..., T, 4]`` with signs flipped so that consecutive samples have ⟨q_t, q_{t−1}⟩ ≥ 0.

    The first sample keeps its sign; sample t is multiplied by c_t = c_{t−1}·sign⟨q_t, q_{t−1}⟩
    (a cumulative product), so a recording whose quaternions jump to −q midway comes out
    continuous. The rotations are unchanged.
    """
    xp = namespace(qs, xp=xp)
    qs = xp.asarray(qs)
    d = xp.sum(qs[..., 1:, :] * qs[..., :-1, :], axis=-1)
    ones = xp.ones_like(qs[..., :, 0])
    step = xp.where(d < 0.0, -ones[..., 1:], ones[..., 1:])
    sign = xp.concatenate([ones[..., :1], xp.cumprod(step, axis=-1)], axis=-1)
    return qs * sign[..., None]


def markley_mean(qs: Array, weights: Array | None = None, *, xp: ModuleType | None = None) -> Array:
    """The rotation average of ``qs`` ``[..., N, 4]`` (Markley, Cheng, Crassidis & Oshman 2007).

    The unit eigenvector of the largest eigenvalue of M = Σ_i w_i q_i q_iᵀ (the q_i normalised
    first; ``weights`` ``[..., N]``, default all 1): the quaternion maximising Σ_i w_i ⟨q, q_i⟩²,
    which is invariant to the sign of every q_i. Returned on the hemisphere w ≥ 0.
    """
    xp = namespace(qs, weights, xp=xp)
    qs = quat_normalize(xp.asarray(qs), xp=xp)
    w = xp.ones_like(qs[..., 0]) if weights is None else xp.asarray(weights)
    m = xp.einsum("...n,...ni,...nj->...ij", w, qs, qs)
    _, vectors = xp.linalg.eigh(m)  # eigenvalues ascending
    mean = vectors[..., :, -1]
    return xp.where(mean[..., 0:1] < 0.0, -mean, mean)


def geodesic_angle(a: Array, b: Array, *, xp: ModuleType | None = None) -> Array:
    """The angle of the rotation between a and b, in radians in [0, π], shape ``[...]``.

    θ = 2 arccos|⟨a, b⟩|, computed as 2 atan2(‖vec(a* ⊗ b)‖, |scal(a* ⊗ b)|): accurate near 0
    (where arccos loses half the digits), symmetric, invariant to the signs of a and b and to
    their norms. Gradient 0 (not NaN) at a = ±b.
    """
    xp = namespace(a, b, xp=xp)
    r = quat_multiply(quat_conjugate(a, xp=xp), b, xp=xp)
    return 2.0 * xp.arctan2(_safe_norm(r[..., 1:4], xp), xp.abs(r[..., 0:1]))[..., 0]


def rotation_angle(q: Array, *, xp: ModuleType | None = None) -> Array:
    """The angle θ ∈ [0, π] of the rotation q, 2 atan2(‖v‖, |w|), shape ``[...]``: its geodesic angle from the identity."""
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    return 2.0 * xp.arctan2(_safe_norm(q[..., 1:4], xp), xp.abs(q[..., 0:1]))[..., 0]


def rotation_vector(q: Array, *, xp: ModuleType | None = None) -> Array:
    """The rotation vector θ n of q (the log map of SO(3)), ``[..., 3]``: θ ∈ [0, π] its angle, n its axis.

    Taken on the hemisphere w ≥ 0 (the same for q and −q): θ n = (θ / ‖v‖) v for q = (w, v), with
    θ = 2 atan2(‖v‖, |w|) (:func:`rotation_angle`) and θ / ‖v‖ → 2 / |w| at v = 0 (exactly zero
    there). Invariant to the norm of q; inverse of the rotation exp(½ θ n) for θ < π.
    """
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    w, v = q[..., 0:1], q[..., 1:4]
    v = xp.where(w < 0.0, -v, v)
    s = _safe_norm(v, xp)
    ratio = 2.0 * xp.arctan2(s, xp.abs(w)) / xp.where(s > 0.0, s, 1.0)
    # Either branch's denominator is 1 where it is not used: no division by zero, no NaN gradient.
    return xp.where(s > 0.0, ratio, 2.0 / xp.where(s > 0.0, 1.0, xp.abs(w))) * v


def relative(q: Array, goal: Array, *, xp: ModuleType | None = None) -> Array:
    """q_rel = goal⁻¹ ⊗ q: q seen from the goal's axes, the identity at the goal (unit quaternions).

    Written out as (g_w q_w + g·u, (g_w u − q_w g) − g × u) for goal = (g_w, g), q = (q_w, u), so
    that at q = ±goal the vector part is exactly zero (each term cancels its twin bit for bit);
    the Hamilton product summed left to right leaves ~1e-17 there, and with the ``l2`` potential
    that is a unit latent speed in an arbitrary direction at the goal instead of rest.
    """
    xp = namespace(q, goal, xp=xp)
    q, goal = xp.asarray(q), xp.asarray(goal)
    gw, g, qw, u = goal[..., 0:1], goal[..., 1:4], q[..., 0:1], q[..., 1:4]
    w = gw * qw + _dot(g, u, xp)
    return xp.concatenate([w, (gw * u - qw * g) - cross(g, u, xp)], axis=-1)


def absolute(q_rel: Array, goal: Array, *, xp: ModuleType | None = None) -> Array:
    """q = goal ⊗ q_rel: the inverse of :func:`relative`."""
    xp = namespace(q_rel, goal, xp=xp)
    return quat_multiply(goal, q_rel, xp=xp)


def gibbs_from_quat(q_rel: Array, *, xp: ModuleType | None = None) -> Array:
    """The Gibbs vector g = v / w = tan(θ/2) n of q_rel = (w, v), ``[..., 3]``.

    Taken on the hemisphere w ≥ 0 (g is the same for q and −q) and invariant to the norm of
    q_rel. |w| is clipped at :data:`GIBBS_W_MIN` = 10⁻¹², so g is finite everywhere: ‖g‖ ≤ 10¹²
    for a unit q_rel, and at exactly θ = π (w = 0) g = ±10¹² n with the sign of the stored v.
    """
    xp = namespace(q_rel, xp=xp)
    q_rel = xp.asarray(q_rel)
    w, v = q_rel[..., 0:1], q_rel[..., 1:4]
    v = xp.where(w < 0.0, -v, v)
    return v / xp.maximum(xp.abs(w), GIBBS_W_MIN)


def quat_from_gibbs(g: Array, *, xp: ModuleType | None = None) -> Array:
    """The unit quaternion (1, g) / √(1 + ‖g‖²) of the Gibbs vector g, on the hemisphere w > 0.

    Computed with g scaled by max(1, max_i |g_i|) so that ‖g‖² cannot overflow; the inverse of
    :func:`gibbs_from_quat` for every rotation by θ < π.
    """
    xp = namespace(g, xp=xp)
    g = xp.asarray(g)
    scale = xp.maximum(xp.max(xp.abs(g), axis=-1, keepdims=True), 1.0)
    w, v = 1.0 / scale, g / scale
    q = xp.concatenate([w, v], axis=-1)
    return q / xp.sqrt(w * w + _dot(v, v, xp))


def gibbs_rate_from_omega(g: Array, omega: Array, frame: Frame = "world", *, xp: ModuleType | None = None) -> Array:
    """ġ from the angular velocity of q_rel = (1, g)/√(1 + ‖g‖²), ``[..., 3]``.

    ``frame="world"`` (sdsef's convention, q̇_rel = ½ ω ⊗ q_rel, ω the world ω in goal axes,
    :func:`omega_in_goal_frame`): ġ = ½ (I − [g]× + g gᵀ) ω = ½ (ω − g × ω + g (g·ω)).
    ``frame="body"`` (q̇_rel = ½ q_rel ⊗ ω): ġ = ½ (I + [g]× + g gᵀ) ω.
    """
    xp = namespace(g, omega, xp=xp)
    g, omega = xp.asarray(g), xp.asarray(omega)
    g_x = cross(g, omega, xp)
    if frame == "world":
        return 0.5 * (omega - g_x + g * _dot(g, omega, xp))
    if frame == "body":
        return 0.5 * (omega + g_x + g * _dot(g, omega, xp))
    raise ValueError(f"unknown frame {frame!r}; choose world or body")


def omega_from_gibbs_rate(g: Array, gdot: Array, frame: Frame = "world", *, xp: ModuleType | None = None) -> Array:
    """The angular velocity of q_rel from ġ: the inverse of :func:`gibbs_rate_from_omega`, ``[..., 3]``.

    ``frame="world"`` (sdsef's convention; the result is the world ω in goal axes, turned into
    world axes by :func:`omega_in_world_frame`): ω = 2 (ġ + g × ġ) / (1 + ‖g‖²).
    ``frame="body"``: ω = 2 (ġ − g × ġ) / (1 + ‖g‖²).
    (I ∓ [g]× + g gᵀ)(I ± [g]×) = (1 + ‖g‖²) I, since [g]×² = g gᵀ − ‖g‖² I and gᵀ[g]× = 0.
    """
    xp = namespace(g, gdot, xp=xp)
    g, gdot = xp.asarray(g), xp.asarray(gdot)
    g_x = cross(g, gdot, xp)
    if frame == "world":
        num = gdot + g_x
    elif frame == "body":
        num = gdot - g_x
    else:
        raise ValueError(f"unknown frame {frame!r}; choose world or body")
    return 2.0 * num / (1.0 + _dot(g, g, xp))


def rotate(q: Array, v: Array, *, xp: ModuleType | None = None) -> Array:
    """R(q) v = q ⊗ (0, v) ⊗ q* for a unit q, ``[..., 3]``: v + w t + u × t with t = 2 u × v, q = (w, u)."""
    xp = namespace(q, v, xp=xp)
    q, v = xp.asarray(q), xp.asarray(v)
    w, u = q[..., 0:1], q[..., 1:4]
    t = 2.0 * cross(u, v, xp)
    return v + w * t + cross(u, t, xp)


def omega_in_goal_frame(omega: Array, goal: Array, *, xp: ModuleType | None = None) -> Array:
    """ω' = R(goal)ᵀ ω: a world-frame ω in the goal's axes, the rate of q_rel = goal⁻¹ ⊗ q (q̇_rel = ½ ω' ⊗ q_rel)."""
    xp = namespace(omega, goal, xp=xp)
    return rotate(quat_conjugate(goal, xp=xp), omega, xp=xp)


def omega_in_world_frame(omega_goal: Array, goal: Array, *, xp: ModuleType | None = None) -> Array:
    """ω = R(goal) ω': the inverse of :func:`omega_in_goal_frame`."""
    xp = namespace(omega_goal, goal, xp=xp)
    return rotate(goal, omega_goal, xp=xp)


def matrix_from_quat(q: Array, *, xp: ModuleType | None = None) -> Array:
    """The rotation matrix R(q), ``[..., 3, 3]``, of a unit q = (w, x, y, z): R v = :func:`rotate` (q, v)."""
    xp = namespace(q, xp=xp)
    q = xp.asarray(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
    return xp.stack([xp.stack(row, axis=-1) for row in rows], axis=-2)


def exp_step(q: Array, omega: Array, dt: Array, *, xp: ModuleType | None = None) -> Array:
    """q ← exp(½ ω dt) ⊗ q, renormalised: a step along the world-frame angular velocity ω.

    exp(½ ω dt) = (cos a, (sin a / a) ½ dt ω) with a = ½ ‖ω‖ dt, the exact exponential of the
    pure quaternion (a rotation by ‖ω‖ dt about ω/‖ω‖, so constant ω integrates exactly); for
    a² < 10⁻⁸ cos a and sin a / a are their Taylor series in a², so ω → 0 is exact and its
    gradient finite. ``dt``: a float or an array ``[...]`` broadcasting with the batch axes.
    """
    xp = namespace(q, omega, dt, xp=xp)
    q, omega = xp.asarray(q), xp.asarray(omega)
    # A Python dt stays a Python float: a 0-d float64 array would promote float32 inputs.
    half_dt = 0.5 * float(dt) if isinstance(dt, int | float) else 0.5 * xp.asarray(dt)[..., None]
    h = half_dt * omega
    s = _dot(h, h, xp)  # a²
    big = s > SMALL_ANGLE2
    a = xp.sqrt(xp.where(big, s, 1.0))
    cos_a = xp.where(big, xp.cos(a), 1.0 - s / 2.0 + s * s / 24.0)
    sinc_a = xp.where(big, xp.sin(a) / a, 1.0 - s / 6.0 + s * s / 120.0)
    dq = xp.concatenate([cos_a, sinc_a * h], axis=-1)
    return quat_normalize(quat_multiply(dq, q, xp=xp), xp=xp)


def unit_quaternion(q, what: str) -> tuple[float, float, float, float]:
    """``q`` as four floats of unit norm; ConfigError unless 4 finite numbers of norm within 1e-3 of 1.

    It is normalised unless its norm is 1 to rounding already (then it is kept bit for bit,
    so that a goal handed in comes back as it was: with the ``l2`` potential an ulp matters).
    """
    values = real_array(q, what, ConfigError)
    if values.shape != (4,):
        raise ConfigError(f"{what} has shape {values.shape}; a quaternion (w, x, y, z) has (4,)")
    norm = float(np.linalg.norm(values))
    if not (np.all(np.isfinite(values)) and abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE):
        raise ConfigError(f"{what} must be a unit quaternion (norm within 1e-3 of 1), got {values.tolist()}")
    if abs(norm - 1.0) > _ROUNDING:
        values = values / norm
    w, x, y, z = values.tolist()
    return w, x, y, z
