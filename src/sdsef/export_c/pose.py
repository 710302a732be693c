"""The C functions of a pose skill: the chart of :mod:`sdsef.core.posechart` around ``<name>_velocity``.

The ``asinh_gibbs`` chart's record (:data:`sdsef.core.charts.ASINH_GIBBS`) names its emitter,
``"pose_functions"``, a key of :data:`EMITTERS`.

A pose model is a 6-D field on z = (p, r), r = asinh(‖g‖) g/‖g‖ the stretched Gibbs vector g of
q*⁻¹ ⊗ q (docs/design/pose.md). In C::

    int <name>_pose_velocity(const double p[3], const double q[4], double v[3], double w[3]);
    int <name>_pose_step(double p[3], double q[4], double dt);  /* in place */

``q`` is (w, x, y, z) of unit norm within 10⁻³, the rule of the numpy runtime
(:data:`sdsef.core.rotations.QUATERNION_NORM_TOLERANCE`): a zeroed or corrupted sensor quaternion
returns ``<NAME>_ERR_QUATERNION`` rather than a command (g itself would not notice the norm);
``w`` is the world-frame angular velocity (q̇ = ½ ω ⊗ q). ``<name>_pose_velocity`` computes
z = (p, r), ż = f(z) with ``<name>_velocity``, then v = ṗ and ω = R(q*) ω' with
ω' = 2 sech ρ (a ṙ + b r (r·ṙ)) + 2 a² r × ṙ, ρ = ‖r‖, a = tanh ρ / ρ, b = (1 − a) / ρ²;
``<name>_pose_step`` takes p ← p + v dt and q ← exp(½ ω dt) ⊗ q, renormalised. Both follow
:mod:`sdsef.core.rotations` operation for operation (the hemisphere, |w| clipped at 10⁻¹², the
Taylor branches below 10⁻⁸ for (½ ‖ω‖ dt)², ‖g‖² and ρ²) and return the codes of
``<name>_velocity`` (the step also ``<NAME>_ERR_DT`` for a dt that is not finite and > 0, after
checking p and q, as :meth:`sdsef.runtime.RuntimePosePolicy.step` does); on an error v and ω are
zero and the step leaves p and q unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from sdsef.core.rotations import GIBBS_W_MIN, QUATERNION_NORM_TOLERANCE, SMALL_ANGLE2
from sdsef.export_c.header import error_defines
from sdsef.export_c.literals import number

__all__ = ["EMITTERS", "pose_functions", "pose_prototypes"]


def pose_prototypes(p: str) -> str:
    """The declarations ``<name>_model.h`` gets for a pose model."""
    P = p.upper()
    return f"""
{error_defines(P, "QUATERNION")}
/* Pose skill: p (3), q = (w, x, y, z) of unit norm; v (3) and the world-frame angular velocity
   w (3), q' = w q / 2. Returns 0, or {P}_ERR_NONFINITE (p or q), {P}_ERR_QUATERNION or
   {P}_ERR_OVERFLOW, with v and w all zeros. */
int {p}_pose_velocity(const double *p, const double *q, double *v, double *w);
/* p += v dt, q = exp(w dt / 2) q renormalised, in place, dt > 0. Returns 0, or the codes of
   {p}_pose_velocity, {P}_ERR_DT (checked after p and q) or {P}_ERR_OVERFLOW (the new pose is not
   finite); p and q unchanged on an error. */
int {p}_pose_step(double *p, double *q, double dt);
"""


def pose_functions(p: str, P: str, goal_quaternion: Sequence[float]) -> str:
    """The C source of the pose functions for the goal orientation ``goal_quaternion`` (w, x, y, z)."""
    g = ", ".join(number(float(c)) for c in goal_quaternion)
    return f"""
/* -- pose skill (sdsef.core.posechart) -- */
static const double {P}_GOAL_Q[4] = {{{g}}};

static void {p}_quat_mul(const double *a, const double *b, double *out)
{{
    /* term for term as sdsef.core.rotations.quat_multiply */
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}}

static void {p}_cross(const double *a, const double *b, double *out)
{{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}}

{_check(p, P)}
{_velocity(p, P)}
{_step(p, P)}"""


def _velocity(p: str, P: str) -> str:
    return f"""int {p}_pose_velocity(const double *p, const double *q, double *v, double *w)
{{
    const double *goal = {P}_GOAL_Q;
    double rel[4], gu[3], z[6], zd[6], num[3], ug[3], t[3], ut[3], rw, n2, c, a, b, sech, radial;
    int i, rc;
    for (i = 0; i < 3; ++i) v[i] = w[i] = 0.0;
    if ((rc = {p}_pose_check_(p, q)) != 0) return rc;
    /* q*^-1 (x) q as sdsef.core.rotations.relative: exactly the identity at q = +-q* */
    {p}_cross(goal + 1, q + 1, gu);
    rel[0] = goal[0] * q[0] + (goal[1] * q[1] + goal[2] * q[2] + goal[3] * q[3]);
    for (i = 0; i < 3; ++i) rel[1 + i] = (goal[0] * q[1 + i] - q[0] * goal[1 + i]) - gu[i];
    rw = fabs(rel[0]) > {number(GIBBS_W_MIN)} ? fabs(rel[0]) : {number(GIBBS_W_MIN)};
    for (i = 0; i < 3; ++i) {{
        z[i] = p[i];
        z[3 + i] = (rel[0] < 0.0 ? -rel[1 + i] : rel[1 + i]) / rw; /* g, on the hemisphere w >= 0 */
    }}
    /* r = asinh(|g|) g / |g| (sdsef.core.posechart.stretch) */
    n2 = z[3] * z[3] + z[4] * z[4] + z[5] * z[5];
    c = n2 > {number(SMALL_ANGLE2)} ? asinh(sqrt(n2)) / sqrt(n2) : 1.0 - n2 / 6.0 + 3.0 * n2 * n2 / 40.0;
    for (i = 3; i < 6; ++i) z[i] *= c;
    if ((rc = {p}_velocity(z, zd)) != 0) return rc;
    /* w in goal axes: 2 sech(rho) (a rdot + b r (r . rdot)) + 2 a^2 r x rdot, rho = |r| (sdsef.core.posechart) */
    n2 = z[3] * z[3] + z[4] * z[4] + z[5] * z[5];
    if (n2 > {number(SMALL_ANGLE2)}) {{
        a = tanh(sqrt(n2)) / sqrt(n2);
        b = (1.0 - a) / n2;
        sech = 1.0 / cosh(sqrt(n2));
    }} else {{ /* Taylor series */
        a = 1.0 - n2 / 3.0 + 2.0 * n2 * n2 / 15.0;
        b = 1.0 / 3.0 - 2.0 * n2 / 15.0 + 17.0 * n2 * n2 / 315.0;
        sech = 1.0 - n2 / 2.0 + 5.0 * n2 * n2 / 24.0;
    }}
    radial = b * (z[3] * zd[3] + z[4] * zd[4] + z[5] * zd[5]);
    {p}_cross(z + 3, zd + 3, num);
    for (i = 0; i < 3; ++i) num[i] = 2.0 * (sech * (a * zd[3 + i] + radial * z[3 + i]) + a * a * num[i]);
    /* R(q*) w: w + q*_w t + u x t with t = 2 u x w, u the vector part of q* */
    {p}_cross(goal + 1, num, ug);
    for (i = 0; i < 3; ++i) t[i] = 2.0 * ug[i];
    {p}_cross(goal + 1, t, ut);
    for (i = 0; i < 3; ++i) {{
        v[i] = zd[i];
        w[i] = num[i] + goal[0] * t[i] + ut[i];
    }}
    return 0;
}}
"""


def _check(p: str, P: str) -> str:
    """The pose functions' argument check, in the order of :func:`sdsef.runtime.posemath.as_poses`."""
    return f"""static int {p}_pose_check_(const double *p, const double *q)
{{
    double n;
    int i;
    for (i = 0; i < 3; ++i)
        if (!isfinite(p[i])) return {P}_ERR_NONFINITE;
    for (i = 0; i < 4; ++i)
        if (!isfinite(q[i])) return {P}_ERR_NONFINITE;
    n = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (!(fabs(n - 1.0) <= {number(QUATERNION_NORM_TOLERANCE)})) return {P}_ERR_QUATERNION;
    return 0;
}}
"""


def _step(p: str, P: str) -> str:
    return f"""int {p}_pose_step(double *p, double *q, double dt)
{{
    double v[3], w[3], h[3], dq[4], out[4], pn[3], s, a, c, sc, n;
    int i, rc;
    if ((rc = {p}_pose_check_(p, q)) != 0) return rc;
    if (!(dt > 0.0) || !isfinite(dt)) return {P}_ERR_DT; /* 0, negative, NaN, inf */
    if ((rc = {p}_pose_velocity(p, q, v, w)) != 0) return rc;
    for (i = 0; i < 3; ++i) h[i] = 0.5 * dt * w[i];
    s = h[0] * h[0] + h[1] * h[1] + h[2] * h[2];
    if (s > {number(SMALL_ANGLE2)}) {{
        a = sqrt(s);
        c = cos(a);
        sc = sin(a) / a;
    }} else {{ /* Taylor series: exact at w = 0 */
        c = 1.0 - s / 2.0 + s * s / 24.0;
        sc = 1.0 - s / 6.0 + s * s / 120.0;
    }}
    dq[0] = c;
    for (i = 0; i < 3; ++i) dq[1 + i] = sc * h[i];
    {p}_quat_mul(dq, q, out);
    n = sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2] + out[3] * out[3]);
    for (i = 0; i < 3; ++i) pn[i] = p[i] + dt * v[i];
    if (!isfinite(n) || !(n > 0.0) || !isfinite(pn[0]) || !isfinite(pn[1]) || !isfinite(pn[2]))
        return {P}_ERR_OVERFLOW;
    for (i = 0; i < 3; ++i) p[i] = pn[i];
    for (i = 0; i < 4; ++i) q[i] = out[i] / n;
    return 0;
}}
"""


#: The C emitters a chart record may name (:attr:`sdsef.core.charts.Chart.c_emitter`):
#: ``(prototypes(name), functions(name, NAME, goal_quaternion))``.
EMITTERS: dict[str, tuple[Callable[[str], str], Callable[[str, str, Sequence[float]], str]]] = {
    "pose_functions": (pose_prototypes, pose_functions),
}
