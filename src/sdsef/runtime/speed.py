"""The learned speed α of a model, arranged for evaluation: its numbers, its table and its math together.

    α(x_n) = exp(w·φ(x_n) + c),    φ_j(x) = √(2/m) cos(a_j·x + b_j),

a positive scalar field that multiplies the velocity; it changes how fast the paths are
traversed, never the paths nor the sign of V̇ (α > 0), so the field stays stable
whatever its weights. Like a coupling layer's conditioner
(:mod:`sdsef.runtime.coupling`), w·φ is evaluated at one state around one m-sized
product, for a batch with :func:`~sdsef.runtime.numerics.sincos`, and, for a 2-D model,
from a piecewise Chebyshev table (:mod:`sdsef.runtime.chebyshev`, a priori error
1e-14 · max(1, Σ_j |w_j|)) inside the box it was built on, exactly outside it. A
model without a learned speed has none (α = 1: the field's ``speed`` is None).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sdsef.core.modelspec import SpeedSpec
from sdsef.runtime.chebyshev import FeatureTable, evaluate, evaluate_one, tabulate
from sdsef.runtime.numerics import TAME, frozen, sincos

__all__ = ["RuntimeSpeed"]


@dataclass(frozen=True, slots=True, eq=False)
class RuntimeSpeed:
    """α(x_n) = exp(w·φ(x_n) + c), with √(2/m) folded into ``weights``; :meth:`compile` builds it from a file's."""

    frequencies: np.ndarray  # [m, n]
    phases: np.ndarray  # [m]
    weights: np.ndarray  # [m]
    bias: float
    angle_matrix: np.ndarray  # [m, n + 1] (bias column last)
    frequencies_t: np.ndarray  # [n, m]
    table: FeatureTable | None = None  # w·φ(x_n) tabulated (n = 2), or None

    @classmethod
    def compile(cls, spec: SpeedSpec) -> RuntimeSpeed:
        """The speed of the file, its weights times the feature amplitude √(2/m), without a table."""
        A, b = spec.frequencies, spec.phases
        w = spec.weights * math.sqrt(2.0 / b.shape[0])
        return cls(
            frozen(A), frozen(b), frozen(w), spec.bias, frozen(np.concatenate([A, b[:, None]], axis=1)), frozen(A.T)
        )

    def with_table(self, lo: np.ndarray, hi: np.ndarray) -> RuntimeSpeed:
        """This speed with w·φ tabulated on the box [lo, hi] of x_n (n = 1 or 2), exact outside it."""
        return replace(self, table=tabulate(self.weights[None, :], self.frequencies, self.phases, lo, hi))

    def alpha_one(self, xn: list) -> float:
        """α at one normalised state (a list)."""
        if self.table is not None:
            r = evaluate_one(self.table, xn)
            if r is not None:
                return math.exp(r[0] + self.bias)
        if not sum(map(abs, xn)) < TAME:
            with np.errstate(all="ignore"):
                return math.exp(self._sum_one(xn) + self.bias)
        return math.exp(self._sum_one(xn) + self.bias)

    def _sum_one(self, xn: list) -> float:
        th = np.dot(self.angle_matrix, np.array(xn + [1.0]))
        np.cos(th, out=th)
        return float(np.dot(self.weights, th))

    def alpha_batch(self, Z: np.ndarray) -> np.ndarray:
        """α at the normalised states ``Z`` ``[B, n]``."""
        if self.table is None:
            arg = self._sum_batch(Z)
        else:
            values, inside = evaluate(self.table, Z)
            arg = values[:, 0]
            if not inside.all():
                arg[~inside] = self._sum_batch(Z[~inside])
        return np.exp(arg + self.bias)

    def _sum_batch(self, Z: np.ndarray) -> np.ndarray:
        th = Z @ self.frequencies_t
        th += self.phases
        return sincos(th, want_sin=False)[1] @ self.weights
