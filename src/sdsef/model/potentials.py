"""Latent potentials Φ(r), r = ψ(x) − ψ(x*), and their gradients.

Any Φ with a unique minimum at r = 0, radially unbounded, makes V = Φ∘(ψ − ψ(x*))
a Lyapunov function for ẋ = −J_ψ⁻¹ ∇Φ: V̇ = −∇Φᵀ J_ψ J_ψ⁻¹ ∇Φ = −‖∇Φ‖² < 0
away from the goal (Rana et al. 2020, Thm. 1).

- ``l2``:        Φ = ‖r‖,              ∇Φ = r/‖r‖ (unit latent speed, the paper's choice)
- ``soft-l2``:   Φ = √(‖r‖² + ε²),     ∇Φ = r/√(‖r‖² + ε²) (smooth at the goal)
- ``quadratic``: Φ = ½‖r‖²,            ∇Φ = r (exponential approach)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sdsef.modelspec import POTENTIALS

__all__ = ["POTENTIALS", "potential_gradient", "potential_value"]


def _safe_norm(r):
    # ‖r‖ whose gradient at r = 0 is 0 instead of NaN (the double-where trick),
    # so that f(x*) = 0 exactly and training never sees a NaN from the goal sample.
    sq = jnp.sum(r * r, axis=-1, keepdims=True)
    nonzero = sq > 0.0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)


def potential_value(name: str, r: jax.Array, epsilon: float) -> jax.Array:
    """Φ(r) for ``r`` of shape ``[..., n]``; returns ``[...]``."""
    if name == "l2":
        return _safe_norm(r)[..., 0]
    if name == "soft-l2":
        return jnp.sqrt(jnp.sum(r * r, axis=-1) + epsilon**2)
    if name == "quadratic":
        return 0.5 * jnp.sum(r * r, axis=-1)
    raise ValueError(f"unknown potential {name!r}; choose one of {', '.join(POTENTIALS)}")


def potential_gradient(name: str, r: jax.Array, epsilon: float) -> jax.Array:
    """∇Φ(r), shape ``[..., n]``; exactly 0 at r = 0 for every potential."""
    if name == "l2":
        norm = _safe_norm(r)
        return jnp.where(norm > 0.0, r / jnp.where(norm > 0.0, norm, 1.0), 0.0)
    if name == "soft-l2":
        return r / jnp.sqrt(jnp.sum(r * r, axis=-1, keepdims=True) + epsilon**2)
    if name == "quadratic":
        return r
    raise ValueError(f"unknown potential {name!r}; choose one of {', '.join(POTENTIALS)}")
