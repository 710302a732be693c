"""sdsef.export_c.library: the exported C policy compiled and called through ctypes, as the simulator drives it."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

import sdsef.runtime as rt
from helpers import CC, NO_CC, random_points, rel_err, saved
from sdsef.core.errors import ConfigError, SdsefError
from sdsef.export_c.library import CompiledPolicy
from sdsef.runtime.obstacles import Sphere

pytestmark = pytest.mark.skipif(CC is None, reason=NO_CC)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clib")
    path, demos = saved(folder, 3)
    runtime = rt.load(path)
    return CompiledPolicy.build(runtime, folder, name="lib_test"), runtime, demos


def test_the_library_computes_the_runtimes_field(built):
    c, runtime, demos = built
    X = random_points(demos, 50)
    got = np.array([c.velocity(x) for x in X])
    assert np.all(rel_err(got, runtime.velocity(X)) < 1e-9)
    assert np.linalg.norm(runtime.velocity(X), axis=1).min() > 0  # not a field of zeros
    assert c.potential(X[0]) == pytest.approx(float(runtime.potential(X[0])), rel=1e-9)
    np.testing.assert_array_equal(c.goal, runtime.goal)


def test_with_goal_compiles_the_moved_policy(built):
    c, runtime, _ = built
    goal = runtime.goal + 0.3
    moved = c.with_goal(goal)
    np.testing.assert_array_equal(moved.goal, goal)
    assert np.all(moved.velocity(goal) == 0.0)  # the goal is an exact zero of the C field too
    x = runtime.goal - 0.2
    assert rel_err(moved.velocity(x), runtime.with_goal(goal).velocity(x)) < 1e-9


def _error(call) -> tuple[type, str]:
    with pytest.raises((ValueError, SdsefError)) as info:
        call()
    return type(info.value), str(info.value)


def test_errors_are_reported_not_returned_as_zeros(built, tmp_path):
    c, runtime, _ = built
    with pytest.raises(ValueError, match=r"the state \[nan, 0.0, 0.0\] is not finite"):
        c.velocity([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="one state of 3 numbers"):
        c.velocity([0.0, 0.0])
    with pytest.raises(ValueError, match="one state of 3 numbers"):
        c.potential([0.0, 0.0])  # the C code would read past the array
    with pytest.raises(SdsefError, match="loaded in this process already"):
        CompiledPolicy.build(runtime, c.library.parent, name="lib_test")  # dlopen would return the old code


def _sphere_on_the_data(runtime, demos) -> Sphere:
    # Halfway along the first demo, a tenth of the data's largest range: on the path, clear of the goal.
    path = demos.trajectories[0]
    lo, hi = runtime.data_box
    return Sphere(path[len(path) // 2], 0.1 * float(np.max(hi - lo)))


def test_with_obstacles_passes_them_to_the_c_code(built):
    c, runtime, demos = built
    sphere = _sphere_on_the_data(runtime, demos)
    avoiding, reference = c.with_obstacles([sphere]), runtime.with_obstacles([sphere])
    assert avoiding.library == c.library  # nothing compiled: the obstacles are passed at run time
    assert avoiding.obstacles == (sphere,) and c.obstacles == ()
    X = random_points(demos, 200)
    X = X[sphere.gamma(X) > 1.05][:50]
    got = np.array([avoiding.velocity(x) for x in X])
    assert np.all(rel_err(got, reference.velocity(X)) < 1e-9)
    # The modulation changes the field near the sphere; the plain policy's stays unmodulated.
    near = sphere.center + np.array([1.2 * sphere.radius, 0.0, 0.0])
    assert rel_err(avoiding.velocity(near), c.velocity(near)) > 1e-3
    assert rel_err(c.velocity(near), runtime.velocity(near)) < 1e-9
    assert rel_err(avoiding.with_obstacles([]).velocity(near), c.velocity(near)) < 1e-12


def test_with_obstacles_refuses_one_containing_the_goal_and_survives_a_moved_goal(built):
    c, runtime, demos = built
    with pytest.raises(ConfigError, match="contains the goal"):
        c.with_obstacles([Sphere(runtime.goal, 0.01)])
    sphere = _sphere_on_the_data(runtime, demos)
    moved = c.with_obstacles([sphere]).with_goal(runtime.goal + 0.05, name="lib_test_obstacle_moved")
    assert moved.obstacles == (sphere,)
    near = sphere.center + np.array([0.0, 1.2 * sphere.radius, 0.0])
    expected = runtime.with_goal(runtime.goal + 0.05).with_obstacles([sphere]).velocity(near)
    assert rel_err(moved.velocity(near), expected) < 1e-9


def _stepping(dt, method):
    return lambda p, x: p.step(x, dt, method)


BAD_CALLS = {
    "nan state": lambda p, x: p.velocity([np.nan, *x[1:]]),
    "complex state": lambda p, x: p.velocity(x + 1j),
    "bool state": lambda p, x: p.velocity(np.ones(3, bool)),
    "overflowing state": lambda p, x: p.velocity([1e308, -1e308, 1e308]),
    "nan potential": lambda p, x: p.potential([np.inf, *x[1:]]),
    **{f"dt {dt!r} {m}": _stepping(dt, m) for dt in (0.0, -1.0, np.nan, np.inf, True, "0.1") for m in ("euler", "rk4")},
    "unknown method": lambda p, x: p.step(x, 0.01, "midpoint"),
    "overflowing step": lambda p, x: p.step(x, 1e308),
    "overflowing rk4 step": lambda p, x: p.step(x, 1e308, "rk4"),
}


@pytest.mark.parametrize("call", BAD_CALLS.values(), ids=BAD_CALLS.keys())
def test_the_library_raises_the_runtimes_error(built, call):
    c, runtime, demos = built
    x = random_points(demos, 1)[0]
    assert _error(lambda: call(c, x)) == _error(lambda: call(runtime, x))


def test_the_library_steps_as_the_runtime_steps(built):
    c, runtime, demos = built
    for x in random_points(demos, 5):
        for method in ("euler", "rk4"):
            assert rel_err(c.step(x, 0.01, method), runtime.step(x, 0.01, method)).max() < 1e-9


def test_the_library_refuses_a_state_inside_an_obstacle_as_the_runtime(built):
    c, runtime, demos = built
    sphere = _sphere_on_the_data(runtime, demos)
    avoiding, reference = c.with_obstacles([sphere]), runtime.with_obstacles([sphere])
    inside = sphere.center + 0.5 * sphere.radius
    for method in ("euler", "rk4"):
        kind, message = _error(partial(avoiding.step, inside, 0.01, method))
        assert (kind, message) == _error(partial(reference.step, inside, 0.01, method))
        assert "inside" in message
        assert _error(partial(avoiding.step, inside, 0.0, method)) == _error(
            partial(reference.step, inside, 0.0, method)
        )
    outside = sphere.center + np.array([1.5 * sphere.radius, 0.0, 0.0])
    assert rel_err(avoiding.step(outside, 0.01), reference.step(outside, 0.01)).max() < 1e-9
