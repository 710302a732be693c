"""One optimiser step, pure and jitted: mini-batch, loss, gradient, update.

The optimiser is a chain of optax pieces,

    clip_by_global_norm → adam(lr(t)) → scale(rewind_scale),

the last two under ``inject_hyperparams``, which keeps ``rewind_scale`` in the
optimiser state, where the loop halves it when it rewinds a diverging run.

After a step whose loss or gradient is not finite nothing moves any more: the
last good parameters and Adam moments stay, and the loop sees ``failed`` and
stops the run. (``optax.apply_if_finite`` instead skips the bad step and goes
on; wrapped around the chain it also changed how XLA fuses the step, and the
parameters in the last digit from the third step on, which Adam's normalised
updates amplify into a different fit: 3.05 instead of 2.92 for LASA Angle's
selection score at seed 0.) The sample weights (1 for a sample, 0 for padding)
let the same step serve a batch of skills under ``vmap``.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from optax import tree_utils

from sdsef.training.config import FitConfig
from sdsef.training.objective import TrainingData, loss

__all__ = ["TrainState", "compiled", "init_state", "optimizer", "rewind_scale", "with_rewind_scale"]


class TrainState(NamedTuple):
    trained: Any  # the trained half of the policy (a pytree)
    opt_state: Any
    step: jax.Array  # updates applied
    key: jax.Array
    failed: jax.Array  # a step's loss or gradient was not finite


def _adam_then_scale(learning_rate, rewind_scale) -> optax.GradientTransformation:
    return optax.chain(optax.adam(learning_rate), optax.scale(rewind_scale))


def optimizer(config: FitConfig) -> optax.GradientTransformation:
    """The optimiser of ``config`` (its ``steps`` resolved) as a chain of optax pieces."""
    if config.schedule == "cosine":
        assert config.steps is not None, "resolve() sets the steps"
        lr = optax.cosine_decay_schedule(config.learning_rate, config.steps, alpha=0.01)
    else:
        lr = config.learning_rate
    clip = [optax.clip_by_global_norm(config.clip_norm)] if config.clip_norm else []
    # A constant learning rate stays a constant of the compiled step (static), as in a plain optax.adam.
    static = () if callable(lr) else ("learning_rate",)
    adam = optax.inject_hyperparams(_adam_then_scale, static_args=static)(learning_rate=lr, rewind_scale=1.0)
    return optax.chain(*clip, adam)


def rewind_scale(opt_state) -> float:
    """The factor on every update (1 until the loop rewinds a diverging run)."""
    return float(tree_utils.tree_get(opt_state, "rewind_scale"))


def with_rewind_scale(opt_state: Any, scale: float) -> Any:
    """``opt_state`` with the factor on every update set to ``scale``."""
    # A power of two: halving the updates is exact, so a rewound run differs
    # from a fresh one only by its step size.
    return tree_utils.tree_set(opt_state, rewind_scale=jnp.asarray(scale, jnp.float32))


def init_state(trained, optimizer: optax.GradientTransformation, key: jax.Array) -> TrainState:
    return TrainState(
        trained=trained,
        opt_state=optimizer.init(trained),
        # Strongly typed like the step's output: a weakly typed 0 made the
        # second call compile the whole step again (~6 s per fit).
        step=jnp.asarray(0, jnp.int32),
        key=key,
        failed=jnp.asarray(False),
    )


def make_step(config: FitConfig, optimizer: optax.GradientTransformation):
    """``step(state, fixed, data) -> (state, loss)``: one optimiser step."""

    def step(state: TrainState, fixed, data: TrainingData):
        x, v, w = data.x, data.v, data.w
        key, k_batch = jax.random.split(state.key)
        if config.batch_size is not None and config.batch_size < x.shape[0]:
            idx = jax.random.choice(k_batch, x.shape[0], (config.batch_size,), p=w / jnp.sum(w))
            xb, vb, wb = x[idx], v[idx], jnp.ones(config.batch_size, x.dtype)
        else:
            xb, vb, wb = x, v, w
        (total, _), grads = jax.value_and_grad(loss, has_aux=True)(state.trained, fixed, xb, vb, wb, data.speed, config)
        finite = [jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)]
        ok = jnp.isfinite(total) & jnp.all(jnp.stack(finite))
        live = ok & ~state.failed
        updates, opt_state = optimizer.update(grads, state.opt_state, state.trained)
        trained = optax.apply_updates(state.trained, updates)
        return TrainState(
            trained=_where(live, trained, state.trained),
            opt_state=_where(live, opt_state, state.opt_state),
            step=state.step + live.astype(state.step.dtype),
            key=key,
            failed=state.failed | ~ok,
        ), total

    return step


def _where(cond: jax.Array, new: Any, old: Any) -> Any:
    return jax.tree.map(lambda a, b: jnp.where(cond, a, b), new, old)


def step_key(config: FitConfig) -> FitConfig:
    """``config`` with the fields that do not change the compiled step set to one value.

    Fits differing only in them (the seed, the progress bar, ...) share one compilation.
    """
    return replace(config, seed=0, progress=False, chunk=1, patience=None)


@functools.lru_cache(maxsize=16)
def compiled(config: FitConfig) -> tuple[optax.GradientTransformation, Any]:
    """``(optimizer, jitted step)`` for a :func:`step_key`, built once per process.

    One jitted step driven from Python rather than a ``lax.scan`` of steps:
    XLA's CPU backend ran the scanned body several times slower.
    """
    opt = optimizer(config)
    return opt, jax.jit(make_step(config, opt))
