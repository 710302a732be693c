"""A learned positive speed factor α(x) = exp(w·φ(x) + c).

Multiplying a stable field by any α(x) > 0 keeps its Lyapunov function
(V̇ becomes α·V̇ < 0), so the speed along the learned paths can be fitted freely.
The authors' code uses a small MLP for log α; a linear function of random
Fourier features is as expressive at this scale, and keeps inference to the same
two primitives as the flow (one matrix product, one cos).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from sdsef.model.features import FourierFeatures

__all__ = ["SpeedScaling"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class SpeedScaling:
    features: FourierFeatures
    weights: jax.Array  # [m]
    bias: jax.Array  # []

    @classmethod
    def unit(cls, key, n_dim: int, n_features: int, length_scale: float):
        """α ≡ 1 at initialisation."""
        features = FourierFeatures.sample(key, n_features, n_dim, length_scale)
        return cls(features, jnp.zeros(n_features), jnp.zeros(()))

    def __call__(self, x):
        """α(x) > 0 for ``x`` of shape ``[..., n]``; returns ``[..., 1]``."""
        return jnp.exp(self.features(x) @ self.weights + self.bias)[..., None]
