"""Piecewise Chebyshev tables of random-Fourier-feature functions (numpy only).

Every learned function of an SDS-EF model is a sum of random Fourier features,

    F_k(u) = Σ_j W_kj cos(a_j·u + b_j),     u ∈ R^d,

which costs m cosines (and, for the Jacobian, m sines) per evaluation. A
coupling layer's conditioner u ↦ (s(u), t(u)) has d = 1 input for every layer
of a 2-D model and d ∈ {1, 2} for a 3-D one, and the speed's argument of a 2-D
model has d = 2. Such a function of one or two variables is cheaper to
*tabulate* once: the box the inputs visit is cut into cells of half-width r and,
in each, F is replaced by its Chebyshev interpolant of degree D (tensor product
for d = 2). Evaluating it is then a cell lookup and (D + 1)^d multiply-adds per
output, with no transcendental function.

The Jacobian terms −∂F_k/∂u_i = Σ_j W_kj a_ji sin(a_j·u + b_j) are sums of the
same kind (sines instead of cosines) and are tabulated alongside, as sums in
their own right rather than as derivatives of the interpolant, which would
lose two or three digits to the differentiation.

Accuracy, a priori. For an output Σ_j w_j cos(a_j·u + b_j) (or sin), along
axis i the (D+1)-th derivative is at most M^(i) = Σ_j |w_j| |a_ji|^{D+1}, and
Chebyshev interpolation of degree D on an interval of half-width r errs by at
most M r^{D+1} / (2^D (D+1)!) (e.g. Mason & Handscomb, *Chebyshev Polynomials*,
2003, Thm 6.5); the tensor product adds the Lebesgue constant
Λ_D ≤ 1 + (2/π) log(D + 1) for the second axis. :func:`cell_half_width` picks r
so that this bound is ``TOLERANCE`` · max(1, Σ_j |w_j|) for every output — a
relative error of ~1e-14, the size of the rounding in the m-term sum itself.
Inputs outside the tabulated box are not extrapolated: :func:`evaluate`
reports them, and the caller computes them exactly.

Coefficients are kept in the Chebyshev basis (``coefficients``); the runtime's
single-state path reads each cell converted to powers of τ (``monomials``),
which at the degree used, 9, costs ~1e-13 relative — the conversion loses more
digits the higher the degree.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.polynomial import chebyshev

__all__ = ["TOLERANCE", "FeatureTable", "cell_half_width", "evaluate", "evaluate_one", "tabulate"]

TOLERANCE = 1e-14
DEGREES = {1: 9, 2: 9}  # per input dimension: (D + 1)^d coefficients per output and cell
MAX_CELLS = 1024  # a larger box is tabulated only around its centre; the rest is computed exactly


class FeatureTable(NamedTuple):
    """A piecewise Chebyshev interpolant of a vector function of d = 1 or 2 variables.

    The box ``[lo, lo + cells·2r]`` is cut into ``cells[i]`` intervals of width
    2r along axis i; ``coefficients[cell, k]`` is output k's Chebyshev series in
    the cell's local coordinates τ ∈ [−1, 1]^d (shape ``[D + 1]`` or
    ``[D + 1, D + 1]``), cells numbered row-major.
    """

    lo: tuple[float, ...]
    inv_width: float  # 1 / (2r): cells per unit length
    cells: tuple[int, ...]
    coefficients: np.ndarray  # [Π cells, outputs, (D + 1,) * d]
    # d = 1: per cell, the same polynomials in powers of τ for Horner's rule on
    # Python floats, rows highest degree first: ``monomials[cell][D − k][output]``
    # multiplies τ^k. (Converting degree D loses ~log10(2^(D−1)) digits, ~1e-13 here.)
    monomials: tuple[tuple[tuple[float, ...], ...], ...] | None = None

    @property
    def n_inputs(self) -> int:
        return len(self.cells)

    @property
    def n_outputs(self) -> int:
        return self.coefficients.shape[1]

    @property
    def degree(self) -> int:
        return self.coefficients.shape[-1] - 1


def _lebesgue(degree: int) -> float:
    return 1.0 + 2.0 / math.pi * math.log(degree + 1)


def cell_half_width(weights: np.ndarray, frequencies: np.ndarray, degree: int) -> float:
    """The largest cell half-width r at which every output's a priori error bound is TOLERANCE·max(1, Σ_j |w_kj|).

    ``weights`` is ``[outputs, m]`` (amplitude √(2/m) included) and
    ``frequencies`` ``[m, d]``.
    """
    d = frequencies.shape[1]
    absw = np.abs(weights)
    derivative_bound = sum(absw @ np.abs(frequencies[:, i]) ** (degree + 1) for i in range(d))
    derivative_bound = derivative_bound * _lebesgue(degree) ** (d - 1)  # [outputs]
    target = TOLERANCE * np.maximum(1.0, absw.sum(axis=1))
    with np.errstate(divide="ignore"):
        ratio = target * 2.0**degree * math.factorial(degree + 1) / derivative_bound
    return float(ratio.min()) ** (1.0 / (degree + 1))


def _features_on_grid(cos_weights, sin_weights, frequencies, phases, axes: list[np.ndarray]) -> np.ndarray:
    """W_c cos(A u + b) and W_s sin(A u + b) on the tensor grid ``axes``: ``[outputs, len(axes[0]), ...]``."""
    if len(axes) == 1:
        th = np.outer(axes[0], frequencies[:, 0]) + phases
        return np.concatenate([cos_weights @ np.cos(th).T, sin_weights @ np.sin(th).T])
    # cos(α + β) = cos α cos β − sin α sin β and sin(α + β) = sin α cos β + cos α sin β
    # with α = a₁u₁, β = a₂u₂ + b: the grid's N₁·N₂ points cost (N₁ + N₂)·m sines
    # and cosines and two matrix products per output.
    first = np.outer(axes[0], frequencies[:, 0])
    second = np.outer(axes[1], frequencies[:, 1]) + phases
    c1, s1, c2, s2 = np.cos(first), np.sin(first), np.cos(second), np.sin(second)
    return np.stack(
        [(c1 * w) @ c2.T - (s1 * w) @ s2.T for w in cos_weights]
        + [(s1 * w) @ c2.T + (c1 * w) @ s2.T for w in sin_weights]
    )


def tabulate(weights, frequencies, phases, lo, hi, *, derivatives: bool = False) -> FeatureTable:
    """Tabulate F(u) = W cos(A u + b) on the box [lo, hi] (d = 1 or 2 inputs).

    Args:
        weights: ``W`` ``[outputs, m]``, the feature amplitude √(2/m) included.
        frequencies: ``A`` ``[m, d]``; ``phases``: ``b`` ``[m]``.
        lo, hi: the corners of the box (``[d]`` each) the inputs are expected in.
        derivatives: also tabulate −∂F_k/∂u_i = Σ_j W_kj A_ji sin(a_j·u + b_j),
            appended as outputs ``outputs + k·d + i``.
    """
    weights = np.asarray(weights, dtype=np.float64)
    frequencies = np.asarray(frequencies, dtype=np.float64)
    phases = np.asarray(phases, dtype=np.float64)
    d = frequencies.shape[1]
    sin_weights = (
        (weights[:, None, :] * frequencies.T[None, :, :]).reshape(-1, weights.shape[1])
        if derivatives
        else np.zeros((0, weights.shape[1]))
    )
    if d not in DEGREES:
        raise ValueError(f"tables take 1 or 2 inputs, not {d}")
    degree = DEGREES[d]
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise ValueError(f"the box to tabulate must be finite with lo <= hi, got {lo} and {hi}")
    r = cell_half_width(np.concatenate([weights, sin_weights]), frequencies, degree)
    width = 2.0 * min(r, float((hi - lo).max()) / 2.0 + 1e-12)
    cells = np.maximum(np.ceil((hi - lo) / width), 1.0)
    if cells.prod() > MAX_CELLS:  # keep the cells small; tabulate the middle of the box
        centre = 0.5 * (lo + hi)
        cells = np.minimum(cells, math.floor(MAX_CELLS ** (1.0 / d)))
        lo = centre - 0.5 * cells * width
    cells = cells.astype(int)
    # Chebyshev points of the first kind, ξ_j = cos(π (j + ½) / (D + 1)), in every cell.
    xi = np.cos(math.pi * (np.arange(degree + 1) + 0.5) / (degree + 1))
    axes = [(lo[i] + width * (np.arange(cells[i])[:, None] + 0.5) + 0.5 * width * xi).ravel() for i in range(d)]
    values = _features_on_grid(weights, sin_weights, frequencies, phases, axes)  # [c, P₁(D+1), ...]
    # Discrete cosine transform: c_k = (2 − δ_k0)/(D + 1) Σ_j f(ξ_j) T_k(ξ_j).
    transform = 2.0 / (degree + 1) * np.cos(np.outer(np.arange(degree + 1), np.arccos(xi)))
    transform[0] *= 0.5
    c = values.shape[0]
    if d == 1:
        coef = np.einsum("kj,cpj->pck", transform, values.reshape(c, cells[0], degree + 1))
    else:
        grid = values.reshape(c, cells[0], degree + 1, cells[1], degree + 1)
        coef = np.einsum("kj,lm,cpjqm->pqckl", transform, transform, grid).reshape(
            cells[0] * cells[1], c, degree + 1, degree + 1
        )
    coef = np.ascontiguousarray(coef)
    coef.setflags(write=False)
    monomials = None
    if d == 1:
        # T_k(τ) = Σ_i P[i, k] τ^i, so the power-series coefficients are coef @ Pᵀ.
        powers = np.zeros((degree + 1, degree + 1))
        for k in range(degree + 1):
            powers[: k + 1, k] = chebyshev.cheb2poly(np.eye(k + 1)[k])
        mono = coef @ powers.T  # [cells, outputs, D + 1], ascending powers
        monomials = tuple(tuple(tuple(row) for row in cell.T[::-1].tolist()) for cell in mono)
    return FeatureTable(tuple(float(v) for v in lo), 1.0 / width, tuple(int(v) for v in cells), coef, monomials)


def _basis(tau: np.ndarray, degree: int) -> np.ndarray:
    """T_0(τ) … T_D(τ) for an array τ ``[N]``: ``[N, D + 1]``, by T_{k+1} = 2τT_k − T_{k−1}."""
    out = np.empty((tau.shape[0], degree + 1))
    out[:, 0] = 1.0
    out[:, 1] = tau
    two_tau = 2.0 * tau
    for k in range(2, degree + 1):
        np.multiply(two_tau, out[:, k - 1], out=out[:, k])
        out[:, k] -= out[:, k - 2]
    return out


def evaluate(table: FeatureTable, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The table at the rows of ``U`` ``[N, d]``: ``(values [N, outputs], inside [N])``.

    Rows outside the tabulated box (or not finite) have ``inside`` False and
    meaningless values: compute those exactly.
    """
    q = (U - np.asarray(table.lo)) * table.inv_width
    cells = np.asarray(table.cells)
    inside = np.all((q >= 0.0) & (q < cells), axis=1)
    q = np.where(inside[:, None], q, 0.5)
    index = q.astype(np.intp)  # q ≥ 0: truncation is the floor
    tau = 2.0 * (q - index) - 1.0
    degree = table.degree
    if table.n_inputs == 1:
        return np.einsum("nck,nk->nc", table.coefficients[index[:, 0]], _basis(tau[:, 0], degree)), inside
    coef = table.coefficients[index[:, 0] * table.cells[1] + index[:, 1]]
    inner = np.einsum("nckl,nl->nck", coef, _basis(tau[:, 1], degree))
    return np.einsum("nck,nk->nc", inner, _basis(tau[:, 0], degree)), inside


def _basis_one(t: float, degree: int) -> list[float]:
    two_t, previous, current = 2.0 * t, 1.0, t
    out = [1.0, t]
    for _ in range(degree - 1):
        previous, current = current, two_t * current - previous
        out.append(current)
    return out


def evaluate_one(table: FeatureTable, u: list[float]) -> list[float] | None:
    """The table at one point ``u`` (a list of d floats), or None outside the box."""
    lo, inv, cells, coef, _ = table
    degree = coef.shape[-1] - 1
    q0 = (u[0] - lo[0]) * inv
    if not 0.0 <= q0 < cells[0]:
        return None
    i0 = int(q0)
    basis0 = _basis_one(2.0 * (q0 - i0) - 1.0, degree)
    if len(cells) == 1:
        return np.dot(coef[i0], basis0).tolist()
    q1 = (u[1] - lo[1]) * inv
    if not 0.0 <= q1 < cells[1]:
        return None
    i1 = int(q1)
    inner = np.dot(coef[i0 * cells[1] + i1], _basis_one(2.0 * (q1 - i1) - 1.0, degree))
    return np.dot(inner, basis0).tolist()
