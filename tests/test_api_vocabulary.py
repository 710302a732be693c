"""One vocabulary: the JAX ``Policy`` and the numpy ``RuntimePolicy`` of one saved model answer the same calls alike.

Every derived policy below is built by the *same* function applied to either
class (``with_goal`` in both modes, ``with_speed``, ``with_max_speed``), and
``velocity``, ``potential``, ``velocity_and_potential`` and the properties
must then agree: the JAX policy is evaluated in float64 (its float32 weights
cast up), so that the comparison is of the two implementations, not of
float32 rounding.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sdsef.runtime as rt
from helpers import saved
from sdsef.core.errors import ConfigError
from sdsef.model import io

SHARED = ("velocity", "potential", "velocity_and_potential", "with_goal", "with_speed", "with_max_speed")
PROPERTIES = ("n_dim", "n_layers", "potential_name", "epsilon", "speed_factor", "max_speed")


@pytest.fixture(scope="module", params=[(2, "l2", True), (3, "soft-l2", False)], ids=["2d-l2", "3d-soft-l2"])
def model(request, tmp_path_factory):
    n_dim, potential, speed = request.param
    path, demos = saved(tmp_path_factory.mktemp("vocab"), n_dim, potential=potential, speed=speed, seed=n_dim)
    lo, hi = demos.bounds()
    points = np.random.default_rng(5).uniform(lo - (hi - lo), hi + (hi - lo), (200, n_dim))
    return path, points, hi - lo


def _float64(policy):
    return jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), policy)


def _variants(span: np.ndarray, limit: float) -> dict:
    """Derived policies, each one function for both classes."""
    shift = np.linspace(0.3, -0.4, len(span)) * span
    return {
        "as-loaded": lambda p: p,
        "shape": lambda p: p.with_goal(p.goal + shift),
        "field": lambda p: p.with_goal(p.goal + shift, preserve="field"),
        "speed": lambda p: p.with_speed(2.5),
        "max_speed": lambda p: p.with_max_speed(limit),
        "composed": lambda p: (
            p.with_goal(p.goal + shift, preserve="field")
            .with_speed(0.5)
            .with_goal(p.goal - shift)
            .with_max_speed(limit)
        ),
    }


def test_both_classes_have_the_shared_names(model):
    path, _, _ = model
    jax_policy, runtime = io.load(path), rt.load(path)
    for name in SHARED:
        assert callable(getattr(jax_policy, name)) and callable(getattr(runtime, name)), name
    for name in PROPERTIES:
        assert getattr(jax_policy, name) == getattr(runtime, name), name
    assert isinstance(jax_policy.potential_name, str)
    np.testing.assert_allclose(np.asarray(jax_policy.goal), runtime.goal, rtol=1e-6)
    for a, b in zip(jax_policy.data_box, runtime.data_box):
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("variant", ["as-loaded", "shape", "field", "speed", "max_speed", "composed"])
def test_the_same_call_gives_the_same_field(model, variant):
    path, X, span = model
    base = rt.load(path)
    limit = float(np.median(np.linalg.norm(base.velocity(X), axis=1)))  # half the points are clamped
    derive = _variants(span, limit)[variant]
    runtime = derive(base)
    with jax.enable_x64(True):
        jax_policy = derive(_float64(io.load(path)))
        v, V = (np.asarray(a) for a in jax.jit(lambda p, x: p.velocity_and_potential(x))(jax_policy, jnp.asarray(X)))
        v_call, V_alone = np.asarray(jax_policy(jnp.asarray(X))), np.asarray(jax_policy.potential(jnp.asarray(X)))
        goal, box = np.asarray(jax_policy.goal), [np.asarray(a) for a in jax_policy.data_box]
    assert v.dtype == np.float64
    np.testing.assert_allclose(v, runtime.velocity(X), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(V, runtime.potential(X), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(v_call, v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(V_alone, V, rtol=1e-12, atol=1e-12)
    v_rt, V_rt = runtime.velocity_and_potential(X)
    np.testing.assert_array_equal(v_rt, runtime.velocity(X))
    np.testing.assert_array_equal(V_rt, runtime.potential(X))
    np.testing.assert_allclose(goal, runtime.goal, rtol=1e-12, atol=1e-12)
    for a, b in zip(box, runtime.data_box):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
    assert (jax_policy.speed_factor, jax_policy.max_speed) == (runtime.speed_factor, runtime.max_speed)
    if variant in ("max_speed", "composed"):
        speeds = np.linalg.norm(v, axis=1)
        assert speeds.max() <= limit * (1 + 1e-12) and np.any(speeds >= limit * (1 - 1e-12))


@pytest.mark.parametrize("preserve", ["shape", "field"])
def test_the_new_goal_is_an_exact_zero_on_both(model, preserve):
    path, _, span = model
    for policy in (io.load(path), rt.load(path)):  # the JAX one as it computes: float32
        moved = policy.with_goal(policy.goal + 0.25 * span, preserve=preserve)
        g = moved.goal
        assert np.array_equal(np.asarray(moved.velocity(g)), np.zeros(len(span))), type(policy).__name__
        assert np.array_equal(np.asarray(moved.with_speed(3.0).with_max_speed(0.1).velocity(g)), np.zeros(len(span)))
        phi0 = policy.epsilon if policy.potential_name == "soft-l2" else 0.0
        assert float(moved.potential(g)) == pytest.approx(phi0, abs=1e-7)


def test_with_speed_multiplies_the_field_and_composes(model):
    path, X, _ = model
    jax_policy = io.load(path)
    x = jnp.asarray(X, jnp.float32)
    # Scaling by 2 is exact in floating point: the factor is applied, nothing else changes.
    np.testing.assert_array_equal(np.asarray(jax_policy.with_speed(2.0)(x)), 2.0 * np.asarray(jax_policy(x)))
    for policy in (jax_policy, rt.load(path)):
        assert policy.speed_factor == 1.0 and policy.max_speed is None
        assert policy.with_speed(2.0).with_speed(3.0).speed_factor == 6.0
        assert (
            policy.with_max_speed(4.0).max_speed == 4.0
            and policy.with_max_speed(4.0).with_max_speed(None).max_speed is None
        )
        for bad in (0.0, -1.0, float("nan"), float("inf"), "fast"):
            with pytest.raises(ConfigError):
                policy.with_speed(bad)
            with pytest.raises(ConfigError):
                policy.with_max_speed(bad)
        with pytest.raises(ConfigError, match="combined speed factor"):
            policy.with_speed(1e308).with_speed(1e308)
        with pytest.raises(ConfigError, match="preserve must be"):
            policy.with_goal(policy.goal, preserve="speed")


@pytest.mark.slow  # ~8 s a model: gradients through every speed setting compile anew
def test_speed_settings_keep_jit_and_gradients_working(model):
    path, X, _ = model
    policy = io.load(path).with_speed(1.5).with_max_speed(0.5)
    x = jnp.asarray(X[:8], jnp.float32)
    jitted = jax.jit(lambda p, x: p(x))(policy, x)  # eager and jitted float32 differ by rounding only
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(policy(x)), rtol=1e-5, atol=1e-6)
    # The clamp is safe to differentiate, at the goal (f = 0) too.
    jac = jax.jacfwd(policy.velocity)(policy.goal)
    grad = jax.grad(lambda x: jnp.sum(policy.velocity(x) ** 2))(policy.goal)
    assert np.all(np.isfinite(np.asarray(jac))) and np.all(np.isfinite(np.asarray(grad)))
    assert policy.speed_factor == 1.5  # static: not a leaf the optimiser could move
    assert len(jax.tree.leaves(policy)) == len(jax.tree.leaves(io.load(path)))


def test_potential_value_is_a_deprecated_alias(model):
    path, X, _ = model
    policy = io.load(path)
    x = jnp.asarray(X[:10], jnp.float32)
    with pytest.warns(DeprecationWarning, match="potential_value"):
        old = policy.potential_value(x)
    np.testing.assert_array_equal(np.asarray(old), np.asarray(policy.potential(x)))


def test_files_hold_the_learned_field_only(model, tmp_path):
    path, X, span = model
    policy = io.load(path)
    for derived, what in ((policy.with_speed(2.0), "speed factor 2"), (policy.with_max_speed(3.0), "max_speed 3")):
        with pytest.raises(ConfigError, match=what):
            io.save(derived, tmp_path / "refused.sdsef")
    assert not (tmp_path / "refused.sdsef").exists()
    # Back at k = 1 it saves, and loads back as it was.
    io.save(policy.with_speed(2.0).with_speed(0.5), tmp_path / "k1.sdsef")
    again = io.load(tmp_path / "k1.sdsef")
    assert again.speed_factor == 1.0 and again.max_speed is None
    x = jnp.asarray(X, jnp.float32)
    np.testing.assert_array_equal(np.asarray(again(x)), np.asarray(policy(x)))
    # A policy whose goal moved with preserve="field" is an ordinary one: saved, the runtime reads the same field.
    g = np.asarray(policy.goal, np.float64) + 0.25 * span
    io.save(policy.with_goal(g, preserve="field"), tmp_path / "field.sdsef")
    from_file, derived = rt.load(tmp_path / "field.sdsef"), rt.load(path).with_goal(g, preserve="field")
    # The file holds g and g_n in float32: the two agree to float32 rounding of the normalisation.
    v_file, v_derived = from_file.velocity(X), derived.velocity(X)
    assert np.all(np.linalg.norm(v_file - v_derived, axis=1) <= 1e-5 * np.linalg.norm(v_derived, axis=1) + 1e-7)
    np.testing.assert_allclose(from_file.potential(X), derived.potential(X), rtol=1e-5, atol=1e-7)
    for a, b in zip(from_file.data_box, derived.data_box):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
