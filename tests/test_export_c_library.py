"""sdsef.export_c.library: the exported C policy compiled and called through ctypes, as the simulator drives it."""

from __future__ import annotations

import numpy as np
import pytest

import sdsef.runtime as rt
from helpers import CC, NO_CC, random_points, rel_err, saved
from sdsef.errors import SdsefError
from sdsef.export_c.library import CompiledPolicy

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


def test_errors_are_reported_not_returned_as_zeros(built, tmp_path):
    c, runtime, _ = built
    with pytest.raises(ValueError, match="lib_test_velocity returned 1: a state that is not finite"):
        c.velocity([np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="one state of 3 numbers"):
        c.velocity([0.0, 0.0])
    with pytest.raises(SdsefError, match="loaded in this process already"):
        CompiledPolicy.build(runtime, c.library.parent, name="lib_test")  # dlopen would return the old code
