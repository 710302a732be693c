"""How to fit: :class:`FitConfig` and the run length it resolves to for a data set."""

from __future__ import annotations

import math
import operator
import warnings
from collections.abc import Sequence
from dataclasses import InitVar, dataclass, field, replace

from sdsef.core.errors import ConfigError, positive_finite
from sdsef.model.policy import ModelConfig

__all__ = [
    "CHECKPOINTS",
    "LOSSES",
    "MAX_AUTO_STEPS",
    "MAX_FUNNEL_WIDTH",
    "MAX_RESTARTS",
    "MAX_SEED",
    "MAX_STEPS",
    "MIN_PASSES",
    "MIN_STEPS",
    "SCHEDULES",
    "SELECTIONS",
    "FitConfig",
    "per_skill",
    "resolve",
]

LOSSES = ("mse", "smooth-l1")
SCHEDULES = ("cosine", "constant")
SELECTIONS = ("reproduction", "loss")
#: With ``steps=None``: at least this many steps ...
MIN_STEPS = 1500
#: ... and at least this many passes over the samples (mini-batch steps × batch / samples) ...
MIN_PASSES = 85
#: ... but not more than this many steps.
MAX_AUTO_STEPS = 4000
#: The most steps a run may be given (25x the automatic maximum; ~15 min of a LASA fit on a
#: 2-core CPU): one mistyped number must not ask for hours.
MAX_STEPS = 100_000
#: The most restarts (fits with seeds ``seed``, ``seed + 1``, ...) one configuration may ask for.
MAX_RESTARTS = 20
#: The largest seed: JAX's and numpy's generators take it, and ``seed + restarts`` as well.
MAX_SEED = 2**31 - 1
#: The widest funnel: the data box's widest span (wider pulls from points nowhere near the demos).
MAX_FUNNEL_WIDTH = 1.0
#: With ``chunk=None``: checkpoints judged over a run (one every ``steps / CHECKPOINTS`` steps).
CHECKPOINTS = 30


@dataclass(frozen=True)
class FitConfig:
    """How to fit. Defaults were chosen on LASA (docs/design/defaults.md).

    Every number must be finite and in its range (a :class:`~sdsef.core.errors.ConfigError`
    naming the field otherwise), counts whole numbers.

    Attributes:
        model: the architecture.
        steps: optimiser steps (the length of the learning-rate schedule).
            None: by the data's size (:func:`resolve`), 1500 for LASA's 1645
            samples, 3000 for 9000 samples of robot demonstrations. At most
            :data:`MAX_STEPS`.
        learning_rate: Adam's peak learning rate.
        schedule: ``"cosine"`` (decay to 1% of the peak over ``steps``) or ``"constant"``.
        l2_penalty: λ of the penalty λ·‖θ‖² on the trained weights θ, added to
            the loss (an L2 penalty, not optax's decoupled weight decay; it
            bounds the flow's scales, which the far field needs, docs/design/far-field.md).
            ``weight_decay=`` is its former name, still accepted with a
            :class:`DeprecationWarning`.
        funnel_width: σ of the funnel around the demos, as a fraction of the data box's widest
            span (the funnel is round in the data, :func:`~sdsef.training.objective.funnel_widths`):
            points p = x + δ beside every second sample, each with the target velocity of its
            nearest demo sample j plus the pull (x_j − p)/τ (:mod:`sdsef.training.objective`).
            None: the demos alone (the paper). 0.05 is where LASA's accuracy holds and 10 cm
            pushes of the RoboTasks skills stay near the demos (docs/design/off-the-demos.md). At most
            :data:`MAX_FUNNEL_WIDTH`.
        funnel_time: τ as a fraction of the demos' mean duration (0.3: a 10 s demo pulls a
            pushed state back with a 3 s time constant). 0.1 pulled harder and fitted RoboTasks a
            little better, but bent a known 7-D field's off-demo flow three times as much
            (docs/design/off-the-demos.md).
        loss: ``"mse"`` (mean ‖ẋ − f(x)‖², the paper's) or ``"smooth-l1"`` (the
            authors' code), of the residuals divided by the demos' RMS speed, so
            that ``l2_penalty`` weighs the same against the fit on fast and
            slow recordings.
        clip_norm: clip the gradient to this global norm (None: no clipping).
        batch_size: samples per step; None for full batch.
        patience: stop when the training loss (mean over ``chunk`` steps) has not
            improved by 0.1 % for this many steps (None: never, the default:
            under a cosine schedule the loss is flat while the learning rate is
            high and falls as it decays, so a plateau rule stops too early).
        select: which of the parameters seen (every ``chunk`` steps) are
            returned: ``"reproduction"``, those whose Euler rollouts from the
            demos' starts reproduce the demos best
            (:func:`~sdsef.training.selection.reproduction_score`), or
            ``"loss"``, those of lowest training loss.
        restarts: fit this many times (seeds ``seed``, ``seed + 1``, …) and keep
            the run with the best selection score; at most :data:`MAX_RESTARTS`.
        seed: seeds the random features and the mini-batches: same seed, same model;
            ``0..MAX_SEED``.
        chunk: steps between checkpoints (judged for ``select``), progress
            reports and early-stopping checks; None: ``steps / 30``.
        progress: show a progress bar with the loss on stderr.
    """

    model: ModelConfig = field(default_factory=ModelConfig)
    steps: int | None = None
    learning_rate: float = 5e-3
    schedule: str = "cosine"
    l2_penalty: float = 1e-3
    funnel_width: float | None = 0.05
    funnel_time: float = 0.3
    loss: str = "mse"
    clip_norm: float | None = 1.0
    batch_size: int | None = 256
    patience: int | None = None
    select: str = "reproduction"
    seed: int = 0
    restarts: int = 1
    chunk: int | None = None
    progress: bool = True
    weight_decay: InitVar[float | None] = None

    def __post_init__(self, weight_decay: float | None):
        if weight_decay is not None:
            warnings.warn(
                "FitConfig(weight_decay=) is now FitConfig(l2_penalty=): it is an L2 penalty added to the loss, "
                "not a decoupled weight decay",
                DeprecationWarning,
                stacklevel=3,
            )
            # The frozen dataclass's own __init__ has set the default: the old keyword wins.
            object.__setattr__(self, "l2_penalty", weight_decay)
        self._check()

    def _check(self) -> None:
        # Every number is checked finite and in range here, not only where the command line
        # parses it: a sweep spec, a script or a notebook builds FitConfigs too, and an inf
        # learning rate or a 10^12-step run must fail in one line before any work.
        if self.steps is not None:
            _count("steps", self.steps, 1, MAX_STEPS)
        positive_finite(self.learning_rate, "learning_rate")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"unknown schedule {self.schedule!r}; choose {' or '.join(SCHEDULES)}")
        if self.loss not in LOSSES:
            raise ConfigError(f"unknown loss {self.loss!r}; choose {' or '.join(LOSSES)}")
        if not (math.isfinite(self.l2_penalty) and self.l2_penalty >= 0):
            raise ConfigError(f"l2_penalty must be a finite number >= 0, got {self.l2_penalty}")
        if self.funnel_width is not None and not 0 < self.funnel_width <= MAX_FUNNEL_WIDTH:
            raise ConfigError(
                f"funnel_width must be in (0, {MAX_FUNNEL_WIDTH:g}] (a fraction of the data box's widest span; "
                f"None for no funnel), got {self.funnel_width}"
            )
        positive_finite(self.funnel_time, "funnel_time")
        if self.clip_norm is not None:
            positive_finite(self.clip_norm, "clip_norm")
        if self.batch_size is not None:
            _count("batch_size", self.batch_size, 1, None)
        if self.patience is not None:
            _count("patience", self.patience, 1, None)
        if self.select not in SELECTIONS:
            raise ConfigError(f"unknown select {self.select!r}; choose {' or '.join(SELECTIONS)}")
        _count("restarts", self.restarts, 1, MAX_RESTARTS)
        _count("seed", self.seed, 0, MAX_SEED)
        if self.chunk is not None:
            _count("chunk", self.chunk, 1, None)


def _count(name: str, value: object, lo: int, hi: int | None) -> int:
    """``value`` as an int; ConfigError unless it is a whole number in ``lo..hi`` (``hi`` None: no cap)."""
    try:
        n = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ConfigError(f"{name} must be a whole number, got {value!r}") from None
    if n < lo or (hi is not None and n > hi):
        bound = f">= {lo}" if hi is None else f"in {lo}..{hi:,}"
        raise ConfigError(f"{name} must be {bound}, got {value!r}")
    return n


def resolve(config: FitConfig, n_samples: int) -> FitConfig:
    """``config`` with ``steps`` and ``chunk`` filled in for ``n_samples`` training samples.

    ``steps=None`` is ``max(MIN_STEPS, MIN_PASSES passes over the samples)``,
    at most ``MAX_AUTO_STEPS``. The defaults were chosen on LASA, where 1500
    steps of 256 samples are ~230 passes over a shape's 1645 samples; robot
    recordings at 100 Hz have 9000 (RoboTasks), and 1500 steps were only 43
    passes: with ~3000 the four tasks' average DTWD over two seeds fell from
    3.55 % to 2.50 % of the range (docs/design/defaults.md). ``chunk=None`` judges
    ``CHECKPOINTS`` checkpoints per run whatever its length, so that the cost
    of judging (one rollout of every demonstration) does not grow with the steps.
    """
    steps = config.steps
    if steps is None:
        batch = min(config.batch_size or n_samples, n_samples)
        steps = min(MAX_AUTO_STEPS, max(MIN_STEPS, -(-MIN_PASSES * n_samples // batch)))
    chunk = config.chunk if config.chunk is not None else max(1, steps // CHECKPOINTS)
    return replace(config, steps=steps, chunk=chunk)


def per_skill(config: FitConfig | Sequence[FitConfig] | None, n_skills: int) -> list[FitConfig]:
    """One configuration per skill: ``config`` for all (None: the default), or a list of ``n_skills``.

    Raises:
        ConfigError: a list of another length.
    """
    if config is None or isinstance(config, FitConfig):
        return [config or FitConfig()] * n_skills
    configs = list(config)
    if len(configs) != n_skills:
        raise ConfigError(f"{len(configs)} configurations for {n_skills} skills")
    return configs
