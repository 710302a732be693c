"""Properties of the flow and the policy that must hold for *any* parameters."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import random_policy

DIMS = (2, 3, 7)
POTENTIALS = ("l2", "soft-l2", "quadratic")


# Everything is jitted: op-by-op (eager) JAX compiles each primitive for each
# new shape, which makes an unjitted test of a 10-layer flow take seconds.
_velocity = jax.jit(lambda policy, x: policy(x))
_v_dot = jax.jit(lambda policy, x: jnp.sum(jax.vmap(jax.grad(policy.potential))(x) * policy(x), axis=-1))
_jacobian_autodiff = jax.jit(lambda flow, x: jax.vmap(jax.jacfwd(flow))(x))


def _points(n_dim, count=64, seed=1, spread=0.6):
    return jnp.asarray(np.random.default_rng(seed).uniform(-spread, spread, (count, n_dim)), jnp.float32)


@pytest.mark.parametrize("n_dim", DIMS)
def test_inverse_undoes_forward(n_dim):
    flow = random_policy(n_dim).flow
    x = _points(n_dim)
    y = flow(x)
    assert not np.allclose(y, x, atol=1e-2), "random weights should move the points"
    np.testing.assert_allclose(flow.inverse(y), x, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(flow(flow.inverse(x)), x, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("n_dim", DIMS)
def test_dense_jacobian_matches_autodiff(n_dim):
    flow = random_policy(n_dim).flow
    x = _points(n_dim, count=16)
    expected = _jacobian_autodiff(flow, x)
    np.testing.assert_allclose(jax.jit(lambda f, x: f.jacobian(x))(flow, x), expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("n_dim", DIMS)
def test_inverse_jvp_equals_linear_solve(n_dim):
    flow = random_policy(n_dim).flow
    x = _points(n_dim, count=32)
    v = _points(n_dim, count=32, seed=2)
    J = _jacobian_autodiff(flow, x)
    expected = jnp.linalg.solve(J, v[..., None])[..., 0]
    np.testing.assert_allclose(flow.inverse_jvp(x, v), expected, rtol=2e-4, atol=2e-5)


@pytest.mark.parametrize("n_dim", DIMS)
def test_log_det_matches_dense_jacobian(n_dim):
    flow = random_policy(n_dim).flow
    x = _points(n_dim, count=16)
    _, logdet = jnp.linalg.slogdet(_jacobian_autodiff(flow, x))
    np.testing.assert_allclose(flow.log_det_jacobian(x), logdet, rtol=1e-4, atol=1e-4)


def test_identity_initialisation():
    policy = random_policy(3, weight_scale=0.0)
    x = _points(3)
    np.testing.assert_array_equal(policy.flow(x), x)
    np.testing.assert_array_equal(policy.speed(x), 1.0)


@pytest.mark.parametrize("potential", POTENTIALS)
@pytest.mark.parametrize("n_dim", DIMS)
def test_goal_is_an_equilibrium(n_dim, potential):
    policy = random_policy(n_dim, potential=potential)
    v = _velocity(policy, policy.goal)
    np.testing.assert_array_equal(v, np.zeros(n_dim))
    # ... and the gradient of the field there is finite (training never sees NaN).
    jac = jax.jit(lambda p, x: jax.jacfwd(p)(x))(policy, policy.goal)
    assert np.all(np.isfinite(jac))


@pytest.mark.parametrize("learn_speed", (True, False))
@pytest.mark.parametrize("potential", POTENTIALS)
@pytest.mark.parametrize("n_dim", DIMS)
def test_lyapunov_function_decreases_along_the_field(n_dim, potential, learn_speed):
    policy = random_policy(n_dim, potential=potential, learn_speed=learn_speed, seed=n_dim)
    x = _points(n_dim, count=200, seed=3)
    x = x[jnp.linalg.norm(x - policy.goal, axis=-1) > 1e-2]
    v_dot = _v_dot(policy, x)
    assert np.all(v_dot < 0), f"V increases at {np.sum(v_dot >= 0)} points"
    # V̇ = −α ‖∇Φ‖²: check the identity itself, not only its sign.
    r = policy.flow(x) - policy.latent_goal()
    from sdsef.core.potentials import potential_gradient

    alpha = policy.speed(x)[..., 0] if learn_speed else 1.0
    expected = -alpha * jnp.sum(potential_gradient(potential, r, policy.epsilon) ** 2, axis=-1)
    np.testing.assert_allclose(v_dot, expected, rtol=2e-3, atol=1e-6)


def test_speed_factor_is_positive_even_for_large_weights():
    policy = random_policy(2, weight_scale=5.0)
    assert np.all(np.asarray(policy.speed(_points(2, 500, spread=5.0))) > 0)


def test_velocity_in_data_units_follows_the_normalisation():
    from dataclasses import replace

    policy = random_policy(2)
    scale = jnp.asarray([0.5, 4.0], jnp.float32)
    scaled = replace(policy, scale=scale)
    offset = policy.goal_normalized - policy.goal * scale
    x = _points(2)
    expected = policy.velocity_normalized(x * scale + offset) / scale
    np.testing.assert_allclose(_velocity(scaled, x), expected, rtol=1e-4, atol=1e-6)


def test_with_goal_translates_the_field():
    policy = random_policy(2)
    goal = jnp.asarray([1.5, -2.0], jnp.float32)
    moved = policy.with_goal(goal)
    np.testing.assert_array_equal(moved.goal, goal)
    x = _points(2)
    shift = goal - policy.goal
    np.testing.assert_allclose(_velocity(moved, x + shift), _velocity(policy, x), rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(_velocity(moved, goal), np.zeros(2))


@pytest.mark.parametrize("field", ["length_scale", "epsilon"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("inf"), float("nan")])
def test_model_config_refuses_scales_that_are_not_finite_and_positive(field, value):
    from sdsef import ModelConfig
    from sdsef.core.errors import ConfigError

    with pytest.raises(ConfigError, match=f"{field} must be a finite number > 0"):
        ModelConfig(**{field: value})


@pytest.mark.parametrize("factor", [True, "1.5", 10**400, float("inf"), 0.0])
def test_speed_factors_must_be_finite_positive_real_numbers(factor):
    from sdsef.core.errors import ConfigError

    policy = random_policy(2, n_layers=1, n_features=4)
    with pytest.raises(ConfigError, match="speed factor must be a"):
        policy.with_speed(factor)
