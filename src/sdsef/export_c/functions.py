"""The exported C functions: velocity, potential and the two steps, with their static helpers.

The potential's part comes from its registry entry (:mod:`sdsef.core.potentials`):
Φ as an expression of ``sq`` = ‖r‖², and for ∇Φ = r/ρ the divisor ρ. Everything
else is the runtime's field written out: normalise, the forward calls of the
layers, ∇Φ, the backward calls, α, the factor and the speed limit.
"""

from __future__ import annotations

import math

from sdsef.core.potentials import Potential
from sdsef.export_c.kernels import c_table_degree, layer_kind, layer_tag
from sdsef.export_c.literals import number
from sdsef.runtime import CompiledModel

__all__ = ["field_functions"]


def field_functions(model: CompiledModel, p: str, k: float, vmax: float | None, eps2: float) -> str:
    """The public functions of the C prefix ``p`` (and their helpers); ``k``, ``vmax`` and ``eps2`` finite."""
    return "\n".join(
        [
            _helpers(p),
            _velocity(model, p, k, vmax, eps2),
            _potential(model, p, eps2),
            _steps(p),
        ]
    )


def _helpers(p: str) -> str:
    P = p.upper()
    return f"""\
static int {p}_finite_(const double *v)
{{
    int i, ok = 1;
    for (i = 0; i < {P}_DIM; ++i) ok &= isfinite(v[i]) != 0;
    return ok;
}}

static void {p}_zero_(double *v)
{{
    int i;
    for (i = 0; i < {P}_DIM; ++i) v[i] = 0.0;
}}

static int {p}_normalize_(const double *x, double *xn)
{{
    int i, at_goal = 1;
    for (i = 0; i < {P}_DIM; ++i) {{
        if (x[i] != {p}_goal[i]) at_goal = 0;
        xn[i] = (x[i] - {p}_anchor_[i]) * {p}_scale_[i] + {p}_goal_n_[i];
    }}
    return at_goal;
}}
"""


def _forward_calls(model: CompiledModel, p: str) -> str:
    def call(i, L):
        table = ""
        if (t := L.table) is not None and c_table_degree(L):
            where = f"the Chebyshev table of layer {i}"
            table = (
                f"{p}_l{i}_T_, {number(t.lo[0], where + ' (its lower end)')}, "
                f"{number(t.inv_width, where + ' (its cells per unit length)')}, {int(t.cells[0])}, "
            )
        return (
            f"    {p}_forward_{layer_tag(layer_kind(L), c_table_degree(L))}({table}{p}_l{i}_A_, {p}_l{i}_b_, "
            f"{p}_l{i}_W_, y, zb[{i}], e[{i}], M[{i}]);"
        )

    return "\n".join(call(i, L) for i, L in enumerate(model.layers))


def _backward_calls(model: CompiledModel, p: str) -> str:
    return "\n".join(
        f"    {p}_backward_{L.a0}_{L.n_cond}_{L.b0}_{L.n_upd}(zb[{i}], e[{i}], M[{i}], u);"
        for i, L in reversed(list(enumerate(model.layers)))
    )


def _gradient(pot: Potential, p: str, eps2: float) -> str:
    """u = ∇Φ(y − latent goal); returns early (xdot = 0) at the latent goal or where ρ is not finite."""
    P = p.upper()
    if pot.c_divisor is None:
        return f"    for (i = 0; i < {P}_DIM; ++i) u[i] = y[i] - {p}_latent_goal_[i];\n"
    start, divisor = pot.c_divisor("sq", number(eps2))
    return f"""\
    sq = {start};
    for (i = 0; i < {P}_DIM; ++i) {{
        u[i] = y[i] - {p}_latent_goal_[i];
        sq += u[i] * u[i];
    }}
    if (!(sq > 0.0) || !isfinite(sq)) {{ /* 0: at the latent goal; inf or NaN: overflow */
        {p}_zero_(xdot);
        return sq == 0.0 ? 0 : {P}_ERR_OVERFLOW;
    }}
    norm = {divisor};
    for (i = 0; i < {P}_DIM; ++i) u[i] /= norm;
"""


def _alpha(model: CompiledModel, p: str) -> str:
    """alpha = α(x_n), summed over the speed's features (nothing without a learned speed)."""
    speed = model.speed
    if speed is None:
        return ""
    P, ms = p.upper(), speed.phases.shape[0]
    return f"""\
    {{
        double th[{ms}], sns[{ms}], cs[{ms}], acc = 0.0;
        int j;
        for (j = 0; j < {ms}; ++j) {{
            double a = {p}_speed_b_[j];
            for (i = 0; i < {P}_DIM; ++i) a += {p}_speed_A_[j * {P}_DIM + i] * xn[i];
            th[j] = a;
        }}
        {p}_sincos_{ms}(th, sns, cs);
        for (j = 0; j < {ms}; ++j) acc += {p}_speed_w_[j] * cs[j];
        alpha = exp(acc + {number(speed.bias, "array 'speed.bias'")});
    }}
"""


def _clamp(p: str, vmax: float | None) -> str:
    """xdot scaled down to the speed limit where above it (nothing without one)."""
    if vmax is None:
        return ""
    P = p.upper()
    return f"""\
    sq = 0.0;
    for (i = 0; i < {P}_DIM; ++i) sq += xdot[i] * xdot[i];
    norm = sqrt(sq);
    if (norm > {number(vmax)}) {{
        const double f = {number(vmax)} / norm;
        for (i = 0; i < {P}_DIM; ++i) xdot[i] *= f;
    }}
"""


def _velocity(model: CompiledModel, p: str, k: float, vmax: float | None, eps2: float) -> str:
    P = p.upper()
    fwd_calls, grad, bwd_calls = (
        _forward_calls(model, p),
        _gradient(model.potential, p, eps2),
        _backward_calls(model, p),
    )
    alpha, clamp = _alpha(model, p), _clamp(p, vmax)
    return f"""\
int {p}_velocity(const double *x, double *xdot)
{{
    double xn[{P}_DIM], y[{P}_DIM], u[{P}_DIM];
    double zb[{P}_N_LAYERS][{P}_DIM], e[{P}_N_LAYERS][{P}_DIM], M[{P}_N_LAYERS][2 * {P}_DIM * {P}_DIM];
    double sq = 0.0, norm = 1.0, alpha = 1.0, coef;
    int i;
    (void)norm;
    if (!{p}_finite_(x)) {{
        {p}_zero_(xdot);
        return {P}_ERR_NONFINITE;
    }}
    if ({p}_normalize_(x, xn)) {{
        {p}_zero_(xdot);
        return 0;
    }}
    for (i = 0; i < {P}_DIM; ++i) y[i] = xn[i];
{fwd_calls}
    if (!{p}_finite_(y)) {{
        {p}_zero_(xdot);
        return {P}_ERR_OVERFLOW;
    }}
{grad}{bwd_calls}
{alpha}    coef = -{number(k, "the speed factor")} * alpha;
    for (i = 0; i < {P}_DIM; ++i) xdot[i] = coef * u[i] / {p}_scale_[i];
{clamp}    (void)sq;
    if (!{p}_finite_(xdot)) {{
        {p}_zero_(xdot);
        return {P}_ERR_OVERFLOW;
    }}
    return 0;
}}
"""


def _potential(model: CompiledModel, p: str, eps2: float) -> str:
    P, pot = p.upper(), model.potential
    fwd_calls = _forward_calls(model, p)
    at_goal = number(pot.value(0.0, eps2, math))  # Phi(0)
    value = pot.c_value("sq", number(eps2))
    return f"""\
double {p}_potential(const double *x)
{{
    double xn[{P}_DIM], y[{P}_DIM], r;
    double zb[{P}_N_LAYERS][{P}_DIM], e[{P}_N_LAYERS][{P}_DIM], M[{P}_N_LAYERS][2 * {P}_DIM * {P}_DIM];
    double sq = 0.0;
    int i;
    if (!{p}_finite_(x)) return NAN;
    if ({p}_normalize_(x, xn)) return {at_goal};
    for (i = 0; i < {P}_DIM; ++i) y[i] = xn[i];
{fwd_calls}
    for (i = 0; i < {P}_DIM; ++i) {{
        r = y[i] - {p}_latent_goal_[i];
        sq += r * r;
    }}
    r = {value};
    return r == r ? r : INFINITY; /* NaN from an overflowed flow: V is beyond any double */
}}
"""


def _dt_check(p: str) -> str:
    """The steps' argument check: x first, then dt, in the order (and by the rule) of sdsef.runtime."""
    P = p.upper()
    return f"""\
static int {p}_step_args_(const double *x, double dt)
{{
    if (!{p}_finite_(x)) return {P}_ERR_NONFINITE;
    if (!(dt > 0.0) || !isfinite(dt)) return {P}_ERR_DT; /* 0, negative, NaN, inf */
    return 0;
}}"""


def _steps(p: str) -> str:
    P = p.upper()
    return f"""\
{_dt_check(p)}

int {p}_step(double *x, double dt)
{{
    double f[{P}_DIM], t[{P}_DIM];
    int i, rc;
    if ((rc = {p}_step_args_(x, dt)) != 0) return rc;
    if ((rc = {p}_velocity(x, f)) != 0) return rc;
    for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + dt * f[i];
    if (!{p}_finite_(t)) return {P}_ERR_OVERFLOW;
    for (i = 0; i < {P}_DIM; ++i) x[i] = t[i];
    return 0;
}}

int {p}_step_rk4(double *x, double dt)
{{
    double k1[{P}_DIM], k2[{P}_DIM], k3[{P}_DIM], k4[{P}_DIM], t[{P}_DIM];
    int i, rc;
    if ((rc = {p}_step_args_(x, dt)) != 0) return rc;
    if ((rc = {p}_velocity(x, k1)) != 0) return rc;
    for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + 0.5 * dt * k1[i];
    if ((rc = {p}_velocity(t, k2)) != 0) return rc == {P}_ERR_NONFINITE ? {P}_ERR_OVERFLOW : rc;
    for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + 0.5 * dt * k2[i];
    if ((rc = {p}_velocity(t, k3)) != 0) return rc == {P}_ERR_NONFINITE ? {P}_ERR_OVERFLOW : rc;
    for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + dt * k3[i];
    if ((rc = {p}_velocity(t, k4)) != 0) return rc == {P}_ERR_NONFINITE ? {P}_ERR_OVERFLOW : rc;
    for (i = 0; i < {P}_DIM; ++i) t[i] = x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    if (!{p}_finite_(t)) return {P}_ERR_OVERFLOW;
    for (i = 0; i < {P}_DIM; ++i) x[i] = t[i];
    return 0;
}}
"""
