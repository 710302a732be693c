"""The fitting loop: dispatch the jitted step, judge checkpoints, stop, rewind, restart.

Python only dispatches :func:`~sdsef.training.step.make_step`'s step and, every
``chunk`` steps, reports progress, judges a checkpoint and decides on early
stopping or a rewind; the optimisation itself is pure and jitted.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sdsef._pytree import combine, partition
from sdsef.data.demos import Demonstrations, blend_onto_goal
from sdsef.errors import DataError, TrainingError
from sdsef.model.policy import Policy
from sdsef.modelspec import MAX_DIM
from sdsef.progress import Progress
from sdsef.training.config import FitConfig, resolve
from sdsef.training.objective import initial_policy, trainable_mask, training_data
from sdsef.training.selection import Best, compiled_judge, reproduction_score
from sdsef.training.step import TrainState, compiled, init_state, rewind_scale, step_key, with_rewind_scale

__all__ = ["DIVERGENCE_FACTOR", "MAX_REWINDS", "PLATEAU_GAIN", "TrainingResult", "fit", "train"]

logger = logging.getLogger(__name__)

#: The plateau rule's "improved": the chunk loss fell by this fraction of the lowest so far.
PLATEAU_GAIN = 1e-3
#: A chunk whose mean training loss exceeds this multiple of the lowest so far
#: means the optimisation is diverging (see :func:`train`).
DIVERGENCE_FACTOR = 10.0
#: How many times a diverging run is rewound, at half the step size each time, before it is stopped.
MAX_REWINDS = 3


@dataclass(frozen=True)
class TrainingResult:
    """What :func:`train` returns.

    Attributes:
        policy: the checkpoint that ``FitConfig.select`` chose: by default the one
            whose rollouts reproduce the demonstrations best, else the lowest loss.
        history: the training loss (mean over each ``chunk`` steps' batches).
        best_loss: the loss of ``policy`` on all samples (weight penalty included).
        best_score: its selection score (``FitConfig.select``): the
            :func:`~sdsef.training.selection.reproduction_score` in data units, or the loss.
        n_steps: optimiser steps taken (by the returned run).
        best_step: the step at which ``policy`` was taken (0: the untrained policy).
        seconds: wall time of the optimisation (all restarts), compilation included.
        stop_reason: ``"steps"``, ``"plateau"``, ``"non-finite"`` or
            ``"diverged"`` (still diverging after :data:`MAX_REWINDS` rewinds).
        rewinds: how often the run diverged and was rewound (see :func:`train`).
        seed: the seed of the returned run.
    """

    policy: Policy
    history: tuple[float, ...]
    best_loss: float
    best_score: float
    n_steps: int
    best_step: int
    seconds: float
    stop_reason: str
    seed: int
    rewinds: int = 0

    def record(self) -> dict:
        """The training record a model file keeps beside the parameters (``io.save(..., extra=)``)."""
        return {
            "fit_seconds": self.seconds,
            "n_steps": self.n_steps,
            "best_step": self.best_step,
            "rewinds": self.rewinds,
            "best_loss": self.best_loss,
            "stop_reason": self.stop_reason,
        }


def train(
    demos: Demonstrations,
    config: FitConfig | None = None,
    checkpoint: Callable[[Policy], None] | None = None,
    checkpoint_seconds: float = 30.0,
) -> TrainingResult:
    """Fit a policy to ``demos``; returns the best policy with its training record.

    Demonstrations whose final points differ are fitted blended onto their
    mean (:func:`~sdsef.data.demos.blend_onto_goal`), the policy's goal.

    With ``config.restarts`` > 1 the fit is repeated with seeds ``seed``,
    ``seed + 1``, … (other random features, other mini-batches) and the run
    with the best selection score is returned; ``seconds`` counts them all.

    Args:
        checkpoint: called with the best policy so far (of the current run)
            whenever it improved and ``checkpoint_seconds`` have passed since
            the last call, and once more when training is interrupted
            (KeyboardInterrupt, which is then re-raised), so that a long fit
            stopped by Ctrl-C keeps what it had learnt.

    A run whose training loss blows up (a chunk's mean loss above
    :data:`DIVERGENCE_FACTOR` × the lowest so far: too large a step for this
    data) is rewound to the parameters and optimiser state of its lowest loss
    and continues with half the learning rate, at most :data:`MAX_REWINDS`
    times; ``rewinds`` counts them and a warning is logged (``logging``,
    logger ``sdsef.training.loop``), as is a run stopped by a non-finite update.

    Raises:
        TrainingError: the loss was non-finite from the very first step.
        DataError: a demonstration ends far from the others (see :func:`blend_onto_goal`).
    """
    config = config or FitConfig()
    if not 2 <= demos.n_dim <= MAX_DIM:
        # The bound of the model file: a fit must not produce a model nothing can load.
        raise DataError(f"{demos.name or 'data'} has {demos.n_dim} dimension(s); sdsef fits 2 to {MAX_DIM}")
    start = time.perf_counter()
    # One attractor: recorded demos that end slightly apart are fitted as
    # ending at their mean final point (the goal); evaluation still compares
    # against the demos as recorded.
    demos = replace(demos, trajectories=blend_onto_goal(demos.trajectories, demos.name))
    runs = [
        _train_once(demos, replace(config, seed=config.seed + k), checkpoint, checkpoint_seconds)
        for k in range(config.restarts)
    ]
    best = min(runs, key=lambda run: run.best_score)
    return replace(best, seconds=time.perf_counter() - start)


def fit(demos: Demonstrations, config: FitConfig | None = None) -> Policy:
    """The policy :func:`train` fits to ``demos`` (its record left out)."""
    return train(demos, config).policy


class _Run:
    """One run's checkpoints: judging them, keeping the best, handing it to ``checkpoint``."""

    def __init__(self, demos: Demonstrations, config: FitConfig, policy: Policy, checkpoint, checkpoint_seconds):
        self.demos, self.config, self.normalizer = demos, config, policy.normalizer
        self.data = training_data(demos, policy.normalizer)
        self.trained, self.fixed = partition(policy, trainable_mask(policy))
        self.best = Best(self.trained)
        self._judge = compiled_judge(step_key(config))
        self._checkpoint, self._checkpoint_seconds = checkpoint, checkpoint_seconds
        self._saved_score, self._saved_at = float("inf"), time.perf_counter()

    def consider(self, state: TrainState) -> None:
        """Judge the parameters of ``state`` as a checkpoint."""
        loss, rollouts = self._judge(state.trained, self.fixed, self.data)
        loss = float(loss)
        score = loss if self.config.select == "loss" else reproduction_score(rollouts, self.demos, self.normalizer)
        self.best.consider(state.trained, score, loss, int(state.step))

    def save_best(self, force: bool) -> None:
        """Hand the best checkpoint to ``checkpoint`` if it improved and one is due (or ``force``)."""
        due = time.perf_counter() - self._saved_at >= self._checkpoint_seconds
        improved = np.isfinite(self.best.score) and self.best.score < self._saved_score
        if self._checkpoint is not None and improved and (force or due):
            self._checkpoint(combine(self.best.trained, self.fixed))
            self._saved_score, self._saved_at = self.best.score, time.perf_counter()


def _train_once(demos: Demonstrations, config: FitConfig, checkpoint=None, checkpoint_seconds=30.0) -> TrainingResult:
    config = resolve(config, sum(demos.lengths))
    run = _Run(demos, config, initial_policy(demos, config), checkpoint, checkpoint_seconds)
    start = time.perf_counter()
    optimizer, step = compiled(step_key(config))
    state = init_state(run.trained, optimizer, jax.random.PRNGKey(config.seed + 1))
    run.consider(state)
    bar = Progress(config.progress, config.steps or 0, demos.name or "fit")
    try:
        state, history, stop_reason, rewinds = _optimise(run, step, state, bar)
    except KeyboardInterrupt:
        run.save_best(force=True)
        raise
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    best, name = run.best, demos.name or "fit"
    if not np.isfinite(best.score):
        raise TrainingError(f"{name}: no finite loss was reached; check the data's scale and the learning rate")
    if stop_reason == "non-finite":
        logger.warning(
            "%s: the loss became non-finite at step %d; keeping the best parameters so far (loss %.4g)",
            name,
            int(state.step),
            best.loss,
        )
    if rewinds:
        logger.warning(
            "%s: the training loss blew up %d time(s); each time the fit went back to its best point and on at "
            "half the step size%s",
            name,
            rewinds,
            "; it still diverged and was stopped" if stop_reason == "diverged" else "",
        )
    return TrainingResult(
        policy=combine(best.trained, run.fixed),
        history=tuple(history),
        best_loss=best.loss,
        best_score=best.score,
        n_steps=int(state.step),
        best_step=best.step,
        seconds=seconds,
        stop_reason=stop_reason,
        seed=config.seed,
        rewinds=rewinds,
    )


def _optimise(run: _Run, step: Any, state: TrainState, bar: Progress) -> tuple[TrainState, list[float], str, int]:
    """Step until ``steps`` (or a stop rule); returns ``(state, history, stop_reason, rewinds)``."""
    config, data, fixed = run.config, run.data, run.fixed
    steps, chunk = config.steps, config.chunk
    assert steps is not None and chunk is not None, "resolve() sets both"
    lowest, last_gain = float("inf"), 0
    # The parameters and optimiser state at the lowest chunk loss so far: where
    # a diverging run is rewound to. (JAX arrays are immutable: keeping them is free.)
    safe_loss, safe, rewinds = run.best.loss, state, 0
    history: list[float] = []
    done = 0
    while done < steps:
        # Steps are dispatched asynchronously; the host waits only once a chunk.
        n = min(chunk, steps - done)
        losses = []
        for _ in range(n):
            state, loss = step(state, fixed, data)
            losses.append(loss)
        done += n
        loss = float(jnp.mean(jnp.stack(losses)))
        history.append(loss)
        bar.update(n, f"loss={loss:.3g}")
        if bool(state.failed):
            return state, history, "non-finite", rewinds
        if loss > DIVERGENCE_FACTOR * safe_loss:
            # The loss has blown up (too large a step for this data): such runs
            # do not recover by themselves, and every later checkpoint would be
            # worse than the untrained policy. Go back to the best point and go
            # on at half the step size.
            if rewinds == MAX_REWINDS:
                return state, history, "diverged", rewinds
            rewinds += 1
            scale = rewind_scale(state.opt_state) / 2
            state = state._replace(trained=safe.trained, opt_state=with_rewind_scale(safe.opt_state, scale))
            continue
        if loss < safe_loss:
            safe_loss, safe = loss, state
        run.consider(state)
        run.save_best(force=False)
        # The plateau is judged on the training loss (its mean over a chunk):
        # the selection score of single checkpoints is too noisy to say that
        # training has stopped making progress.
        if loss < (1.0 - PLATEAU_GAIN) * lowest:
            lowest, last_gain = loss, int(state.step)
        if config.patience is not None and int(state.step) - last_gain >= config.patience:
            return state, history, "plateau", rewinds
    return state, history, "steps", rewinds
