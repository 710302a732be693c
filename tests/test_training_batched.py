"""Fitting skills in vmapped batches (sdsef.training.batched): each skill gets what train() gives it alone."""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pytest

from helpers import make_demos, synthetic_demos
from sdsef.core.errors import ConfigError, DataError
from sdsef.core.modelspec import MAX_DIM
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import ModelConfig
from sdsef.training import FitConfig, train, trainable_mask
from sdsef.training.batched import compiled_batched, stack, step_samples, take, train_batched
from sdsef.training.loop import Run
from sdsef.training.step import compiled, step_key

TINY = FitConfig(model=ModelConfig(n_layers=2, n_features=16), steps=200, chunk=20, progress=False)
# Constant steps this large blow the loss up on some data and not on other.
REWINDING = FitConfig(
    model=ModelConfig(n_layers=4, n_features=32),
    steps=100,
    chunk=10,
    learning_rate=0.1,
    schedule="constant",
    funnel_width=None,  # the demos alone: which seeds blow up below was measured without the funnel
    progress=False,
)


def _skills():
    return [synthetic_demos(2, seed=s) for s in range(3)]


def _record(result) -> tuple:
    return (result.history, result.best_loss, result.best_score, result.n_steps, result.best_step,
            result.stop_reason, result.rewinds, result.seed)  # fmt: skip


def _assert_same_fit(a, b) -> None:
    assert _record(a) == _record(b)
    leaves_a, leaves_b = jax.tree.leaves(a.policy), jax.tree.leaves(b.policy)
    assert jax.tree.structure(a.policy) == jax.tree.structure(b.policy) and len(leaves_a) == len(leaves_b)
    for la, lb in zip(leaves_a, leaves_b):
        np.testing.assert_array_equal(la, lb)


@pytest.mark.slow
def test_lockstep_batches_give_the_sequential_fits_bit_for_bit():
    # vectorize=False runs the batched machinery (stacked states, per-run
    # rewinds, selection, restarts, batches cut by max_batch, a 3-D skill in a
    # batch of its own) with each run's unbatched step: the results must be
    # train()'s to the bit, rewinds included.
    skills = [synthetic_demos(2, seed=1), make_demos(2, seed=0), synthetic_demos(3, seed=0)]
    config = replace(REWINDING, restarts=2)
    sequential = [train(demos, config) for demos in skills]
    assert any(r.rewinds for r in sequential), "the rewind path must be exercised"
    for a, b in zip(sequential, train_batched(skills, config, vectorize=False, max_batch=3)):
        _assert_same_fit(a, b)


def test_one_vmapped_step_is_each_skills_own_step_up_to_rounding():
    # From the same states, one vmapped step draws the same mini-batches (same
    # keys, so the same samples), counts the same steps and computes the same
    # losses: measured at most 2.7e-7 relative (2 ulps) over 200 states of 3 skills.
    runs = [Run(demos, TINY) for demos in _skills()]
    optimizer, step = compiled(step_key(runs[0].config))
    states = [run.initial_state(optimizer) for run in runs]
    for _ in range(3):
        states = [step(s, run.fixed, run.data)[0] for s, run in zip(states, runs)]
    vstep = compiled_batched(step_key(runs[0].config))
    stacked = stack(states)
    batched, losses = vstep(stacked, stack([r.fixed for r in runs]), stack([step_samples(r.data) for r in runs]))
    for i, (state, run) in enumerate(zip(states, runs)):
        alone, loss = step(state, run.fixed, run.data)
        mine = take(batched, i)
        np.testing.assert_array_equal(mine.key, alone.key)
        assert int(mine.step) == int(alone.step) == 4 and not bool(mine.failed)
        np.testing.assert_allclose(float(losses[i]), float(loss), rtol=1e-6)
    assert len({float(x) for x in losses}) == len(runs), "each slice is its own skill's"


@pytest.mark.slow
def test_vmapped_fits_are_the_sequential_fits_up_to_rounding_with_a_potential_smooth_at_the_goal():
    # Measured (see the module docstring), 3 skills x 2 restarts: parameters
    # within 1.3e-5 of their leaf's largest value, scores within 2e-7 and chunk
    # losses within 4e-7 (relative) after 200 steps; the same checkpoints and stops.
    skills = _skills()
    config = replace(TINY, model=replace(TINY.model, potential="soft-l2"), restarts=2)
    for a, b in zip([train(d, config) for d in skills], train_batched(skills, config)):
        assert (a.n_steps, a.best_step, a.stop_reason, a.rewinds, a.seed) == (
            b.n_steps, b.best_step, b.stop_reason, b.rewinds, b.seed)  # fmt: skip
        np.testing.assert_allclose(b.best_score, a.best_score, rtol=1e-5)
        np.testing.assert_allclose(b.history, a.history, rtol=1e-5)
        for la, lb in zip(jax.tree.leaves(a.policy), jax.tree.leaves(b.policy)):
            scale = max(float(np.max(np.abs(la), initial=0.0)), 1e-3)
            np.testing.assert_allclose(lb, la, rtol=0, atol=2e-4 * scale)


@pytest.mark.slow
def test_vmapped_fits_with_the_l2_potential_start_alike_and_fit_as_well():
    # With l2 the goal samples' f(x*) = 0 needs psi(x*) to the bit, which the
    # vmapped kernels do not give: the fits part after a few steps (module
    # docstring). What holds: the same untrained parts from the same seed, the
    # same length, and scores within 10 % (measured at most 3.2 % over 12 fits,
    # where other seeds move them by ~10 %).
    skills = _skills()
    for a, b in zip([train(d, TINY) for d in skills], train_batched(skills, TINY)):
        assert b.n_steps == a.n_steps and b.history[-1] < 0.5 * b.history[0]
        assert b.best_score == pytest.approx(a.best_score, rel=0.1)
        mask = trainable_mask(a.policy)
        for la, lb, trained in zip(jax.tree.leaves(a.policy), jax.tree.leaves(b.policy), jax.tree.leaves(mask)):
            if not trained:
                np.testing.assert_array_equal(lb, la)


@pytest.mark.slow
def test_a_skill_that_rewinds_leaves_its_neighbours_fits_unchanged():
    # A's slice of the vmapped batch must be the same bits whether its
    # neighbour's loss blows up (that neighbour alone is rewound, to its own
    # safe point, at half its own step size) or not. Which neighbours blow up
    # is chaotic (module docstring): of these, measured on the development CPU,
    # seeds 2 and 5 do not and seed 0 does; the test needs one of each.
    a = synthetic_demos(2, seed=1)
    pairs = [train_batched([a, synthetic_demos(2, seed=s)], REWINDING) for s in (2, 0, 5)]
    assert len({neighbour.rewinds > 0 for _, neighbour in pairs}) == 2, "a calm and a rewinding neighbour"
    for mine, _ in pairs[1:]:
        _assert_same_fit(pairs[0][0], mine)


def test_refusals_are_one_line_errors():
    skills = _skills()
    with pytest.raises(ConfigError, match="2 configurations for 3 skills"):
        train_batched(skills, [TINY, TINY])
    with pytest.raises(ConfigError, match="max_batch must be >= 1"):
        train_batched(skills, TINY, max_batch=0)
    wide = Demonstrations((np.linspace(np.zeros(MAX_DIM + 1), np.ones(MAX_DIM + 1), 20),), dt=0.1, name="wide")
    with pytest.raises(DataError, match=f"wide has {MAX_DIM + 1} dimension"):
        train_batched([skills[0], wide], TINY)
    assert train_batched([], TINY) == []
