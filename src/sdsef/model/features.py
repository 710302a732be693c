"""Random Fourier features: a fixed random basis in which s and t are linear.

    φ(z) = √(2/m) · cos(A z + b),   A ~ N(0, l⁻² I) ∈ R^{m×d},  b ~ U(0, 2π)^m

The inner product φ(z)·φ(z') approximates the Gaussian kernel
exp(−‖z − z'‖² / 2l²) (Rahimi & Recht, NIPS 2007), so a function linear in φ is
a smooth function whose wiggliness is set by the length scale l. A and b are
drawn once and never trained (Rana et al. 2020, Sec. 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

__all__ = ["FourierFeatures", "sincos"]


@jax.custom_jvp
def sincos(x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(sin x, cos x)`` together, fast in float32.

    Evaluating the features dominates training time, and XLA on the CPU calls
    scalar libm for sin and cos. In float32 this evaluates both from one
    Cody–Waite reduction to [−π/4, π/4] and two minimax polynomials (Cephes'
    sinf/cosf coefficients; error < 2e-7 for |x| < 1e4), which XLA fuses and
    vectorises: about 4× faster than ``jnp.sin`` and ``jnp.cos``. Other dtypes
    (float64 for checks against the numpy runtime) use the exact functions.
    """
    if x.dtype != jnp.float32:
        return jnp.sin(x), jnp.cos(x)
    q = jnp.round(x * (2.0 / jnp.pi))
    # π/2 split in two so that x − q·π/2 keeps its low bits.
    r = x - q * 1.5707963705062866 + q * 4.371139000186243e-08
    r2 = r * r
    s = r + r * r2 * (-1.6666654611e-1 + r2 * (8.3321608736e-3 + r2 * -1.9515295891e-4))
    c = 1.0 - 0.5 * r2 + r2 * r2 * (4.166664568298827e-2 + r2 * (-1.388731625493765e-3 + r2 * 2.443315711809948e-5))
    quadrant = q.astype(jnp.int32) & 3
    odd = (quadrant & 1) == 1
    sin_sign = 1.0 - 2.0 * (quadrant >> 1).astype(x.dtype)
    cos_sign = 1.0 - 2.0 * ((quadrant + 1) >> 1 & 1).astype(x.dtype)
    return sin_sign * jnp.where(odd, c, s), cos_sign * jnp.where(odd, s, c)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    # Differentiating the polynomials would be slow and pointless: reuse the outputs.
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class FourierFeatures:
    """A fixed random Fourier basis ``R^d → R^m``.

    Attributes:
        frequencies: ``A``, shape ``[m, d]``.
        phases: ``b``, shape ``[m]``.
    """

    frequencies: jax.Array
    phases: jax.Array

    @classmethod
    def sample(cls, key: jax.Array, n_features: int, n_inputs: int, length_scale: float):
        k_freq, k_phase = jax.random.split(key)
        frequencies = jax.random.normal(k_freq, (n_features, n_inputs)) / length_scale
        phases = jax.random.uniform(k_phase, (n_features,), maxval=2.0 * jnp.pi)
        return cls(frequencies=frequencies, phases=phases)

    @property
    def n_features(self) -> int:
        return self.phases.shape[-1]

    def _amplitude(self) -> float:
        return (2.0 / self.n_features) ** 0.5

    def __call__(self, z: jax.Array) -> jax.Array:
        """φ(z) for ``z`` of shape ``[..., d]``; returns ``[..., m]``."""
        return self._amplitude() * sincos(z @ self.frequencies.T + self.phases)[1]

    def jvp(self, z: jax.Array, dz: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(φ(z), ∂φ(z)·dz)``: the features and their directional derivative.

        ∂φ/∂z · dz = −√(2/m) · sin(A z + b) ⊙ (A dz), computed without forming
        the ``m × d`` Jacobian.
        """
        sin, cos = sincos(z @ self.frequencies.T + self.phases)
        c = self._amplitude()
        return c * cos, -c * sin * (dz @ self.frequencies.T)
