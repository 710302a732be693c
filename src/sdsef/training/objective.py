"""What is fitted: the training data in normalised units, the trained leaves, and the loss

    L(θ) = Σᵢ wᵢ ρ((ẋᵢ − f_θ(xᵢ)) / s) / Σᵢ wᵢ + λ ‖θ‖²

with ρ = ‖·‖² (the paper's mean squared error) or the smooth-L1 of the authors'
code, s the demos' RMS speed and λ the L2 penalty.

The samples are the demonstrations' (x, ẋ) and, unless ``FitConfig.funnel_width`` is None, a
*funnel* around them: beside every second demo sample a point p = x + δ, δ ~ N(0, σ²) per
axis with σ a fraction of the data box's widest span (round in the data, whatever the
normalisation), whose target velocity is ẋ_j + (x_j − p)/τ for the demo sample j nearest to p
(the demos' velocity there and a pull back onto them, τ = ``funnel_time`` × the demos' mean
duration), at weight 1/2. The paper fits the demos only, and nothing then says what the
field does a push away from them: on RoboTasks, rollouts from states 10 cm off the demos went
up to 1.3 m from the data before turning back (docs/design/off-the-demos.md). The funnel changes the
fit, never the guarantee: f is −α J⁻¹∇Φ for any weights.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.core.normalization import Normalizer, normalization_groups
from sdsef.data.demos import Demonstrations
from sdsef.model.features import FourierFeatures
from sdsef.model.policy import Policy
from sdsef.training.config import FitConfig
from sdsef.training.pytree import combine

__all__ = [
    "FUNNEL_WEIGHT",
    "TrainingData",
    "funnel_samples",
    "funnel_widths",
    "initial_policy",
    "loss",
    "trainable_mask",
    "training_data",
]


class TrainingData(NamedTuple):
    """The training data in normalised units: samples, and whole demos padded to one length."""

    x: jax.Array  # [N, n] positions
    v: jax.Array  # [N, n] velocities
    w: jax.Array  # [N] 1 for a sample, 0 for padding
    paths: jax.Array  # [D, T, n] demonstrations, each padded with its last point
    dt: jax.Array  # [] time step
    speed: jax.Array  # [] RMS speed of the samples (normalised units)


def _bucket(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


#: The funnel's weight against a demo sample's 1 (in the loss and in the mini-batch draw).
FUNNEL_WEIGHT = 0.5


def funnel_samples(
    x: np.ndarray, v: np.ndarray, widths: np.ndarray, pull_rate: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Points ``p = x + δ`` (δ_i ~ N(0, widths_i²)) beside every second sample of ``x, v`` (normalised
    units), each with the target velocity ``v_j + pull_rate · (x_j − p)`` of its *nearest* demo
    sample j: along the demos and back onto them.

    The nearest sample, not the one ``p`` was drawn from: where the demos lie close together
    (LASA's seven per shape), a point drawn from one demo often lands on another, whose own
    velocity is then the target, so the funnel never contradicts the data. Nearness is
    measured in units of ``widths``, the metric in which the funnel is round.
    """
    from scipy.spatial import KDTree

    rng = np.random.default_rng(seed)
    widths = np.broadcast_to(np.asarray(widths, np.float64), x.shape[1:])
    points = x[::2] + widths * rng.standard_normal(x[::2].shape)
    _, nearest = KDTree(x / widths).query(points / widths)
    return points, v[nearest] + pull_rate * (x[nearest] - points)


def funnel_widths(demos: Demonstrations, normalizer: Normalizer, width: float) -> np.ndarray:
    """σ per normalised axis: ``width`` in the *shared* normalisation, so that the funnel is round in the data.

    A per-axis normaliser stretches a thin axis; a funnel of the same normalised width on every
    axis would then be thin across the motion, exactly where a push goes (bottle2shelf: 1.2 cm
    across, 6 cm along). Measured in the shared scales it is a ball in data units (within each
    axis group, e.g. the positions; a pose chart's Gibbs axes are a group of their own).
    """
    points = np.concatenate(demos.trajectories)
    shared = Normalizer.fit(points, normalization_groups(demos.axis_groups, demos.n_dim, "shared") or None)
    return width * np.asarray(normalizer.scale) / shared.scale


def training_data(demos: Demonstrations, normalizer: Normalizer, config: FitConfig | None = None) -> TrainingData:
    """The demonstrations (and the funnel around them, module docstring) as normalised float32 arrays.

    ``config``: the fit's, for the funnel (``funnel_width``, ``funnel_time``, ``seed``); None for
    the demos alone. Sample and path counts are padded up to buckets (weight 0, resp. the demo's
    last point), because JAX compiles anew for every array shape: with buckets, all 30 LASA
    shapes share one compiled training step.
    """
    x, v = demos.stacked()
    x, v = normalizer.normalize(x), normalizer.normalize_velocity(v)
    rms_speed = float(np.sqrt(np.mean(np.sum(v**2, axis=1))))  # of the demos: the funnel's targets are made up
    w = np.ones(len(x))
    if config is not None and config.funnel_width is not None:
        duration = demos.dt * float(np.mean(np.asarray(demos.lengths) - 1))
        pull_rate = 1.0 / (config.funnel_time * duration) if duration > 0 else 0.0
        widths = funnel_widths(demos, normalizer, config.funnel_width)
        xf, vf = funnel_samples(x, v, widths, pull_rate, config.seed)
        x, v, w = np.concatenate([x, xf]), np.concatenate([v, vf]), np.concatenate([w, np.full(len(xf), FUNNEL_WEIGHT)])
    n_samples = _bucket(len(x), 1024)
    pad = n_samples - len(x)
    x = np.concatenate([x, np.repeat(normalizer.normalize(demos.goal)[None], pad, axis=0)])
    v = np.concatenate([v, np.zeros((pad, demos.n_dim))])
    w = np.concatenate([w, np.zeros(pad)])
    length = _bucket(max(demos.lengths), 64)
    paths = np.stack([np.concatenate([t, np.repeat(t[-1:], length - len(t), axis=0)]) for t in demos.trajectories])
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    return TrainingData(
        x=f32(x),
        v=f32(v),
        w=f32(w),
        paths=f32(normalizer.normalize(paths)),
        dt=f32(demos.dt),
        # Demos that never move have no speed to measure the residuals against.
        speed=f32(rms_speed if rms_speed > 0 else 1.0),
    )


def initial_policy(demos: Demonstrations, config: FitConfig) -> Policy:
    """The untrained policy fitting will start from (ψ = identity)."""
    groups = normalization_groups(demos.axis_groups, demos.n_dim, config.model.normalization)
    normalizer = Normalizer.fit(np.concatenate(demos.trajectories), groups or None)
    return Policy.init(jax.random.PRNGKey(config.seed), config.model, normalizer, demos.goal)


def trainable_mask(policy: Policy) -> Policy:
    """True on the leaves the optimiser fits: the coupling and speed weights.

    The random features, the goal and the normalisation stay as they are.
    """
    mask = jax.tree.map(
        lambda node: jax.tree.map(lambda _: not isinstance(node, FourierFeatures), node),
        policy,
        is_leaf=lambda node: isinstance(node, FourierFeatures),
    )
    return replace(mask, goal=False, goal_normalized=False, scale=False)


def _sample_loss(kind: str, residual: jax.Array) -> jax.Array:
    if kind == "mse":
        return jnp.sum(residual**2, axis=-1)
    # torch.nn.SmoothL1Loss (beta = 1) summed over the axes.
    a = jnp.abs(residual)
    return jnp.sum(jnp.where(a < 1.0, 0.5 * a**2, a - 0.5), axis=-1)


def loss(trained, fixed, x, v, w, speed, config: FitConfig) -> tuple[jax.Array, jax.Array]:
    """``(L(θ), its data term)`` of the trained leaves ``trained`` on the samples ``x, v`` weighted ``w``."""
    policy = combine(trained, fixed)
    # Residuals relative to the demos' RMS speed: the balance between fit and
    # weight penalty must not depend on how fast the demos were recorded.
    # (Robot recordings are ~4x slower in normalised units than LASA; measured
    # in absolute terms, the same penalty weighed ~20x more on them.)
    residual = (v - policy.velocity_normalized(x)) / speed
    data = jnp.sum(w * _sample_loss(config.loss, residual)) / jnp.sum(w)
    penalty = sum(jnp.sum(p**2) for p in jax.tree.leaves(trained))
    return data + config.l2_penalty * penalty, data
