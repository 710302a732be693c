"""The funnel: samples beside the demos whose targets pull a pushed state back (sdsef.training.objective)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import synthetic_demos
from sdsef.core.errors import ConfigError
from sdsef.core.normalization import Normalizer
from sdsef.data import Demonstrations
from sdsef.training import FitConfig
from sdsef.training.objective import FUNNEL_WEIGHT, funnel_samples, funnel_widths, training_data


def test_funnel_targets_are_the_nearest_demo_velocity_plus_a_pull_back():
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=(101, 3)), rng.normal(size=(101, 3))
    widths = np.array([0.1, 0.1, 0.4])
    points, targets = funnel_samples(x, v, widths, pull_rate=2.0, seed=7)
    assert points.shape == (51, 3)  # beside every second sample
    delta = points - x[::2]
    assert np.all(np.abs(delta.std(axis=0) / widths - 1) < 0.25)  # δ_i ~ N(0, widths_i²)
    for p, target in zip(points, targets):
        j = np.argmin(np.sum(((x - p) / widths) ** 2, axis=1))  # nearest in the funnel's own metric
        np.testing.assert_allclose(target, v[j] + 2.0 * (x[j] - p), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(funnel_samples(x, v, widths, 2.0, seed=7)[0], points)  # the seed fixes the draw
    assert not np.array_equal(funnel_samples(x, v, widths, 2.0, seed=8)[0], points)


def test_a_funnel_point_on_another_demo_takes_that_demos_velocity():
    # Two parallel demos 0.1 apart moving opposite ways: a point drawn from one that lands on the other must not
    # get the first one's velocity (that would contradict the data there).
    t = np.linspace(0.0, 1.0, 200)
    x = np.concatenate([np.column_stack([t, np.zeros_like(t)]), np.column_stack([t, np.full_like(t, 0.1)])])
    v = np.concatenate([np.tile([1.0, 0.0], (200, 1)), np.tile([-1.0, 0.0], (200, 1))])
    points, targets = funnel_samples(x, v, np.array([0.05, 0.05]), pull_rate=0.0, seed=0)
    upper = points[:, 1] > 0.05  # nearer the second demo
    assert upper.any() and (~upper).any()
    np.testing.assert_array_equal(targets[upper], np.tile([-1.0, 0.0], (upper.sum(), 1)))
    np.testing.assert_array_equal(targets[~upper], np.tile([1.0, 0.0], ((~upper).sum(), 1)))


def test_training_data_adds_the_funnel_at_its_weight_and_keeps_the_demos_speed_scale():
    demos = synthetic_demos(n_dim=2, n_demos=3, length=60)
    normalizer = Normalizer.fit(np.concatenate(demos.trajectories))
    alone = training_data(demos, normalizer)
    none = training_data(demos, normalizer, FitConfig(funnel_width=None))
    with_funnel = training_data(demos, normalizer, FitConfig(funnel_width=0.1, funnel_time=0.1, seed=3))
    n = sum(demos.lengths)
    for a, b in zip(alone, none):  # funnel_width=None: exactly the demos alone
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    w = np.asarray(with_funnel.w)
    assert np.sum(w == 1.0) == n and np.sum(w == FUNNEL_WEIGHT) == (n + 1) // 2
    np.testing.assert_array_equal(np.asarray(with_funnel.x)[:n], np.asarray(alone.x)[:n])
    assert float(with_funnel.speed) == float(alone.speed)  # the made-up targets do not set the scale
    # τ = 0.1 × the mean duration: the pull back onto the nearest sample is (x_j − p) / τ.
    tau = 0.1 * demos.dt * np.mean(np.asarray(demos.lengths) - 1)
    x, v = np.asarray(with_funnel.x, np.float64), np.asarray(with_funnel.v, np.float64)
    points, targets = x[n : n + (n + 1) // 2], v[n : n + (n + 1) // 2]
    widths = funnel_widths(demos, normalizer, 0.1)  # the metric the nearest sample is found in
    j = np.argmin((((points[:, None] - x[None, :n]) / widths) ** 2).sum(axis=2), axis=1)
    np.testing.assert_allclose(targets, v[j] + (x[j] - points) / tau, atol=1e-4)


def test_funnel_settings_are_checked():
    for bad in (0.0, -0.1, 1.5, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match=r"funnel_width must be in \(0, 1\]"):
            FitConfig(funnel_width=bad)
    for bad in (0.0, float("inf")):
        with pytest.raises(ConfigError, match="funnel_time must be a finite number > 0"):
            FitConfig(funnel_time=bad)


def test_the_funnel_is_round_in_the_data_whatever_the_normalisation():
    # A box 60 across 12: per-axis normalisation stretches the thin axis five-fold, the funnel must not.
    t = np.linspace(0.0, 1.0, 400)[:, None]
    paths = tuple(np.hstack([60.0 * (1 - t), 2.0 * k + 6.0 * np.sin(2 * t)]) for k in range(3))
    demos = Demonstrations(paths, dt=0.01)
    points = np.concatenate(paths)
    for groups in (None, ((0, 1),)):
        normalizer = Normalizer.fit(points, groups)
        data = training_data(demos, normalizer, FitConfig(funnel_width=0.1))
        n = len(points)
        w = np.asarray(data.w)
        x = normalizer.denormalize(np.asarray(data.x, np.float64)[n:][w[n:] == FUNNEL_WEIGHT])
        delta = x - points[::2]
        widest = np.ptp(points, axis=0).max()
        np.testing.assert_allclose(delta.std(axis=0), 0.1 * widest, rtol=0.06)  # 6 units on both axes
