"""What is fitted: the training data in normalised units, the trained leaves, and the loss

    L(θ) = Σᵢ wᵢ ρ((ẋᵢ − f_θ(xᵢ)) / s) / Σᵢ wᵢ + λ ‖θ‖²

with ρ = ‖·‖² (the paper's mean squared error) or the smooth-L1 of the authors'
code, s the demos' RMS speed and λ the L2 penalty.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sdsef._pytree import combine
from sdsef.data.demos import Demonstrations
from sdsef.model.features import FourierFeatures
from sdsef.model.policy import Policy
from sdsef.normalization import Normalizer
from sdsef.training.config import FitConfig

__all__ = ["TrainingData", "initial_policy", "loss", "trainable_mask", "training_data"]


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


def training_data(demos: Demonstrations, normalizer: Normalizer) -> TrainingData:
    """The demonstrations as normalised float32 arrays for :func:`~sdsef.training.train`.

    Sample and path counts are padded up to buckets (weight 0, resp. the
    demo's last point), because JAX compiles anew for every array shape:
    with buckets, all 30 LASA shapes share one compiled training step.
    """
    x, v = demos.stacked()
    n_samples = _bucket(len(x), 1024)
    pad = n_samples - len(x)
    x = np.concatenate([x, np.repeat(demos.goal[None], pad, axis=0)])
    v = np.concatenate([v, np.zeros((pad, demos.n_dim))])
    w = np.arange(n_samples) < n_samples - pad
    length = _bucket(max(demos.lengths), 64)
    paths = np.stack([np.concatenate([t, np.repeat(t[-1:], length - len(t), axis=0)]) for t in demos.trajectories])
    v = normalizer.normalize_velocity(v)
    rms_speed = float(np.sqrt(np.mean(np.sum(v[w] ** 2, axis=1))))
    f32 = lambda a: jnp.asarray(a, jnp.float32)
    return TrainingData(
        x=f32(normalizer.normalize(x)),
        v=f32(v),
        w=f32(w),
        paths=f32(normalizer.normalize(paths)),
        dt=f32(demos.dt),
        # Demos that never move have no speed to measure the residuals against.
        speed=f32(rms_speed if rms_speed > 0 else 1.0),
    )


def initial_policy(demos: Demonstrations, config: FitConfig) -> Policy:
    """The untrained policy fitting will start from (ψ = identity)."""
    normalizer = Normalizer.fit(np.concatenate(demos.trajectories), demos.axis_groups or None)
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
