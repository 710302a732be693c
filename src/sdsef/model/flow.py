"""The diffeomorphism ψ = ψ_K ∘ … ∘ ψ_1, a stack of affine coupling layers.

By the chain rule J_ψ(x) = J_K(z_{K−1}) ⋯ J_1(z_0) with z_0 = x and
z_k = ψ_k(z_{k−1}), hence

    J_ψ(x)⁻¹ v = J_1(z_0)⁻¹ ( J_2(z_1)⁻¹ ( ⋯ J_K(z_{K−1})⁻¹ v ))

— one forward sweep to record the z_k, one backward sweep of cheap triangular
solves. No n×n matrix is formed or inverted on this path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from sdsef.model.coupling import AffineCoupling

__all__ = ["Flow"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Flow:
    """A composition of coupling layers, alternating which half is conditioned."""

    layers: tuple[AffineCoupling, ...]

    @classmethod
    def identity(cls, key, n_dim: int, n_layers: int, n_features: int, length_scale: float):
        keys = jax.random.split(key, n_layers)
        return cls(
            tuple(AffineCoupling.identity(k, n_dim, bool(i % 2), n_features, length_scale) for i, k in enumerate(keys))
        )

    @property
    def n_dim(self) -> int:
        layer = self.layers[0]
        return layer.scale_weights.shape[-2] + layer.features.frequencies.shape[-1]

    def __call__(self, x):
        """ψ(x) for ``x`` of shape ``[..., n]``."""
        for layer in self.layers:
            x = layer.forward(x)
        return x

    def inverse(self, y: jax.Array) -> jax.Array:
        """ψ⁻¹(y), exact up to rounding."""
        for layer in reversed(self.layers):
            y = layer.inverse(y)
        return y

    def _inputs(self, x):
        # The input of every layer, z_0 … z_{K−1}, plus the output z_K.
        zs = [x]
        for layer in self.layers:
            zs.append(layer.forward(zs[-1]))
        return zs

    def forward_and_inverse_jvp(
        self, x: jax.Array, v_of_y: Callable[[jax.Array], jax.Array]
    ) -> tuple[jax.Array, jax.Array]:
        """``(y, J_ψ(x)⁻¹ v)`` where ``v = v_of_y(y)`` depends on ``y = ψ(x)``.

        The policy needs ∇Φ at ψ(x) before it can pull it back, so the vector
        is given as a function of y: one forward sweep serves both.
        """
        zs = self._inputs(x)
        y = zs[-1]
        u = v_of_y(y)
        for layer, z in zip(reversed(self.layers), reversed(zs[:-1])):
            u = layer.inverse_jvp(z, u)
        return y, u

    def inverse_jvp(self, x: jax.Array, v: jax.Array) -> jax.Array:
        """``J_ψ(x)⁻¹ v``."""
        return self.forward_and_inverse_jvp(x, lambda _: v)[1]

    def jvp(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """``J_ψ(x) u``."""
        for layer in self.layers:
            u = layer.jvp(x, u)
            x = layer.forward(x)
        return u

    def jacobian(self, x: jax.Array) -> jax.Array:
        """Dense ``J_ψ(x)`` ``[..., n, n]``, for tests and analysis (not the hot path)."""
        eye = jnp.eye(x.shape[-1], dtype=x.dtype)
        cols = jax.vmap(lambda e: self.jvp(x, jnp.broadcast_to(e, x.shape)))(eye)
        return jnp.moveaxis(cols, 0, -1)

    def log_det_jacobian(self, x: jax.Array) -> jax.Array:
        """``log det J_ψ(x)`` (always finite: every factor is exp(Σ s) > 0)."""
        total = jnp.zeros(x.shape[:-1], x.dtype)
        for layer in self.layers:
            total = total + layer.log_det_jacobian(x)
            x = layer.forward(x)
        return total
