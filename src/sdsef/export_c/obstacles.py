"""The C functions of the modulated field: obstacles passed at run time, as an array of structs.

Every export gets them (:func:`sdsef.export_c.export_c`)::

    typedef struct {
        int kind;                               /* <NAME>_SPHERE, <NAME>_ELLIPSOID, <NAME>_ROUNDED_BOX */
        double center[<NAME>_DIM];
        double size[<NAME>_DIM];                /* sphere: size[0] = radius; semi-axes; half-extents */
        double rounding;                        /* rounded box: the corner radius */
        double rotation[<NAME>_DIM * <NAME>_DIM]; /* row-major; columns: the obstacle's axes */
        double velocity[<NAME>_DIM];            /* data units / s */
    } <name>_obstacle;

    void <name>_obstacle_init(<name>_obstacle *o, int kind);   /* zeros, identity rotation */
    int  <name>_velocity_obstacles(const double *x, const <name>_obstacle *obs, int n_obs, double *xdot);
    int  <name>_step_obstacles(double *x, const <name>_obstacle *obs, int n_obs, double dt);      /* Euler */
    int  <name>_step_rk4_obstacles(double *x, const <name>_obstacle *obs, int n_obs, double dt);  /* RK4 */

They compute what :mod:`sdsef.runtime.avoidance` computes, operation for operation (the
rounded box's gauge sorts its breakpoints with a stable insertion sort, as numpy's stable
argsort orders them), on top of ``<name>_velocity``: the same field to ~1e-15 relative
beyond the plain field's own agreement. Each call checks its obstacles — a known kind,
finite values, sizes > 0, 0 < rounding ≤ the smallest half-extent, a rotation orthogonal to
``ROTATION_TOLERANCE`` (the sphere's is ignored), at most ``<NAME>_MAX_OBSTACLES``, none
containing the goal — and returns ``<NAME>_ERR_OBSTACLE`` otherwise. The steps refuse a state
inside (or on) an obstacle with ``<NAME>_ERR_INSIDE`` and halve their length (up to
``MAX_HALVINGS`` times, else x stays) until the new state is outside every obstacle where it
then is (the obstacles move with their velocity during the step): x never enters one.
:func:`obstacle_struct` and :func:`c_obstacles` give the struct and arrays of it for ctypes.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from functools import cache

import numpy as np

from sdsef.export_c.header import error_defines
from sdsef.export_c.literals import number
from sdsef.runtime.avoidance import GAMMA_FLOOR
from sdsef.runtime.obstacles import ROTATION_TOLERANCE, Ellipsoid, Obstacle, RoundedBox, Sphere
from sdsef.runtime.stepping import MAX_HALVINGS

__all__ = ["KINDS", "MAX_OBSTACLES", "c_obstacles", "obstacle_functions", "obstacle_prototypes", "obstacle_struct"]

KINDS = {Sphere: 1, Ellipsoid: 2, RoundedBox: 3}
MAX_OBSTACLES = 64  # per call of the C functions (their weights live on the stack)


@cache
def obstacle_struct(n_dim: int) -> type[ctypes.Structure]:
    """The ctypes mirror of ``<name>_obstacle`` for an ``n_dim``-D model."""
    vec = ctypes.c_double * n_dim
    fields = [
        ("kind", ctypes.c_int),
        ("center", vec),
        ("size", vec),
        ("rounding", ctypes.c_double),
        ("rotation", ctypes.c_double * (n_dim * n_dim)),
        ("velocity", vec),
    ]
    return type(f"Obstacle{n_dim}", (ctypes.Structure,), {"_fields_": fields})


def c_obstacles(obstacles: Sequence[Obstacle], n_dim: int) -> ctypes.Array:
    """``obstacles`` as a ctypes array of :func:`obstacle_struct`, to pass as ``obs`` (with ``n_obs = len``)."""
    struct = obstacle_struct(n_dim)
    out = (struct * len(obstacles))()
    for o, ob in zip(out, obstacles):
        size = np.zeros(n_dim)
        if isinstance(ob, Sphere):
            size[0] = ob.radius
        elif isinstance(ob, Ellipsoid):
            size[:] = ob.axes
        elif isinstance(ob, RoundedBox):
            size[:], o.rounding = ob.half_extents, ob.rounding
        o.kind = KINDS[type(ob)]
        o.center[:], o.size[:], o.velocity[:] = ob.center.tolist(), size.tolist(), ob.velocity.tolist()
        o.rotation[:] = np.asarray(ob.rotation, dtype=np.float64).ravel().tolist()
    return out


def obstacle_prototypes(p: str) -> str:
    """The declarations ``<name>_model.h`` gets: constants, the struct, the functions."""
    P = p.upper()
    return f"""
/* Obstacles passed at run time (docs/design/obstacles.md): xdot = sum_k w_k [M_k(x)(f(x) - v_k) + v_k],
   M_k = E D E^-1 with D = diag(1 - 1/Gamma_k, 1 + 1/Gamma_k, ...) along the reference direction
   x - c_k and the tangent plane; on each boundary the normal velocity is the obstacle's own. */
#define {P}_SPHERE 1
#define {P}_ELLIPSOID 2
#define {P}_ROUNDED_BOX 3
#define {P}_MAX_OBSTACLES {MAX_OBSTACLES}
{error_defines(P, "OBSTACLE", "INSIDE")}
typedef struct {{
    int kind;                             /* {P}_SPHERE, {P}_ELLIPSOID or {P}_ROUNDED_BOX */
    double center[{P}_DIM];               /* data units */
    double size[{P}_DIM];                 /* sphere: size[0] = radius; ellipsoid: semi-axes; box: half-extents */
    double rounding;                      /* box: corner radius, 0 < rounding <= min half-extent */
    double rotation[{P}_DIM * {P}_DIM];   /* row-major, orthogonal; its columns are the obstacle's axes */
    double velocity[{P}_DIM];             /* data units / s */
}} {p}_obstacle;

/* Sets *o to a {P}_DIM-D obstacle of that kind at the origin: sizes 0, identity rotation, at rest. */
void {p}_obstacle_init({p}_obstacle *o, int kind);

/* xdot = the field modulated around the n_obs obstacles (0 <= n_obs <= {P}_MAX_OBSTACLES).
   Returns 0, the codes of {p}_velocity, or {P}_ERR_OBSTACLE, with xdot all zeros on an error. */
int {p}_velocity_obstacles(const double *x, const {p}_obstacle *obs, int n_obs, double *xdot);

/* One Euler / RK4 step of the modulated field, in place, halved until x ends outside every
   obstacle (each moved by its velocity over the step), dt > 0. Returns 0, an error code of
   {p}_velocity_obstacles, {P}_ERR_DT (checked after x) or {P}_ERR_INSIDE (x inside or on an
   obstacle); x unchanged on an error. */
int {p}_step_obstacles(double *x, const {p}_obstacle *obs, int n_obs, double dt);
int {p}_step_rk4_obstacles(double *x, const {p}_obstacle *obs, int n_obs, double dt);
"""


def obstacle_functions(p: str, vmax: float | None) -> str:
    """The C source of the obstacle functions (``vmax``: the policy's speed limit, or None)."""
    return "\n".join(
        ["\n/* -- obstacles (sdsef.export_c.obstacles) -- */", _gauges(p), _checks(p), _modulate(p, vmax), _steps(p)]
    )


def _gauges(p: str) -> str:
    return _box_gauge(p) + "\n" + _gauge(p)


def _box_gauge(p: str) -> str:
    P = p.upper()
    return f"""static double {p}_box_gauge_(const double *y, const double *h, double rho, double *gl)
{{
    /* lambda with |max(|y| - lambda (h - rho), 0)| = lambda rho (sdsef.runtime.obstacles.rounded_box_gauge) */
    double u[{P}_DIM], c[{P}_DIM], beta[{P}_DIM], S = 0.0, B = 0.0, C = 0.0, best = INFINITY, lam = 0.0, s;
    int order[{P}_DIM], i, k, m;
    for (i = 0; i < {P}_DIM; ++i) {{
        u[i] = fabs(y[i]);
        c[i] = h[i] - rho > 0.0 ? h[i] - rho : 0.0;
        beta[i] = c[i] > 0.0 ? u[i] / c[i] : (u[i] > 0.0 ? INFINITY : 0.0);
        order[i] = i;
    }}
    for (i = 1; i < {P}_DIM; ++i) {{ /* stable sort, largest breakpoint first */
        m = order[i];
        for (k = i; k > 0 && beta[order[k - 1]] < beta[m]; --k) order[k] = order[k - 1];
        order[k] = m;
    }}
    for (k = 0; k < {P}_DIM; ++k) {{
        const int j = order[k];
        const double lower = k + 1 < {P}_DIM ? beta[order[k + 1]] : 0.0;
        double A, den, cand, viol;
        S += c[j] * c[j];
        B += u[j] * c[j];
        C += u[j] * u[j];
        A = S - rho * rho;
        s = B * B - A * C;
        den = B + sqrt(s > 0.0 ? s : 0.0);
        cand = den > 0.0 ? C / den : INFINITY;
        viol = (lower - cand > 0.0 ? lower - cand : 0.0) + (cand > beta[j] ? cand - beta[j] : 0.0);
        if (!isfinite(cand)) viol = INFINITY;
        if (viol < best) {{
            best = viol;
            lam = cand;
        }}
    }}
    if (C == 0.0) lam = 0.0;
    s = 0.0;
    for (i = 0; i < {P}_DIM; ++i) {{
        const double mi = u[i] - lam * c[i] > 0.0 ? u[i] - lam * c[i] : 0.0;
        gl[i] = mi;
        s += mi * c[i];
    }}
    s += lam * (rho * rho);
    for (i = 0; i < {P}_DIM; ++i) gl[i] = s > 0.0 ? (y[i] > 0.0 ? gl[i] : (y[i] < 0.0 ? -gl[i] : 0.0)) / s : 0.0;
    return lam;
}}
"""


def _gauge(p: str) -> str:
    P = p.upper()
    return f"""/* Gamma of o at x, the obstacle moved by t * velocity; g = grad Gamma and d = x - centre (world frame). */
static double {p}_gauge_(const {p}_obstacle *o, const double *x, double t, double *g, double *d)
{{
    double y[{P}_DIM], z[{P}_DIM], gl[{P}_DIM], gamma, s = 0.0;
    int i, j;
    for (i = 0; i < {P}_DIM; ++i) d[i] = x[i] - (o->center[i] + t * o->velocity[i]);
    if (o->kind == {P}_SPHERE) {{
        for (i = 0; i < {P}_DIM; ++i) s += d[i] * d[i];
        s = sqrt(s);
        for (i = 0; i < {P}_DIM; ++i) g[i] = s * o->size[0] > 0.0 ? d[i] / (s * o->size[0]) : 0.0;
        return s / o->size[0];
    }}
    for (j = 0; j < {P}_DIM; ++j) {{ /* y = R^T d */
        y[j] = 0.0;
        for (i = 0; i < {P}_DIM; ++i) y[j] += d[i] * o->rotation[i * {P}_DIM + j];
    }}
    if (o->kind == {P}_ELLIPSOID) {{
        for (i = 0; i < {P}_DIM; ++i) {{
            z[i] = y[i] / o->size[i];
            s += z[i] * z[i];
        }}
        gamma = sqrt(s);
        for (i = 0; i < {P}_DIM; ++i) gl[i] = gamma * o->size[i] > 0.0 ? z[i] / (gamma * o->size[i]) : 0.0;
    }} else {{
        gamma = {p}_box_gauge_(y, o->size, o->rounding, gl);
    }}
    for (i = 0; i < {P}_DIM; ++i) {{ /* g = R gl */
        g[i] = 0.0;
        for (j = 0; j < {P}_DIM; ++j) g[i] += gl[j] * o->rotation[i * {P}_DIM + j];
    }}
    return gamma;
}}
"""


def _checks(p: str) -> str:
    P = p.upper()
    return f"""void {p}_obstacle_init({p}_obstacle *o, int kind)
{{
    int i;
    o->kind = kind;
    o->rounding = 0.0;
    for (i = 0; i < {P}_DIM; ++i) o->center[i] = o->size[i] = o->velocity[i] = 0.0;
    for (i = 0; i < {P}_DIM * {P}_DIM; ++i) o->rotation[i] = i % ({P}_DIM + 1) == 0 ? 1.0 : 0.0;
}}

static int {p}_obstacle_ok_(const {p}_obstacle *o)
{{
    double g[{P}_DIM], d[{P}_DIM], smallest = INFINITY;
    int i, j, k, n_size = o->kind == {P}_SPHERE ? 1 : {P}_DIM;
    if (o->kind < {P}_SPHERE || o->kind > {P}_ROUNDED_BOX) return 0;
    if (!{p}_finite_(o->center) || !{p}_finite_(o->velocity)) return 0;
    for (i = 0; i < n_size; ++i) {{
        if (!(o->size[i] > 0.0) || !isfinite(o->size[i])) return 0;
        if (o->size[i] < smallest) smallest = o->size[i];
    }}
    if (o->kind == {P}_ROUNDED_BOX && !(o->rounding > 0.0 && o->rounding <= smallest)) return 0;
    if (o->kind != {P}_SPHERE) {{
        for (j = 0; j < {P}_DIM; ++j)
            for (k = 0; k < {P}_DIM; ++k) {{
                double s = 0.0;
                for (i = 0; i < {P}_DIM; ++i) s += o->rotation[i * {P}_DIM + j] * o->rotation[i * {P}_DIM + k];
                if (!(fabs(s - (j == k ? 1.0 : 0.0)) <= {number(ROTATION_TOLERANCE)})) return 0;
            }}
    }}
    return {p}_gauge_(o, {p}_goal, 0.0, g, d) > 1.0; /* the goal outside */
}}

static int {p}_obstacles_ok_(const {p}_obstacle *obs, int n_obs)
{{
    int k;
    if (n_obs < 0 || n_obs > {P}_MAX_OBSTACLES || (n_obs > 0 && obs == 0)) return 0;
    for (k = 0; k < n_obs; ++k)
        if (!{p}_obstacle_ok_(&obs[k])) return 0;
    return 1;
}}

/* Whether x is outside every obstacle, each moved by t * velocity. */
static int {p}_outside_(const double *x, double t, const {p}_obstacle *obs, int n_obs)
{{
    double g[{P}_DIM], d[{P}_DIM];
    int k;
    for (k = 0; k < n_obs; ++k)
        if (!({p}_gauge_(&obs[k], x, t, g, d) > 1.0)) return 0;
    return 1;
}}
"""


def _modulate(p: str, vmax: float | None) -> str:
    P = p.upper()
    clamp = ""
    if vmax is not None:
        clamp = f"""    s = 0.0;
    for (i = 0; i < {P}_DIM; ++i) s += u[i] * u[i];
    s = sqrt(s);
    if (s > {number(vmax)}) {{
        const double f = {number(vmax)} / s;
        for (i = 0; i < {P}_DIM; ++i) u[i] *= f;
    }}
"""
    return f"""/* xdot = sum_k w_k [M_k (f - v_k) + v_k] at x, the obstacles moved by t * velocity (sdsef.runtime.avoidance). */
static void {p}_modulate_(const double *x, double t, const {p}_obstacle *obs, int n_obs, const double *f, double *xdot)
{{
    double dist[{P}_MAX_OBSTACLES], g[{P}_DIM], d[{P}_DIM], rel[{P}_DIM], u[{P}_DIM], vs[{P}_DIM];
    double dmin = INFINITY, wsum = 0.0, s;
    int i, k;
    for (k = 0; k < n_obs; ++k) {{
        s = {p}_gauge_(&obs[k], x, t, g, d) - 1.0;
        dist[k] = s > 0.0 ? s : 0.0;
        if (dist[k] < dmin) dmin = dist[k];
    }}
    for (k = 0; k < n_obs; ++k) wsum += dist[k] > 0.0 ? dmin / dist[k] : 1.0;
    for (i = 0; i < {P}_DIM; ++i) u[i] = vs[i] = 0.0;
    for (k = 0; k < n_obs; ++k) {{
        const double w = (dist[k] > 0.0 ? dmin / dist[k] : 1.0) / wsum;
        const double gamma = {p}_gauge_(&obs[k], x, t, g, d);
        const double gf = gamma > {number(GAMMA_FLOOR)} ? gamma : {number(GAMMA_FLOOR)};
        double ny = 0.0, nr = 0.0, b, lam_e, lam_r;
        for (i = 0; i < {P}_DIM; ++i) {{
            rel[i] = f[i] - obs[k].velocity[i];
            ny += g[i] * d[i];
            nr += g[i] * rel[i];
        }}
        b = ny > 0.0 ? nr / ny : 0.0;
        lam_e = 1.0 + 1.0 / gf;
        lam_r = b < 0.0 ? 1.0 - 1.0 / gf : 1.0;
        for (i = 0; i < {P}_DIM; ++i) {{
            u[i] += w * (lam_e * rel[i] + (lam_r - lam_e) * b * d[i]);
            vs[i] += w * obs[k].velocity[i];
        }}
    }}
{clamp}    for (i = 0; i < {P}_DIM; ++i) xdot[i] = u[i] + vs[i];
}}

static int {p}_velocity_at_(const double *x, double t, const {p}_obstacle *obs, int n_obs, double *xdot)
{{
    double f[{P}_DIM];
    int rc;
    if ((rc = {p}_velocity(x, f)) != 0) {{
        {p}_zero_(xdot);
        return rc;
    }}
    {p}_modulate_(x, t, obs, n_obs, f, xdot);
    if (!{p}_finite_(xdot)) {{
        {p}_zero_(xdot);
        return {P}_ERR_OVERFLOW;
    }}
    return 0;
}}

int {p}_velocity_obstacles(const double *x, const {p}_obstacle *obs, int n_obs, double *xdot)
{{
    if (!{p}_obstacles_ok_(obs, n_obs)) {{
        {p}_zero_(xdot);
        return {P}_ERR_OBSTACLE;
    }}
    if (n_obs == 0) return {p}_velocity(x, xdot);
    return {p}_velocity_at_(x, 0.0, obs, n_obs, xdot);
}}
"""


def _steps(p: str) -> str:
    P = p.upper()
    return f"""static int {p}_step_obstacles_(double *x, const {p}_obstacle *obs, int n_obs, double dt, int rk4)
{{
    double k1[{P}_DIM], k2[{P}_DIM], k3[{P}_DIM], k4[{P}_DIM], t[{P}_DIM], h = dt;
    int i, j, rc;
    if ((rc = {p}_step_args_(x, dt)) != 0) return rc;
    if ((rc = {p}_velocity_obstacles(x, obs, n_obs, k1)) != 0) return rc;
    if (!{p}_outside_(x, 0.0, obs, n_obs)) return {P}_ERR_INSIDE;
    for (j = 0; j <= {MAX_HALVINGS}; ++j, h *= 0.5) {{
        if (rk4) {{ /* the obstacles where they are at each stage's time */
            for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + 0.5 * h * k1[i];
            if ((rc = {p}_velocity_at_(t, 0.5 * h, obs, n_obs, k2)) != 0) return {P}_ERR_OVERFLOW;
            for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + 0.5 * h * k2[i];
            if ((rc = {p}_velocity_at_(t, 0.5 * h, obs, n_obs, k3)) != 0) return {P}_ERR_OVERFLOW;
            for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + h * k3[i];
            if ((rc = {p}_velocity_at_(t, h, obs, n_obs, k4)) != 0) return {P}_ERR_OVERFLOW;
            for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }} else {{
            for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + h * k1[i];
        }}
        if (!{p}_finite_(t)) return {P}_ERR_OVERFLOW;
        if ({p}_outside_(t, h, obs, n_obs)) {{
            for (i = 0; i < {P}_DIM; ++i) x[i] = t[i];
            return 0;
        }}
    }}
    return 0; /* no step of up to {MAX_HALVINGS} halvings stays outside: x stays where it is */
}}

int {p}_step_obstacles(double *x, const {p}_obstacle *obs, int n_obs, double dt)
{{
    return {p}_step_obstacles_(x, obs, n_obs, dt, 0);
}}

int {p}_step_rk4_obstacles(double *x, const {p}_obstacle *obs, int n_obs, double dt)
{{
    return {p}_step_obstacles_(x, obs, n_obs, dt, 1);
}}
"""
