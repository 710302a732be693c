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

import warnings
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.core.errors import ConfigError, positive_finite
from sdsef.core.modelspec import MAX_COMPILED_LAYERS, MAX_FEATURES, compile_limit_problem
from sdsef.core.normalization import NORMALIZATIONS, Normalizer
from sdsef.core.potentials import POTENTIALS, potential_gradient, potential_value
from sdsef.model.flow import Flow
from sdsef.model.speed import SpeedScaling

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
        normalization: how the data box becomes [−0.5, 0.5]: ``"per-axis"`` (the paper's: each
            axis stretched to span 1 on its own) or ``"shared"`` (one scale for every axis outside
            the data's own axis groups, from the widest span: the box keeps its shape). Shared
            fits RoboTasks better without the funnel and LASA worse (docs/design/off-the-demos.md).
    """

    n_layers: int = 10
    n_features: int = 200
    length_scale: float = 0.45
    potential: str = "l2"
    epsilon: float = 0.02
    learn_speed: bool = True
    normalization: str = "per-axis"

    def __post_init__(self):
        # The model file's bounds (sdsef.core.modelspec): a fit must not produce a model nothing can load.
        # ... and what sdsef compiles: a fit must not produce a model its own check refuses.
        if not 1 <= self.n_layers <= MAX_COMPILED_LAYERS:
            raise ConfigError(f"n_layers must be in 1..{MAX_COMPILED_LAYERS}, got {self.n_layers}")
        if not 1 <= self.n_features <= MAX_FEATURES:
            raise ConfigError(f"n_features must be in 1..{MAX_FEATURES}, got {self.n_features}")
        positive_finite(self.length_scale, "length_scale")
        if self.potential not in POTENTIALS:
            raise ConfigError(f"unknown potential {self.potential!r}; choose one of {', '.join(POTENTIALS)}")
        positive_finite(self.epsilon, "epsilon")
        if self.normalization not in NORMALIZATIONS:
            raise ConfigError(
                f"unknown normalization {self.normalization!r}; choose one of {', '.join(NORMALIZATIONS)}"
            )


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Policy:
    """A globally stable vector field learned from demonstrations.

    Its vocabulary is that of :class:`sdsef.runtime.RuntimePolicy`:
    :meth:`velocity` (also ``__call__``), :meth:`potential`,
    :meth:`velocity_and_potential`, ``goal``, ``n_dim``, ``n_layers``,
    ``potential_name``, ``epsilon``, ``speed_factor``, ``max_speed``,
    ``data_box``, and :meth:`with_goal`, :meth:`with_speed`,
    :meth:`with_max_speed`, which return new policies.

    Attributes:
        flow: the diffeomorphism ψ (normalised space → latent space).
        speed: the learned positive speed factor α(x), or None for α ≡ 1.
        goal: the attractor x* in data units; the normalisation is written relative to it.
        goal_normalized: x* in normalised units, where ψ was trained.
        scale: per-axis scale of the normalisation
            ``x_n = goal_normalized + (x − goal) * scale``.
        potential_name, epsilon: the latent potential Φ (the model file's ``potential``).
        speed_factor: the constant k > 0 the field is multiplied by (:meth:`with_speed`).
        max_speed: the limit on ‖ẋ‖ in data units / s, or None (:meth:`with_max_speed`).

    The last four are static (part of the tree structure, not leaves): the
    optimiser never sees them, and with the defaults k = 1 and no limit the
    field's computation is exactly that of a policy without them.
    """

    flow: Flow
    speed: SpeedScaling | None
    goal: jax.Array
    goal_normalized: jax.Array
    scale: jax.Array
    potential_name: str = field(metadata=dict(static=True), default="l2")
    epsilon: float = field(metadata=dict(static=True), default=0.02)
    speed_factor: float = field(metadata=dict(static=True), default=1.0)
    max_speed: float | None = field(metadata=dict(static=True), default=None)

    def __post_init__(self):
        # Static fields only: the leaves may be tracers, masks or None inside JAX transformations.
        positive_finite(self.speed_factor, "speed_factor")
        if self.max_speed is not None:
            positive_finite(self.max_speed, "max_speed")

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
        policy = cls(
            flow=flow,
            speed=speed,
            goal=jnp.asarray(goal, dtype=jnp.float32),
            goal_normalized=jnp.asarray(normalizer.normalize(goal), dtype=jnp.float32),
            scale=jnp.asarray(normalizer.scale, dtype=jnp.float32),
            potential_name=config.potential,
            epsilon=config.epsilon,
        )
        problem = compile_limit_problem(config.n_layers, policy.n_numbers)
        if problem is not None:  # before any compile: XLA would run out of memory on it
            raise ConfigError(f"a {n_dim}-D model of {config.n_features} features: {problem}; use fewer")
        return policy

    # -- properties --------------------------------------------------------
    @property
    def n_dim(self) -> int:
        return self.goal.shape[-1]

    @property
    def n_layers(self) -> int:
        return len(self.flow.layers)

    @property
    def n_numbers(self) -> int:
        """How many numbers the policy holds: every array of the flow, the speed and the goal (what a step reads)."""
        return sum(int(np.size(leaf)) for leaf in jax.tree.leaves(self))

    @property
    def normalizer(self) -> Normalizer:
        scale = np.asarray(self.scale, np.float64)
        offset = np.asarray(self.goal_normalized, np.float64) - np.asarray(self.goal, np.float64) * scale
        return Normalizer(scale=scale, offset=offset)

    @property
    def data_box(self) -> tuple[jax.Array, jax.Array]:
        """``(lo, hi)``: the bounding box of the demonstrations the model was fitted on (data units).

        It is where the normalisation maps [−0.5, 0.5]^n, so it moves with a
        rigid :meth:`with_goal` (as the runtime's does).
        """
        return self.goal + (-0.5 - self.goal_normalized) / self.scale, self.goal + (
            0.5 - self.goal_normalized
        ) / self.scale

    # -- the field in normalised units -------------------------------------
    def latent_goal(self) -> jax.Array:
        return self.flow(self.goal_normalized)

    def velocity_and_potential_normalized(self, x_n: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(f(x_n), V(x_n))`` from one forward sweep of ψ (normalised units).

        A rollout that watches V along its path gets V for free this way; under
        jit, callers that use only f lose nothing (the V terms are dead code).
        """
        y_goal = self.latent_goal()
        grad = lambda y: potential_gradient(self.potential_name, y - y_goal, self.epsilon)
        y, v = self.flow.forward_and_inverse_jvp(x_n, grad)
        v = -v
        if self.speed is not None:
            v = self.speed(x_n) * v
        # Decided when tracing: with the defaults the traced computation has neither step.
        if self.speed_factor != 1.0:
            v = self.speed_factor * v
        if self.max_speed is not None:
            v = _clamped(v, self.scale, self.max_speed)
        return v, potential_value(self.potential_name, y - y_goal, self.epsilon)

    def velocity_normalized(self, x_n: jax.Array) -> jax.Array:
        """f(x_n) for ``x_n`` ``[..., n]`` in normalised units."""
        return self.velocity_and_potential_normalized(x_n)[0]

    def potential_normalized(self, x_n: jax.Array) -> jax.Array:
        """V(x_n) = Φ(ψ(x_n) − ψ(x*))."""
        return potential_value(self.potential_name, self.flow(x_n) - self.latent_goal(), self.epsilon)

    # -- the field in data units -------------------------------------------
    def normalize(self, x: jax.Array) -> jax.Array:
        """x_n = x * scale + offset, written relative to the goal.

        Mathematically the same; numerically it sends ``goal`` to
        ``goal_normalized`` *exactly*, so f(x*) = 0 holds to the bit in data
        units too. (With the ‖·‖ potential the field does not vanish near the
        goal, only at it: 1 ulp off would give a unit latent speed.)
        """
        return self.goal_normalized + (x - self.goal) * self.scale

    def velocity(self, x: jax.Array) -> jax.Array:
        """ẋ = f(x) for ``x`` ``[..., n]`` in data units (velocity in data units / s)."""
        return self.velocity_normalized(self.normalize(x)) / self.scale

    __call__ = velocity

    def potential(self, x: jax.Array) -> jax.Array:
        """V(x) = Φ(ψ(x_n) − ψ(x*_n)) for ``x`` ``[..., n]`` in data units (V itself lives in latent units).

        V has its minimum at the goal and decreases along every path of the field.
        """
        return self.potential_normalized(self.normalize(x))

    def potential_value(self, x: jax.Array) -> jax.Array:
        """Deprecated name of :meth:`potential` (the runtime's name); it will be removed."""
        warnings.warn(
            "Policy.potential_value(x) is deprecated; use Policy.potential(x)", DeprecationWarning, stacklevel=2
        )
        return self.potential(x)

    def velocity_and_potential(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(f(x), V(x))`` in data units, sharing one forward sweep of ψ."""
        v, value = self.velocity_and_potential_normalized(self.normalize(x))
        return v / self.scale, value

    # -- derived policies --------------------------------------------------
    def with_goal(self, goal, preserve: str = "shape") -> Policy:
        """A policy whose attractor is ``goal`` (data units); globally stable either way.

        ``preserve="shape"`` (default) translates the learned field rigidly,
        f_g(x) = f(x − g + x*): every path keeps its shape and speed profile,
        shifted by g − x*, so a motion started at its demonstration's start
        shifted by g − x* reproduces the demonstration, shifted.

        ``preserve="field"`` keeps the learned diffeomorphism where it is and
        moves only the potential's minimum: V_g(x) = Φ(ψ(x_n) − ψ(g_n)). The
        latent paths are straight lines to ψ(g_n) instead of ψ(x*_n), so from
        the demonstrations' starts the motion first moves much like the
        demonstrations and then bends to end at g. Here that is the same
        normalisation written relative to g (``goal`` = g, ``goal_normalized``
        = g_n), so the policy is an ordinary one: it saves, and the runtime
        loads it, as it is.

        These are the runtime's :meth:`~sdsef.runtime.RuntimePolicy.with_goal`.
        """
        if preserve not in ("shape", "field"):
            raise ConfigError(f"preserve must be 'shape' or 'field', got {preserve!r}")
        goal = jnp.asarray(goal, dtype=self.goal.dtype)
        if goal.shape != self.goal.shape:
            raise ConfigError(f"goal has shape {goal.shape}; the policy needs {self.goal.shape}")
        if preserve == "shape":
            return replace(self, goal=goal)
        return replace(self, goal=goal, goal_normalized=self.normalize(goal))

    def with_speed(self, factor: float) -> Policy:
        """The field times ``factor`` > 0 (on top of any factor already set).

        The paths are the same, traversed ``factor`` times faster; V is still
        a Lyapunov function. The factor is a static field (changing it
        recompiles); a model file does not record it, so :func:`sdsef.model.io.save`
        refuses a policy whose factor is not 1 (apply it after loading).
        """
        k = self.speed_factor * positive_finite(factor, "speed factor")
        return replace(self, speed_factor=positive_finite(k, "the combined speed factor"))

    def with_max_speed(self, max_speed: float | None) -> Policy:
        """Clamp ‖ẋ‖ (data units / s) to ``max_speed`` (None: no clamp), as the runtime does.

        Velocities above the limit are scaled down by a positive factor, which
        keeps V decreasing along every path: the policy stays globally stable.
        Like the speed factor it is a static field that model files do not
        record (:func:`sdsef.model.io.save` refuses a policy with a limit).
        """
        limit = None if max_speed is None else positive_finite(max_speed, "max_speed")
        return replace(self, max_speed=limit)


def _clamped(v_n: jax.Array, scale: jax.Array, max_speed: float) -> jax.Array:
    """``v_n`` (normalised) scaled down where its speed in data units, ‖v_n / scale‖, exceeds ``max_speed``."""
    sq = jnp.sum(jnp.square(v_n / scale), axis=-1, keepdims=True)
    norm = jnp.sqrt(jnp.where(sq > 0.0, sq, 1.0))  # never sqrt(0): its derivative would make gradients NaN
    return jnp.where(norm > max_speed, v_n * (max_speed / norm), v_n)
