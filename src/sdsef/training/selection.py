"""Which checkpoint a fit returns: the one whose rollouts reproduce the demonstrations best.

A lower training loss does not mean better rollouts (3000 steps lower the loss
and worsen LASA's Angle), so by default every ``chunk`` steps the parameters are
judged by the paper's own protocol: Euler rollouts from the demos' starts,
compared with the demos by RMSE, average DTW and Fréchet distance.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.analysis.metrics import trajectory_metrics
from sdsef.core.integrators import integrator_step
from sdsef.core.normalization import Normalizer
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import Policy
from sdsef.training.config import FitConfig
from sdsef.training.objective import TrainingData, loss
from sdsef.training.pytree import combine

__all__ = ["SCORE_POINTS", "Best", "compiled_judge", "reproduce_normalized", "reproduction_score"]

#: Longest curve the checkpoint score compares sample by sample (see :func:`reproduction_score`).
SCORE_POINTS = 250


def reproduce_normalized(policy: Policy, paths: jax.Array, dt: jax.Array) -> jax.Array:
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

    def judge(trained, fixed, data: TrainingData):
        total, _ = loss(trained, fixed, data.x, data.v, data.w, data.speed, config)
        if config.select == "loss":
            return total, None
        return total, reproduce_normalized(combine(trained, fixed), data.paths, data.dt)

    return judge


@functools.lru_cache(maxsize=16)
def compiled_judge(config: FitConfig) -> Any:
    """The jitted judge for a :func:`~sdsef.training.step.step_key`, built once per process."""
    return jax.jit(_make_judge(config))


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


class Best:
    """The best checkpoint seen so far by its selection score."""

    def __init__(self, trained):
        self.trained, self.score, self.loss, self.step = trained, float("inf"), float("inf"), 0

    def consider(self, trained, score: float, loss: float, step: int) -> None:
        if np.isfinite(score) and np.isfinite(loss) and score < self.score:
            self.trained, self.score, self.loss, self.step = trained, score, loss, step
