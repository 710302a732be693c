"""Shared test helpers: synthetic demonstrations, policies with random weights, point sets, the shared data.

Test files import these with ``from helpers import ...`` (pytest puts ``tests/``
on ``sys.path``, as it does for ``conftest.py``); ``conftest.py`` keeps only the
fixtures.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from sdsef.analysis import synthetic
from sdsef.data.demos import Demonstrations
from sdsef.model import io
from sdsef.model.policy import ModelConfig, Policy
from sdsef.training import FitConfig, initial_policy

# -- the shared material beside the checkout ---------------------------------------

SHARED = Path(os.environ.get("SDSEF_SHARED") or Path(__file__).resolve().parents[1].parent / "shared")
ROBOTTASKS = SHARED / "data" / "robottasks"


def robottasks_file(task: str) -> Path:
    """``ROBOTTASKS/<task>.npy``, or skip the test saying why it is absent."""
    path = ROBOTTASKS / f"{task}.npy"
    if not path.is_file():
        pytest.skip(
            f"RoboTasks data not found at {path} (shared material beside the checkout, or under $SDSEF_SHARED; "
            "a user's machine has none)"
        )
    return path


# -- a C compiler ------------------------------------------------------------------

CC = shutil.which("cc") or shutil.which("gcc")
NO_CC = "no C compiler (cc or gcc) on PATH"


# -- demonstrations ----------------------------------------------------------------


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


def make_demos(n_dim: int, seed: int = 0) -> Demonstrations:
    """Curved demonstrations in data units far from [-0.5, 0.5] (offset and unequal spans)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 40)[:, None]
    span = 2.0 ** (np.arange(n_dim) % 3)  # 1, 2, 4, 1, ...
    goal = rng.uniform(-5.0, 5.0, n_dim)
    trajs = []
    for _ in range(3):
        start = goal + span * rng.uniform(0.5, 1.0, n_dim) * rng.choice([-1.0, 1.0], n_dim)
        bend = span * rng.uniform(-0.3, 0.3, n_dim)
        trajs.append(goal + (start - goal) * (1 - t) ** 2 + bend * np.sin(np.pi * t) * (1 - t))
    return Demonstrations(tuple(trajs), dt=0.02, name="synthetic")


# -- policies with random non-trivial weights ----------------------------------------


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


def make_policy(
    n_dim: int,
    potential: str = "l2",
    speed: bool = True,
    seed: int = 0,
    n_layers: int = 4,
    n_features: int = 32,
    weight_scale: float = 0.3,
) -> tuple[Policy, Demonstrations]:
    """An untrained policy fitted to :func:`make_demos`'s normalisation, its trainable weights random instead of zero."""
    demos = make_demos(n_dim, seed)
    config = FitConfig(
        model=ModelConfig(n_layers=n_layers, n_features=n_features, potential=potential, learn_speed=speed),
        seed=seed,
        progress=False,
    )
    policy = initial_policy(demos, config)
    rng = np.random.default_rng(seed + 100)

    def rand(a):
        return jnp.asarray(weight_scale * rng.standard_normal(np.shape(a)), jnp.float32)

    layers = tuple(
        dataclasses.replace(layer, scale_weights=rand(layer.scale_weights), shift_weights=rand(layer.shift_weights))
        for layer in policy.flow.layers
    )
    sp = policy.speed
    if sp is not None:
        sp = dataclasses.replace(sp, weights=rand(sp.weights), bias=jnp.asarray(0.2, jnp.float32))
    policy = dataclasses.replace(policy, flow=dataclasses.replace(policy.flow, layers=layers), speed=sp)
    return policy, demos


def saved(tmp_path: Path, n_dim: int, **kw) -> tuple[Path, Demonstrations]:
    """:func:`make_policy` saved to ``tmp_path/model<n_dim>.sdsef``: the path and the demos."""
    policy, demos = make_policy(n_dim, **kw)
    path = tmp_path / f"model{n_dim}.sdsef"
    io.save(policy, path)
    return path, demos


# -- points and errors ---------------------------------------------------------------


def data_box(demos: Demonstrations) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The demos' bounding box: ``(lo, hi, hi - lo)``."""
    lo, hi = demos.bounds()
    return lo, hi, hi - lo


def random_points(demos: Demonstrations, count: int, seed: int = 1, margin: float = 1.0) -> np.ndarray:
    """``count`` uniform points of the data box grown by ``margin`` spans on every side."""
    lo, hi, span = data_box(demos)
    return np.random.default_rng(seed).uniform(lo - margin * span, hi + margin * span, (count, len(lo)))


def rel_err(a, b) -> np.ndarray:
    """‖a − b‖ / ‖b‖ along the last axis."""
    return np.linalg.norm(a - b, axis=-1) / np.maximum(np.linalg.norm(b, axis=-1), 1e-300)
