"""The C pose functions (sdsef.export_c.pose) against the numpy chart around the runtime policy."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from helpers import CC, NO_CC, rel_err, saved
from sdsef import runtime as rt
from sdsef.core import posechart, rotations
from sdsef.core.errors import ConfigError
from sdsef.export_c import export_c
from sdsef.export_c.header import ERROR_CODES
from sdsef.export_c.pose import pose_functions, pose_prototypes
from sdsef.runtime import load
from test_export_c import BAD_DTS, header_codes

pytestmark = pytest.mark.skipif(CC is None, reason=NO_CC)

GOAL_Q = rotations.quat_normalize(np.array([0.3, -0.5, 0.7, 0.2]))
DOUBLES = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pose_c")
    path, demos = saved(tmp, 6, seed=4)
    # A pose model's goal is (p*, g = 0): the goal orientation is the chart's origin.
    policy = load(path)
    policy = policy.with_goal(np.concatenate([policy.goal[:3], np.zeros(3)]))
    export_c(policy, tmp, name="pm")
    (tmp / "pose.c").write_text(
        '#include <math.h>\n#include "pm_model.h"\n' + pose_prototypes("pm") + pose_functions("pm", "PM", GOAL_Q)
    )
    lib = tmp / "libpm.so"
    subprocess.run(
        [CC, "-O2", "-std=c99", "-shared", "-fPIC", "-o", lib, tmp / "pm_model.c", tmp / "pose.c", "-lm"], check=True
    )
    c = ctypes.CDLL(str(lib))
    c.pm_pose_velocity.argtypes = [DOUBLES] * 4
    c.pm_pose_step.argtypes = [DOUBLES, DOUBLES, ctypes.c_double]
    return c, policy, demos


def _poses(demos, n: int, max_angle_deg: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    box = np.concatenate(demos.trajectories)[:, :3]
    p = rng.uniform(box.min(0), box.max(0), (n, 3))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = np.radians(rng.uniform(0, max_angle_deg, n)) / 2
    q_rel = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], axis=1)
    q = rotations.absolute(q_rel, GOAL_Q) * rng.choice([-1.0, 1.0], (n, 1))  # either sign
    return p, q


def _c_velocity(c, p, q):
    v, w = np.zeros(3), np.zeros(3)
    rc = c.pm_pose_velocity(*(np.ascontiguousarray(a).ctypes.data_as(DOUBLES) for a in (p, q, v, w)))
    return rc, v, w


def _numpy_velocity(policy, p, q):
    z = posechart.to_chart(p, q, GOAL_Q)
    return posechart.pose_velocity(z, policy.velocity(z), GOAL_Q)


def test_c_pose_velocity_matches_the_numpy_chart_around_the_runtime(compiled):
    c, policy, demos = compiled
    p, q = _poses(demos, 200, max_angle_deg=150.0)
    v_ref, w_ref = _numpy_velocity(policy, p, q)
    got = [_c_velocity(c, p[i], q[i]) for i in range(len(p))]
    assert all(rc == 0 for rc, _, _ in got)
    assert rel_err(np.stack([v for _, v, _ in got]), v_ref).max() < 1e-9
    assert rel_err(np.stack([w for _, _, w in got]), w_ref).max() < 1e-9


def test_c_pose_step_matches_euler_and_the_quaternion_exponential(compiled):
    c, policy, demos = compiled
    p, q = _poses(demos, 50, max_angle_deg=120.0, seed=1)
    dt = 0.01
    v, w = _numpy_velocity(policy, p, q)
    p_ref, q_ref = p + dt * v, rotations.exp_step(q, w, dt)
    for i in range(len(p)):
        pi, qi = p[i].copy(), q[i].copy()
        assert c.pm_pose_step(pi.ctypes.data_as(DOUBLES), qi.ctypes.data_as(DOUBLES), dt) == 0
        assert np.max(np.abs(pi - p_ref[i])) <= 1e-9 * (1 + np.max(np.abs(p_ref[i])))
        assert np.degrees(rotations.geodesic_angle(qi, q_ref[i])) < 1e-9
        assert abs(np.linalg.norm(qi) - 1.0) < 1e-15


def test_c_pose_velocity_is_zero_at_the_goal_finite_near_pi_and_refuses_nan(compiled):
    c, policy, demos = compiled
    goal_p = policy.goal[:3]
    rc, v, w = _c_velocity(c, goal_p, GOAL_Q)
    assert rc == 0 and not v.any() and not w.any()
    # Rotations within 1e-6 of pi from the goal: g is huge, the velocity finite.
    p, q = _poses(demos, 20, max_angle_deg=180.0 - 1e-4, seed=2)
    for i in range(len(p)):
        rc, v, w = _c_velocity(c, p[i], q[i])
        assert rc in (0, 2) and np.all(np.isfinite(v)) and np.all(np.isfinite(w))
    rc, v, w = _c_velocity(c, goal_p, np.array([np.nan, 0.0, 0.0, 1.0]))
    assert rc == 1 and not v.any() and not w.any()


@pytest.mark.parametrize("scale", [0.0, 0.5, 1.0 - 2e-3, 1.0 + 2e-3, 2.0])
def test_c_pose_functions_refuse_a_quaternion_the_runtime_refuses(compiled, scale):
    c, policy, demos = compiled
    p, q = _poses(demos, 1, max_angle_deg=90.0, seed=3)
    rc, v, w = _c_velocity(c, p[0], scale * q[0])
    assert rc == ERROR_CODES["QUATERNION"][0] and not v.any() and not w.any()  # 3 before issue 24, as ERR_OBSTACLE
    pi, qi = p[0].copy(), scale * q[0]
    before = (pi.copy(), qi.copy())
    assert c.pm_pose_step(pi.ctypes.data_as(DOUBLES), qi.ctypes.data_as(DOUBLES), 0.01) == ERROR_CODES["QUATERNION"][0]
    assert np.array_equal(pi, before[0]) and np.array_equal(qi, before[1])
    runtime = rt.RuntimePosePolicy(policy, GOAL_Q)
    with pytest.raises(ValueError, match="unit"):
        runtime.pose_velocity(p[0], scale * q[0])


def test_c_pose_functions_accept_a_quaternion_within_the_tolerance(compiled):
    c, policy, demos = compiled
    p, q = _poses(demos, 1, max_angle_deg=90.0, seed=3)
    rc, v, w = _c_velocity(c, p[0], (1.0 + 9e-4) * q[0])
    v_ref, w_ref = _numpy_velocity(policy, p[0], q[0])
    assert rc == 0 and rel_err(v, v_ref).max() < 1e-9 and rel_err(w, w_ref).max() < 1e-9


def test_a_pose_export_has_every_error_code_once_and_distinct(compiled, tmp_path):
    _, policy, _ = compiled
    h, _ = export_c(rt.RuntimePosePolicy(policy, GOAL_Q), tmp_path, name="pz")
    codes = header_codes(h.read_text())
    assert set(codes) == set(ERROR_CODES)  # the plain, obstacle and pose codes in one header
    assert len(set(codes.values())) == len(codes) and 0 not in codes.values()


def _c_step(c, p, q, dt):
    p, q = np.array(p, np.float64), np.array(q, np.float64)
    rc = c.pm_pose_step(p.ctypes.data_as(DOUBLES), q.ctypes.data_as(DOUBLES), dt)
    return rc, p, q


def test_c_pose_step_refuses_the_dt_the_runtime_refuses(compiled):
    c, policy, demos = compiled
    runtime = rt.RuntimePosePolicy(policy, GOAL_Q)
    p, q = _poses(demos, 1, max_angle_deg=90.0, seed=5)
    for dt in BAD_DTS:
        rc, p1, q1 = _c_step(c, p[0], q[0], dt)
        assert rc == ERROR_CODES["DT"][0], dt
        assert np.array_equal(p1, p[0]) and np.array_equal(q1, q[0])  # unchanged
        with pytest.raises(ConfigError, match="dt must be a finite number > 0"):
            runtime.step(p[0], q[0], dt)
    rc, p1, q1 = _c_step(c, p[0], q[0], 5e-324)  # the smallest dt > 0: accepted by both
    assert rc == 0 and np.all(np.isfinite(p1))
    runtime.step(p[0], q[0], 5e-324)
    # p and q are checked before dt, in the runtime's order.
    assert _c_step(c, [np.nan, 0.0, 0.0], q[0], 0.0)[0] == ERROR_CODES["NONFINITE"][0]
    assert _c_step(c, p[0], 2.0 * q[0], 0.0)[0] == ERROR_CODES["QUATERNION"][0]


def test_a_pose_step_that_overflows_is_refused_by_both(compiled):
    c, policy, demos = compiled
    runtime = rt.RuntimePosePolicy(policy, GOAL_Q)
    p, q = _poses(demos, 1, max_angle_deg=90.0, seed=6)
    v, _ = runtime.pose_velocity(p[0], q[0])
    dt = 1.7e308
    assert np.abs(v).max() > 1.1  # so p + dt v leaves the doubles (> 1.87e308)
    rc, p1, q1 = _c_step(c, p[0], q[0], dt)
    assert rc == ERROR_CODES["OVERFLOW"][0] and np.array_equal(p1, p[0]) and np.array_equal(q1, q[0])
    for P, Q in ((p[0], q[0]), (p, q)):  # one pose, and a batch
        with pytest.raises(ValueError, match="the new state overflows"):
            runtime.step(P, Q, dt)
