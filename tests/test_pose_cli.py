"""`sdsef fit DATA --quat ORDER`: a pose skill from a file, saved with its goal orientation."""

from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

import sdsef
from helpers import CC, NO_CC
from sdsef.cli import main
from sdsef.core import rotations
from sdsef.model.pose import PosePolicy
from sdsef.runtime import load_pose

DOUBLES = ctypes.POINTER(ctypes.c_double)
GOAL_Q = rotations.quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))


def _pose_file(path, order: str) -> np.ndarray:
    """Three demos [60, 7] whose positions and orientations both decay onto one goal pose."""
    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, 60)[:, None]
    demos = []
    for _ in range(3):
        p0, g0 = rng.uniform(-1, 1, 3) + 2.0, rng.uniform(-0.6, 0.6, 3)
        p = p0 * (1 - s) ** 2
        q = rotations.absolute(rotations.quat_from_gibbs(g0 * (1 - s) ** 2), GOAL_Q)
        demos.append(np.concatenate([p, rotations.from_wxyz(q, order)], axis=1))
    arr = np.stack(demos)
    np.save(path, arr)
    return arr


@pytest.mark.parametrize("order", ["wxyz", "xyzw"])
def test_fit_with_a_quaternion_order_saves_a_pose_skill(tmp_path, order, capsys):
    data, out = tmp_path / "poses.npy", tmp_path / "pose.sdsef"
    _pose_file(data, order)
    args = ["fit", str(data), "--quat", order, "--dt", "0.02", "--out", str(out), "--steps", "40"]
    assert main([*args, "--layers", "2", "--features", "8", "-q", "--no-check"]) == 0
    assert "n=6" in capsys.readouterr().out
    policy = sdsef.load(out)
    assert isinstance(policy, PosePolicy) and policy.quaternion_order == order
    assert np.degrees(rotations.geodesic_angle(np.asarray(policy.goal_quaternion), GOAL_Q)) < 1e-6
    runtime = load_pose(out)
    v, w = runtime.pose_velocity(np.asarray(runtime.goal_position), np.asarray(runtime.goal_quaternion))
    assert not np.any(v) and not np.any(w)  # the goal pose is at rest


def test_fit_refuses_pose_data_whose_quaternions_are_not_unit(tmp_path, capsys):
    data = tmp_path / "poses.npy"
    arr = _pose_file(data, "wxyz")
    arr[1, 17, 3:] *= 0.97
    np.save(data, arr)
    out = tmp_path / "pose.sdsef"
    assert main(["fit", str(data), "--quat", "wxyz", "--dt", "0.02", "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdsef: error: ") and "demo 1" in err and "sample 17" in err
    assert not out.exists()


@pytest.mark.skipif(CC is None, reason=NO_CC)
def test_export_of_a_pose_model_gives_c_pose_functions_that_agree_with_the_runtime(tmp_path):
    data, model, out = tmp_path / "poses.npy", tmp_path / "pose.sdsef", tmp_path / "c"
    arr = _pose_file(data, "wxyz")
    fit = ["fit", str(data), "--quat", "wxyz", "--dt", "0.02", "--out", str(model), "--steps", "20"]
    assert main([*fit, "--layers", "2", "--features", "8", "-q", "--no-check"]) == 0
    assert main(["export", str(model), "--c", str(out), "--name", "pz"]) == 0
    assert "int pz_pose_velocity(" in (out / "pz_model.h").read_text()
    lib = out / "libpz.so"
    subprocess.run([CC, "-O2", "-std=c99", "-shared", "-fPIC", "-o", lib, out / "pz_model.c", "-lm"], check=True)
    c = ctypes.CDLL(str(lib))
    c.pz_pose_velocity.argtypes = [DOUBLES] * 4
    runtime = load_pose(model)
    # Not the demos' last samples: they are the goal pose up to rounding, where the l2 field
    # jumps (a unit latent speed in whatever direction the rounding points).
    for k, sample in enumerate(arr[:, :-1].reshape(-1, 7)[::17]):
        p, q = sample[:3].copy(), sample[3:].copy()
        v, w = np.zeros(3), np.zeros(3)
        assert c.pz_pose_velocity(*(a.ctypes.data_as(DOUBLES) for a in (p, q, v, w))) == 0
        v_ref, w_ref = runtime.pose_velocity(p, q)
        np.testing.assert_allclose(v, v_ref, rtol=1e-9, atol=1e-12, err_msg=f"sample {17 * k}")
        np.testing.assert_allclose(w, w_ref, rtol=1e-9, atol=1e-12)
