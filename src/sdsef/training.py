"""Fitting a policy to demonstrations: minimise mean ‖ẋ − f(x)‖² over the samples.

The whole optimisation step — loss, gradient, clipping, Adam update, best-state
tracking and the non-finite guard — is one jitted function; Python only
dispatches it and, every ``chunk`` steps, reports progress and decides on early
stopping. The sample weights (1 for a sample, 0 for
padding) make the same step serve a batch of skills under ``vmap``.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from sdsef._pytree import combine, partition
from sdsef.data.demos import Demonstrations, Normalizer, blend_onto_goal
from sdsef.errors import ConfigError, DataError, TrainingError
from sdsef.integrators import integrator_step
from sdsef.metrics import trajectory_metrics
from sdsef.model.features import FourierFeatures
from sdsef.model.policy import ModelConfig, Policy
from sdsef.modelspec import MAX_DIM

__all__ = ["FitConfig", "TrainingResult", "fit", "resolve", "train"]

LOSSES = ("mse", "smooth-l1")
SCHEDULES = ("cosine", "constant")
SELECTIONS = ("reproduction", "loss")
PLATEAU_GAIN = 1e-3
#: A chunk whose mean training loss exceeds this multiple of the lowest so far
#: means the optimisation is diverging (see :func:`train`).
DIVERGENCE_FACTOR = 10.0
#: How many times a diverging run is rewound, at half the step size each time, before it is stopped.
MAX_REWINDS = 3
#: With ``steps=None``: at least this many steps ...
MIN_STEPS = 1500
#: ... and at least this many passes over the samples (mini-batch steps × batch / samples) ...
MIN_PASSES = 85
#: ... but not more than this many steps.
MAX_AUTO_STEPS = 4000
#: With ``chunk=None``: checkpoints judged over a run (one every ``steps / CHECKPOINTS`` steps).
CHECKPOINTS = 30
#: Longest curve the checkpoint score compares sample by sample (see :func:`reproduction_score`).
SCORE_POINTS = 250


@dataclass(frozen=True)
class FitConfig:
    """How to fit. Defaults were chosen on LASA (see the README, "How the defaults were chosen").

    Attributes:
        model: the architecture.
        steps: optimiser steps (the length of the learning-rate schedule).
            None: by the data's size (:func:`resolve`), 1500 for LASA's 1645
            samples, 3000 for 9000 samples of robot demonstrations.
        learning_rate: Adam's peak learning rate.
        schedule: ``"cosine"`` (decay to 1% of the peak over ``steps``) or ``"constant"``.
        weight_decay: L2 penalty on the trained weights, added to the loss.
        loss: ``"mse"`` (mean ‖ẋ − f(x)‖², the paper's) or ``"smooth-l1"`` (the
            authors' code), of the residuals divided by the demos' RMS speed, so
            that ``weight_decay`` weighs the same against the fit on fast and
            slow recordings.
        clip_norm: clip the gradient to this global norm (None: no clipping).
        batch_size: samples per step; None for full batch.
        patience: stop when the training loss (mean over ``chunk`` steps) has not
            improved by 0.1 % for this many steps (None: never, the default:
            under a cosine schedule the loss is flat while the learning rate is
            high and falls as it decays, so a plateau rule stops too early).
        select: which of the parameters seen (every ``chunk`` steps) are
            returned: ``"reproduction"``, those whose Euler rollouts from the
            demos' starts reproduce the demos best (:func:`reproduction_score`),
            or ``"loss"``, those of lowest training loss.
        restarts: fit this many times (seeds ``seed``, ``seed + 1``, …) and keep
            the run with the best selection score.
        seed: seeds the random features and the mini-batches: same seed, same model.
        chunk: steps between checkpoints (judged for ``select``), progress
            reports and early-stopping checks; None: ``steps / 30``.
        progress: show a progress bar with the loss on stderr.
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    steps: int | None = None
    learning_rate: float = 5e-3
    schedule: str = "cosine"
    weight_decay: float = 1e-3
    loss: str = "mse"
    clip_norm: float | None = 1.0
    batch_size: int | None = 256
    patience: int | None = None
    select: str = "reproduction"
    seed: int = 0
    restarts: int = 1
    chunk: int | None = None
    progress: bool = True

    def __post_init__(self):
        if self.steps is not None and self.steps < 1:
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
        if self.select not in SELECTIONS:
            raise ConfigError(f"unknown select {self.select!r}; choose {' or '.join(SELECTIONS)}")
        if self.restarts < 1:
            raise ConfigError(f"restarts must be >= 1, got {self.restarts}")
        if self.chunk is not None and self.chunk < 1:
            raise ConfigError(f"chunk must be >= 1, got {self.chunk}")


def resolve(config: FitConfig, n_samples: int) -> FitConfig:
    """``config`` with ``steps`` and ``chunk`` filled in for ``n_samples`` training samples.

    ``steps=None`` is ``max(MIN_STEPS, MIN_PASSES passes over the samples)``,
    at most ``MAX_AUTO_STEPS``. The defaults were chosen on LASA, where 1500
    steps of 256 samples are ~230 passes over a shape's 1645 samples; robot
    recordings at 100 Hz have 9000 (RoboTasks), and 1500 steps were only 43
    passes: with ~3000 the four tasks' average DTWD over two seeds fell from
    3.55 % to 2.50 % of the range (NOTES.md). ``chunk=None`` judges ``CHECKPOINTS``
    checkpoints per run whatever its length, so that the cost of judging
    (one rollout of every demonstration) does not grow with the steps.
    """
    steps = config.steps
    if steps is None:
        batch = min(config.batch_size or n_samples, n_samples)
        steps = min(MAX_AUTO_STEPS, max(MIN_STEPS, -(-MIN_PASSES * n_samples // batch)))
    chunk = config.chunk if config.chunk is not None else max(1, steps // CHECKPOINTS)
    return replace(config, steps=steps, chunk=chunk)


@dataclass(frozen=True)
class TrainingResult:
    """What :func:`train` returns.

    Attributes:
        policy: the checkpoint that ``FitConfig.select`` chose: by default the one
            whose rollouts reproduce the demonstrations best, else the lowest loss.
        history: the training loss (mean over each ``chunk`` steps' batches).
        best_loss: the loss of ``policy`` on all samples (weight penalty included).
        best_score: its selection score (``FitConfig.select``): the
            :func:`reproduction_score` in data units, or the loss.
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


def _loss(trained, fixed, x, v, w, speed, config: FitConfig):
    policy = combine(trained, fixed)
    # Residuals relative to the demos' RMS speed: the balance between fit and
    # weight penalty must not depend on how fast the demos were recorded.
    # (Robot recordings are ~4x slower in normalised units than LASA; measured
    # in absolute terms, the same penalty weighed ~20x more on them.)
    residual = (v - policy.velocity_normalized(x)) / speed
    data = jnp.sum(w * _sample_loss(config.loss, residual)) / jnp.sum(w)
    penalty = sum(jnp.sum(p**2) for p in jax.tree.leaves(trained))
    return data + config.weight_decay * penalty, data


def _optimizer(config: FitConfig) -> optax.GradientTransformation:
    if config.schedule == "cosine":
        assert config.steps is not None, "resolve() sets the steps"
        lr = optax.cosine_decay_schedule(config.learning_rate, config.steps, alpha=0.01)
    else:
        lr = config.learning_rate
    clip = [optax.clip_by_global_norm(config.clip_norm)] if config.clip_norm else []
    return optax.chain(*clip, optax.adam(lr))


class _Data(NamedTuple):
    """The training data in normalised units: samples, and whole demos padded to one length."""

    x: jax.Array  # [N, n] positions
    v: jax.Array  # [N, n] velocities
    w: jax.Array  # [N] 1 for a sample, 0 for padding
    paths: jax.Array  # [D, T, n] demonstrations, each padded with its last point
    dt: jax.Array  # [] time step
    speed: jax.Array  # [] RMS speed of the samples (normalised units)


class _State(NamedTuple):
    trained: Any  # the trained half of the policy (a pytree)
    opt_state: Any
    step: jax.Array
    key: jax.Array
    failed: jax.Array
    lr_scale: jax.Array  # multiplies the learning rate; halved at every rewind


def _init_state(trained, optimizer, key) -> _State:
    return _State(
        trained=trained,
        opt_state=optimizer.init(trained),
        # Strongly typed like the step's output: a weakly typed 0 made the
        # second call compile the whole step again (~6 s per fit).
        step=jnp.asarray(0, jnp.int32),
        key=key,
        failed=jnp.asarray(False),
        lr_scale=jnp.asarray(1.0, jnp.float32),
    )


def _make_step(config: FitConfig, optimizer):
    """``step(state, fixed, data) -> (state, loss)``: one optimiser step."""

    def step(state: _State, fixed, data: _Data):
        x, v, w = data.x, data.v, data.w
        key, k_batch = jax.random.split(state.key)
        if config.batch_size is not None and config.batch_size < x.shape[0]:
            idx = jax.random.choice(k_batch, x.shape[0], (config.batch_size,), p=w / jnp.sum(w))
            xb, vb, wb = x[idx], v[idx], jnp.ones(config.batch_size, x.dtype)
        else:
            xb, vb, wb = x, v, w
        (total, _), grads = jax.value_and_grad(_loss, has_aux=True)(
            state.trained, fixed, xb, vb, wb, data.speed, config
        )
        ok = jnp.isfinite(total) & jnp.all(jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grads)]))
        updates, opt_state = optimizer.update(grads, state.opt_state, state.trained)
        updates = jax.tree.map(lambda u: state.lr_scale * u, updates)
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


def reproduce_normalized(policy: Policy, paths, dt):
    """Euler rollouts ``[D, T, n]`` from the first point of each of ``paths`` ``[D, T, n]``.

    Normalised units in and out; the paper's evaluation protocol (one step of
    ``dt`` per demonstration sample).
    """

    def body(x, _):
        x = integrator_step(policy.velocity_normalized, x, dt, "euler")
        return x, x

    _, xs = jax.lax.scan(body, paths[:, 0], None, length=paths.shape[1] - 1)
    return jnp.concatenate([paths[:, :1], xs.swapaxes(0, 1)], axis=1)


def _make_judge(config: FitConfig):
    """``judge(trained, fixed, data) -> (loss, rollouts)`` on all the data.

    Checkpoints are judged on all samples, not on a mini-batch, so that the
    parameters returned are the best ones and not the luckiest batch's.
    """

    def judge(trained, fixed, data: _Data):
        total, _ = _loss(trained, fixed, data.x, data.v, data.w, data.speed, config)
        if config.select == "loss":
            return total, None
        return total, reproduce_normalized(combine(trained, fixed), data.paths, data.dt)

    return judge


def reproduction_score(rollouts: np.ndarray, demos: Demonstrations, normalizer: Normalizer) -> float:
    """Mean over demos of (RMSE + average DTW + Fréchet) / 3, in data units.

    The three metrics the paper reports, on the training demonstrations; a
    checkpoint that reproduces them better by all three scores lower.

    DTW and Fréchet cost O(T²) per demonstration: on 1000-sample robot demos,
    scoring took as long as training. Demonstrations longer than
    :data:`SCORE_POINTS` samples are therefore scored on every k-th sample of
    both curves (k = ⌈T / SCORE_POINTS⌉, the last sample always kept): the
    score only ranks checkpoints, and on curves this densely sampled the
    thinned metrics rank them the same. Shorter demos (all of LASA) are scored
    exactly.
    """
    total = 0.0
    for path, demo in zip(normalizer.denormalize(np.asarray(rollouts, np.float64)), demos.trajectories):
        path = path[: len(demo)]
        if not np.all(np.isfinite(path)):
            return float("inf")
        keep = _thinned(len(demo))
        total += sum(trajectory_metrics(path[keep], demo[keep]).values()) / 3.0
    return total / demos.n_demos


def _thinned(length: int) -> np.ndarray:
    """Indices of every k-th of ``length`` samples, ending at the last, at most ``SCORE_POINTS + 1``."""
    stride = -(-length // SCORE_POINTS)
    return np.arange(length - 1, -1, -stride)[::-1]


def _select(cond, new, old):
    return jax.tree.map(lambda a, b: jnp.where(cond, a, b), new, old)


# -- data -------------------------------------------------------------------


def _bucket(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


def training_data(demos: Demonstrations, normalizer: Normalizer) -> _Data:
    """The demonstrations as normalised float32 arrays for :func:`train`.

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
    return _Data(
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
    normalizer = Normalizer.fit(np.concatenate(demos.trajectories))
    return Policy.init(jax.random.PRNGKey(config.seed), config.model, normalizer, demos.goal)


# -- the loop ---------------------------------------------------------------


def _step_key(config: FitConfig) -> FitConfig:
    # The fields that do not change the compiled step, set to one value so
    # that fits differing only in them share one compilation.
    return replace(config, seed=0, progress=False, chunk=1, patience=None)


@functools.lru_cache(maxsize=16)
def _compiled(config: FitConfig):
    """``(optimizer, step, judge)`` for a configuration, jitted once per process.

    One jitted step driven from Python rather than a ``lax.scan`` of steps:
    XLA's CPU backend ran the scanned body several times slower.
    """
    optimizer = _optimizer(config)
    return optimizer, jax.jit(_make_step(config, optimizer)), jax.jit(_make_judge(config))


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
    times; ``rewinds`` counts them and a line on stderr says so.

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


def _train_once(demos: Demonstrations, config: FitConfig, checkpoint=None, checkpoint_seconds=30.0) -> TrainingResult:
    config = resolve(config, sum(demos.lengths))
    policy = initial_policy(demos, config)
    data = training_data(demos, policy.normalizer)

    start = time.perf_counter()
    trained, fixed = partition(policy, trainable_mask(policy))
    optimizer, step, judge = _compiled(_step_key(config))
    state = _init_state(trained, optimizer, jax.random.PRNGKey(config.seed + 1))
    best = _Best(trained)

    def consider(state: _State) -> None:
        loss, rollouts = judge(state.trained, fixed, data)
        loss = float(loss)
        if config.select == "loss":
            score = loss
        else:
            score = reproduction_score(rollouts, demos, policy.normalizer)
        best.consider(state.trained, score, loss, int(state.step))

    consider(state)
    saved = {"score": float("inf"), "at": time.perf_counter()}

    def save_best(force: bool) -> None:
        due = time.perf_counter() - saved["at"] >= checkpoint_seconds
        if checkpoint is not None and np.isfinite(best.score) and best.score < saved["score"] and (force or due):
            checkpoint(combine(best.trained, fixed))
            saved.update(score=best.score, at=time.perf_counter())

    lowest, last_gain = float("inf"), 0
    # The parameters and optimiser state at the lowest chunk loss so far: where
    # a diverging run is rewound to. (JAX arrays are immutable: keeping them is free.)
    safe_loss, safe, rewinds = best.loss, (state.trained, state.opt_state), 0
    history: list[float] = []
    steps, chunk = config.steps, config.chunk
    assert steps is not None and chunk is not None, "resolve() sets both"
    bar = _Progress(config.progress, steps, demos.name or "fit")
    stop_reason = "steps"
    try:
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
            bar.update(n, loss)
            if bool(state.failed):
                stop_reason = "non-finite"
                break
            if loss > DIVERGENCE_FACTOR * safe_loss:
                # The loss has blown up (too large a step for this data): such
                # runs do not recover by themselves, and every later checkpoint
                # would be worse than the untrained policy. Go back to the best
                # point and go on at half the step size.
                if rewinds == MAX_REWINDS:
                    stop_reason = "diverged"
                    break
                rewinds += 1
                state = state._replace(trained=safe[0], opt_state=safe[1], lr_scale=state.lr_scale / 2)
                continue
            if loss < safe_loss:
                safe_loss, safe = loss, (state.trained, state.opt_state)
            consider(state)
            save_best(force=False)
            # The plateau is judged on the training loss (its mean over a
            # chunk): the selection score of single checkpoints is too noisy
            # to say that training has stopped making progress.
            if loss < (1.0 - PLATEAU_GAIN) * lowest:
                lowest, last_gain = loss, int(state.step)
            if config.patience is not None and int(state.step) - last_gain >= config.patience:
                stop_reason = "plateau"
                break
    except KeyboardInterrupt:
        save_best(force=True)
        raise
    finally:
        bar.close()
    seconds = time.perf_counter() - start

    if not np.isfinite(best.score):
        raise TrainingError(
            f"{demos.name or 'fit'}: no finite loss was reached; check the data's scale and the learning rate"
        )
    if stop_reason == "non-finite":
        print(
            f"sdsef: {demos.name or 'fit'}: the loss became non-finite at step {int(state.step)}; "
            f"keeping the best parameters so far (loss {best.loss:.4g})",
            file=sys.stderr,
        )
    if rewinds:
        print(
            f"sdsef: {demos.name or 'fit'}: the training loss blew up {rewinds} time(s); each time the fit "
            f"went back to its best point and on at half the step size"
            + ("; it still diverged and was stopped" if stop_reason == "diverged" else ""),
            file=sys.stderr,
        )
    return TrainingResult(
        policy=combine(best.trained, fixed),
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


class _Best:
    """The best checkpoint seen so far by its selection score."""

    def __init__(self, trained):
        self.trained, self.score, self.loss, self.step = trained, float("inf"), float("inf"), 0

    def consider(self, trained, score: float, loss: float, step: int) -> None:
        if np.isfinite(score) and np.isfinite(loss) and score < self.score:
            self.trained, self.score, self.loss, self.step = trained, score, loss, step
