"""Property-based tests: the guarantees hold for random dimensions, weights, potentials and speeds.

Weight scales up to 0.3 (the realistic range and somewhat beyond: trained LASA
weights give |s| well below 1 per layer) must give exact-to-float32 results;
beyond ~1 float32 breaks down (docs/guide/certificate.md, "Numerical limits (float32)"), which
:func:`sdsef.analysis.certificate.float32_error` must detect.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import random_policy
from sdsef.analysis.certificate import PRECISION_BOUND, float32_error
from sdsef.core.potentials import POTENTIALS

# Few examples, no deadline: each new dimension compiles anew.
SETTINGS = settings(max_examples=8, deadline=None)

policies = st.builds(
    random_policy,
    n_dim=st.integers(2, 7),
    weight_scale=st.sampled_from([0.0, 0.03, 0.1, 0.3]),
    potential=st.sampled_from(POTENTIALS),
    learn_speed=st.booleans(),
    n_layers=st.just(4),
    n_features=st.just(32),
    seed=st.integers(0, 2**16),
)

_velocity = jax.jit(lambda p, x: p(x))
_round_trip = jax.jit(lambda flow, x: flow.inverse(flow(x)))
_solve_vs_inverse_jvp = jax.jit(
    lambda flow, x, v: (flow.inverse_jvp(x, v), jnp.linalg.solve(jax.vmap(jax.jacfwd(flow))(x), v[..., None])[..., 0])
)
_v_dot = jax.jit(lambda p, x: jnp.sum(jax.vmap(jax.grad(p.potential))(x) * p(x), axis=-1))


def _points(n_dim, seed, count=32, spread=0.6):
    return jnp.asarray(np.random.default_rng(seed).uniform(-spread, spread, (count, n_dim)), jnp.float32)


@SETTINGS
@given(policy=policies, seed=st.integers(0, 1000))
def test_inverse_undoes_forward(policy, seed):
    x = _points(policy.n_dim, seed)
    np.testing.assert_allclose(_round_trip(policy.flow, x), x, rtol=1e-4, atol=1e-4)


@SETTINGS
@given(policy=policies, seed=st.integers(0, 1000))
def test_inverse_jvp_is_the_linear_solve(policy, seed):
    x, v = _points(policy.n_dim, seed), _points(policy.n_dim, seed + 1)
    fast, dense = _solve_vs_inverse_jvp(policy.flow, x, v)
    scale = np.linalg.norm(np.asarray(dense), axis=-1, keepdims=True)
    error = np.linalg.norm(np.asarray(fast - dense), axis=-1, keepdims=True)
    assert np.all(error <= 1e-3 * scale + 1e-5), float(np.max(error / (scale + 1e-12)))


@SETTINGS
@given(policy=policies)
def test_goal_is_an_equilibrium(policy):
    np.testing.assert_array_equal(_velocity(policy, policy.goal), np.zeros(policy.n_dim))


@SETTINGS
@given(policy=policies, seed=st.integers(0, 1000))
def test_lyapunov_function_decreases_away_from_the_goal(policy, seed):
    x = _points(policy.n_dim, seed, count=64)
    x = x[np.linalg.norm(np.asarray(x - policy.goal), axis=-1) > 1e-2]
    v_dot = np.asarray(_v_dot(policy, x))
    assert np.all(v_dot < 0), f"V increases at {np.sum(v_dot >= 0)} of {len(x)} points"


@settings(max_examples=3, deadline=None)
@given(n_dim=st.integers(2, 7), seed=st.integers(0, 2**16))
def test_float32_breakdown_is_detected(n_dim, seed):
    # Measured (docs/guide/certificate.md, "Numerical limits (float32)"): weights of scale 0.1 keep the float32 velocity within
    # ~3e-5 of float64; scale 3 makes it meaningless (relative errors > 1e10).
    x = np.random.default_rng(seed).uniform(-0.5, 0.5, (64, n_dim))
    good = random_policy(n_dim, weight_scale=0.1, n_layers=10, n_features=200, seed=seed)
    bad = random_policy(n_dim, weight_scale=3.0, n_layers=10, n_features=200, seed=seed)
    assert float32_error(good, x) < 0.1 * PRECISION_BOUND
    assert float32_error(bad, x) > PRECISION_BOUND
