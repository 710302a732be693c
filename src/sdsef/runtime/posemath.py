"""The pose runtime's arithmetic: its input checks and one pose on Python floats (numpy only).

One pose is evaluated on Python floats, the formulas of :mod:`sdsef.core.rotations` and
:mod:`sdsef.core.posechart` written out term for term (the same products in the same order, so the
single-state path agrees with the batch path to rounding): a few µs where numpy's per-call
overhead on arrays of three or four numbers would cost tens.

A chart record names its one-state functions (:attr:`sdsef.core.charts.Chart.one_state`; the core
does not import the runtime); :func:`one_state` resolves the names against
:data:`ONE_STATE_FUNCTIONS`, the one place they are looked up.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sdsef.core import rotations
from sdsef.core.arrays import real_array
from sdsef.core.charts import Chart
from sdsef.core.errors import ConfigError
from sdsef.core.rotations import QUATERNION_NORM_TOLERANCE, SMALL_ANGLE2, unit_quaternion

__all__ = [
    "ONE_STATE_FUNCTIONS",
    "QUATERNION_NORM_TOLERANCE",
    "ChartOne",
    "Limits",
    "OmegaOne",
    "Quat",
    "as_poses",
    "chart_one",
    "clamp_batch",
    "clamp_one",
    "exp_step_one",
    "omega_one",
    "one_state",
    "unit_quaternion",
]


Quat = tuple[float, float, float, float]
Limits = tuple[float | None, float | None]
ChartOne = Callable[[list[float], list[float], Quat], list[float]]  # (p, q, q*) -> z
OmegaOne = Callable[[list[float], list[float], Quat], list[float]]  # (r, ṙ, q*) -> ω, world frame


# -- checks -------------------------------------------------------------------------


def as_poses(p, q) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(p, q, single)`` as float64: one pose ``[3]``, ``[4]`` or a batch ``[B, 3]``, ``[B, 4]``; ValueError otherwise.

    Every number must be real (not complex, bool or text: :func:`~sdsef.runtime.checks.real_array`)
    and finite, and every quaternion of unit norm within 1e-3 (a sensor's
    NaN or a zeroed quaternion must stop a control loop, not become a command).
    """
    p, q = real_array(p, "a position"), real_array(q, "a quaternion")
    if p.shape == (3,) and q.shape == (4,):
        values = p.tolist() + q.tolist()
        if not all(map(math.isfinite, values)):
            raise ValueError(f"the pose {values[:3]}, {values[3:]} is not finite (NaN or inf)")
        norm = math.sqrt(sum(v * v for v in values[3:]))
        if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:
            raise ValueError(f"the quaternion {values[3:]} is not of unit norm (within 1e-3): norm {norm:.6g}")
        return p, q, True
    if p.ndim == 2 and q.ndim == 2 and p.shape[1] == 3 and q.shape[1] == 4 and len(p) == len(q):
        bad = ~(np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1))
        if bad.any():
            row = int(np.argmax(bad))
            raise ValueError(f"pose {row} of the batch, {p[row].tolist()}, {q[row].tolist()}, is not finite")
        off = np.abs(np.linalg.norm(q, axis=1) - 1.0) > QUATERNION_NORM_TOLERANCE
        if off.any():
            row = int(np.argmax(off))
            raise ValueError(f"quaternion {row} of the batch, {q[row].tolist()}, is not of unit norm (within 1e-3)")
        return p, q, False
    raise ValueError(
        f"expected a pose (position (3,), quaternion (4,)) or a batch ((B, 3), (B, 4)), got shapes {p.shape}, {q.shape}"
    )


# -- speed limits -------------------------------------------------------------------------


def clamp_one(v: list[float], omega: list[float], limits: Limits) -> tuple[list[float], list[float]]:
    """``(v, ω)`` times c = min(1, v_max / ‖v‖, ω_max / ‖ω‖): one positive factor for both."""
    c = 1.0
    for vector, limit in zip((v, omega), limits):
        if limit is not None:
            norm = math.sqrt(sum(x * x for x in vector))
            if norm > limit:
                c = min(c, limit / norm)
    if c == 1.0:
        return v, omega
    return [c * x for x in v], [c * x for x in omega]


def clamp_batch(v: np.ndarray, omega: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """:func:`clamp_one` for ``[B, 3]`` rows."""
    c = np.ones((len(v), 1))
    for vector, limit in zip((v, omega), limits):
        if limit is not None:
            norm = np.linalg.norm(vector, axis=1, keepdims=True)
            c = np.minimum(c, np.where(norm > limit, limit / np.where(norm > limit, norm, 1.0), 1.0))
    return c * v, c * omega


# -- one pose on Python floats (the formulas of sdsef.core.rotations, term for term) -----------


def chart_one(p: list[float], q: list[float], goal: Quat) -> list[float]:
    """z = (p, r) with r = stretch(gibbs(goal⁻¹ ⊗ q)): :func:`sdsef.core.rotations.relative`, ``gibbs_from_quat``,
    then :func:`sdsef.core.posechart.stretch` (r = asinh(‖g‖) g / ‖g‖).

    The relative rotation is (g_w q_w + g·u, (g_w u − q_w g) − g × u), written so that at
    q = ±goal its vector part is exactly zero (so is the C export's): with the ``l2``
    potential an ulp there would be a unit latent speed at the goal.
    """
    gw, gx, gy, gz = goal
    qw, ux, uy, uz = q
    w = gw * qw + (gx * ux + gy * uy + gz * uz)
    x = (gw * ux - qw * gx) - (gy * uz - gz * uy)
    y = (gw * uy - qw * gy) - (gz * ux - gx * uz)
    z = (gw * uz - qw * gz) - (gx * uy - gy * ux)
    if w < 0.0:
        x, y, z = -x, -y, -z
    d = max(abs(w), rotations.GIBBS_W_MIN)
    gx, gy, gz = x / d, y / d, z / d
    s = gx * gx + gy * gy + gz * gz
    if s > rotations.SMALL_ANGLE2:
        norm = math.sqrt(s)
        c = math.asinh(norm) / norm
    else:
        c = 1.0 - s / 6.0 + 3.0 * s * s / 40.0
    return [*p, c * gx, c * gy, c * gz]


def omega_one(r: list[float], rdot: list[float], goal: Quat) -> list[float]:
    """ω = R(goal) ω', ω' = 2 sech ρ (a ṙ + b r (r·ṙ)) + 2 a² r × ṙ, world frame (:func:`sdsef.core.posechart.pose_velocity`)."""
    rx, ry, rz = r
    dx, dy, dz = rdot
    s = rx * rx + ry * ry + rz * rz
    if s > rotations.SMALL_ANGLE2:
        rho = math.sqrt(s)
        a = math.tanh(rho) / rho
        b, sech = (1.0 - a) / s, 1.0 / math.cosh(rho)
    else:
        a, b = 1.0 - s / 3.0 + 2.0 * s * s / 15.0, 1.0 / 3.0 - 2.0 * s / 15.0 + 17.0 * s * s / 315.0
        sech = 1.0 - s / 2.0 + 5.0 * s * s / 24.0
    radial = b * (rx * dx + ry * dy + rz * dz)
    a2 = a * a
    vx = 2.0 * (sech * (a * dx + radial * rx) + a2 * (ry * dz - rz * dy))
    vy = 2.0 * (sech * (a * dy + radial * ry) + a2 * (rz * dx - rx * dz))
    vz = 2.0 * (sech * (a * dz + radial * rz) + a2 * (rx * dy - ry * dx))
    # R(goal) v = v + w t + u × t with t = 2 u × v (:func:`sdsef.core.rotations.rotate`)
    w, ux, uy, uz = goal
    tx, ty, tz = 2.0 * (uy * vz - uz * vy), 2.0 * (uz * vx - ux * vz), 2.0 * (ux * vy - uy * vx)
    return [
        vx + w * tx + (uy * tz - uz * ty),
        vy + w * ty + (uz * tx - ux * tz),
        vz + w * tz + (ux * ty - uy * tx),
    ]


def exp_step_one(q: list[float], omega: list[float], dt: float) -> list[float]:
    """exp(½ ω dt) ⊗ q, renormalised (:func:`sdsef.core.rotations.exp_step`)."""
    half_dt = 0.5 * dt
    hx, hy, hz = half_dt * omega[0], half_dt * omega[1], half_dt * omega[2]
    s = hx * hx + hy * hy + hz * hz
    if s > SMALL_ANGLE2:
        a = math.sqrt(s)
        cos_a, sinc_a = math.cos(a), math.sin(a) / a
    else:
        cos_a, sinc_a = 1.0 - s / 2.0 + s * s / 24.0, 1.0 - s / 6.0 + s * s / 120.0
    aw, ax, ay, az = cos_a, sinc_a * hx, sinc_a * hy, sinc_a * hz
    bw, bx, by, bz = q
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return [w / n, x / n, y / n, z / n]


#: The one-state functions a chart record may name, by name.
ONE_STATE_FUNCTIONS: dict[str, ChartOne | OmegaOne] = {"chart_one": chart_one, "omega_one": omega_one}


def one_state(chart: Chart) -> tuple[ChartOne, OmegaOne]:
    """``(to_chart, omega)`` on Python floats of the pose chart ``chart``: the functions its record names."""
    names = chart.one_state if isinstance(chart, Chart) else None
    if names is None or chart.kind != "pose":
        raise ConfigError(f"expected a pose chart with a one-state form (sdsef.core.charts), got {chart!r}")
    return ONE_STATE_FUNCTIONS[names.to_chart], ONE_STATE_FUNCTIONS[names.pose_velocity]
