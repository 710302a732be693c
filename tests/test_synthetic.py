"""Synthetic tasks from a known field, and fits that must recover it (n = 3 and n = 7)."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdsef.analysis.synthetic import random_policy, synthetic_task
from sdsef.cli import main
from sdsef.core.errors import ConfigError
from sdsef.model.io import load
from sdsef.model.policy import ModelConfig
from sdsef.model.rollouts import rollout
from sdsef.training import FitConfig, initial_policy

SMALL = ModelConfig(n_layers=4, n_features=32)


@pytest.mark.parametrize("n_dim", [3, 7])
def test_demos_are_rollouts_of_the_true_field(n_dim):
    task = synthetic_task(n_dim, config=SMALL, n_demos=4)
    demos, policy = task.demos, task.policy
    assert demos.n_dim == n_dim and demos.n_demos == 4
    assert len(set(demos.lengths)) > 1  # each ends where it arrives: lengths differ
    goal = np.asarray(policy.goal, np.float64)
    # One RK4 step of the true field from each sample lands on the next (one
    # batched call: a call per demo would compile once per length).
    x = np.concatenate([d[:-1] for d in demos.trajectories])
    step = rollout(policy, x, demos.dt, 1, method="rk4").positions[:, 1]
    span = np.ptp(np.concatenate(demos.trajectories), axis=0)
    np.testing.assert_allclose(
        step, np.concatenate([d[1:] for d in demos.trajectories]), rtol=0, atol=1e-5 * span.max()
    )
    potential = jax.jit(policy.potential)
    for demo in demos.trajectories:
        # The true field's Lyapunov function decreases along every demo ...
        v = np.asarray(potential(jnp.asarray(demo, jnp.float32)))
        assert np.all(np.diff(v) < 0)
        # ... which ends on its first sample within the goal radius.
        distance = np.linalg.norm(demo - goal, axis=-1)
        assert distance[-1] <= task.goal_radius < distance[:-1].min()


def test_tasks_are_reproducible_and_starts_scatter_as_documented():
    task, again = synthetic_task(3, config=SMALL), synthetic_task(3, config=SMALL)
    other = synthetic_task(3, config=SMALL, seed=1)
    for a, b in zip(task.demos.trajectories, again.demos.trajectories):
        np.testing.assert_array_equal(a, b)
    assert not np.allclose(task.demos.trajectories[0][0], other.demos.trajectories[0][0])
    starts = task.starts(2000, seed=5)
    np.testing.assert_allclose(starts.std(axis=0), task.start_spread, rtol=0.1)
    np.testing.assert_allclose(starts.mean(axis=0), task.start_centre, atol=0.1 * task.start_spread.max())


def test_random_policy_has_random_weights_and_still_stops_at_its_goal():
    policy = random_policy(3, SMALL, weight_scale=0.3, seed=2)
    weights = np.concatenate([np.ravel(layer.shift_weights) for layer in policy.flow.layers])
    assert 0.25 < weights.std() < 0.35
    assert np.all(np.asarray(policy(policy.goal)) == 0.0)


def test_a_field_too_stiff_to_integrate_is_a_config_error():
    with pytest.raises(ConfigError, match=r"weight_scale 20.0 gives a field too stiff"):
        synthetic_task(3, config=SMALL, weight_scale=20.0)


# -- recovery of the known field through the command line, with default settings ----------


def _uneven_time(demo: np.ndarray, dt: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """``demo`` (sampled at ``dt``) re-sampled at jittered time stamps, as a logger records."""
    t = dt * np.arange(len(demo))
    stamps = t + rng.uniform(-0.3, 0.3, len(t)) * dt
    stamps[0], stamps[-1] = t[0], t[-1]
    return np.column_stack([np.interp(stamps, t, axis) for axis in demo.T]), stamps


def _relative_velocity_error(policy, task, paths) -> float:
    """mean ‖f̂(x) − f(x)‖ / mean ‖f(x)‖ over the samples of ``paths`` (the goal samples left out)."""
    x = jnp.asarray(np.concatenate([p[:-1] for p in paths]), jnp.float32)
    true = np.asarray(task.policy(x))
    error = np.linalg.norm(np.asarray(policy(x)) - true, axis=1)
    return float(error.mean() / np.linalg.norm(true, axis=1).mean())


@pytest.mark.slow
@pytest.mark.parametrize("n_dim, timed", [(3, True), (7, False)])
def test_cli_fit_with_defaults_recovers_the_known_field(tmp_path, capsys, n_dim, timed):
    """``sdsef fit FILE.npz`` + ``sdsef evaluate --json``, default settings, on 3-D
    time-stamped (unevenly sampled) end-effector-like data and on 7-D joint-like data.

    The bound: on paths of the true field from 20 held-out starts (drawn like the
    demos' starts), the fitted field's velocity error is at most a quarter of the
    error of the untrained policy the fit starts from (ψ = identity, α ≡ 1:
    straight lines to the goal at unit speed; seed 0 measured about 0.1 of it in
    3-D). A fit that learned nothing, or only the demos' own samples, would not
    reach it; one that found the field does with room to spare.
    """
    task = synthetic_task(n_dim)
    demos = task.demos
    # ψ bends the paths (the untrained policy's are straight): the task is not trivial.
    bends = [
        np.linalg.norm(np.diff(t, axis=0), axis=1).sum() / np.linalg.norm(t[-1] - t[0]) for t in demos.trajectories
    ]
    assert min(bends) > 1.05
    path = tmp_path / f"task{n_dim}.npz"
    if timed:
        rng = np.random.default_rng(0)
        pairs = [_uneven_time(d, demos.dt, rng) for d in demos.trajectories]
        np.savez(
            path,
            **{f"positions_{i}": p for i, (p, _) in enumerate(pairs)},
            **{f"time_{i}": t for i, (_, t) in enumerate(pairs)},
        )
        dt_args = ["--dt", str(demos.dt)]  # resample onto the task's step
    else:
        np.savez(path, **{f"positions_{i}": p for i, p in enumerate(demos.trajectories)}, dt=demos.dt)
        dt_args = []
    model, report = tmp_path / "m.sdsef", tmp_path / "r.json"
    assert main(["fit", str(path), "--out", str(model), *dt_args, "-q"]) == 0
    assert main(["evaluate", str(model), "--json", str(report)]) == 0
    doc = json.loads(report.read_text())
    lo, hi = demos.bounds()
    assert len(doc["per_demo"]) == demos.n_demos
    # The robottasks acceptance bound, here on data made by a field of the model class.
    assert doc["dtwd"] <= 0.02 * np.max(hi - lo), doc

    fitted = load(model)
    held_out = task.trajectories(task.starts(20, seed=1000), 5 * max(demos.lengths))
    error = _relative_velocity_error(fitted, task, held_out)
    baseline = _relative_velocity_error(initial_policy(demos, FitConfig()), task, held_out)
    print(f"n={n_dim}: held-out velocity error {error:.3f} of the true speed; untrained policy {baseline:.3f}")
    assert error <= 0.25 * baseline, (error, baseline)
