"""The field f(x) and its Lyapunov function V(x) of a compiled model, at one state and for batches.

    ẋ = f(x) = −k · α(x_n) · J_ψ(x_n)⁻¹ ∇Φ(ψ(x_n) − ψ(x*_n)) / scale,
    V(x) = Φ(ψ(x_n) − ψ(x*_n)),    x_n = (x − anchor)·scale + x*_n,

with Φ and ∇Φ = r/ρ(‖r‖²) from :mod:`sdsef.core.potentials`, ψ and J_ψ⁻¹ the sweeps over
the model's layers (:mod:`sdsef.runtime.sweeps`, :mod:`sdsef.runtime.coupling`) and α its
speed (:mod:`sdsef.runtime.speed`; 1 without one). A single state ``[n]`` is evaluated on
Python floats, a batch ``[B, n]`` in chunks of rows with whole-array operations.

At the target exactly, the velocity is exactly zero and V = Φ(0), whatever the
potential: positions are normalised relative to the anchor, so x = anchor maps
onto x*_n bit for bit, and the target is checked for besides (it differs from
the anchor after ``with_goal(preserve="field")``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sdsef.runtime.checks import overflow
from sdsef.runtime.compiled import CompiledModel
from sdsef.runtime.sweeps import backward_batch, backward_one, forward_batch, forward_one

__all__ = ["CHUNK", "Field"]

CHUNK = 1024  # rows of a batch evaluated together
_LISTS = ("anchor", "goal_normalized", "scale", "target", "latent_goal")  # the model's vectors, also as lists


@dataclass(frozen=True, slots=True)
class Field:
    """f and V of ``model``; the lists are the model's vectors as Python floats, for the single-state path."""

    model: CompiledModel
    anchor: list[float]
    goal_normalized: list[float]
    scale: list[float]
    target: list[float]
    latent_goal: list[float]

    @classmethod
    def of(cls, model: CompiledModel) -> Field:
        """The field of ``model``, with the single-state path's lists derived from it."""
        return cls(model, *(getattr(model, name).tolist() for name in _LISTS))

    def replaced(self, **changes) -> Field:
        """The field of the model with ``changes`` to its vectors or factors (the layers and speed shared)."""
        model = replace(self.model, **changes)
        lists = {name: getattr(model, name).tolist() if name in changes else getattr(self, name) for name in _LISTS}
        return Field(model, **lists)

    # -- one state ------------------------------------------------------------
    def normalize_one(self, x: np.ndarray) -> list:
        """x_n of one state, as a list."""
        return [
            (xi - gi) * si + ni for xi, gi, si, ni in zip(x.tolist(), self.anchor, self.scale, self.goal_normalized)
        ]

    def latent_one(self, xn: list) -> list:
        """ψ(x_n) of one normalised state."""
        return forward_one(self.model.layers, xn)[0]

    def velocity_one(self, x: np.ndarray) -> np.ndarray:
        """f(x) at one finite state ``[n]``; ValueError where it is not finite, OverflowError from math.exp."""
        m = self.model
        if x.tolist() == self.target:
            return np.zeros(m.n_dim)
        xn = self.normalize_one(x)
        y, tape = forward_one(m.layers, xn)
        r = [yi - gi for yi, gi in zip(y, self.latent_goal)]
        pot = m.potential
        if pot.divisor is None:
            g = r
        else:
            norm = pot.divisor(sum(ri * ri for ri in r), m.eps2, math)
            if norm == 0.0:
                return np.zeros(m.n_dim)
            g = [ri / norm for ri in r]
        u = backward_one(m.layers, g, tape)
        coef = -m.speed_factor * (1.0 if m.speed is None else m.speed.alpha_one(xn))
        v = [coef * ui / si for ui, si in zip(u, self.scale)]
        if not all(map(math.isfinite, v)):
            raise overflow(x.tolist())
        if m.max_speed is not None:
            norm = math.sqrt(sum(vi * vi for vi in v))
            if norm > m.max_speed:
                f = m.max_speed / norm
                v = [vi * f for vi in v]
        return np.array(v)

    def potential_one(self, x: np.ndarray) -> float:
        """V(x) at one finite state ``[n]`` (inf where the flow overflows, never NaN)."""
        m = self.model
        if x.tolist() == self.target:
            return self.potential_at_goal()
        try:
            y = self.latent_one(self.normalize_one(x))
        except OverflowError:  # the flow's scale term overflows: V is beyond any float
            return math.inf
        sq = sum((yi - gi) ** 2 for yi, gi in zip(y, self.latent_goal))
        V = m.potential.value(sq, m.eps2, math)
        return V if V == V else math.inf  # NaN from an overflowed flow: V is beyond any float

    def potential_at_goal(self) -> float:
        """V at the target, Φ(0)."""
        return self.model.potential.value(0.0, self.model.eps2, math)

    # -- batches --------------------------------------------------------------
    def velocity_batch(self, X: np.ndarray) -> np.ndarray:
        """f at the finite states ``X`` ``[B, n]``; ValueError naming the first state where it is not finite."""
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported as a ValueError
            return _batched(self._velocity_chunk, X, X.shape)

    def potential_batch(self, X: np.ndarray) -> np.ndarray:
        """V at the finite states ``X`` ``[B, n]`` (inf where the flow overflows, with no numpy warning)."""
        with np.errstate(over="ignore", invalid="ignore"):
            return _batched(self._potential_chunk, X, X.shape[:1])

    def _velocity_chunk(self, X: np.ndarray) -> np.ndarray:
        m = self.model
        dX = X - m.anchor
        Z = dX * m.scale + m.goal_normalized
        Y, tape = forward_batch(m.layers, Z)
        R = Y - m.latent_goal
        pot = m.potential
        if pot.divisor is None:
            G = R
        else:
            norm = pot.divisor(np.einsum("bi,bi->b", R, R), m.eps2, np)[:, None]
            G = np.divide(R, norm, out=np.zeros_like(R), where=norm > 0.0)
        U = backward_batch(m.layers, G, tape)
        coef = (-m.speed_factor) * (np.ones(Z.shape[0]) if m.speed is None else m.speed.alpha_batch(Z))
        V = coef[:, None] * U / m.scale
        V[~np.any(X != m.target, axis=1)] = 0.0
        bad = ~np.isfinite(V)
        if bad.any():
            raise overflow(X[np.argwhere(bad)[0, 0]].tolist())
        if m.max_speed is not None:
            norm = np.sqrt(np.einsum("bi,bi->b", V, V))
            over = norm > m.max_speed
            if np.any(over):
                V[over] *= (m.max_speed / norm[over])[:, None]
        return V

    def _potential_chunk(self, X: np.ndarray) -> np.ndarray:
        m = self.model
        dX = X - m.anchor
        Y, _ = forward_batch(m.layers, dX * m.scale + m.goal_normalized)
        R = Y - m.latent_goal
        V = m.potential.value(np.einsum("bi,bi->b", R, R), m.eps2, np)
        V[np.isnan(V)] = np.inf  # an overflowed flow, as potential_one
        V[~np.any(X != m.target, axis=1)] = self.potential_at_goal()
        return V


def _batched(fn, X: np.ndarray, out_shape) -> np.ndarray:
    out = np.empty(out_shape)
    for i in range(0, X.shape[0], CHUNK):
        out[i : i + CHUNK] = fn(X[i : i + CHUNK])
    return out
