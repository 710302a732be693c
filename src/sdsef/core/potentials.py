"""Latent potentials Φ(r), r = ψ(x) − ψ(x*), and their gradients: each defined once.

Any Φ with a unique minimum at r = 0, radially unbounded, makes V = Φ∘(ψ − ψ(x*))
a Lyapunov function for ẋ = −J_ψ⁻¹ ∇Φ: V̇ = −∇Φᵀ J_ψ J_ψ⁻¹ ∇Φ = −‖∇Φ‖² < 0
away from the goal (Rana et al. 2020, Thm. 1).

Every potential here is radial, Φ(r) = φ(‖r‖²), with ∇Φ(r) = r / ρ(‖r‖²):

- ``l2``:        Φ = ‖r‖,              ∇Φ = r/‖r‖ (unit latent speed, the paper's choice)
- ``soft-l2``:   Φ = √(‖r‖² + ε²),     ∇Φ = r/√(‖r‖² + ε²) (smooth at the goal)
- ``quadratic``: Φ = ½‖r‖²,            ∇Φ = r (exponential approach; no ρ)

A :class:`Potential` holds φ and ρ as functions of the squared norm s = ‖r‖²
against an array namespace ``xp`` (:mod:`math` for Python floats, numpy,
jax.numpy), and the same two as C expressions for :mod:`sdsef.export_c`. Each
caller sums s its own way — the numpy runtime's single state on Python floats,
its batches with ``einsum``, JAX with ``jnp.sum`` — so that each path keeps its
order of summation, and with it its results to the bit. This module imports
nothing: the numpy runtime and the model-file reader use it without JAX.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

__all__ = ["POTENTIALS", "REGISTRY", "Potential", "get_potential", "potential_gradient", "potential_value"]

Array = Any  # a Python float, a numpy array or a JAX array (traced or not)
OfSquare = Callable[[Array, float, ModuleType], Array]  # (s, ε², xp) ↦ φ(s) or ρ(s)


@dataclass(frozen=True, slots=True)
class Potential:
    """Φ(r) = φ(‖r‖²) with ∇Φ(r) = r / ρ(‖r‖²) (or ∇Φ(r) = r where ``divisor`` is None).

    Attributes:
        name: the name model files and configurations use.
        value: φ(s, ε², xp).
        divisor: ρ(s, ε², xp), or None for ∇Φ = r.
        c_value: φ in C, ``(variable holding s, literal of ε²) ↦ expression``.
        c_divisor: ρ in C, ``(variable, literal of ε²) ↦ (start, expression)``: the
            variable sums the r_i² onto ``start`` (ε² first: the order the
            exported code has always summed in).
        smooth: φ and ρ are differentiable at s = 0; where not (l2), autodiff
            sees them at s = 1 and the result 0 at r = 0 (:func:`potential_value`).
        uses_epsilon: whether ε enters at all (others ignore it, finite or not).
    """

    name: str
    value: OfSquare
    divisor: OfSquare | None
    c_value: Callable[[str, str], str]
    c_divisor: Callable[[str, str], tuple[str, str]] | None
    smooth: bool = True
    uses_epsilon: bool = False


REGISTRY: tuple[Potential, ...] = (
    Potential(
        name="l2",
        value=lambda s, eps2, xp: xp.sqrt(s),
        divisor=lambda s, eps2, xp: xp.sqrt(s),
        c_value=lambda s, eps2: f"sqrt({s})",
        c_divisor=lambda s, eps2: ("0.0", f"sqrt({s})"),
        smooth=False,
    ),
    Potential(
        name="soft-l2",
        value=lambda s, eps2, xp: xp.sqrt(s + eps2),
        divisor=lambda s, eps2, xp: xp.sqrt(s + eps2),
        c_value=lambda s, eps2: f"sqrt({s} + {eps2})",
        c_divisor=lambda s, eps2: (eps2, f"sqrt({s})"),
        uses_epsilon=True,
    ),
    Potential(
        name="quadratic",
        value=lambda s, eps2, xp: 0.5 * s,
        divisor=None,
        c_value=lambda s, eps2: f"0.5 * {s}",
        c_divisor=None,
    ),
)
POTENTIALS = tuple(p.name for p in REGISTRY)
_BY_NAME = {p.name: p for p in REGISTRY}


def get_potential(name: str) -> Potential:
    """The potential called ``name``; ValueError naming the choices for any other."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown potential {name!r}; choose one of {', '.join(POTENTIALS)}") from None


def _eps2(p: Potential, epsilon: float) -> float:
    # Only where ε enters: ε**2 of a huge ε raises OverflowError, and l2 never needed it.
    return epsilon**2 if p.uses_epsilon else 0.0


def potential_value(name: str, r: Array, epsilon: float) -> Array:
    """Φ(r) for a numpy or JAX array ``r`` of shape ``[..., n]``; returns ``[...]``.

    Where φ is not differentiable at 0 (l2), s = 0 is replaced by 1 under φ and
    the result by 0 (the double-where trick), so that the gradient at r = 0 is
    0 instead of NaN: f(x*) = 0 exactly, and training never sees a NaN from the
    goal sample.
    """
    p, xp = get_potential(name), r.__array_namespace__()
    if p.smooth:
        return p.value(xp.sum(r * r, axis=-1), _eps2(p, epsilon), xp)
    s = xp.sum(r * r, axis=-1, keepdims=True)
    nonzero = s > 0.0
    return xp.where(nonzero, p.value(xp.where(nonzero, s, 1.0), _eps2(p, epsilon), xp), 0.0)[..., 0]


def potential_gradient(name: str, r: Array, epsilon: float) -> Array:
    """∇Φ(r) for a numpy or JAX array ``r``, shape ``[..., n]``; exactly 0 at r = 0 for every potential."""
    p = get_potential(name)
    if p.divisor is None:
        return r
    xp = r.__array_namespace__()
    s = xp.sum(r * r, axis=-1, keepdims=True)
    if p.smooth:
        return r / p.divisor(s, _eps2(p, epsilon), xp)
    nonzero = s > 0.0
    norm = xp.where(nonzero, p.divisor(xp.where(nonzero, s, 1.0), _eps2(p, epsilon), xp), 0.0)
    return xp.where(norm > 0.0, r / xp.where(norm > 0.0, norm, 1.0), 0.0)
