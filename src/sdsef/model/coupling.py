"""One affine coupling layer (Dinh et al., "Density estimation using Real NVP", ICLR 2017).

The state z ∈ R^n is split into a conditioning part z_a and an updated part z_b:

    forward:   y_a = z_a,   y_b = z_b ⊙ exp(s(z_a)) + t(z_a)
    inverse:   z_a = y_a,   z_b = (y_b − t(y_a)) ⊙ exp(−s(y_a))

with s(z_a) = W_s φ(z_a) and t(z_a) = W_t φ(z_a) linear in random Fourier
features φ (Rana et al. 2020, Sec. 4). The Jacobian is block lower-triangular,

    J = [[ I,                        0          ],
         [ diag(z_b e^s) ∂s + ∂t,    diag(e^s)  ]],

so J v and J⁻¹ v cost one directional derivative of (s, t) each, and
det J = exp(Σ s) > 0: the layer is a diffeomorphism whatever its weights.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

from sdsef.model.features import FourierFeatures

__all__ = ["AffineCoupling"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class AffineCoupling:
    """An affine coupling layer on R^n acting on ``[..., n]`` arrays.

    Attributes:
        features: the fixed random basis φ on the conditioning part.
        scale_weights: ``W_s``, shape ``[n_b, m]``; zero gives s = 0.
        shift_weights: ``W_t``, shape ``[n_b, m]``; zero gives t = 0.
        split: z_a, z_b are ``z[..., :split]`` and ``z[..., split:]`` ...
        flip: ... or the other way round, so that successive layers alternate.
    """

    features: FourierFeatures
    scale_weights: jax.Array
    shift_weights: jax.Array
    split: int = field(metadata=dict(static=True))
    flip: bool = field(metadata=dict(static=True))

    @classmethod
    def identity(cls, key, n_dim: int, flip: bool, n_features: int, length_scale: float):
        """A layer initialised to the identity map (zero output weights)."""
        split = n_dim // 2
        n_cond = n_dim - split if flip else split
        n_upd = n_dim - n_cond
        features = FourierFeatures.sample(key, n_features, n_cond, length_scale)
        zeros = jnp.zeros((n_upd, n_features))
        return cls(features, zeros, zeros, split=split, flip=flip)

    # -- splitting ---------------------------------------------------------
    def _parts(self, z):
        lo, hi = z[..., : self.split], z[..., self.split :]
        return (hi, lo) if self.flip else (lo, hi)

    def _join(self, a, b):
        return jnp.concatenate((b, a) if self.flip else (a, b), axis=-1)

    def scale_and_shift(self, z_a: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(s(z_a), t(z_a))``."""
        phi = self.features(z_a)
        return phi @ self.scale_weights.T, phi @ self.shift_weights.T

    def _scale_and_shift_jvp(self, z_a, dz_a):
        phi, dphi = self.features.jvp(z_a, dz_a)
        s, t = phi @ self.scale_weights.T, phi @ self.shift_weights.T
        ds, dt = dphi @ self.scale_weights.T, dphi @ self.shift_weights.T
        return s, t, ds, dt

    # -- the map -----------------------------------------------------------
    def forward(self, z: jax.Array) -> jax.Array:
        z_a, z_b = self._parts(z)
        s, t = self.scale_and_shift(z_a)
        return self._join(z_a, z_b * jnp.exp(s) + t)

    def inverse(self, y: jax.Array) -> jax.Array:
        y_a, y_b = self._parts(y)
        s, t = self.scale_and_shift(y_a)
        return self._join(y_a, (y_b - t) * jnp.exp(-s))

    # -- Jacobian terms, evaluated at the layer's input z ------------------
    def jvp(self, z: jax.Array, u: jax.Array) -> jax.Array:
        """``J(z) u``."""
        z_a, z_b = self._parts(z)
        u_a, u_b = self._parts(u)
        s, _, ds, dt = self._scale_and_shift_jvp(z_a, u_a)
        e = jnp.exp(s)
        return self._join(u_a, e * u_b + z_b * e * ds + dt)

    def inverse_jvp(self, z: jax.Array, v: jax.Array) -> jax.Array:
        """``J(z)⁻¹ v`` by block forward substitution: u_a = v_a, then
        u_b = e^{−s} ⊙ (v_b − ∂t·u_a) − z_b ⊙ ∂s·u_a."""
        z_a, z_b = self._parts(z)
        v_a, v_b = self._parts(v)
        s, _, ds, dt = self._scale_and_shift_jvp(z_a, v_a)
        return self._join(v_a, (v_b - dt) * jnp.exp(-s) - z_b * ds)

    def log_det_jacobian(self, z: jax.Array) -> jax.Array:
        """``log det J(z) = Σ s(z_a)``."""
        s, _ = self.scale_and_shift(self._parts(z)[0])
        return jnp.sum(s, axis=-1)
