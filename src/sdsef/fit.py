"""Fitting a policy to demonstrations: minimise mean ‖ẋ − f(x)‖² over the samples.

The whole optimisation step — loss, gradient, clipping, Adam update, best-state
tracking and the non-finite guard — is one jitted function; Python only
dispatches it and, every ``chunk`` steps, reports progress and decides on early
stopping. The sample weights (1 for a sample, 0 for
padding) make the same step serve a batch of skills under ``vmap``.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sdsef._pytree import combine, partition
from sdsef.data.demos import Demonstrations, Normalizer
from sdsef.errors import ConfigError, TrainingError
from sdsef.model.features import FourierFeatures
from sdsef.model.policy import ModelConfig, Policy

__all__ = ["FitConfig", "TrainingResult", "fit", "train"]

LOSSES = ("mse", "smooth-l1")
SCHEDULES = ("cosine", "constant")


@dataclass(frozen=True)
class FitConfig:
    """How to fit. Defaults were chosen on LASA (see the README, "How the defaults were chosen").

    Attributes:
        model: the architecture.
        steps: maximum number of optimiser steps.
        learning_rate: Adam's peak learning rate.
        schedule: ``"cosine"`` (decay to 1% of the peak over ``steps``) or ``"constant"``.
        weight_decay: L2 penalty on the trained weights, added to the loss.
        loss: ``"mse"`` (mean ‖ẋ − f(x)‖², the paper's) or ``"smooth-l1"`` (the authors' code).
        clip_norm: clip the gradient to this global norm (None: no clipping).
        batch_size: samples per step; None for full batch.
        patience: stop when the best loss has not improved for this many steps (None: never).
        seed: seeds the random features and the mini-batches: same seed, same model.
        chunk: steps between progress reports and early-stopping checks.
        progress: show a progress bar with the loss on stderr.
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    steps: int = 1500
    learning_rate: float = 5e-3
    schedule: str = "cosine"
    weight_decay: float = 1e-8
    loss: str = "mse"
    clip_norm: float | None = 1.0
    batch_size: int | None = None
    patience: int | None = 300
    seed: int = 0
    chunk: int = 50
    progress: bool = True

    def __post_init__(self):
        if self.steps < 1:
            raise ConfigError(f"steps must be >= 1, got {self.steps}")
        if not self.learning_rate > 0:
            raise ConfigError(f"learning_rate must be > 0, got {self.learning_rate}")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"unknown schedule {self.schedule!r}; choose {' or '.join(SCHEDULES)}")
        if self.loss not in LOSSES:
            raise ConfigError(f"unknown loss {self.loss!r}; choose {' or '.join(LOSSES)}")
        if self.weight_decay < 0:
            raise ConfigError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if self.clip_norm is not None and not self.clip_norm > 0:
            raise ConfigError(f"clip_norm must be > 0 or None, got {self.clip_norm}")
        if self.batch_size is not None and self.batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1 or None, got {self.batch_size}")
        if self.patience is not None and self.patience < 1:
            raise ConfigError(f"patience must be >= 1 or None, got {self.patience}")
        if self.chunk < 1:
            raise ConfigError(f"chunk must be >= 1, got {self.chunk}")


@dataclass(frozen=True)
class TrainingResult:
    """What :func:`train` returns.

    Attributes:
        policy: the policy with the lowest training loss seen.
        history: the training loss (mean over each ``chunk`` steps' batches).
        best_loss: the loss of ``policy`` on all samples (weight penalty included).
        n_steps: optimiser steps taken.
        seconds: wall time of the optimisation, compilation included.
        stop_reason: ``"steps"``, ``"plateau"`` or ``"non-finite"``.
    """

    policy: Policy
    history: tuple[float, ...]
    best_loss: float
    n_steps: int
    seconds: float
    stop_reason: str


# -- the pieces of one step -----------------------------------------------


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


def _sample_loss(kind: str, residual):
    if kind == "mse":
        return jnp.sum(residual**2, axis=-1)
    # torch.nn.SmoothL1Loss (beta = 1) summed over the axes.
    a = jnp.abs(residual)
    return jnp.sum(jnp.where(a < 1.0, 0.5 * a**2, a - 0.5), axis=-1)


def _loss(trained, fixed, x, v, w, config: FitConfig):
    policy = combine(trained, fixed)
    residual = v - policy.velocity_normalized(x)
    data = jnp.sum(w * _sample_loss(config.loss, residual)) / jnp.sum(w)
    penalty = sum(jnp.sum(p**2) for p in jax.tree.leaves(trained))
    return data + config.weight_decay * penalty, data


def _optimizer(config: FitConfig) -> optax.GradientTransformation:
    if config.schedule == "cosine":
        lr = optax.cosine_decay_schedule(config.learning_rate, config.steps, alpha=0.01)
    else:
        lr = config.learning_rate
    clip = [optax.clip_by_global_norm(config.clip_norm)] if config.clip_norm else []
    return optax.chain(*clip, optax.adam(lr))


class _State(NamedTuple):
    trained: object
    opt_state: object
    best: object
    best_loss: jax.Array
    last_improvement: jax.Array
    step: jax.Array
    key: jax.Array
    failed: jax.Array


def _init_state(trained, optimizer, key) -> _State:
    return _State(
        trained=trained,
        opt_state=optimizer.init(trained),
        best=trained,
        best_loss=jnp.asarray(jnp.inf, jnp.float32),
        last_improvement=jnp.asarray(0),
        step=jnp.asarray(0),
        key=key,
        failed=jnp.asarray(False),
    )


def _make_step(config: FitConfig, optimizer):
    """``step(state, fixed, x, v, w) -> (state, loss)``: one optimiser step."""

    def step(state: _State, fixed, x, v, w):
        key, k_batch = jax.random.split(state.key)
        if config.batch_size is not None and config.batch_size < x.shape[0]:
            idx = jax.random.choice(k_batch, x.shape[0], (config.batch_size,), p=w / jnp.sum(w))
            xb, vb, wb = x[idx], v[idx], jnp.ones(config.batch_size, x.dtype)
        else:
            xb, vb, wb = x, v, w
        (total, _), grads = jax.value_and_grad(_loss, has_aux=True)(
            state.trained, fixed, xb, vb, wb, config
        )
        ok = jnp.isfinite(total) & jnp.all(
            jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)])
        )
        updates, opt_state = optimizer.update(grads, state.opt_state, state.trained)
        trained = optax.apply_updates(state.trained, updates)
        # After a non-finite step nothing moves any more: the last good
        # parameters stay, and the loop sees ``failed`` and stops.
        live = ok & ~state.failed
        return state._replace(
            trained=_select(live, trained, state.trained),
            opt_state=_select(live, opt_state, state.opt_state),
            step=state.step + live.astype(state.step.dtype),
            key=key,
            failed=state.failed | ~ok,
        ), total

    return step


def _make_tracker(config: FitConfig):
    """``track(state, fixed, x, v, w) -> state``: keep the parameters of lowest full-data loss.

    The loss is measured on all samples, not on a mini-batch, so that the
    parameters returned are the best ones and not the luckiest batch's.
    """

    def track(state: _State, fixed, x, v, w):
        total, _ = _loss(state.trained, fixed, x, v, w, config)
        improved = jnp.isfinite(total) & (total < state.best_loss)
        return state._replace(
            best=_select(improved, state.trained, state.best),
            best_loss=jnp.where(improved, total, state.best_loss),
            last_improvement=jnp.where(improved, state.step, state.last_improvement),
        )

    return track


def _select(cond, new, old):
    return jax.tree.map(lambda a, b: jnp.where(cond, a, b), new, old)


# -- data -------------------------------------------------------------------


def training_arrays(demos: Demonstrations, normalizer: Normalizer):
    """Normalised ``(x, ẋ)`` samples of all demonstrations, float32."""
    x, v = demos.stacked()
    return (
        jnp.asarray(normalizer.normalize(x), jnp.float32),
        jnp.asarray(normalizer.normalize_velocity(v), jnp.float32),
    )


def initial_policy(demos: Demonstrations, config: FitConfig) -> Policy:
    """The untrained policy fitting will start from (ψ = identity)."""
    normalizer = Normalizer.fit(np.concatenate(demos.trajectories))
    return Policy.init(jax.random.PRNGKey(config.seed), config.model, normalizer, demos.goal)


# -- the loop ---------------------------------------------------------------


class _Progress:
    """A tqdm bar when asked for, else nothing (tqdm is imported only then)."""

    def __init__(self, enabled: bool, total: int, desc: str):
        self._bar = None
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, leave=False)

    def update(self, n: int, loss: float) -> None:
        if self._bar is not None:
            self._bar.update(n)
            self._bar.set_postfix(loss=f"{loss:.3g}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def train(demos: Demonstrations, config: FitConfig | None = None) -> TrainingResult:
    """Fit a policy to ``demos``; returns the best policy with its training record.

    Raises:
        TrainingError: the loss was non-finite from the very first step.
    """
    config = config or FitConfig()
    policy = initial_policy(demos, config)
    x, v = training_arrays(demos, policy.normalizer)
    w = jnp.ones(x.shape[0], jnp.float32)

    trained, fixed = partition(policy, trainable_mask(policy))
    optimizer = _optimizer(config)
    # One jitted step driven from Python: XLA's CPU backend runs a lax.scan
    # body several times slower than the same step as its own program.
    step = jax.jit(_make_step(config, optimizer))
    track = jax.jit(_make_tracker(config))
    state = track(_init_state(trained, optimizer, jax.random.PRNGKey(config.seed + 1)), fixed, x, v, w)

    start = time.perf_counter()
    history: list[float] = []
    bar = _Progress(config.progress, config.steps, demos.name or "fit")
    stop_reason = "steps"
    try:
        done = 0
        while done < config.steps:
            # Steps are dispatched asynchronously; the host waits only once a chunk.
            n = min(config.chunk, config.steps - done)
            losses = []
            for _ in range(n):
                state, loss = step(state, fixed, x, v, w)
                losses.append(loss)
            done += n
            state = track(state, fixed, x, v, w)
            loss = float(jnp.mean(jnp.stack(losses)))
            history.append(loss)
            bar.update(n, loss)
            if bool(state.failed):
                stop_reason = "non-finite"
                break
            if config.patience is not None and int(state.step - state.last_improvement) >= config.patience:
                stop_reason = "plateau"
                break
    finally:
        bar.close()
    seconds = time.perf_counter() - start

    if not np.isfinite(float(state.best_loss)):
        raise TrainingError(
            f"{demos.name or 'fit'}: the loss was not finite from the first step; "
            "check the data's scale and the learning rate"
        )
    if stop_reason == "non-finite":
        print(
            f"sdsef: {demos.name or 'fit'}: the loss became non-finite at step {int(state.step)}; "
            f"keeping the best parameters so far (loss {float(state.best_loss):.4g})",
            file=sys.stderr,
        )
    return TrainingResult(
        policy=combine(state.best, fixed),
        history=tuple(history),
        best_loss=float(state.best_loss),
        n_steps=int(state.step),
        seconds=seconds,
        stop_reason=stop_reason,
    )


def fit(demos: Demonstrations, config: FitConfig | None = None) -> Policy:
    """Fit a globally stable policy to ``demos`` (see :func:`train` for the record)."""
    return train(demos, config).policy
