"""The C kernels, one static function per size or kind: sin/cos of m angles, a layer's forward and backward step.

A model's layers share kernels where their kinds agree (conditioning slice,
updated slice, m, and the table's degree if the C code uses one), so that
the source grows with the number of distinct kinds, not of layers.
"""

from __future__ import annotations

import math

from sdsef.export_c.literals import number
from sdsef.runtime import SINCOS_LIMIT, pi_split
from sdsef.runtime.coupling import RuntimeCoupling
from sdsef.runtime.numerics import RINT_MAGIC

__all__ = [
    "COS4_COEFFS",
    "PIO2_HI",
    "PIO2_LO",
    "SIN4_COEFFS",
    "LayerKind",
    "c_table_degree",
    "layer_backward_function",
    "layer_forward_function",
    "layer_kind",
    "layer_tag",
    "sincos_function",
]

LayerKind = tuple[int, int, int, int, int]  # a0, d_a, b0, d_b, m


def _horner(var: str, coeffs, u: str, indent: str = "        ") -> str:
    lines = [f"{indent}double {var} = {number(coeffs[0])};"]
    lines += [f"{indent}{var} = {var} * {u} + {number(c)};" for c in coeffs[1:]]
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


def sincos_function(p: str, m: int) -> str:
    """C for sin and cos of ``m`` angles together (the runtime's scheme with a π/2 reduction)."""
    M = number(RINT_MAGIC)
    return f"""\
/* sin x[j] and cos x[j], j < {m}: x = q*pi/2 + r with |r| <= pi/4, the Taylor series of
   sin r and cos r to degree 15 and 16, then the quadrant q mod 4 (error < 3e-16).
   Branch-free, so the loop vectorises; |x| > {SINCOS_LIMIT:g} and non-finite x go to
   libm afterwards. (x + M) - M with M = 1.5*2^52 rounds to an integer. */
static void {p}_sincos_{m}(const double *restrict x, double *restrict s, double *restrict c)
{{
    int j;
    for (j = 0; j < {m}; ++j) {{
        const double q = (double)(x[j] * {number(2.0 / math.pi)} + {M}) - {M};
        const double r = (x[j] - q * {number(PIO2_HI)}) - q * {number(PIO2_LO)};
        const double h = (double)(q * 0.5 + {M}) - {M};
        const double o = q - 2.0 * h; /* q = 2h + o, o in {{-1, 0, 1}} */
        const double even = 1.0 - o * o;
        const double hh = (double)(h * 0.5 + {M}) - {M};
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
        if (!(fabs(x[j]) <= {number(SINCOS_LIMIT)})) {{
            s[j] = sin(x[j]);
            c[j] = cos(x[j]);
        }}
    }}
}}
"""


def layer_forward_function(p: str, kind: LayerKind, degree: int | None) -> str:
    """C for one kind of layer: the forward step, keeping b, e^s and the Jacobian term M for the backward one.

    With ``degree`` (a layer of one conditioning input and a table), the forward
    step first looks z_a up in the table and runs Horner's rule on its row; the
    m features are summed only when z_a is outside the table.
    """
    a0, da, b0, db, m = kind
    tag = layer_tag(kind, degree)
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


def layer_backward_function(p: str, a0: int, da: int, b0: int, db: int) -> str:
    """C for v ← J⁻¹v through one kind of layer, from what its forward step kept."""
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


def layer_kind(L: RuntimeCoupling) -> LayerKind:
    """What the layer's kernels are specialised to."""
    return (L.a0, L.n_cond, L.b0, L.n_upd, L.n_features)


def c_table_degree(L: RuntimeCoupling) -> int | None:
    """The degree of the layer's table if the C code uses it (1-D tables only), else None."""
    if L.table is None or L.table.monomials is None:
        return None
    return L.table.degree


def layer_tag(kind: LayerKind, degree: int | None) -> str:
    """The suffix of a forward kernel's name."""
    return "_".join(map(str, kind)) + (f"_t{degree}" if degree else "")
