"""The SDS-EF policy: the natural-gradient field of a latent potential.

    ẋ = f(x) = −α(x) · J_ψ(x)⁻¹ ∇Φ(ψ(x) − ψ(x*))

(Rana et al., "Euclideanizing Flows", L4DC 2020, Eq. 5.) Because ψ is a
diffeomorphism and α > 0, V(x) = Φ(ψ(x) − ψ(x*)) decreases along every solution
and x* is globally asymptotically stable — for *any* parameter values, which is
why training can never break the guarantee.

The policy computes in the normalised space of its training data; ``__call__``
and :meth:`Policy.potential` take and return data units.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.data.demos import Normalizer
from sdsef.errors import ConfigError
from sdsef.model.flow import Flow
from sdsef.model.potentials import POTENTIALS, potential_gradient, potential_value
from sdsef.model.speed import SpeedScaling
from sdsef.modelspec import MAX_FEATURES, MAX_LAYERS

__all__ = ["ModelConfig", "Policy"]


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the policy; the defaults are the paper's.

    Attributes:
        n_layers: K, the number of coupling layers.
        n_features: m, random Fourier features per layer (and for α).
        length_scale: l of the features, in normalised units (data span 1).
        potential: ``"l2"`` (paper), ``"soft-l2"`` or ``"quadratic"``.
        epsilon: smoothing radius of ``soft-l2``, normalised units.
        learn_speed: learn the positive speed factor α(x) (the authors' code does).
    """

    n_layers: int = 10
    n_features: int = 200
    length_scale: float = 0.45
    potential: str = "l2"
    epsilon: float = 0.02
    learn_speed: bool = True

    def __post_init__(self):
        # The model file's bounds (sdsef.modelspec): a fit must not produce a model nothing can load.
        if not 1 <= self.n_layers <= MAX_LAYERS:
            raise ConfigError(f"n_layers must be in 1..{MAX_LAYERS}, got {self.n_layers}")
        if not 1 <= self.n_features <= MAX_FEATURES:
            raise ConfigError(f"n_features must be in 1..{MAX_FEATURES}, got {self.n_features}")
        if not self.length_scale > 0:
            raise ConfigError(f"length_scale must be > 0, got {self.length_scale}")
        if self.potential not in POTENTIALS:
            raise ConfigError(f"unknown potential {self.potential!r}; choose one of {', '.join(POTENTIALS)}")
        if not self.epsilon > 0:
            raise ConfigError(f"epsilon must be > 0, got {self.epsilon}")


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Policy:
    """A globally stable vector field learned from demonstrations.

    Attributes:
        flow: the diffeomorphism ψ (normalised space → latent space).
        speed: the positive speed factor α, or None for α ≡ 1.
        goal: x* in data units.
        goal_normalized: x* in normalised units, where ψ was trained.
        scale: per-axis scale of the normalisation
            ``x_n = goal_normalized + (x − goal) * scale``.
        potential, epsilon: the latent potential Φ.
    """

    flow: Flow
    speed: SpeedScaling | None
    goal: jax.Array
    goal_normalized: jax.Array
    scale: jax.Array
    potential: str = field(metadata=dict(static=True), default="l2")
    epsilon: float = field(metadata=dict(static=True), default=0.02)

    @classmethod
    def init(
        cls,
        key: jax.Array,
        config: ModelConfig,
        normalizer: Normalizer,
        goal: np.ndarray,
    ) -> Policy:
        """An untrained policy: ψ = identity, α ≡ 1, goal ``goal`` (data units)."""
        n_dim = len(normalizer.scale)
        k_flow, k_speed = jax.random.split(key)
        flow = Flow.identity(k_flow, n_dim, config.n_layers, config.n_features, config.length_scale)
        speed = (
            SpeedScaling.unit(k_speed, n_dim, config.n_features, config.length_scale) if config.learn_speed else None
        )
        return cls(
            flow=flow,
            speed=speed,
            goal=jnp.asarray(goal, dtype=jnp.float32),
            goal_normalized=jnp.asarray(normalizer.normalize(goal), dtype=jnp.float32),
            scale=jnp.asarray(normalizer.scale, dtype=jnp.float32),
            potential=config.potential,
            epsilon=config.epsilon,
        )

    # -- properties --------------------------------------------------------
    @property
    def n_dim(self) -> int:
        return self.goal.shape[-1]

    @property
    def normalizer(self) -> Normalizer:
        scale = np.asarray(self.scale, np.float64)
        offset = np.asarray(self.goal_normalized, np.float64) - np.asarray(self.goal, np.float64) * scale
        return Normalizer(scale=scale, offset=offset)

    # -- the field in normalised units -------------------------------------
    def latent_goal(self) -> jax.Array:
        return self.flow(self.goal_normalized)

    def velocity_and_potential_normalized(self, x_n: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(f(x_n), V(x_n))`` from one forward sweep of ψ (normalised units).

        A rollout that watches V along its path gets V for free this way; under
        jit, callers that use only f lose nothing (the V terms are dead code).
        """
        y_goal = self.latent_goal()
        grad = lambda y: potential_gradient(self.potential, y - y_goal, self.epsilon)
        y, v = self.flow.forward_and_inverse_jvp(x_n, grad)
        v = -v
        if self.speed is not None:
            v = self.speed(x_n) * v
        return v, potential_value(self.potential, y - y_goal, self.epsilon)

    def velocity_normalized(self, x_n: jax.Array) -> jax.Array:
        """f(x_n) for ``x_n`` ``[..., n]`` in normalised units."""
        return self.velocity_and_potential_normalized(x_n)[0]

    def potential_normalized(self, x_n: jax.Array) -> jax.Array:
        """V(x_n) = Φ(ψ(x_n) − ψ(x*))."""
        return potential_value(self.potential, self.flow(x_n) - self.latent_goal(), self.epsilon)

    # -- the field in data units -------------------------------------------
    def normalize(self, x: jax.Array) -> jax.Array:
        """x_n = x * scale + offset, written relative to the goal.

        Mathematically the same; numerically it sends ``goal`` to
        ``goal_normalized`` *exactly*, so f(x*) = 0 holds to the bit in data
        units too. (With the ‖·‖ potential the field does not vanish near the
        goal, only at it: 1 ulp off would give a unit latent speed.)
        """
        return self.goal_normalized + (x - self.goal) * self.scale

    def __call__(self, x):
        """ẋ = f(x) for ``x`` ``[..., n]`` in data units (velocity in data units / s)."""
        return self.velocity_normalized(self.normalize(x)) / self.scale

    def potential_value(self, x: jax.Array) -> jax.Array:
        """V(x) for ``x`` in data units (V itself lives in latent units)."""
        return self.potential_normalized(self.normalize(x))

    def velocity_and_potential(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(f(x), V(x))`` in data units, sharing one forward sweep of ψ."""
        v, value = self.velocity_and_potential_normalized(self.normalize(x))
        return v / self.scale, value

    def with_goal(self, goal) -> Policy:
        """The same field translated so that its attractor sits at ``goal`` (data units).

        f_g(x) = f(x − g + x*): every learned path is moved rigidly with the goal,
        so shape and speed along it are preserved and the guarantee carries over.
        """
        goal = jnp.asarray(goal, dtype=self.goal.dtype)
        if goal.shape != self.goal.shape:
            raise ConfigError(f"goal has shape {goal.shape}; the policy needs {self.goal.shape}")
        return replace(self, goal=goal)
