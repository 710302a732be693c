"""The pose certificate (`sdsef check` on a pose model): starts all over SO(3), steps on the manifold.

A random pose model whose flow is close to the identity (quadratic potential, weights of scale
0.01) is tame everywhere, up to θ = π − 10⁻³, and must pass; the same model with a NaN weight, or
its file with weights that break float32, must fail the right check; the starts are uniform on
SO(3) (the angle's law (2/π) sin²(θ/2)) and include θ = π − 10⁻³; a step never crosses θ = π and
is a positive rescaling of the field.
"""

from __future__ import annotations

import dataclasses
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from sdsef.analysis.pose_certificate import (
    EDGE_ANGLE,
    MAX_ANGLE_STEP,
    PoseStep,
    certify_pose,
    edge_count,
    pose_starts,
    uniform_orientations,
)
from sdsef.analysis.synthetic import random_policy
from sdsef.cli import main
from sdsef.core import posechart, rotations
from sdsef.core.modelfile import read_model_file, write_model_file
from sdsef.core.normalization import Normalizer
from sdsef.core.region import DataRegion
from sdsef.data.demos import Demonstrations
from sdsef.model import io
from sdsef.model.policy import ModelConfig
from sdsef.model.pose import PosePolicy

GOAL_Q = rotations.quat_normalize(np.array([0.3, -0.5, 0.7, 0.4]))
DT, LENGTH = 0.02, 500
CHECKS = {
    "equilibrium",
    "convergence",
    "lyapunov",
    "far_field",
    "jacobian",
    "speed_near_goal",
    "precision",
    "angle_precision",
}


def _pose(weight_scale: float = 0.01) -> PosePolicy:
    """A 6-D chart field with goal (p*, 0), positions and g normalised with scales of their own."""
    goal = np.array([0.4, -0.2, 0.1, 0.0, 0.0, 0.0])
    normalizer = Normalizer(scale=np.array([0.8, 1.2, 1.0, 1.5, 1.5, 1.5]), offset=-goal * 0.9)
    config = ModelConfig(n_layers=2, n_features=8, potential="quadratic")
    policy = random_policy(6, config, normalizer=normalizer, goal=goal, weight_scale=weight_scale, seed=3)
    return PosePolicy.from_policy(policy, GOAL_Q)


def _demos(pose: PosePolicy) -> Demonstrations:
    """Straight chart demos onto the goal from two corners of the box p* ± 1, g ∈ [−0.5, 0.5]³."""
    goal = np.asarray(pose.policy.goal, np.float64)
    s = np.linspace(0.0, 1.0, LENGTH)[:, None]
    corners = [goal + np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5]), goal - np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])]
    return Demonstrations(tuple(c + s * (goal - c) for c in corners), dt=DT, axis_groups=((3, 4, 5),))


@pytest.fixture(scope="module")
def certified():
    pose = _pose()
    region = DataRegion.from_demos(_demos(pose))
    return pose, region, certify_pose(pose, region, n_starts=300, n_far=0)


def test_a_tame_random_pose_model_passes(certified):
    _, _, certificate = certified
    assert certificate.passed, "\n".join(certificate.lines())
    checks = {c.name: c for c in certificate.checks}
    assert set(checks) == CHECKS - {"far_field"}
    convergence = checks["convergence"].values
    assert convergence["fraction_reached"] == 1.0 and convergence["n_edge_starts"] == 3
    assert convergence["max_final_angle_deg"] <= 1.0
    assert checks["lyapunov"].values["max_vdot"] < 0


def test_a_nan_weight_fails_convergence_and_lyapunov(certified):
    pose, region, _ = certified
    layers = list(pose.policy.flow.layers)
    layers[1] = dataclasses.replace(layers[1], shift_weights=jnp.asarray(layers[1].shift_weights).at[0, 0].set(jnp.nan))
    chart = dataclasses.replace(pose.policy, flow=dataclasses.replace(pose.policy.flow, layers=tuple(layers)))
    certificate = certify_pose(dataclasses.replace(pose, policy=chart), region, n_starts=50, n_far=0)
    failed = set(certificate.failed)
    assert {"convergence", "lyapunov"} <= failed
    assert "rollouts met a non-finite f or V" in "\n".join(certificate.lines())


# -- the starts and the step -------------------------------------------------------------


def test_orientations_are_uniform_on_so3_up_to_the_edge():
    n = 20_000
    q = uniform_orientations(GOAL_Q, n, np.random.default_rng(5))
    theta = np.sort(rotations.geodesic_angle(q, GOAL_Q))
    assert theta.max() <= EDGE_ANGLE
    # Kolmogorov-Smirnov against the Haar law of the angle, CDF (θ − sin θ)/π (density (2/π) sin²(θ/2))
    law = (theta - np.sin(theta)) / math.pi
    ecdf = np.arange(1, n + 1) / n
    assert np.max(np.abs(ecdf - law)) < 1.63 / math.sqrt(n)  # the 1 % critical value
    # ... and the axes have no preferred direction (seen from the goal)
    axes = rotations.relative(q, GOAL_Q)[:, 1:]
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    assert np.all(np.abs(axes.mean(axis=0)) < 4 / math.sqrt(n))


def test_the_starts_include_the_edge_and_fill_the_3x_position_box(certified):
    pose, region, _ = certified
    n = 1000
    p, q = pose_starts(pose.goal_quaternion, region, n, 3.0, seed=7)
    theta = rotations.geodesic_angle(q, GOAL_Q)
    k = edge_count(n)
    assert k == 10
    np.testing.assert_allclose(theta[:k], EDGE_ANGLE, rtol=0, atol=1e-9)
    assert np.all(theta[k:] < EDGE_ANGLE)
    centre, half = (region.lo[:3] + region.hi[:3]) / 2, 1.5 * (region.hi[:3] - region.lo[:3])
    assert np.all(np.abs(p - centre) <= half)
    assert np.all(np.abs(p - centre).max(axis=0) > 0.98 * half)
    # at the edge the stretched chart point is only asinh(tan(θ/2)) ≈ 8.3 out (‖g‖ would be ~2000)
    r = posechart.to_chart(p[:k], q[:k], GOAL_Q, xp=np)[:, 3:]
    np.testing.assert_allclose(np.linalg.norm(r, axis=-1), math.asinh(math.tan(EDGE_ANGLE / 2)), rtol=1e-6)
    assert 8.2 < math.asinh(math.tan(EDGE_ANGLE / 2)) < 8.4


def test_a_step_is_a_rescaled_field_that_never_crosses_pi(certified):
    pose, region, _ = certified
    p, q = pose_starts(pose.goal_quaternion, region, 400, 3.0, seed=8)
    z = jnp.asarray(posechart.to_chart(p, q, GOAL_Q, xp=np), jnp.float32)
    f = pose.policy.velocity(z)
    max_step = 0.05
    z1, h = PoseStep(pose.goal_quaternion).advance(z, f, DT, max_step)
    _, omega = (np.asarray(a, np.float64) for a in posechart.pose_velocity(z, f, jnp.asarray(GOAL_Q, jnp.float32)))
    z, z1, h, f = (np.asarray(a, np.float64) for a in (z, z1, h, f))
    assert np.all((h > 0) & (h <= DT))
    assert np.all(np.linalg.norm(omega, axis=-1) * h <= MAX_ANGLE_STEP * (1 + 1e-5))
    # the turn exp(½ ω h) ⊗ q of each start (on the goal's hemisphere) stays on that hemisphere:
    # the step never crosses θ = π, where the chart's hemisphere would flip
    q0 = posechart.from_chart(z, GOAL_Q, xp=np)[1]
    turned = rotations.exp_step(q0, omega, h)
    assert np.all(turned @ GOAL_Q > 0)
    near_pi = np.degrees(posechart.angle_of_chart(z[:, 3:])) > 179.0
    assert near_pi.sum() >= 4  # the edge starts are among them
    assert np.all(np.linalg.norm(z1[:, :3] - z[:, :3], axis=-1) <= max_step * (1 + 1e-5))
    # the position moves along v = ṗ scaled by h
    np.testing.assert_allclose(z1[:, :3] - z[:, :3], h[:, None] * f[:, :3], rtol=1e-4, atol=1e-6)
    assert np.any(h == np.float32(DT)) and np.any(h < 0.5 * DT)  # both regimes occur among these starts


# -- the command line ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pose_file(tmp_path_factory):
    pose = _pose()
    path = tmp_path_factory.mktemp("posecert") / "pose.sdsef"
    io.save(pose, path, demos=_demos(pose))
    return path


def test_check_of_a_pose_file_prints_the_verdict_and_exits_0(pose_file, tmp_path, capsys):
    report = tmp_path / "r.json"
    assert main(["check", str(pose_file), "--starts", "200", "--far", "20", "--json", str(report)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{pose_file}: PASSED")
    assert any(line.startswith("  ok    convergence") and "pi - 1e-3" in line for line in out)
    doc = json.loads(report.read_text())
    assert doc["passed"] is True and {c["name"] for c in doc["checks"]} == CHECKS


def test_weights_that_break_float32_fail_the_precision_check(pose_file, tmp_path, capsys):
    header, arrays = read_model_file(pose_file)
    rng = np.random.default_rng(0)
    for k in range(2):
        for kind in ("scale", "shift"):
            name = f"layer{k}.{kind}_weights"
            arrays[name] = 3.0 * rng.standard_normal(arrays[name].shape)
    path = tmp_path / "big.sdsef"
    write_model_file(path, header, arrays)  # a valid file: the loader accepts it
    report = tmp_path / "r.json"
    assert main(["check", str(path), "--starts", "20", "--far", "0", "--json", str(report)]) == 1
    assert "FAIL  precision" in capsys.readouterr().out
    checks = {c["name"]: c for c in json.loads(report.read_text())["checks"]}
    assert checks["precision"]["values"]["max_relative_error"] > 1e-3


def test_a_pose_file_without_its_data_region_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "bare.sdsef"
    io.save(_pose(), path)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not record its data region" in err[0]
