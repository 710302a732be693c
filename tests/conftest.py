"""Shared test helpers: small synthetic data and policies with random weights."""

from __future__ import annotations

import numpy as np
import pytest

from sdsef.data import synthetic
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import ModelConfig, Policy


def random_policy(
    n_dim: int,
    *,
    weight_scale: float = 0.3,
    potential: str = "l2",
    learn_speed: bool = True,
    n_layers: int = 4,
    n_features: int = 32,
    seed: int = 0,
) -> Policy:
    """A small untrained policy whose trainable weights are N(0, weight_scale²) instead of zero.

    Normalisation is the identity and the goal a random point, so that the
    tests exercise every term of the field.
    """
    config = ModelConfig(n_layers=n_layers, n_features=n_features, potential=potential, learn_speed=learn_speed)
    return synthetic.random_policy(n_dim, config, weight_scale=weight_scale, seed=seed)


def synthetic_demos(n_dim: int = 2, n_demos: int = 3, length: int = 60, seed: int = 0) -> Demonstrations:
    """Curved demonstrations converging to the origin (a spiral-ish decay)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, length)[:, None]
    trajs = []
    for _ in range(n_demos):
        start = rng.uniform(-1.0, 1.0, n_dim) + 2.0
        bend = rng.uniform(-0.5, 0.5, n_dim)
        trajs.append(start * (1 - t) ** 2 + bend * np.sin(np.pi * t) * (1 - t))
    return Demonstrations(tuple(trajs), dt=0.02, name="synthetic", units="m")


@pytest.fixture
def demos2d() -> Demonstrations:
    return synthetic_demos(2)
