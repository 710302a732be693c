"""The fitting loop: dispatch the jitted step, judge checkpoints, stop, rewind, restart.

Python only dispatches :func:`~sdsef.training.step.make_step`'s step and, every
``chunk`` steps, reports progress, judges a checkpoint and decides on early
stopping or a rewind; the optimisation itself is pure and jitted.

:func:`train` (and :func:`fit`) take demonstrations of either kind (:func:`sdsef.data.load_demos`)
and are the one recipe the library and ``sdsef fit`` share: the field is fitted to the
demonstrations' field demos (``demos.field_demos()``: plain demos themselves, a pose set's 6-D
chart demos), and the field policy is then wrapped by the chart's kind (:data:`WRAPPERS`): a plain
:class:`~sdsef.model.policy.Policy`, or a :class:`~sdsef.model.pose.PosePolicy` with the set's goal
quaternion, quaternion order and chart. The optimisation never sees the kind.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Generic, TypeVar, overload

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.core.charts import chart_of
from sdsef.core.errors import DataError, TrainingError
from sdsef.core.modelspec import MAX_DIM
from sdsef.core.progress import Progress
from sdsef.data.demos import Demonstrations, blend_onto_goal
from sdsef.data.pose import PoseDemonstrations
from sdsef.model.policy import Policy
from sdsef.model.pose import PosePolicy
from sdsef.training.config import FitConfig, resolve
from sdsef.training.objective import initial_policy, trainable_mask, training_data
from sdsef.training.pytree import combine, partition
from sdsef.training.selection import Best, compiled_judge, reproduction_score
from sdsef.training.step import TrainState, compiled, init_state, rewind_scale, step_key, with_rewind_scale

__all__ = [
    "DIVERGENCE_FACTOR",
    "MAX_REWINDS",
    "PLATEAU_GAIN",
    "WRAPPERS",
    "Run",
    "TrainingResult",
    "chunk_loss",
    "fit",
    "prepared",
    "train",
]

logger = logging.getLogger(__name__)

#: The plateau rule's "improved": the chunk loss fell by this fraction of the lowest so far.
PLATEAU_GAIN = 1e-3
#: A chunk whose mean training loss exceeds this multiple of the lowest so far
#: means the optimisation is diverging (see :func:`train`).
DIVERGENCE_FACTOR = 10.0
#: How many times a diverging run is rewound, at half the step size each time, before it is stopped.
MAX_REWINDS = 3


P = TypeVar("P", Policy, PosePolicy)


@dataclass(frozen=True)
class TrainingResult(Generic[P]):
    """What :func:`train` returns.

    Attributes:
        policy: the checkpoint that ``FitConfig.select`` chose: by default the one
            whose rollouts reproduce the demonstrations best, else the lowest loss; a
            :class:`~sdsef.model.pose.PosePolicy` for pose demonstrations.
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

    policy: P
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


def _pose_policy(policy: Policy, demos: PoseDemonstrations) -> PosePolicy:
    return PosePolicy.from_policy(policy, demos.goal_quaternion, demos.quaternion_order, chart=demos.chart)


#: By chart kind (:attr:`sdsef.core.charts.Chart.kind`): the policy of a fitted field policy and
#: the demonstrations it was fitted to.
WRAPPERS: dict[str, Callable[[Policy, Any], Policy | PosePolicy]] = {
    "position": lambda policy, demos: policy,
    "pose": _pose_policy,
}


@overload
def train(
    demos: Demonstrations,
    config: FitConfig | None = None,
    checkpoint: Callable[[Policy], None] | None = None,
    checkpoint_seconds: float = 30.0,
) -> TrainingResult[Policy]: ...
@overload
def train(
    demos: PoseDemonstrations,
    config: FitConfig | None = None,
    checkpoint: Callable[[PosePolicy], None] | None = None,
    checkpoint_seconds: float = 30.0,
) -> TrainingResult[PosePolicy]: ...
def train(
    demos: Demonstrations | PoseDemonstrations,
    config: FitConfig | None = None,
    checkpoint: Callable[[Any], None] | None = None,
    checkpoint_seconds: float = 30.0,
) -> TrainingResult:
    """Fit a policy to ``demos``; returns the best policy with its training record.

    ``demos`` of either kind (:func:`sdsef.data.load_demos`): the field is fitted to their
    field demos (a pose set's chart demos, :func:`sdsef.data.pose.chart_demos`) and the result's
    ``policy`` is wrapped by their chart's kind (:data:`WRAPPERS`: a ``PosePolicy`` for poses).
    Field demos whose final points differ are fitted blended onto their
    mean (:func:`~sdsef.data.demos.blend_onto_goal`), the policy's goal.

    With ``config.restarts`` > 1 the fit is repeated with seeds ``seed``,
    ``seed + 1``, … (other random features, other mini-batches) and the run
    with the best selection score is returned; ``seconds`` counts them all.

    Args:
        checkpoint: called with the best policy so far (of the current run, wrapped as the
            result's is) whenever it improved and ``checkpoint_seconds`` have passed since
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
    start = time.perf_counter()
    wrap = WRAPPERS[chart_of(demos).kind]
    field = prepared(demos.field_demos())
    saver = None if checkpoint is None else (lambda policy: checkpoint(wrap(policy, demos)))
    runs = [
        _train_once(field, replace(config, seed=config.seed + k), saver, checkpoint_seconds)
        for k in range(config.restarts)
    ]
    best = min(runs, key=lambda run: run.best_score)
    return replace(best, policy=wrap(best.policy, demos), seconds=time.perf_counter() - start)


@overload
def fit(demos: Demonstrations, config: FitConfig | None = None) -> Policy: ...
@overload
def fit(demos: PoseDemonstrations, config: FitConfig | None = None) -> PosePolicy: ...
def fit(demos: Demonstrations | PoseDemonstrations, config: FitConfig | None = None) -> Policy | PosePolicy:
    """The policy :func:`train` fits to ``demos`` of either kind (its record left out)."""
    return train(demos, config).policy


def prepared(demos: Demonstrations) -> Demonstrations:
    """``demos`` as :func:`train` fits them: blended onto their goal, after checking the dimension.

    Raises:
        DataError: not 2 to ``MAX_DIM`` dimensions, or a demonstration ends far from the others.
    """
    if not 2 <= demos.n_dim <= MAX_DIM:
        # The bound of the model file: a fit must not produce a model nothing can load.
        raise DataError(f"{demos.name or 'data'} has {demos.n_dim} dimension(s); sdsef fits 2 to {MAX_DIM}")
    # One attractor: recorded demos that end slightly apart are fitted as
    # ending at their mean final point (the goal); evaluation still compares
    # against the demos as recorded.
    return replace(demos, trajectories=blend_onto_goal(demos.trajectories, demos.name))


def chunk_loss(losses: jax.Array) -> float:
    """A chunk's training loss (its ``history`` entry): the mean of its steps' mini-batch losses ``[n]``."""
    return float(jnp.mean(losses))


class Run:
    """One run between chunks of steps: its checkpoints, its stop rules and its rewinds.

    :func:`train` drives one run with the jitted step; :mod:`sdsef.training.batched`
    drives several in lockstep with one vmapped step. Either hands every chunk's
    end state to :meth:`after_chunk`, which decides alike for both.
    """

    def __init__(self, demos: Demonstrations, config: FitConfig, checkpoint=None, checkpoint_seconds: float = 30.0):
        self.demos, self.config = demos, resolve(config, sum(demos.lengths))
        policy = initial_policy(demos, self.config)
        self.normalizer = policy.normalizer
        self.data = training_data(demos, policy.normalizer, self.config)
        self.trained, self.fixed = partition(policy, trainable_mask(policy))
        self.best = Best(self.trained)
        self._judge = compiled_judge(step_key(self.config))
        self._checkpoint, self._checkpoint_seconds = checkpoint, checkpoint_seconds
        self._saved_score, self._saved_at = float("inf"), time.perf_counter()
        self.history: list[float] = []
        self.rewinds = 0
        self._lowest, self._last_gain = float("inf"), 0
        # The parameters and optimiser state at the lowest chunk loss so far: where
        # a diverging run is rewound to. (JAX arrays are immutable: keeping them is free.)
        self._safe_loss, self._safe = float("inf"), None

    def initial_state(self, optimizer) -> TrainState:
        """The untrained state, judged as the first checkpoint and kept as the first safe point."""
        state = init_state(self.trained, optimizer, jax.random.PRNGKey(self.config.seed + 1))
        self.consider(state)
        self._safe_loss, self._safe = self.best.loss, state
        return state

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

    def after_chunk(self, state: TrainState, loss: float) -> tuple[TrainState, str | None]:
        """Record a chunk whose mean loss was ``loss``; returns ``(state to go on from, stop reason or None)``.

        The state returned is ``state`` itself unless the run was rewound.
        """
        self.history.append(loss)
        if bool(state.failed):
            return state, "non-finite"
        if loss > DIVERGENCE_FACTOR * self._safe_loss:
            # The loss has blown up (too large a step for this data): such runs
            # do not recover by themselves, and every later checkpoint would be
            # worse than the untrained policy. Go back to the best point and go
            # on at half the step size.
            if self.rewinds == MAX_REWINDS:
                return state, "diverged"
            self.rewinds += 1
            safe = self._safe
            assert safe is not None, "initial_state() sets the first safe point"
            scale = rewind_scale(state.opt_state) / 2
            return state._replace(trained=safe.trained, opt_state=with_rewind_scale(safe.opt_state, scale)), None
        if loss < self._safe_loss:
            self._safe_loss, self._safe = loss, state
        self.consider(state)
        self.save_best(force=False)
        # The plateau is judged on the training loss (its mean over a chunk):
        # the selection score of single checkpoints is too noisy to say that
        # training has stopped making progress.
        if loss < (1.0 - PLATEAU_GAIN) * self._lowest:
            self._lowest, self._last_gain = loss, int(state.step)
        if self.config.patience is not None and int(state.step) - self._last_gain >= self.config.patience:
            return state, "plateau"
        return state, None

    def result(self, state: TrainState, stop_reason: str, seconds: float) -> TrainingResult:
        """The run's :class:`TrainingResult`, ended in ``state`` for ``stop_reason``; logs what went wrong.

        Raises:
            TrainingError: no checkpoint had a finite loss.
        """
        best, name = self.best, self.demos.name or "fit"
        if not np.isfinite(best.score):
            raise TrainingError(f"{name}: no finite loss was reached; check the data's scale and the learning rate")
        if stop_reason == "non-finite":
            logger.warning(
                "%s: the loss became non-finite at step %d; keeping the best parameters so far (loss %.4g)",
                name,
                int(state.step),
                best.loss,
            )
        if self.rewinds:
            logger.warning(
                "%s: the training loss blew up %d time(s); each time the fit went back to its best point and on at "
                "half the step size%s",
                name,
                self.rewinds,
                "; it still diverged and was stopped" if stop_reason == "diverged" else "",
            )
        return TrainingResult(
            policy=combine(best.trained, self.fixed),
            history=tuple(self.history),
            best_loss=best.loss,
            best_score=best.score,
            n_steps=int(state.step),
            best_step=best.step,
            seconds=seconds,
            stop_reason=stop_reason,
            seed=self.config.seed,
            rewinds=self.rewinds,
        )


def _train_once(demos: Demonstrations, config: FitConfig, checkpoint=None, checkpoint_seconds=30.0) -> TrainingResult:
    run = Run(demos, config, checkpoint, checkpoint_seconds)
    start = time.perf_counter()
    optimizer, step = compiled(step_key(run.config))
    state = run.initial_state(optimizer)
    bar = Progress(run.config.progress, run.config.steps or 0, demos.name or "fit")
    try:
        state, stop_reason = _optimise(run, step, state, bar)
    except KeyboardInterrupt:
        run.save_best(force=True)
        raise
    finally:
        bar.close()
    return run.result(state, stop_reason, time.perf_counter() - start)


def _optimise(run: Run, step: Any, state: TrainState, bar: Progress) -> tuple[TrainState, str]:
    """Step until ``steps`` (or a stop rule); returns ``(state, stop_reason)``."""
    steps, chunk = run.config.steps, run.config.chunk
    assert steps is not None and chunk is not None, "resolve() sets both"
    done = 0
    while done < steps:
        # Steps are dispatched asynchronously; the host waits only once a chunk.
        n = min(chunk, steps - done)
        losses = []
        for _ in range(n):
            state, loss = step(state, run.fixed, run.data)
            losses.append(loss)
        done += n
        loss = chunk_loss(jnp.stack(losses))
        bar.update(n, f"loss={loss:.3g}")
        state, stop_reason = run.after_chunk(state, loss)
        if stop_reason is not None:
            return state, stop_reason
    return state, "steps"
