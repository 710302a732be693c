"""Fitting: it learns, it is deterministic, and a failed run keeps what was good."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from helpers import synthetic_demos
from sdsef.core.errors import ConfigError
from sdsef.model.policy import ModelConfig
from sdsef.training import CHECKPOINTS, MAX_AUTO_STEPS, MIN_STEPS, FitConfig, resolve, train

SMALL = ModelConfig(n_layers=4, n_features=32)


def _config(**kw):
    return FitConfig(**{"model": SMALL, "steps": 200, "chunk": 20, "restarts": 1, "progress": False, **kw})


def test_training_reduces_the_loss_and_returns_the_best(demos2d):
    result = train(demos2d, _config())
    assert result.n_steps == 200
    assert result.history[-1] < 0.5 * result.history[0]
    assert result.best_loss <= min(result.history) * 1.5
    assert result.stop_reason == "steps"


def test_the_training_step_compiles_once_per_configuration(demos2d):
    # The initial state must have the types the step returns: a weakly typed
    # step counter once made every fit compile the whole step twice.
    from sdsef.training.selection import compiled_judge
    from sdsef.training.step import compiled, step_key

    config = _config(steps=60)
    result = train(demos2d, config)
    _, step = compiled(step_key(config))
    judge = compiled_judge(step_key(config))
    assert step._cache_size() == 1 and judge._cache_size() == 1
    assert result.best_step % config.chunk == 0 and 0 <= result.best_step <= result.n_steps


def test_steps_follow_the_data_size_unless_given():
    # LASA (7 x 235 samples) keeps the 1500 steps the defaults were chosen with;
    # 9000 robot samples get ~85 passes; very large sets stop at the cap.
    assert resolve(FitConfig(), 1645).steps == MIN_STEPS
    assert resolve(FitConfig(), 9000).steps == 2989
    assert resolve(FitConfig(), 10**6).steps == MAX_AUTO_STEPS
    assert resolve(FitConfig(batch_size=None), 9000).steps == MIN_STEPS
    assert resolve(FitConfig(steps=123), 10**6).steps == 123
    # A fixed number of judged checkpoints, whatever the length of the run.
    assert resolve(FitConfig(), 1645).chunk == MIN_STEPS // CHECKPOINTS == 50
    assert resolve(FitConfig(), 9000).chunk == 2989 // CHECKPOINTS
    assert resolve(FitConfig(steps=10, chunk=7), 100).chunk == 7
    assert resolve(FitConfig(steps=10), 100).chunk == 1


def test_a_diverging_run_is_rewound_at_a_smaller_step(demos2d, caplog):
    # A constant learning rate of 0.2 blows the loss up within the first chunk
    # (finite, so the non-finite guard does not see it). Without the rewind
    # every later checkpoint was worse than the untrained policy.
    untrained = train(demos2d, _config(steps=1)).history[0]
    result = train(demos2d, _config(steps=400, learning_rate=0.2, schedule="constant"))
    assert result.history[0] > 10 * untrained
    assert result.rewinds >= 1 and result.stop_reason == "steps"
    assert result.best_step > 0 and result.best_loss < 0.2 * untrained
    assert "blew up" in caplog.text


def test_residuals_are_measured_against_the_demos_rms_speed():
    # A straight line at constant speed: every sample but the resting last one moves
    # 1/(T-1) of the normalised span per step (span 1 on each axis), i.e. sqrt(2)/((T-1) dt).
    from sdsef.data.demos import Demonstrations
    from sdsef.training import initial_policy, training_data

    T, dt = 51, 0.02
    line = np.linspace([0.0, 0.0], [3.0, 1.0], T)
    demos = Demonstrations((line, line + [0.0, 1e-3]), dt=dt)
    data = training_data(demos, initial_policy(demos, FitConfig()).normalizer)
    moving = np.sqrt(2.0) / ((T - 1) * dt)
    assert float(data.speed) == pytest.approx(moving * np.sqrt((T - 1) / T), rel=1e-3)
    # Recorded twice as fast, the same motion has twice the RMS speed.
    faster = Demonstrations(demos.trajectories, dt=dt / 2)
    assert float(training_data(faster, initial_policy(faster, FitConfig()).normalizer).speed) == pytest.approx(
        2 * float(data.speed), rel=1e-6
    )


def test_minibatch_training_also_learns(demos2d):
    result = train(demos2d, _config(batch_size=32))
    assert result.history[-1] < 0.5 * result.history[0]


def test_same_seed_same_model_other_seed_other_model(demos2d):
    a = train(demos2d, _config(seed=3)).policy
    b = train(demos2d, _config(seed=3)).policy
    c = train(demos2d, _config(seed=4)).policy
    for la, lb in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(la, lb)
    assert not np.allclose(a.flow.layers[0].features.frequencies, c.flow.layers[0].features.frequencies)


def test_plateau_stops_early(demos2d):
    # A learning rate this small makes no progress: the plateau rule must end it.
    result = train(demos2d, _config(steps=2000, learning_rate=1e-9, patience=40, schedule="constant"))
    assert result.stop_reason == "plateau"
    assert result.n_steps < 2000


def test_non_finite_loss_stops_and_keeps_the_last_good_parameters(demos2d, caplog):
    # A huge learning rate without clipping blows the weights up within a few steps.
    result = train(demos2d, _config(steps=400, learning_rate=1e4, clip_norm=None, schedule="constant"))
    assert result.stop_reason == "non-finite"
    assert "non-finite" in caplog.text
    assert np.isfinite(result.best_loss)
    assert all(np.all(np.isfinite(leaf)) for leaf in jax.tree.leaves(result.policy))


def test_random_features_are_not_trained(demos2d):
    from sdsef.training import initial_policy

    config = _config()
    before = initial_policy(demos2d, config)
    after = train(demos2d, config).policy
    np.testing.assert_array_equal(before.flow.layers[1].features.frequencies, after.flow.layers[1].features.frequencies)
    np.testing.assert_array_equal(before.goal, after.goal)
    assert not np.array_equal(before.flow.layers[1].scale_weights, after.flow.layers[1].scale_weights)


@pytest.mark.parametrize(
    "bad",
    [
        dict(steps=0),
        dict(learning_rate=-1.0),
        dict(loss="l7"),
        dict(batch_size=0),
        dict(schedule="x"),
        dict(select="best"),
        dict(restarts=0),
        # Not finite, out of range or over a cap: refused by the library, not only the command line.
        dict(learning_rate=float("inf")),
        dict(learning_rate=float("nan")),
        dict(learning_rate=0.0),
        dict(l2_penalty=float("inf")),
        dict(l2_penalty=float("nan")),
        dict(funnel_width=float("nan")),
        dict(funnel_width=float("inf")),
        dict(funnel_width=2.0),
        dict(funnel_time=float("nan")),
        dict(clip_norm=float("inf")),
        dict(steps=10**6),
        dict(steps=1.5),
        dict(restarts=10**4),
        dict(seed=-1),
        dict(seed=2**40),
        dict(chunk=0),
        dict(patience=0),
    ],
)
def test_bad_configuration_is_a_clear_error(bad):
    with pytest.raises(ConfigError) as e:
        FitConfig(**bad)
    (field,) = bad
    assert field in str(e.value) and "\n" not in str(e.value)


def test_the_caps_themselves_are_accepted():
    from sdsef.training.config import MAX_FUNNEL_WIDTH, MAX_RESTARTS, MAX_SEED, MAX_STEPS

    config = FitConfig(steps=MAX_STEPS, restarts=MAX_RESTARTS, seed=MAX_SEED, funnel_width=MAX_FUNNEL_WIDTH)
    assert (config.steps, config.restarts, config.seed) == (MAX_STEPS, MAX_RESTARTS, MAX_SEED)


def test_fit_works_in_3_and_7_dimensions():
    for n in (3, 7):
        demos = synthetic_demos(n)
        result = train(demos, _config(steps=100))
        assert result.policy.n_dim == n
        assert result.history[-1] < result.history[0]


def test_reproduction_score_is_the_metrics_of_the_returned_policy(demos2d):
    from sdsef.analysis.evaluation import evaluate

    result = train(demos2d, _config())
    evaluation = evaluate(result.policy, demos2d)
    expected = np.mean([(d["rmse"] + d["dtwd"] + d["frechet"]) / 3 for d in evaluation.per_demo])
    np.testing.assert_allclose(result.best_score, expected, rtol=1e-3)


def test_selection_by_loss_returns_the_lowest_loss_seen(demos2d):
    result = train(demos2d, _config(select="loss"))
    np.testing.assert_allclose(result.best_score, result.best_loss)
    assert result.best_loss <= min(result.history) * 1.5


def test_restarts_return_the_best_of_the_runs(demos2d):
    single = [train(demos2d, _config(seed=s)) for s in (5, 6)]
    best = train(demos2d, _config(seed=5, restarts=2))
    assert best.best_score == min(r.best_score for r in single)
    assert best.seed == min(single, key=lambda r: r.best_score).seed


def test_package_level_names_are_the_functions_even_after_their_modules_are_imported():
    import sdsef
    import sdsef.analysis.evaluation
    import sdsef.analysis.skills
    import sdsef.model.rollouts
    import sdsef.training

    assert sdsef.fit is sdsef.training.fit and sdsef.train is sdsef.training.train
    assert sdsef.evaluate is sdsef.analysis.skills.evaluate and sdsef.rollout is sdsef.model.rollouts.rollout
    demos = synthetic_demos()
    policy = sdsef.fit(demos, FitConfig(model=ModelConfig(n_layers=2, n_features=8), steps=20, progress=False))
    assert isinstance(policy, sdsef.Policy)
    # For a position skill the one evaluate is the position evaluation, bit for bit.
    assert sdsef.evaluate(policy, demos).per_demo == sdsef.analysis.evaluation.evaluate(policy, demos).per_demo


def test_the_old_weight_decay_keyword_still_works_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="l2_penalty"):
        old = FitConfig(weight_decay=1e-4)
    assert old.l2_penalty == 1e-4 and old == FitConfig(l2_penalty=1e-4)
    assert resolve(old, 1645).l2_penalty == 1e-4  # replace() keeps it, without warning again
    with pytest.raises(ConfigError, match="l2_penalty"):
        FitConfig(l2_penalty=-1.0)
