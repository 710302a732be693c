"""The numpy runtime: stable, immutable, usable without JAX (its parity with JAX, the tables and C: test_parity.py)."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import sdsef
import sdsef.runtime as rt
from helpers import data_box, random_points, rel_err, saved
from sdsef.core.errors import ConfigError, ModelFileError
from sdsef.core.modelfile import read_model_file
from sdsef.runtime.numerics import sincos

SRC = Path(sdsef.__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model2(tmp_path_factory):
    return saved(tmp_path_factory.mktemp("m2"), 2)


# -- no JAX ---------------------------------------------------------------------


@pytest.mark.parametrize("module", ["sdsef.runtime", "sdsef.export_c"])
def test_import_does_not_import_jax(module):
    code = f"import sys, {module}; bad = [m for m in sys.modules if m == 'jax' or m.startswith('jax.')]; print(bad); sys.exit(1 if bad else 0)"
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


# -- the same field as JAX, the tables and C: test_parity.py -------------------------


@pytest.mark.parametrize("n_dim", [2, 3, 7])
def test_which_conditioners_and_speeds_are_tabulated(tmp_path, n_dim):
    path, _ = saved(tmp_path, n_dim, seed=20 + n_dim, n_layers=6, n_features=64)
    fast, exact = rt.load(path), rt.load(path, tables=False)
    assert fast.tables and not exact.tables
    assert sum(L.table is not None for L in fast.compiled.layers) == (6 if n_dim <= 3 else 0)  # 1 or 2 inputs only
    assert (fast.compiled.speed.table is not None) == (n_dim == 2)
    assert all(L.table is None for L in exact.compiled.layers) and exact.compiled.speed.table is None


# -- one coupling layer: its forward, its J⁻¹ and its table ---------------------------


@pytest.mark.parametrize("n_dim", [2, 3, 6])
def test_each_layer_solves_with_the_jacobian_of_its_forward_on_both_paths(tmp_path, n_dim):
    # J by central differences of the layer's own forward (h = 1e-6: errors ~1e-10 relative), so that
    # solve_batch(J v) = v checks the kept terms against the map itself, not against their formula.
    path, _ = saved(tmp_path, n_dim, seed=30 + n_dim)
    rng = np.random.default_rng(0)
    Z, h = rng.uniform(-0.5, 0.5, (12, n_dim)), 1e-6
    for i, L in enumerate(rt.load(path).compiled.layers):
        Y, kept = L.forward_batch(Z)
        steps = [(L.forward_batch(Z + h * e)[0] - L.forward_batch(Z - h * e)[0]) / (2 * h) for e in np.eye(n_dim)]
        J = np.stack(steps, axis=2)  # [B, out, in]
        V = rng.normal(size=Z.shape)
        JV = np.einsum("bij,bj->bi", J, V)
        U = L.solve_batch(JV, kept)
        assert np.abs(U - V).max() <= 1e-7 * np.abs(V).max(), i
        for k in range(3):  # one state on Python floats: the same map and solve, rounded its own way
            z, v = Z[k].tolist(), JV[k].tolist()
            kept_one = L.forward_one(z)
            L.solve_one(v, kept_one)
            assert rel_err(np.array(z), Y[k]) <= 1e-12 and rel_err(np.array(v), U[k]) <= 1e-12, (i, k)
        Z = Y


def test_a_table_stands_for_the_sums_inside_its_box_and_nowhere_else(tmp_path):
    path, _ = saved(tmp_path, 3, seed=33)  # 3-D: conditioners of one and two inputs, all tabulated
    rng = np.random.default_rng(1)
    for i, L in enumerate(rt.load(path).compiled.layers):
        t, exact = L.table, dataclasses.replace(L, table=None)
        assert t is not None and exact.horner is None
        lo = np.asarray(t.lo)
        hi = lo + np.asarray(t.cells) / t.inv_width
        inside = rng.uniform(lo, hi, (40, L.n_cond))
        outside = hi + rng.uniform(0.01, 1.0, (8, L.n_cond))
        # per output [s, t, M]: the a priori bound is 1e-14 of its Σ|weights| (sdsef.runtime.chebyshev)
        scale = np.maximum(1.0, np.abs(np.concatenate([L.weights, L.contracted])).sum(axis=1))
        err = np.abs(L.conditioner_batch(inside) - exact.exact_batch(inside)) / scale
        assert err.max() <= 1e-13, (i, err.max())
        assert np.array_equal(L.conditioner_batch(outside), exact.conditioner_batch(outside)), i
        for u in (inside[0], outside[0]):
            (st, M), (st_x, M_x) = L.conditioner_one(u.tolist()), exact.exact_one(u.tolist())
            got, want = np.concatenate([st, np.ravel(M)]), np.concatenate([st_x, M_x])
            assert np.all(np.abs(got - want) <= 1e-12 * scale), i
        (st, M), (st_x, M_x) = L.conditioner_one(outside[0].tolist()), exact.exact_one(outside[0].tolist())
        assert st == st_x.tolist() and np.array_equal(np.ravel(M), M_x), i  # outside: the sums themselves


def test_data_box_is_the_demonstrations_bounding_box(model2):
    path, demos = model2
    policy = rt.load(path)
    lo, hi = demos.bounds()
    np.testing.assert_allclose(policy.data_box[0], lo, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(policy.data_box[1], hi, rtol=1e-6, atol=1e-6)
    shift = np.array([2.0, -1.0])
    moved = policy.with_goal(policy.goal + shift)
    np.testing.assert_allclose(moved.data_box[0], lo + shift, rtol=1e-6, atol=1e-6)


def test_tables_are_shared_by_derived_policies(model2):
    path, _demos = model2
    policy = rt.load(path)
    moved = policy.with_goal(policy.goal + 1.0).with_speed(2.0).with_max_speed(5.0)
    assert moved.compiled.layers is policy.compiled.layers and moved.tables


@pytest.mark.parametrize("potential", ["l2", "soft-l2", "quadratic"])
def test_zero_velocity_exactly_at_the_goal(tmp_path, potential):
    path, demos = saved(tmp_path, 3, potential=potential)
    policy = rt.load(path)
    g = policy.goal
    assert np.array_equal(policy.velocity(g), np.zeros(3))
    assert np.array_equal(policy.velocity(np.stack([g, g + 1.0]))[0], np.zeros(3))
    phi0 = policy.epsilon if potential == "soft-l2" else 0.0
    assert policy.potential(g) == phi0
    assert policy.potential(g[None])[0] == phi0
    other = g + np.array([1.0, -2.0, 0.5])
    moved = policy.with_goal(other)
    assert np.array_equal(moved.velocity(other), np.zeros(3))
    assert np.array_equal(moved.goal, other)
    # The goal is the minimum of V.
    X = random_points(demos, 200)
    assert np.all(policy.potential(X) > phi0)


def test_goal_matches_the_file(model2):
    path, demos = model2
    policy = rt.load(path)
    header, arrays = read_model_file(path)
    np.testing.assert_allclose(policy.goal, demos.goal, rtol=1e-6, atol=1e-6)
    assert policy.n_dim == 2 == header["model"]["n_dim"]
    again = rt.RuntimePolicy(header, arrays)
    x = random_points(demos, 5)
    np.testing.assert_array_equal(again.velocity(x), policy.velocity(x))


# -- integration and stability -------------------------------------------------


@pytest.mark.parametrize("potential", ["l2", "soft-l2", "quadratic"])
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_rollouts_reach_the_goal(tmp_path, potential, method):
    path, demos = saved(tmp_path, 2, potential=potential, seed=3)
    policy = rt.load(path)
    _, _, span = data_box(demos)
    radius = 0.02 * np.linalg.norm(span)
    starts = random_points(demos, 6, seed=5, margin=0.5)
    for x0 in starts:
        path_ = policy.rollout(x0, dt=0.005, until_goal=radius, max_steps=20_000, method=method)
        assert path_.shape[1:] == (2,)
        np.testing.assert_array_equal(path_[0], x0)
        assert np.linalg.norm(path_[-1] - policy.goal) <= radius
    paths = policy.rollout(starts, dt=0.005, until_goal=radius, max_steps=20_000, method=method)
    assert paths.shape[1:] == starts.shape
    assert np.all(np.linalg.norm(paths[-1] - policy.goal, axis=1) <= radius)


def test_with_goal_translates_the_field_and_rollouts_reach_it(model2):
    path, demos = model2
    policy = rt.load(path)
    _, _, span = data_box(demos)
    g = policy.goal + np.array([3.0, -1.5]) * span
    moved = policy.with_goal(g)
    X = random_points(demos, 300)
    assert rel_err(moved.velocity(X), policy.velocity(X - g + policy.goal)).max() < 1e-9
    np.testing.assert_allclose(moved.potential(X), policy.potential(X - g + policy.goal), rtol=1e-9, atol=1e-12)
    radius = 0.02 * np.linalg.norm(span)
    for x0 in random_points(demos, 4, seed=7):
        p = moved.rollout(x0, dt=0.005, until_goal=radius, max_steps=20_000)
        assert np.linalg.norm(p[-1] - g) <= radius
    # The original is untouched (immutability).
    np.testing.assert_array_equal(policy.goal, rt.load(path).goal)


def test_with_goal_preserving_the_field_moves_only_the_attractor(model2):
    path, demos = model2
    policy = rt.load(path)
    _, _, span = data_box(demos)
    g = policy.goal + np.array([0.4, -0.3]) * span
    moved = policy.with_goal(g, preserve="field")
    np.testing.assert_array_equal(moved.goal, g)
    np.testing.assert_array_equal(moved.velocity(g), np.zeros(2))
    np.testing.assert_array_equal(moved.velocity(np.stack([g, g])), np.zeros((2, 2)))
    assert moved.potential(g) == 0.0 and np.all(moved.potential(random_points(demos, 100)) > 0.0)
    # same ψ, so the same field where the two potentials' gradients align; different elsewhere
    X = random_points(demos, 300)
    assert rel_err(moved.velocity(X), policy.velocity(X)).max() > 1e-3
    # keeping the old goal changes nothing
    same = policy.with_goal(policy.goal, preserve="field")
    assert rel_err(same.velocity(X), policy.velocity(X)).max() <= 1e-12
    radius = 0.02 * np.linalg.norm(span)
    for x0 in random_points(demos, 4, seed=8):
        p = moved.rollout(x0, dt=0.005, until_goal=radius, max_steps=20_000, monotone=True)
        assert np.linalg.norm(p[-1] - g) <= radius
        assert np.all(np.diff(moved.potential(p)) <= 0.0)
    # a later rigid translation moves that field as a whole
    shift = np.array([1.0, 2.0]) * span
    both = moved.with_goal(g + shift)
    np.testing.assert_array_equal(both.goal, g + shift)
    assert rel_err(both.velocity(X + shift), moved.velocity(X)).max() < 1e-9
    with pytest.raises(ConfigError, match="preserve"):
        policy.with_goal(g, preserve="speed")


def test_with_speed_scales_velocities(model2):
    path, demos = model2
    policy = rt.load(path)
    X = random_points(demos, 200)
    v = policy.velocity(X)
    np.testing.assert_allclose(policy.with_speed(2.5).velocity(X), 2.5 * v, rtol=1e-14)
    np.testing.assert_allclose(
        policy.with_speed(2.0).with_speed(3.0).velocity(X[0]), 6.0 * policy.velocity(X[0]), rtol=1e-14
    )
    assert policy.with_speed(2.0).speed_factor == 2.0
    assert policy.speed_factor == 1.0
    for bad in [0.0, -1.0, float("nan"), float("inf"), "fast", None]:
        with pytest.raises(ConfigError):
            policy.with_speed(bad)


def test_max_speed_clamps_and_keeps_convergence(model2):
    path, demos = model2
    policy = rt.load(path)
    X = random_points(demos, 500)
    v = policy.velocity(X)
    vmax = float(np.median(np.linalg.norm(v, axis=1)))
    clamped = policy.with_max_speed(vmax)
    for w in (clamped.velocity(X), np.array([clamped.velocity(x) for x in X[:100]])):
        norms = np.linalg.norm(w, axis=1)
        assert norms.max() <= vmax * (1 + 1e-12)
        # A positive rescaling: same direction, and untouched below the limit.
        ref = v[: len(w)]
        cos = np.einsum("bi,bi->b", w, ref) / (norms * np.linalg.norm(ref, axis=1))
        assert cos.min() > 1 - 1e-12
        slow = np.linalg.norm(ref, axis=1) <= vmax
        np.testing.assert_allclose(w[slow], ref[slow], rtol=1e-12)
    assert clamped.with_max_speed(None).max_speed is None
    for bad in [0.0, -2.0, float("nan"), "x"]:
        with pytest.raises(ConfigError):
            policy.with_max_speed(bad)
    _, _, span = data_box(demos)
    radius = 0.02 * np.linalg.norm(span)
    x0 = random_points(demos, 1, seed=11)[0]
    p = clamped.rollout(x0, dt=0.005, until_goal=radius, max_steps=40_000, method="rk4")
    assert np.linalg.norm(p[-1] - policy.goal) <= radius
    V = clamped.potential(p)
    assert np.all(np.diff(V) <= 1e-12)


@pytest.mark.parametrize("potential", ["l2", "soft-l2", "quadratic"])
def test_perturbation_far_off_still_converges_with_decreasing_potential(tmp_path, potential):
    # Weights of 0.1 rather than 0.3: far from the data, the coupling layers
    # multiply the oscillation of their features by |z_b|·|∂s/∂z_a| each, so with
    # large random weights the field 10 data ranges away has a Lipschitz constant
    # of ~1e5-1e6 and no explicit integrator with a usable dt follows it (the
    # continuous-time guarantee still holds there). The speed limit keeps the
    # step length bounded, as a controller would.
    path, demos = saved(tmp_path, 2, potential=potential, seed=4, weight_scale=0.1)
    _lo, hi, span = data_box(demos)
    size = np.linalg.norm(span)
    policy = rt.load(path).with_max_speed(2.0 * size)
    radius = 0.02 * size
    dt = 0.005
    first = policy.rollout(hi + 0.2 * span, dt=dt, steps=40)
    # A push to 10× the data range away, mid-rollout.
    direction = np.array([1.0, -0.6]) / np.linalg.norm([1.0, -0.6])
    pushed = first[-1] + 10.0 * size * direction
    second = policy.rollout(pushed, dt=dt, until_goal=radius, max_steps=20_000)
    assert np.linalg.norm(second[-1] - policy.goal) <= radius
    V = policy.potential(second)
    assert V[0] > policy.potential(first[-1])
    assert np.all(np.diff(V) < 0.0)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_monotone_steps_decrease_the_potential_where_plain_steps_do_not(model2, method):
    path, demos = model2
    policy = rt.load(path)
    X = random_points(demos, 300, margin=2.0)
    dt = 20 * demos.dt  # coarse enough that plain steps overshoot somewhere
    V0 = policy.potential(X)
    assert np.any(policy.potential(policy.step(X, dt, method)) >= V0)
    stepped = policy.step(X, dt, method, monotone=True)
    assert np.all(policy.potential(stepped) < V0)
    single = np.array([policy.step(x, dt, method, monotone=True) for x in X[:30]])
    np.testing.assert_allclose(single, stepped[:30], rtol=1e-9, atol=1e-12)
    # steps that already decrease V are left as they are
    plain = policy.step(X, dt, method)
    fine = policy.potential(plain) < V0
    np.testing.assert_array_equal(stepped[fine], plain[fine])
    # the goal is a fixed point
    np.testing.assert_array_equal(policy.step(policy.goal, dt, method, monotone=True), policy.goal)
    path_ = policy.rollout(X[:20], dt=dt, steps=50, monotone=True, method=method)
    V = policy.potential(path_.reshape(-1, 2)).reshape(path_.shape[:2])
    assert np.all(np.diff(V, axis=0) <= 0.0)


def test_step_methods(model2):
    path, demos = model2
    policy = rt.load(path)
    x = random_points(demos, 3, seed=2)
    dt = 0.01
    np.testing.assert_allclose(policy.step(x, dt), x + dt * policy.velocity(x), rtol=1e-15)
    np.testing.assert_allclose(policy.step(x[0], dt), x[0] + dt * policy.velocity(x[0]), rtol=1e-14)
    # RK4 agrees with many tiny Euler steps (both approximate the same flow).
    fine = x.copy()
    for _ in range(2000):
        fine = policy.step(fine, dt / 2000)
    coarse = policy.step(x, dt, method="rk4")
    assert np.abs(coarse - fine).max() < 1e-4 * np.abs(policy.velocity(x)).max() * dt + 1e-9
    with pytest.raises(ConfigError):
        policy.step(x, dt, method="midpoint")
    with pytest.raises(ConfigError):
        policy.step(x, -0.1)


def test_rollout_arguments(model2):
    path, demos = model2
    policy = rt.load(path)
    x0 = random_points(demos, 1)[0]
    assert policy.rollout(x0, 0.01, steps=7).shape == (8, 2)
    assert policy.rollout(np.stack([x0, x0]), 0.01, steps=7).shape == (8, 2, 2)
    assert policy.rollout(x0, 0.01, steps=0).shape == (1, 2)
    with pytest.raises(ConfigError):
        policy.rollout(x0, 0.01)
    with pytest.raises(ConfigError):
        policy.rollout(x0, 0.01, steps=5, method="leapfrog")
    # Stops at once when it starts inside the radius.
    assert policy.rollout(policy.goal, 0.01, until_goal=0.1).shape == (1, 2)


# -- errors and immutability ----------------------------------------------------


def test_wrong_dimension_errors_name_the_shapes(model2):
    path, _ = model2
    policy = rt.load(path)
    with pytest.raises(ValueError, match=r"\(2,\).*\(3,\)"):
        policy.velocity(np.zeros(3))
    with pytest.raises(ValueError, match=r"\(5, 3\)"):
        policy.velocity(np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"\(2, 2, 2\)"):
        policy.potential(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        policy.with_goal([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="finite"):
        policy.with_goal([1.0, float("nan")])
    with pytest.raises(ValueError):
        policy.with_goal("here")


def test_immutable(model2):
    path, _ = model2
    policy = rt.load(path)
    with pytest.raises(AttributeError):
        policy.speed_factor = 3.0
    with pytest.raises(AttributeError):
        policy._k = 3.0
    g = policy.goal
    g[0] += 1.0  # a copy
    np.testing.assert_array_equal(policy.goal, rt.load(path).goal)
    assert "RuntimePolicy" in repr(policy.with_speed(2.0).with_max_speed(3.0))


def test_bad_model_content_is_a_model_file_error(model2):
    path, _ = model2
    header, arrays = read_model_file(path)
    broken = dict(arrays)
    del broken["layer1.shift_weights"]
    with pytest.raises(ModelFileError, match=r"layer1.shift_weights"):
        rt.RuntimePolicy(header, broken)
    broken = dict(arrays, scale=np.ones(3))
    with pytest.raises(ModelFileError, match="scale"):
        rt.RuntimePolicy(header, broken)
    bad_header = {**header, "model": {**header["model"], "potential": "cubic"}}
    with pytest.raises(ModelFileError, match="cubic"):
        rt.RuntimePolicy(bad_header, arrays)
    with pytest.raises(ModelFileError):
        rt.load(path.parent / "missing.sdsef")


# -- the shared sin/cos ---------------------------------------------------------


def test_sincos_matches_numpy():
    rng = np.random.default_rng(0)
    theta = np.concatenate(
        [
            rng.uniform(-4.0, 4.0, 10_000),
            rng.uniform(-1e3, 1e3, 10_000),
            rng.uniform(-rt.SINCOS_LIMIT, rt.SINCOS_LIMIT, 10_000),
            np.arange(-64, 65) * (math.pi / 2),
            [0.0, -0.0, 1e-300, 5e-324],
        ]
    )
    s, c = sincos(theta)
    assert np.abs(s - np.sin(theta)).max() < 6e-16
    assert np.abs(c - np.cos(theta)).max() < 6e-16
    assert sincos(theta, want_sin=False)[0] is None
    with np.errstate(invalid="ignore"):
        odd = np.array([1e7, -3e9, np.inf, np.nan, 1.0])
        s, c = sincos(odd)
        np.testing.assert_array_equal(s, np.sin(odd))
        np.testing.assert_array_equal(c, np.cos(odd))


# -- argument checks (issue 24) -------------------------------------------------


@pytest.fixture(scope="module")
def model3(tmp_path_factory):
    return saved(tmp_path_factory.mktemp("m3"), 3, seed=8)


NOT_REAL = {
    "complex": lambda x: x + 2j,
    "complex list": lambda x: (x + 1j).tolist(),
    "bool": lambda x: np.ones(x.shape, bool),
    "text": lambda x: x.astype(str).tolist(),  # numpy would parse these
    "object": lambda x: np.array([None] * x.size, dtype=object).reshape(x.shape),
}


@pytest.mark.parametrize("make", NOT_REAL.values(), ids=NOT_REAL.keys())
def test_states_that_are_not_real_numbers_are_refused(model2, make):
    path, demos = model2
    policy = rt.load(path)
    X = random_points(demos, 4)
    calls = [
        lambda a: policy.velocity(a),
        lambda a: policy.potential(a),
        lambda a: policy.step(a, 0.01),
        lambda a: policy.rollout(a, 0.01, steps=2),
        lambda a: policy.with_goal(a),
    ]
    for bad, n_calls in ((make(X[0]), 5), (make(X), 4)):  # a goal is one point
        for call in calls[:n_calls]:
            with pytest.raises(ValueError, match=r"must be real numbers") as info:
                call(bad)
            assert "\n" not in str(info.value)


BAD_NUMBERS = [0, 0.0, -1.0, math.nan, math.inf, -math.inf, True, False, np.bool_(True), "0.1", 1 + 0j, None, [0.1]]


@pytest.mark.parametrize("value", BAD_NUMBERS, ids=repr)
def test_bad_dt_speed_and_limits_are_refused_in_one_line(model2, value):
    path, demos = model2
    policy = rt.load(path)
    x = random_points(demos, 1)[0]
    calls = [
        lambda v: policy.step(x, v),
        lambda v: policy.step(x, v, "rk4"),
        lambda v: policy.step(x[None], v, monotone=True),
        lambda v: policy.rollout(x, v, steps=3),
        lambda v: policy.with_speed(v),
        lambda v: policy.rollout(x, 0.01, until_goal=v),
    ]
    if value is not None:
        calls.append(lambda v: policy.with_max_speed(v))
    for call in calls:
        with pytest.raises(ConfigError) as info:
            call(value)
        assert "\n" not in str(info.value) and len(str(info.value)) < 200


@pytest.mark.parametrize("steps", [1.5, 2.0, True, "3", -1, 10**7 + 1, 10**400, np.float64(3.0), None])
def test_step_counts_must_be_ints_within_the_cap(model2, steps):
    path, demos = model2
    policy = rt.load(path)
    x = random_points(demos, 1)[0]
    with pytest.raises(ConfigError, match="steps must be an integer") as info:
        if steps is None:  # max_steps follows the same rule
            policy.rollout(x, 0.01, until_goal=0.1, max_steps=2.5)
        else:
            policy.rollout(x, 0.01, steps=steps)
    assert len(str(info.value)) < 200
    assert policy.rollout(x, 0.01, steps=np.int64(3)).shape == (4, 2)  # numpy integers are integers


def test_a_path_beyond_the_cap_is_refused_before_allocating(model2):
    import tracemalloc

    from sdsef.runtime.checks import MAX_PATH_VALUES, MAX_STEPS

    path, demos = model2
    policy = rt.load(path)
    X = random_points(demos, 1000)
    steps = MAX_PATH_VALUES // X.size  # (steps + 1) rows of 2000 numbers: just over the cap
    assert steps <= MAX_STEPS
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match="would make a path of"):
            policy.rollout(X, 0.01, steps=steps)
        with pytest.raises(ConfigError, match="max_steps="):
            policy.rollout(X, 0.01, until_goal=0.1, max_steps=steps)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 * 2**20  # nothing of the 800 MB was allocated
    assert policy.rollout(X[:2], 0.01, steps=3).shape == (4, 2, 2)


def test_an_early_stop_returns_only_the_steps_taken(model2):
    path, _ = model2
    policy = rt.load(path)
    goal = policy.goal
    for x in (goal, np.stack([goal, goal])):
        out = policy.rollout(x, 0.01, until_goal=0.5, max_steps=10**6)
        assert out.shape[0] == 1 and out.base is None  # not a view of a 10**6-step buffer


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_a_step_that_overflows_is_refused_not_returned(model2, method):
    path, demos = model2
    policy = rt.load(path)
    X = random_points(demos, 50)
    X = X[np.abs(policy.velocity(X)).max(axis=1) > 1.1][:3]  # so that x + 1.7e308 f(x) overflows
    assert len(X) > 0
    dt = 1.7e308
    for x in (X[0], X):
        with pytest.raises(ValueError, match="the new state overflows"):
            policy.step(x, dt, method)
        with pytest.raises(ValueError, match="the new state overflows"):
            policy.rollout(x, dt, steps=2, method=method)
    # A monotone step halves what overflows: finite, and V does not rise.
    y = policy.step(X, dt, method, monotone=True)
    assert np.all(np.isfinite(y)) and np.all(policy.potential(y) <= policy.potential(X))


@pytest.mark.parametrize("tables", [True, False], ids=["tables", "exact"])
def test_no_numpy_warning_beside_the_errors(model2, model3, tables):
    """Where the model overflows: a one-line error or an inf V, never a RuntimeWarning on stderr."""
    import warnings

    for path, _ in (model2, model3):
        policy = rt.load(path, tables=tables)
        n = policy.n_dim
        huge = np.array([1e308 * (-1) ** i for i in range(n)])
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a warning would fail the test as an exception
            for X in (huge, np.stack([huge, huge / 3])):
                with pytest.raises(ValueError, match="overflows"):
                    policy.velocity(X)
                V = np.atleast_1d(policy.potential(X))
                assert np.all(V == np.inf)  # beyond any float, never NaN
                with pytest.raises(ValueError, match="overflows"):
                    policy.step(X, 0.01, "rk4")
                with pytest.raises(ValueError, match="overflows"):
                    policy.rollout(X, 0.01, steps=3)
            x = np.full(n, 1e150)
            try:
                policy.velocity(x)
            except ValueError as e:
                assert "overflows" in str(e)


def test_pose_policies_check_their_arguments_alike(tmp_path):
    path, _ = saved(tmp_path, 6, seed=4)
    chart = rt.load(path)
    chart = chart.with_goal(np.concatenate([chart.goal[:3], np.zeros(3)]))
    pose = rt.RuntimePosePolicy(chart, [1.0, 0.0, 0.0, 0.0])
    p, q = pose.goal_position + 0.1, np.array([0.9, 0.1, 0.3, 0.2]) / np.linalg.norm([0.9, 0.1, 0.3, 0.2])
    for bad_p, bad_q in ((p + 1j, q), (p, q + 0j), (p, np.ones(4, bool)), (p.astype(str), q)):
        with pytest.raises(ValueError, match="must be real numbers"):
            pose.pose_velocity(bad_p, bad_q)
    with pytest.raises(ConfigError, match="must be real numbers"):
        rt.RuntimePosePolicy(chart, [1.0 + 0j, 0.0, 0.0, 0.0])
    for call in (
        lambda: pose.with_speed(True),
        lambda: pose.with_max_speed(linear=True),
        lambda: pose.step(p, q, 0.0),
        lambda: pose.step(p, q, -1.0),
        lambda: pose.rollout(p, q, 0.01, steps=1.5),
        lambda: pose.rollout(p, q, 0.01, steps=True),
        lambda: pose.rollout(np.tile(p, (2000, 1)), np.tile(q, (2000, 1)), 0.01, steps=10_000),  # > 10**8 numbers
    ):
        with pytest.raises(ConfigError):
            call()
    assert pose.rollout(p, q, 0.01, steps=np.int32(2))[0].shape == (3, 3)


def test_a_model_with_more_features_than_the_table_budget_is_evaluated_exactly(tmp_path, monkeypatch, caplog):
    # 6 layers x 64 features + a 64-feature speed = 448 tabulable features, over a budget of 400.
    import sdsef.runtime.compiled

    path, demos = saved(tmp_path, 2, seed=3, n_layers=6, n_features=64)
    monkeypatch.setattr(sdsef.runtime.compiled, "MAX_TABLE_FEATURES", 400)
    with caplog.at_level("WARNING", logger="sdsef.runtime.compiled"):
        policy = rt.load(path)
    assert not policy.tables and all(L.table is None for L in policy.compiled.layers)
    assert "448 features to tabulate" in caplog.text and "evaluated exactly" in caplog.text
    x = random_points(demos, 50)
    np.testing.assert_array_equal(policy.velocity(x), rt.load(path, tables=False).velocity(x))
    monkeypatch.setattr(sdsef.runtime.compiled, "MAX_TABLE_FEATURES", 448)
    assert rt.load(path).tables
