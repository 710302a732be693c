"""sin and cos together for whole arrays, π split for exact range reduction, and the runtime's array guards (numpy only).

θ = q·π + r with q = rint(θ/π) and |r| ≤ π/2; then sin θ = (−1)^q sin r and
cos θ = (−1)^q cos r, with sin r, cos r from their Taylor series to degree 23
and 22 (remainder < 2e-18 on |r| ≤ π/2). π is split into PI_HI, which has 33
significant bits so that q·PI_HI is exact for |q| < 2^20, and PI_LO, the
double nearest π − PI_HI: r is then exact to rounding for |θ| ≤ SINCOS_LIMIT.
Outside that range (or for non-finite θ) np.sin and np.cos are used instead.
The C export (:mod:`sdsef.export_c`) uses the same scheme with a π/2 reduction.

Beside them, what every part of the evaluation shares: :func:`frozen`, the read-only
float64 arrays a compiled model is made of, and :data:`TAME`, the bound below which a
single-state numpy call cannot overflow (so needs no ``np.errstate``).
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np

__all__ = [
    "COS_COEFFS",
    "INV_PI",
    "PI_HI",
    "PI_LO",
    "RINT_MAGIC",
    "SINCOS_LIMIT",
    "SIN_COEFFS",
    "TAME",
    "frozen",
    "pi_split",
    "sincos",
]

_PI_DIGITS = "3.14159265358979323846264338327950288419716939937510582097494459230781640628620899"


def pi_split(divisor: int = 1) -> tuple[float, float]:
    """π/divisor as HI + LO: HI with 33 significant bits, LO the double nearest the rest."""
    with localcontext() as ctx:
        ctx.prec = 80
        x = Decimal(_PI_DIGITS) / divisor
        hi_bits = np.float64(float(x)).view(np.uint64) & np.uint64(~((1 << 20) - 1) & ((1 << 64) - 1))
        hi = float(hi_bits.view(np.float64))
        lo = float(x - Decimal(hi))
    return hi, lo


PI_HI, PI_LO = pi_split()
INV_PI = 1.0 / math.pi
SINCOS_LIMIT = 1e5
# Horner coefficients, innermost first: sin r = r·Σ_k S_k r^{2k}, cos r = Σ_k C_k r^{2k}.
SIN_COEFFS = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(11, -1, -1))
COS_COEFFS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(11, -1, -1))
RINT_MAGIC = 6755399441055744.0  # 1.5·2^52: (x + M) − M rounds x to an integer, ties to even
# Σ|z| of a numpy call's inputs below this keeps A·z, the feature sums and M·v finite (the
# model's values are at most MAX_MAGNITUDE = 1e12), so numpy cannot warn; above it (or for
# inf and NaN, which an overflowing flow hands on) the single-state path silences numpy, whose
# result the caller checks. The test costs a few hundred ns, an np.errstate a few µs.
TAME = 1e250


def frozen(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array that cannot be written to."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def sincos(
    theta: np.ndarray, want_sin: bool = True, bound: float | None = None
) -> tuple[np.ndarray | None, np.ndarray]:
    """``(sin θ, cos θ)`` of a float64 array, both from one range reduction.

    Accurate to ~4e-16 absolute (the same as ``np.sin``/``np.cos`` to within a
    couple of ulps). With ``want_sin=False`` the sine is skipped (None is
    returned for it). ``bound``, if given, is a known upper bound of |θ| that
    spares the scan for out-of-range values.
    """
    if bound is None or not bound <= SINCOS_LIMIT:
        lo, hi = theta.min(initial=0.0), theta.max(initial=0.0)
        if not (-SINCOS_LIMIT <= lo and hi <= SINCOS_LIMIT):  # also catches NaN
            return (np.sin(theta) if want_sin else None), np.cos(theta)
    # t = θ/π + 1.5·2^52 holds q = rint(θ/π) in its low mantissa bits, so that
    # q = t − 1.5·2^52 exactly and the lowest bit of t's integer view is q's parity.
    t = theta * INV_PI
    t += RINT_MAGIC
    q = t - RINT_MAGIC
    r = q * PI_HI
    np.subtract(theta, r, out=r)
    q *= PI_LO
    r -= q
    # (−1)^q as the sign bit: sin θ = sin((−1)^q r) and cos θ = (−1)^q cos r.
    sign = t.view(np.int64)
    np.left_shift(sign, 63, out=sign)
    r2 = np.multiply(r, r)
    c = r2 * COS_COEFFS[0]
    for coef in COS_COEFFS[1:-1]:
        c += coef
        c *= r2
    c += COS_COEFFS[-1]
    c.view(np.int64).__ixor__(sign)
    if not want_sin:
        return None, c
    r.view(np.int64).__ixor__(sign)
    s = np.multiply(r2, SIN_COEFFS[0], out=q)
    for coef in SIN_COEFFS[1:-1]:
        s += coef
        s *= r2
    s += SIN_COEFFS[-1]
    s *= r
    return s, c
