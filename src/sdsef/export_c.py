"""Export a policy as self-contained C99: ``<name>_model.h`` and ``<name>_model.c``.

    >>> from sdsef.export_c import export_c
    >>> export_c("angle.sdsef", "firmware/", name="angle")
    [PosixPath('firmware/angle_model.h'), PosixPath('firmware/angle_model.c')]

The generated code needs only ``<math.h>`` and a C99 compiler; the weights are
embedded as ``static const double`` arrays printed with ``%.17g`` (exact round
trip), nothing is allocated on the heap and no global is written, so the
functions are reentrant. It computes the same field as :mod:`sdsef.runtime`
(to rounding, ~1e-15 relative, where both use the same tables or both sum the
features; ~1e-11 where only the runtime has a table), with the runtime policy's goal, speed factor and speed
limit baked in: export ``policy.with_goal(g).with_speed(k)`` to get those.

The C API (``<name>`` is the ``name`` argument, ``<NAME>`` its upper case)::

    int    <name>_velocity(const double *x, double *xdot);  /* xdot = f(x) */
    double <name>_potential(const double *x);               /* V(x) */
    int    <name>_step(double *x, double dt);               /* Euler, in place */
    int    <name>_step_rk4(double *x, double dt);           /* RK4, in place */

The ``int`` functions return 0 on success, ``<NAME>_ERR_NONFINITE`` (1) when a
component of ``x`` (or ``dt``) is NaN or infinite, and ``<NAME>_ERR_OVERFLOW``
(2) when ``x`` is finite but the field overflows there (a state far outside
the model's range). On an error ``<name>_velocity`` sets ``xdot`` to zeros, so
that a control loop that ignores the code commands no motion, and the steps
leave ``x`` unchanged. ``<name>_potential`` returns NaN for a non-finite ``x``.

Nothing in the input can inject code into the generated files: the files are
pure ASCII; free text (the ``source`` and the sdsef version in the header
comment) passes through :func:`comment_text`, which escapes everything but
printable ASCII and breaks up comment delimiters; ``name`` must be a C
identifier of at most 64 characters that is neither a C keyword nor starts
with ``_``; and every number is a finite ``%.17g`` literal (a model whose
weights, tables or derived values are not finite is refused with
:class:`~sdsef.errors.ModelFileError`, a non-finite speed factor or speed
limit with :class:`~sdsef.errors.ConfigError`). Both files are generated
before either is written, and written (each atomically) only once the folder
accepts them.

Layers whose conditioner has one input and a table in the runtime policy (every
layer of a 2-D model, half of a 3-D one; see :mod:`sdsef.chebyshev`) embed that
table and evaluate it the way the runtime's single-state path does: a cell
lookup and Horner's rule on one row, s, t and the Jacobian term together.
Other layers, states outside a table, and the speed α are summed over their
features: the angles θ = A z_a + b, then sin θ and cos θ together from one
range reduction and two polynomials (like ``sdsef.runtime._sincos``, accurate
to ~3e-16; the loop has no branches, so compilers vectorise it at ``-O2``).
Each layer keeps z_b, e^s and the Jacobian term for the backward sweep J⁻¹v,
which then costs a few multiply-adds per layer. The tables make the source
about 6× larger (1.4 MB for a K = 10, m = 200 2-D model) and a query ~8×
faster; export a policy loaded with ``tables=False`` (``sdsef export
--exact``) for the small, table-free source.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from sdsef import __version__
from sdsef.errors import ConfigError, ModelFileError, SdsefError
from sdsef.modelfile import atomic_write_files
from sdsef.runtime import SINCOS_LIMIT, CompiledModel, RuntimePolicy, load, pi_split

__all__ = ["comment_text", "export_c"]

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
MAX_NAME_LENGTH = 64
# Keywords of C89 to C23 (those of C11 on start with '_', which names may not anyway).
C_KEYWORDS = frozenset(
    """
    auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while alignas alignof bool constexpr false nullptr
    static_assert thread_local true typeof typeof_unqual
""".split()
)
COMMENT_LIMIT = 200  # characters of free text embedded in a comment
_RINT_MAGIC = "6755399441055744.0"  # 1.5·2^52: (x + M) − M is x rounded to an integer


def comment_text(text: str, limit: int = COMMENT_LIMIT) -> str:
    """``text`` as printable ASCII that can go anywhere inside a C ``/* ... */`` comment.

    Printable ASCII stays as it is, except what could end, open or splice a
    comment or look like a directive: a backslash becomes ``\\x5c`` (a
    trailing one would splice lines), ``#`` ``\\x23`` (so that not even a
    naive scan sees an ``#include``), a ``/`` after a ``*`` ``\\x2f``, a ``*``
    after a ``/`` ``\\x2a`` and a ``?`` after a ``?`` ``\\x3f`` (trigraphs);
    the last three also as the first or last character, so that the result is
    safe next to any text. Every other character is escaped: ``\\xNN`` below
    U+0100 (control characters, newlines), ``\\uNNNN`` (lone surrogates too,
    as from a file name that is not UTF-8) or ``\\UNNNNNNNN``. Longer results
    are cut to ``limit`` characters, the last three an ellipsis ``...``.
    """
    text = str(text)
    limit = max(int(limit), 3)
    delims = {"/": "*", "*": "/", "?": "?"}  # escaped after this character (or first, or last)
    pieces: list[str] = []
    prev = ""
    for ch in text:
        o = ord(ch)
        if ch in delims and (prev == "" or prev == delims[ch]):
            piece = f"\\x{o:02x}"
        elif 0x20 <= o < 0x7F and ch not in "\\#":
            piece = ch
        elif o < 0x100:
            piece = f"\\x{o:02x}"
        elif o < 0x10000:
            piece = f"\\u{o:04x}"
        else:
            piece = f"\\U{o:08x}"
        pieces.append(piece)
        prev = piece[-1]
        if sum(map(len, pieces)) > limit:  # enough to know it gets cut
            break
    if pieces and pieces[-1] in delims:
        pieces[-1] = f"\\x{ord(pieces[-1]):02x}"
    if sum(map(len, pieces)) > limit:
        while pieces and sum(map(len, pieces)) > limit - 3:
            pieces.pop()
        pieces.append("...")
    return "".join(pieces)


def _shown(text) -> str:
    """``text`` for a one-line error message: as it is if printable, else its ASCII repr, cut at 200 characters."""
    text = os.fsdecode(text) if isinstance(text, (bytes, os.PathLike)) else str(text)
    if len(text) > 200:
        text = text[:200] + "..."
    return text if text.isprintable() else ascii(text)


def _reason(e: Exception) -> str:
    """The one-line reason of an OSError (its strerror) or of another exception."""
    reason = getattr(e, "strerror", None) or str(e) or type(e).__name__
    return " ".join(str(reason).split())


def _num(v: float, what: str = "a generated constant") -> str:
    v = float(v)
    if not math.isfinite(v):
        raise ModelFileError(f"cannot export: {what} is not finite ({v})")
    s = "%.17g" % v
    if "e" not in s and "." not in s and "n" not in s:
        s += ".0"
    return s


def _array(cname: str, values, what: str, per_line: int = 4) -> str:
    flat = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(flat)):
        raise ModelFileError(f"cannot export: non-finite values in {what}")
    items = [_num(v, what) for v in flat]
    lines = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    body = ",\n    ".join(lines)
    return f"static const double {cname}[{len(flat)}] = {{\n    {body}\n}};\n"


def _horner(var: str, coeffs, u: str, indent: str = "        ") -> str:
    lines = [f"{indent}double {var} = {_num(coeffs[0])};"]
    lines += [f"{indent}{var} = {var} * {u} + {_num(c)};" for c in coeffs[1:]]
    return "\n".join(lines)


def _split_poly(var: str, coeffs) -> str:
    # p(u) = E(u²) + u·O(u²): two independent Horner chains of half the length
    # (the loop is latency-bound otherwise). ``coeffs`` is highest degree first.
    low_first = list(reversed(coeffs))
    even, odd = low_first[0::2], low_first[1::2]
    return "\n".join(
        [
            _horner(f"{var}_e", list(reversed(even)), "r4"),
            _horner(f"{var}_o", list(reversed(odd)), "r4"),
            f"        const double {var} = {var}_e + r2 * {var}_o;",
        ]
    )


# The C code reduces by π/2 rather than π: polynomials of degree 15 and 16 instead
# of 23 and 22 (Taylor remainder < 5e-17 on |r| <= π/4), and the quadrant is
# applied by exact blends (one of the two products is zero). In C that is ~20%
# faster than the numpy runtime's reduction, where whole-array selects cost more.
PIO2_HI, PIO2_LO = pi_split(2)
SIN4_COEFFS = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(7, -1, -1))
COS4_COEFFS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(8, -1, -1))


def _sincos_function(p: str, m: int) -> str:
    return f"""\
/* sin x[j] and cos x[j], j < {m}: x = q*pi/2 + r with |r| <= pi/4, the Taylor series of
   sin r and cos r to degree 15 and 16, then the quadrant q mod 4 (error < 3e-16).
   Branch-free, so the loop vectorises; |x| > {SINCOS_LIMIT:g} and non-finite x go to
   libm afterwards. (x + M) - M with M = 1.5*2^52 rounds to an integer. */
static void {p}_sincos_{m}(const double *restrict x, double *restrict s, double *restrict c)
{{
    int j;
    for (j = 0; j < {m}; ++j) {{
        const double q = (double)(x[j] * {_num(2.0 / math.pi)} + {_RINT_MAGIC}) - {_RINT_MAGIC};
        const double r = (x[j] - q * {_num(PIO2_HI)}) - q * {_num(PIO2_LO)};
        const double h = (double)(q * 0.5 + {_RINT_MAGIC}) - {_RINT_MAGIC};
        const double o = q - 2.0 * h; /* q = 2h + o, o in {{-1, 0, 1}} */
        const double even = 1.0 - o * o;
        const double hh = (double)(h * 0.5 + {_RINT_MAGIC}) - {_RINT_MAGIC};
        const double sg = 1.0 - 2.0 * fabs(h - 2.0 * hh); /* (-1)^h */
        const double r2 = r * r;
        const double r4 = r2 * r2;
{_split_poly("ps", SIN4_COEFFS)}
{_split_poly("pc", COS4_COEFFS)}
        const double sr = ps * r;
        s[j] = sg * (even * sr + o * pc);
        c[j] = sg * (even * pc - o * sr);
    }}
    for (j = 0; j < {m}; ++j) {{
        if (!(fabs(x[j]) <= {_num(SINCOS_LIMIT)})) {{
            s[j] = sin(x[j]);
            c[j] = cos(x[j]);
        }}
    }}
}}
"""


def _layer_functions(p: str, kind: tuple[int, int, int, int, int], degree: int | None) -> str:
    """C for one kind of layer: the forward step, keeping b, e^s and the Jacobian term M for the backward one.

    With ``degree`` (a layer of one conditioning input and a table), the forward
    step first looks z_a up in the table and runs Horner's rule on its row; the
    m features are summed only when z_a is outside the table.
    """
    a0, da, b0, db, m = kind
    tag = _layer_tag(kind, degree)
    nr = 2 * db + 2 * db * da  # s, t, then M[k*da + i] = -d(s, t)_k / dz_a[i]
    table_args = (
        "const double *restrict T, double lo, double inv, int cells,\n                              " if degree else ""
    )
    lookup = ""
    if degree:
        lookup = f"""\
    const double q = (z[{a0}] - lo) * inv;
    if (q >= 0.0 && q < (double)cells) {{
        const int c = (int)q;
        const double t = 2.0 * (q - (double)c) - 1.0;
        const double *row = T + c * {(degree + 1) * nr};
        for (k = 0; k < {nr}; ++k) r[k] = row[k];
        for (j = 1; j <= {degree}; ++j)
            for (k = 0; k < {nr}; ++k) r[k] = r[k] * t + row[j * {nr} + k];
    }} else
"""
    return f"""\
/* Coupling layer, conditioning z[{a0}..{a0 + da - 1}], updating z[{b0}..{b0 + db - 1}], {m} features.
   A [{m}][{da}], b [{m}], W [{m}][{2 * db}] = sqrt(2/m) * (scale weights, shift weights){"; T: the table" if degree else ""}.
   Keeps zb = z_b, e = exp(s) and M = -d(s, t)/dz_a for the backward step. */
static void {p}_forward_{tag}({table_args}const double *restrict A, const double *restrict b,
                              const double *restrict W, double *restrict z,
                              double *restrict zb, double *restrict e, double *restrict M)
{{
    double r[{nr}];
    int i, j, k;
{lookup}    {{
        double th[{m}], sn[{m}], cs[{m}];
        for (j = 0; j < {m}; ++j) {{
            double a = b[j];
            for (i = 0; i < {da}; ++i) a += A[j * {da} + i] * z[{a0} + i];
            th[j] = a;
        }}
        {p}_sincos_{m}(th, sn, cs);
        for (k = 0; k < {nr}; ++k) r[k] = 0.0;
        for (j = 0; j < {m}; ++j)
            for (k = 0; k < {2 * db}; ++k) {{
                const double w = W[j * {2 * db} + k];
                r[k] += w * cs[j];
                for (i = 0; i < {da}; ++i) r[{2 * db} + k * {da} + i] += w * A[j * {da} + i] * sn[j];
            }}
    }}
    for (k = 0; k < {db}; ++k) {{
        zb[k] = z[{b0} + k];
        e[k] = exp(r[k]);
        z[{b0} + k] = zb[k] * e[k] + r[{db} + k];
    }}
    for (k = 0; k < {2 * db * da}; ++k) M[k] = r[{2 * db} + k];
}}
"""


def _backward_function(p: str, a0: int, da: int, b0: int, db: int) -> str:
    return f"""\
/* v <- J(z)^-1 v for a layer conditioning z[{a0}..{a0 + da - 1}] and updating z[{b0}..{b0 + db - 1}]. */
static void {p}_backward_{a0}_{da}_{b0}_{db}(const double *restrict zb, const double *restrict e,
                               const double *restrict M, double *restrict v)
{{
    double q[{2 * db}];
    int i, k;
    for (k = 0; k < {2 * db}; ++k) {{
        q[k] = 0.0;
        for (i = 0; i < {da}; ++i) q[k] += M[k * {da} + i] * v[{a0} + i];
    }}
    for (k = 0; k < {db}; ++k) v[{b0} + k] = (v[{b0} + k] + q[{db} + k]) / e[k] + zb[k] * q[k];
}}
"""


def _layer_tag(kind: tuple[int, int, int, int, int], degree: int | None) -> str:
    return "_".join(map(str, kind)) + (f"_t{degree}" if degree else "")


def _c_table(L) -> int | None:
    """The degree of the layer's table if the C code uses it (1-D tables only), else None."""
    if L.table is None or L.table.monomials is None:
        return None
    return L.table.degree


def _check_finite(model: CompiledModel) -> None:
    """ModelFileError naming the first array that holds a non-finite value, causes before consequences.

    The runtime refuses non-finite arrays in a model file, but values derived
    from them can still overflow: weights times sqrt(2/m) (> 1 for m = 1), the
    Chebyshev tables of huge weights or frequencies, the latent goal.
    (:func:`_array` checks again, as every literal is written.)
    """

    def check(values, what):
        if not np.all(np.isfinite(np.asarray(values, dtype=np.float64))):
            raise ModelFileError(f"cannot export: non-finite values in {what}")

    check(model.scale, "array 'scale'")
    check(model.goal_normalized, "array 'goal_normalized'")
    check(model.target, "the goal")
    check(model.anchor, "the normalisation anchor (the goal, moved)")
    for i, L in enumerate(model.layers):
        check(L.frequencies, f"array 'layer{i}.frequencies'")
        check(L.phases, f"array 'layer{i}.phases'")
        check(L.scale_weights, f"layer {i}'s scale weights (array 'layer{i}.scale_weights' times sqrt(2/m))")
        check(L.shift_weights, f"layer {i}'s shift weights (array 'layer{i}.shift_weights' times sqrt(2/m))")
        if _c_table(L):
            t = L.table
            check([*t.lo, t.inv_width], f"the Chebyshev table of layer {i} (its box)")
            check(
                t.monomials,
                f"the Chebyshev table of layer {i} (its weights or frequencies are too large "
                f"to tabulate; export a policy loaded with tables=False, sdsef export --exact)",
            )
    speed = model.speed
    if speed is not None:
        check(speed.frequencies, "array 'speed.frequencies'")
        check(speed.phases, "array 'speed.phases'")
        check(speed.weights, "the speed weights (array 'speed.weights' times sqrt(2/m))")
        check(speed.bias, "array 'speed.bias'")
    check(model.latent_goal, "the latent goal psi(goal_n) (the flow overflows at the goal)")


def _finite(value, what: str, error=ModelFileError) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise error(f"cannot export: {what} is not finite ({v})")
    return v


def _generate(model: CompiledModel, name: str, source: str) -> tuple[str, str]:
    """The texts of ``<name>_model.h`` and ``<name>_model.c`` (pure ASCII).

    ``name`` must have been checked (:func:`_check_name`); ``source`` may be
    any text. Raises ModelFileError (ConfigError for the speed factor and
    limit) naming any value that is not finite.
    """
    p = name
    P = name.upper()
    n = model.n_dim
    layers = model.layers
    K = len(layers)
    M = max(L.n_features for L in layers)
    speed = model.speed
    pot = model.potential

    def kind(L):
        return (L.a0, L.n_cond, L.b0, L.n_upd, L.n_features)

    forward_kinds = list(dict.fromkeys((kind(L), _c_table(L)) for L in layers))
    backward_kinds = list(dict.fromkeys(kind(L)[:4] for L in layers))
    sincos_sizes = sorted({L.n_features for L in layers} | ({speed.phases.shape[0]} if speed else set()))
    stack_bytes = 8 * (2 * K * n + 2 * K * n * n + 8 * n + 3 * M + 8)

    goal = model.target
    _check_finite(model)
    k = _finite(model.speed_factor, "the speed factor", ConfigError)
    vmax = model.max_speed
    if vmax is not None:
        vmax = _finite(vmax, "the speed limit", ConfigError)
    eps2 = _finite(model.eps2, "the soft-l2 epsilon squared") if pot == "soft-l2" else 0.0
    # Free text in the comments: escaped (see comment_text). The numbers are
    # finite floats and the potential one of the runtime's names, but they pass
    # through it too, so that no future change can put raw text there.
    goal_txt = comment_text(", ".join("%.10g" % g for g in goal))
    pot_txt = comment_text(pot)
    version_txt = comment_text(__version__, 40)
    source_txt = comment_text(source) if source else ""
    k_txt = comment_text("%g" % k)
    limit_txt = "no speed limit" if vmax is None else comment_text("speed limit |xdot| <= %g" % vmax)
    header = f"""\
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
 *   {P}_ERR_NONFINITE  x (or dt) holds a NaN or an infinity,
 *   {P}_ERR_OVERFLOW   x is finite but f(x) (or the new state) is not: x is far
 *                      outside the region the model was trained on.
 *   On an error xdot is all zeros (a loop that ignores the code commands no
 *   motion) and the steps leave x unchanged. {p}_potential returns NaN for a
 *   non-finite x.
 *
 * Thread safety: no global or static variable is written; every function is
 * reentrant and may run concurrently in several threads. No heap allocation;
 * one call uses about {stack_bytes} bytes of stack ({P}_STACK_BYTES).
 */
#ifndef {P}_MODEL_H
#define {P}_MODEL_H

#define {P}_DIM {n}
#define {P}_N_LAYERS {K}
#define {P}_N_FEATURES {M}
#define {P}_STACK_BYTES {stack_bytes}

/* Return codes of {p}_velocity, {p}_step and {p}_step_rk4 (0: success). */
#define {P}_ERR_NONFINITE 1 /* x (or dt) holds a NaN or an infinity */
#define {P}_ERR_OVERFLOW 2  /* x is finite, f(x) or the new state is not */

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

/* One explicit Euler step, in place: x <- x + dt * f(x).
   Returns 0, or an error code of {p}_velocity with x unchanged. */
int {p}_step(double *x, double dt);

/* One classic Runge-Kutta (RK4) step, in place.
   Returns 0, or an error code of {p}_velocity with x unchanged. */
int {p}_step_rk4(double *x, double dt);

#ifdef __cplusplus
}}
#endif

#endif /* {P}_MODEL_H */
"""

    out = []
    out.append(f"""\
/* {p}_model.c: generated by sdsef {__version__}; see {p}_model.h. Do not edit. */
#include <math.h>

#include "{p}_model.h"

const double {p}_goal[{P}_DIM] = {{{", ".join(_num(g, "the goal") for g in goal)}}};
""")
    # x_n = (x - anchor) * scale + goal_n
    out.append(_array(f"{p}_anchor_", model.anchor, "the normalisation anchor (the goal, moved)"))
    out.append(_array(f"{p}_goal_n_", model.goal_normalized, "array 'goal_normalized'"))
    out.append(_array(f"{p}_scale_", model.scale, "array 'scale'"))
    out.append(
        _array(f"{p}_latent_goal_", model.latent_goal, "the latent goal psi(goal_n) (the flow overflows at the goal)")
    )
    for i, L in enumerate(layers):
        W = np.concatenate([L.scale_weights, L.shift_weights]).T  # [m, 2nb]
        out.append(_array(f"{p}_l{i}_A_", L.frequencies, f"array 'layer{i}.frequencies'"))
        out.append(_array(f"{p}_l{i}_b_", L.phases, f"array 'layer{i}.phases'"))
        out.append(_array(f"{p}_l{i}_W_", W, f"layer {i}'s weights"))
        if _c_table(L):
            out.append(_array(f"{p}_l{i}_T_", L.table.monomials, f"the Chebyshev table of layer {i}"))
    if speed is not None:
        out.append(_array(f"{p}_speed_A_", speed.frequencies, "array 'speed.frequencies'"))
        out.append(_array(f"{p}_speed_b_", speed.phases, "array 'speed.phases'"))
        out.append(_array(f"{p}_speed_w_", speed.weights, "the speed weights (array 'speed.weights' times sqrt(2/m))"))
    out.append("\n")
    for m in sincos_sizes:
        out.append(_sincos_function(p, m))
        out.append("\n")
    for layer_kind, degree in forward_kinds:
        out.append(_layer_functions(p, layer_kind, degree))
        out.append("\n")
    for a0, da, b0, db in backward_kinds:
        out.append(_backward_function(p, a0, da, b0, db))
        out.append("\n")

    def forward_call(i, L):
        table = ""
        if _c_table(L):
            t = L.table
            where = f"the Chebyshev table of layer {i}"
            table = (
                f"{p}_l{i}_T_, {_num(t.lo[0], where + ' (its lower end)')}, "
                f"{_num(t.inv_width, where + ' (its cells per unit length)')}, {int(t.cells[0])}, "
            )
        return (
            f"    {p}_forward_{_layer_tag(kind(L), _c_table(L))}({table}{p}_l{i}_A_, {p}_l{i}_b_, "
            f"{p}_l{i}_W_, y, zb[{i}], e[{i}], M[{i}]);"
        )

    fwd_calls = "\n".join(forward_call(i, L) for i, L in enumerate(layers))
    bwd_calls = "\n".join(
        f"    {p}_backward_{L.a0}_{L.n_cond}_{L.b0}_{L.n_upd}(zb[{i}], e[{i}], M[{i}], u);"
        for i, L in reversed(list(enumerate(layers)))
    )
    fwd_only = fwd_calls

    if pot == "quadratic":
        grad = f"    for (i = 0; i < {P}_DIM; ++i) u[i] = y[i] - {p}_latent_goal_[i];\n"
        value = "0.5 * sq"
    else:
        grad = f"""\
    sq = {_num(eps2)};
    for (i = 0; i < {P}_DIM; ++i) {{
        u[i] = y[i] - {p}_latent_goal_[i];
        sq += u[i] * u[i];
    }}
    if (!(sq > 0.0) || !isfinite(sq)) {{ /* 0: at the latent goal; inf or NaN: overflow */
        {p}_zero_(xdot);
        return sq == 0.0 ? 0 : {P}_ERR_OVERFLOW;
    }}
    norm = sqrt(sq);
    for (i = 0; i < {P}_DIM; ++i) u[i] /= norm;
"""
        value = "sqrt(sq)" if pot == "l2" else f"sqrt(sq + {_num(eps2)})"
    at_goal = _num(math.sqrt(eps2)) if pot == "soft-l2" else "0.0"  # Phi(0)

    if speed is not None:
        ms = speed.phases.shape[0]
        alpha = f"""\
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
        alpha = exp(acc + {_num(speed.bias, "array 'speed.bias'")});
    }}
"""
    else:
        alpha = ""

    clamp = ""
    if vmax is not None:
        clamp = f"""\
    sq = 0.0;
    for (i = 0; i < {P}_DIM; ++i) sq += xdot[i] * xdot[i];
    norm = sqrt(sq);
    if (norm > {_num(vmax)}) {{
        const double f = {_num(vmax)} / norm;
        for (i = 0; i < {P}_DIM; ++i) xdot[i] *= f;
    }}
"""

    out.append(f"""\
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
{alpha}    coef = -{_num(k, "the speed factor")} * alpha;
    for (i = 0; i < {P}_DIM; ++i) xdot[i] = coef * u[i] / {p}_scale_[i];
{clamp}    (void)sq;
    if (!{p}_finite_(xdot)) {{
        {p}_zero_(xdot);
        return {P}_ERR_OVERFLOW;
    }}
    return 0;
}}

double {p}_potential(const double *x)
{{
    double xn[{P}_DIM], y[{P}_DIM], r;
    double zb[{P}_N_LAYERS][{P}_DIM], e[{P}_N_LAYERS][{P}_DIM], M[{P}_N_LAYERS][2 * {P}_DIM * {P}_DIM];
    double sq = 0.0;
    int i;
    if (!{p}_finite_(x)) return NAN;
    if ({p}_normalize_(x, xn)) return {at_goal};
    for (i = 0; i < {P}_DIM; ++i) y[i] = xn[i];
{fwd_only}
    for (i = 0; i < {P}_DIM; ++i) {{
        r = y[i] - {p}_latent_goal_[i];
        sq += r * r;
    }}
    return {value};
}}

int {p}_step(double *x, double dt)
{{
    double f[{P}_DIM], t[{P}_DIM];
    int i, rc;
    if (!isfinite(dt)) return {P}_ERR_NONFINITE;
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
    if (!isfinite(dt)) return {P}_ERR_NONFINITE;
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
""")
    return header, "".join(out)


def _check_name(name) -> None:
    if not isinstance(name, str):
        raise ConfigError(f"name must be a string (a C identifier), got {type(name).__name__}")
    if len(name) > MAX_NAME_LENGTH:
        raise ConfigError(
            f"name must be at most {MAX_NAME_LENGTH} characters, got {len(name)}: {_shown(repr(name[:20]))}..."
        )
    if not _IDENT.match(name):
        raise ConfigError(
            f"name must be a C identifier (ASCII letters, digits and _, not starting with a digit), "
            f"got {_shown(repr(name))}"
        )
    if name.startswith("_"):
        raise ConfigError(
            f"name must not start with _ (C reserves such identifiers for the compiler and its library), got {name!r}"
        )
    if name in C_KEYWORDS:
        raise ConfigError(f"name must not be a C keyword, got {name!r}")


def export_c(
    model: str | os.PathLike | RuntimePolicy, outdir: str | os.PathLike, name: str = "sdsef", source: str = ""
) -> list[Path]:
    """Write ``outdir/<name>_model.h`` and ``outdir/<name>_model.c``; returns their paths.

    The C API and its error codes are in the module docstring (and the
    header's comment): ``int <name>_velocity(const double *x, double *xdot)``
    returns 0, ``<NAME>_ERR_NONFINITE`` (x not finite) or
    ``<NAME>_ERR_OVERFLOW`` (f(x) not finite), with ``xdot`` zero on an error;
    ``<name>_step`` / ``<name>_step_rk4`` return the same codes and leave x
    unchanged on an error; ``<name>_potential`` is NaN for a non-finite x.

    Args:
        model: a ``.sdsef`` file or a :class:`~sdsef.runtime.RuntimePolicy`
            (whose goal, speed factor and speed limit are exported).
        outdir: the folder to write to (created if missing). Both files are
            generated first and written only if that succeeds; each is
            written atomically (either the old one or the whole new one), and
            both are renamed into place together.
        name: the C prefix of every exported symbol and of the file names
            (``<name>_velocity``, ``<NAME>_DIM``): a C identifier of at most
            64 ASCII letters, digits and ``_``, not a C keyword and not
            starting with ``_``.
        source: where the model came from, for the header comment (default:
            the file name when ``model`` is a path). Any text: it is escaped
            to printable ASCII that cannot end the comment, and cut at 200
            characters (see :func:`comment_text`).

    Raises:
        ConfigError: a bad ``name``, ``source`` or ``outdir`` (a file, or a
            folder that cannot be created or written), or a non-finite speed
            factor or speed limit.
        ModelFileError: the model cannot be read, or holds (or its tables or
            derived values hold) values that are not finite.
    """
    _check_name(name)
    if source is None:
        source = ""
    elif isinstance(source, (bytes, os.PathLike)):
        source = os.fsdecode(source)
    if not isinstance(source, str):
        raise ConfigError(f"source must be text, got {type(source).__name__}")
    try:
        outdir = Path(outdir)
    except TypeError:
        raise ConfigError(f"outdir must be a path, got {type(outdir).__name__}") from None
    h_path = outdir / f"{name}_model.h"
    c_path = outdir / f"{name}_model.c"
    try:
        outdir_is_file = outdir.exists() and not outdir.is_dir()
        target_is_folder = [path for path in (h_path, c_path) if path.is_dir()]
    except (OSError, ValueError) as e:  # e.g. a name too long, or a NUL in it
        raise ConfigError(f"{_shown(outdir)}: cannot be used as the output folder ({_reason(e)})") from None
    if outdir_is_file:
        raise ConfigError(f"{_shown(outdir)}: is a file, not a folder")
    if target_is_folder:
        raise ConfigError(f"{_shown(target_is_folder[0])}: is a folder, not a file")

    where = ""
    if isinstance(model, RuntimePolicy):
        policy = model
    elif isinstance(model, (str, bytes, os.PathLike)):
        model_path = os.fsdecode(model)
        policy, source = load(model_path), source or Path(model_path).name
        where = f"{_shown(model_path)}: "
    else:
        raise ConfigError(f"model must be a model file or a RuntimePolicy, got {type(model).__name__}")
    try:
        header, source_c = _generate(policy.compiled, name, source)
    except SdsefError as e:
        raise type(e)(f"{where}{e}") from None
    files = [(h_path, header.encode("ascii")), (c_path, source_c.encode("ascii"))]

    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{_shown(outdir)}: cannot create the output folder ({_reason(e)})") from None
    try:
        atomic_write_files(files)
    except OSError as e:
        raise ConfigError(f"{_shown(outdir)}: cannot write the C files there ({_reason(e)})") from None
    return [h_path, c_path]
