"""``<name>_model.h``: the header comment (what is baked in, how to build and call it) and the declarations."""

from __future__ import annotations

from sdsef.core.rotations import QUATERNION_NORM_TOLERANCE
from sdsef.core.version import __version__
from sdsef.export_c.literals import comment_text
from sdsef.runtime import CompiledModel

__all__ = ["ERROR_CODES", "error_defines", "header_text", "stack_bytes"]

#: Every return code of the exported functions (``<NAME>_ERR_<key>``: value, meaning), in one table
#: so that no two share a value (QUATERNION was 3 like OBSTACLE until issue 24). The plain functions
#: return the first two and DT, the obstacle functions (docs/design/obstacles.md) also OBSTACLE and INSIDE,
#: the pose functions QUATERNION. 0 is success.
ERROR_CODES = {
    "NONFINITE": (1, "x (or p, q) holds a NaN or an infinity"),
    "OVERFLOW": (2, "x is finite, f(x), a stage of a step or the new state is not"),
    "OBSTACLE": (3, "an obstacle is invalid or contains the goal, or n_obs is out of range"),
    "INSIDE": (4, "the state to step from is inside (or on) an obstacle"),
    "QUATERNION": (5, f"q is not a unit quaternion (norm off 1 by more than {QUATERNION_NORM_TOLERANCE:g})"),
    "DT": (6, "dt is not a finite number > 0 (0, negative, NaN or inf)"),
}


def stack_bytes(model: CompiledModel) -> int:
    """About the stack one call of the C functions takes (its largest arrays)."""
    n, K = model.n_dim, len(model.layers)
    M = max(L.n_features for L in model.layers)
    return 8 * (2 * K * n + 2 * K * n * n + 8 * n + 3 * M + 8)


def header_text(model: CompiledModel, p: str, source: str, k: float, vmax: float | None) -> str:
    """The whole header of the C prefix ``p``, with the speed factor ``k`` and limit ``vmax`` (both finite)."""
    return _comment(model, p, source, k, vmax) + _declarations(model, p)


def _comment(model: CompiledModel, p: str, source: str, k: float, vmax: float | None) -> str:
    P, K = p.upper(), len(model.layers)
    M = max(L.n_features for L in model.layers)
    # Free text in the comments: escaped (see comment_text). The numbers are
    # finite floats and the potential one of the runtime's names, but they pass
    # through it too, so that no future change can put raw text there.
    goal_txt = comment_text(", ".join("%.10g" % g for g in model.target))
    pot_txt = comment_text(model.potential.name)
    version_txt = comment_text(__version__, 40)
    source_txt = comment_text(source) if source else ""
    k_txt = comment_text("%g" % k)
    limit_txt = "no speed limit" if vmax is None else comment_text("speed limit |xdot| <= %g" % vmax)
    stack = stack_bytes(model)
    return f"""\
/* {p}_model.h: a globally stable motion policy (SDS-EF, "Euclideanizing Flows",
 * Rana et al., L4DC 2020), exported by sdsef {version_txt}{f" from {source_txt}" if source_txt else ""}.
 * Generated code: do not edit; export again instead.
 *
 *   f(x) = -k * alpha(x_n) * J_psi(x_n)^-1 grad Phi(psi(x_n) - psi(x*_n)) / scale,
 *   x_n = (x - anchor) * scale + x*_n,   potential '{pot_txt}', {K} layers, {M} features
 *   (anchor = goal, unless the goal was moved with preserve="field": then psi(x*_n) is psi(goal_n)).
 *
 * Baked in: goal = ({goal_txt}), speed factor k = {k_txt},
 * {limit_txt} (data units / s). Change them on the
 * sdsef.runtime policy (with_goal / with_speed / with_max_speed) and export again.
 *
 * Build: self-contained C99, needs only <math.h>:
 *     cc -O2 -std=c99 -c {p}_model.c            # link the program with -lm
 *   Add -march=native (or your target's SIMD flags) for a few times more speed.
 *   Do NOT use -ffast-math / -Ofast: the sin/cos code relies on IEEE rounding.
 *
 * Use, e.g. in a 1 kHz control loop:
 *     #include "{p}_model.h"
 *     double x[{P}_DIM], xdot[{P}_DIM];
 *     for (;;) {{                         // every 1 ms
 *         read_position(x);              // data units (those of the demonstrations)
 *         if ({p}_velocity(x, xdot) != 0) // desired velocity, data units / s
 *             report_fault();            // x not finite, or f overflowed: xdot is all 0
 *         command_velocity(xdot);
 *         wait_for_next_tick();
 *     }}
 *   or integrate open loop:  if ({p}_step(x, 0.001) != 0) ...;  // x <- x + 0.001 * f(x)
 *
 * Errors: {p}_velocity, {p}_step and {p}_step_rk4 return 0 on success, else
 *   {P}_ERR_NONFINITE  x holds a NaN or an infinity,
 *   {P}_ERR_OVERFLOW   x is finite but f(x) (or a stage, or the new state) is
 *                      not: x is far outside the region the model was trained
 *                      on, or dt is so large that the step overflows,
 *   {P}_ERR_DT         (the steps) dt is not a finite number > 0: 0, negative,
 *                      NaN or inf (checked after x, as sdsef.runtime does).
 *   On an error xdot is all zeros (a loop that ignores the code commands no
 *   motion) and the steps leave x unchanged. {p}_potential returns NaN for a
 *   non-finite x and inf where the flow overflows at a finite one. The
 *   obstacle and pose functions below add {P}_ERR_OBSTACLE, {P}_ERR_INSIDE and
 *   {P}_ERR_QUATERNION; every code has a value of its own.
 *
 * Thread safety: no global or static variable is written; every function is
 * reentrant and may run concurrently in several threads. No heap allocation;
 * one call uses about {stack} bytes of stack ({P}_STACK_BYTES).
 */
"""


def error_defines(P: str, *names: str) -> str:
    """The ``#define <P>_ERR_<name> <code> /* meaning */`` lines of ``names``."""
    return "".join(f"#define {P}_ERR_{name} {ERROR_CODES[name][0]} /* {ERROR_CODES[name][1]} */\n" for name in names)


def _declarations(model: CompiledModel, p: str) -> str:
    P, n, K = p.upper(), model.n_dim, len(model.layers)
    M = max(L.n_features for L in model.layers)
    stack = stack_bytes(model)
    return f"""\
#ifndef {P}_MODEL_H
#define {P}_MODEL_H

#define {P}_DIM {n}
#define {P}_N_LAYERS {K}
#define {P}_N_FEATURES {M}
#define {P}_STACK_BYTES {stack}

/* Return codes of {p}_velocity, {p}_step and {p}_step_rk4 (0: success). */
{error_defines(P, "NONFINITE", "OVERFLOW", "DT")}
#ifdef __cplusplus
extern "C" {{
#endif

/* The attractor, data units. */
extern const double {p}_goal[{P}_DIM];

/* xdot = f(x): x and xdot are arrays of {P}_DIM doubles (they may not overlap).
   Returns 0, or {P}_ERR_NONFINITE / {P}_ERR_OVERFLOW with xdot all zeros. */
int {p}_velocity(const double *x, double *xdot);

/* The Lyapunov function V(x) >= 0; it decreases along every path of f.
   NaN if x holds a NaN or an infinity. */
double {p}_potential(const double *x);

/* One explicit Euler step, in place: x <- x + dt * f(x), dt > 0.
   Returns 0, or {P}_ERR_NONFINITE, {P}_ERR_DT or {P}_ERR_OVERFLOW with x unchanged. */
int {p}_step(double *x, double dt);

/* One classic Runge-Kutta (RK4) step, in place, dt > 0.
   Returns 0, or {P}_ERR_NONFINITE, {P}_ERR_DT or {P}_ERR_OVERFLOW with x unchanged. */
int {p}_step_rk4(double *x, double dt);

#ifdef __cplusplus
}}
#endif

#endif /* {P}_MODEL_H */
"""
