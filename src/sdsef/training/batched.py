"""Fitting several skills at once: one jitted, ``vmap``-ped step over stacked parameter sets (the GPU path).

:func:`train_batched` fits every skill (and every restart of it) as its own
:class:`~sdsef.training.loop.Run`, exactly as :func:`~sdsef.training.train` would
set it up: the same initial parameters from the same seed, the same padded
training data with its sample weights, the same mini-batch keys. What changes
is who steps them: the parameter sets, Adam states and samples of all runs of
a batch are stacked along a new leading axis, and one jitted ``jax.vmap`` of
:func:`~sdsef.training.step.make_step` advances them all with one dispatch.
Every ``chunk`` steps each run's slice is handed to its own
:meth:`~sdsef.training.loop.Run.after_chunk`, which judges the checkpoint
(with the unbatched judge, on the run's own demonstrations), applies the stop
rules and, if that run's loss blew up, rewinds that run alone: its slice of the
stacked state, learning-rate factor (``rewind_scale``) included, is replaced;
the other slices are not touched. A run that stops keeps the state it stopped
in; its slice goes on being stepped with the others and is ignored.

Runs share a batch only when one compiled step serves them all: the same
dimension, the same size bucket of samples (``training_data`` pads to
multiples of 1024), the same model and step configuration (resolved ``steps``
included, since the cosine schedule depends on it) and the same ``chunk``.
Other skills go into other batches, fitted one batch after the other; the
seed, ``select``, ``restarts`` and ``patience`` may differ within a batch.

Equality with :func:`~sdsef.training.train`, measured on the development CPU
(jax 0.10.2, XLA:CPU): the vmapped step is the unbatched one up to float
rounding, not to the bit. One step from the same state gives the same
mini-batch, step count and flags, and parameters and Adam moments that differ
in the last bits (at most 2 units in the last place; tests/test_training_batched.py).
The sources are XLA's choices, which depend on the rank of the arrays: a
rank-3 reduction goes to a YNNPACK fusion where the rank-2 one is a fused
loop (which contracts ``a*a + b*b`` into a fused multiply-add), and the
algebraic simplifier turns ``r / broadcast(s)`` into ``r * broadcast(1/s)`` in
one program and not the other (the residuals over the RMS speed, optax's
gradient clipping). Adam's normalised updates then amplify these last bits
chaotically: ~4e-9 after the first step, ~1e-2 after the third, ~0.3 after 300
(2-D synthetic demos, weights ~0.1): a batched fit is another fit of the same
distribution, not a copy of the sequential one. ``vectorize=False`` keeps the
whole batched machinery (stacking, per-run rewinds, selection, restarts) but
dispatches each run's unbatched step on its own slice: its results are those
of :func:`~sdsef.training.train` bit for bit, which the tests check.

Speed: on the 2-core development CPU the batched step is not expected to be
faster than fitting the skills one by one (XLA's CPU kernels are already busy
with one skill's 256 samples; see :mod:`sdsef.parallel.fits`); its speed is to be
measured on a GPU (``python benchmarks/fit_many.py --steps 1500 --modes seq batched``).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import jax
import jax.numpy as jnp

from sdsef.core.errors import ConfigError
from sdsef.core.progress import Progress
from sdsef.data.demos import Demonstrations
from sdsef.training.config import FitConfig, per_skill
from sdsef.training.loop import Run, TrainingResult, chunk_loss, prepared
from sdsef.training.objective import TrainingData
from sdsef.training.step import TrainState, compiled, make_step, step_key

__all__ = ["compiled_batched", "put", "stack", "step_samples", "take", "train_batched"]

# step_all(stacked states, stacked fixed leaves, stacked samples) -> (stacked states, losses [K])
StepAll = Callable[[TrainState, Any, TrainingData], tuple[TrainState, jax.Array]]


def train_batched(
    demos_list: Sequence[Demonstrations],
    config: FitConfig | Sequence[FitConfig] | None = None,
    *,
    vectorize: bool = True,
    max_batch: int | None = None,
) -> list[TrainingResult]:
    """Fit one policy per entry of ``demos_list`` in vmapped batches; results in the same order.

    Args:
        config: one configuration for all, or one per skill; None is the default.
        vectorize: step a batch with one ``vmap``-ped dispatch (True), or with
            each run's own unbatched step (False: bit-identical to
            :func:`~sdsef.training.train`, the reference the vmapped path is tested against).
        max_batch: at most this many runs (skills × restarts) per batch, to
            bound the memory of one step (None: as many as can share one).

    Each result is what :func:`~sdsef.training.train` returns for that skill,
    except ``seconds``: the wall time of the batches its runs were fitted in,
    shared with the other skills there.

    Raises:
        ConfigError: a list of configurations of the wrong length, or ``max_batch`` < 1.
        DataError, TrainingError: as :func:`~sdsef.training.train` (the first skill to fail).
    """
    demos_list = list(demos_list)
    configs = per_skill(config, len(demos_list))
    if max_batch is not None and max_batch < 1:
        raise ConfigError(f"max_batch must be >= 1 or None, got {max_batch}")
    runs: list[tuple[int, Run]] = []
    for i, (demos, cfg) in enumerate(zip(demos_list, configs)):
        demos = prepared(demos)
        runs += [(i, Run(demos, replace(cfg, seed=cfg.seed + k))) for k in range(cfg.restarts)]
    outcomes: list[Any] = [None] * len(runs)
    seconds = [0.0] * len(demos_list)
    for batch in _batches([run for _, run in runs], max_batch):
        start = time.perf_counter()
        ended = _fit_batch([runs[j][1] for j in batch], vectorize)
        took = time.perf_counter() - start
        for j, outcome in zip(batch, ended):
            outcomes[j] = outcome
        for i in {runs[j][0] for j in batch}:
            seconds[i] += took
    results: list[list[TrainingResult]] = [[] for _ in demos_list]
    for (i, run), (state, stop_reason) in zip(runs, outcomes):
        results[i].append(run.result(state, stop_reason, seconds[i]))
    # As train(): the best restart by its selection score, the first of equals.
    return [min(skill, key=lambda r: r.best_score) for skill in results]


def _batch_key(run: Run) -> tuple:
    """What the runs of one batch have alike: one compiled step, one chunk length, stackable leaves."""
    # The step reads neither the selection rule nor the number of restarts.
    step_config = replace(step_key(run.config), select="loss", restarts=1)
    leaves = jax.tree.leaves((run.trained, run.fixed, run.data.x))
    shapes = tuple((leaf.shape, str(leaf.dtype)) for leaf in leaves)
    return step_config, run.config.chunk, jax.tree.structure((run.trained, run.fixed)), shapes


def _batches(runs: list[Run], max_batch: int | None) -> list[list[int]]:
    """Indices of ``runs`` grouped by :func:`_batch_key` (first-seen order), cut to ``max_batch``."""
    groups: dict[tuple, list[int]] = {}
    for j, run in enumerate(runs):
        groups.setdefault(_batch_key(run), []).append(j)
    size = max_batch or len(runs)
    return [group[k : k + size] for group in groups.values() for k in range(0, len(group), size)]


@functools.lru_cache(maxsize=16)
def compiled_batched(config: FitConfig) -> Any:
    """The jitted ``vmap`` of :func:`~sdsef.training.step.make_step` for a :func:`step_key`, built once per process.

    ``step(states, fixed, data) -> (states, losses)`` on states, fixed leaves and
    samples stacked along a leading axis of runs.
    """
    optimizer, _ = compiled(config)
    return jax.jit(jax.vmap(make_step(config, optimizer)))


@jax.jit
def stack(trees: list) -> Any:
    """Like-shaped pytrees stacked leaf by leaf along a new leading axis."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


@jax.jit
def take(tree: Any, i: jax.Array | int) -> Any:
    """Slice ``i`` of a :func:`stack`-ed pytree (an exact copy)."""
    return jax.tree.map(lambda a: a[i], tree)


@jax.jit
def put(tree: Any, i: jax.Array | int, value: Any) -> Any:
    """A :func:`stack`-ed pytree with slice ``i`` replaced by ``value``."""
    return jax.tree.map(lambda a, v: a.at[i].set(v), tree, value)


def step_samples(data: TrainingData) -> TrainingData:
    """``data`` as the step reads it: the samples, without the demonstrations.

    The runs of a batch are judged one by one on their own demonstrations,
    which may differ in number and length between them.
    """
    return data._replace(paths=data.paths[:0, :0])


def _looped(runs: list[Run]) -> StepAll:
    """``step_all`` dispatching each run's own unbatched step on its slice (``vectorize=False``)."""
    steps = [compiled(step_key(run.config))[1] for run in runs]

    def step_all(states: TrainState, fixed: Any, data: TrainingData) -> tuple[TrainState, jax.Array]:
        out = [step(take(states, i), run.fixed, run.data) for i, (run, step) in enumerate(zip(runs, steps))]
        return stack([state for state, _ in out]), jnp.stack([loss for _, loss in out])

    return step_all


def _fit_batch(runs: list[Run], vectorize: bool) -> list[tuple[TrainState, str]]:
    """Fit ``runs`` (one :func:`_batch_key`) in lockstep; returns each one's ``(final state, stop reason)``."""
    config = runs[0].config
    optimizer, _ = compiled(step_key(config))
    states = stack([run.initial_state(optimizer) for run in runs])
    fixed = stack([run.fixed for run in runs])
    data = stack([step_samples(run.data) for run in runs])
    step_all = compiled_batched(_batch_key(runs[0])[0]) if vectorize else _looped(runs)
    bar = Progress(any(run.config.progress for run in runs), config.steps or 0, f"{len(runs)} fits")
    try:
        return _lockstep(runs, step_all, states, fixed, data, bar)
    finally:
        bar.close()


def _lockstep(runs: list[Run], step_all: StepAll, states: TrainState, fixed, data, bar) -> list[tuple[TrainState, str]]:
    steps, chunk = runs[0].config.steps, runs[0].config.chunk
    assert steps is not None and chunk is not None, "resolve() sets both"
    ended: dict[int, tuple[TrainState, str]] = {}
    done = 0
    while done < steps and len(ended) < len(runs):
        n = min(chunk, steps - done)
        losses = []
        for _ in range(n):
            states, loss = step_all(states, fixed, data)
            losses.append(loss)
        done += n
        losses = jnp.stack(losses)  # [n, runs]
        bar.update(n, f"loss={float(jnp.mean(losses)):.3g}")
        for i, run in enumerate(runs):
            if i in ended:
                continue
            state = take(states, i)
            after, stop_reason = run.after_chunk(state, chunk_loss(losses[:, i]))
            if stop_reason is not None:
                ended[i] = (after, stop_reason)
            elif after is not state:  # rewound: this run's slice only
                states = put(states, i, after)
    return [ended[i] if i in ended else (take(states, i), "steps") for i in range(len(runs))]
