"""Pose models: the JAX :class:`~sdsef.model.pose.PosePolicy`, the numpy :class:`~sdsef.runtime.RuntimePosePolicy`, their file.

A pose skill is a 6-D policy on the chart z = (p, r), r the stretched Gibbs vector of q*⁻¹ ⊗ q, plus the goal
quaternion q* (docs/design/pose.md). For random weights (every potential, non-trivial
normalisation): V decreases along the pose field, the goal pose is an exact zero, ω is the
angular velocity of the motion the chart field describes (finite differences of quaternions
to their order), q and −q are one pose, rotations near π stay finite, rollouts from random
poses converge in position and angle, JAX and the runtime agree to 1e-9 in float64, and the
file's ``pose`` record round-trips and is refused in one line when it is hostile.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sdsef
import sdsef.runtime as rt
from sdsef.analysis.synthetic import random_policy
from sdsef.core import posechart, rotations
from sdsef.core.errors import ConfigError, ModelFileError
from sdsef.core.modelfile import read_model_file, write_model_file
from sdsef.core.normalization import Normalizer
from sdsef.model import io
from sdsef.model.policy import ModelConfig
from sdsef.model.pose import PosePolicy

POTENTIALS = ("l2", "soft-l2", "quadratic")


def random_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def axis_angle(axis, angle):
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def pose_policy(
    potential: str = "soft-l2", seed: int = 0, n_layers: int = 4, n_features: int = 32, weight_scale: float = 0.3
) -> PosePolicy:
    """A random 6-D chart field with a non-trivial normalisation (positions per axis, g one scale) and goal (p*, 0)."""
    rng = np.random.default_rng(seed)
    goal = np.concatenate([rng.uniform(-1.0, 1.0, 3), np.zeros(3)])
    scale = np.concatenate([1.0 / rng.uniform(0.5, 2.0, 3), np.full(3, 1.0 / rng.uniform(0.5, 2.0))])
    normalizer = Normalizer(scale=scale, offset=rng.uniform(-0.2, 0.2, 6) - goal * scale)
    config = ModelConfig(n_layers=n_layers, n_features=n_features, potential=potential)
    policy = random_policy(6, config, normalizer=normalizer, goal=goal, weight_scale=weight_scale, seed=seed)
    return PosePolicy.from_policy(policy, random_quats(rng, 1)[0], quaternion_order="xyzw")


@pytest.fixture(scope="module", params=[(p, s) for s, p in enumerate(POTENTIALS)], ids=lambda m: f"{m[0]}-{m[1]}")
def model(request, tmp_path_factory):
    """A saved random pose model: its path, the JAX policy as saved and the runtime policy loaded from the file."""
    potential, seed = request.param
    pose = pose_policy(potential, seed)
    path = tmp_path_factory.mktemp("pose") / "pose.sdsef"
    io.save(pose, path)
    return path, pose, rt.load_pose(path)


def random_poses(runtime, count: int, seed: int, max_degrees: float = 175.0) -> tuple[np.ndarray, np.ndarray]:
    """Positions in a box of ±1.5 about the goal; orientations uniform on SO(3) (both signs) within ``max_degrees`` of it.

    Beyond ~175° the chart point is far out (‖r‖ = asinh(tan(θ/2)) > 3.8), where these random fields
    grow fast and their evaluation is ill-conditioned (:func:`test_rotations_near_pi_stay_finite`).
    """
    rng = np.random.default_rng(seed)
    q = random_quats(rng, 10 * count + 100)
    q = q[rotations.geodesic_angle(q, runtime.goal_quaternion) <= np.radians(max_degrees)][:count]
    assert len(q) == count
    return runtime.goal_position + rng.uniform(-1.5, 1.5, (count, 3)), q


def assert_close(actual, desired, rel: float) -> None:
    """max |actual − desired| ≤ rel · max(1, max |desired|): relative to the vectors' scale, not per entry."""
    actual, desired = np.asarray(actual), np.asarray(desired)
    err, scale = np.abs(actual - desired).max(), max(1.0, np.abs(desired).max())
    assert err <= rel * scale, (err, scale)


def _float64(pose: PosePolicy) -> PosePolicy:
    return jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), pose)


# -- the field -----------------------------------------------------------------------------


def test_the_potential_decreases_along_the_pose_field(model):
    _, _, runtime = model
    p, q = random_poses(runtime, 300, seed=1, max_degrees=179.0)
    v, omega = runtime.pose_velocity(p, q)
    h = 1e-6 / (1.0 + np.linalg.norm(np.concatenate([v, omega], axis=1), axis=1))  # a step of ~1e-6 in the pose
    ahead = runtime.potential(p + h[:, None] * v, rotations.exp_step(q, omega, h))
    behind = runtime.potential(p - h[:, None] * v, rotations.exp_step(q, -omega, h))
    dV = (ahead - behind) / (2 * h)
    assert np.all(dV < 0), dV.max()
    # ... and at the rate the chart field gives: the pose motion is the chart motion (where the
    # chart is not so curved, ‖g‖ = tan(θ/2) < 10, that the O(h²) terms of the two differences part)
    z = runtime.to_chart(p, q)
    zdot = runtime.policy.velocity(z)
    hz = h[:, None] * zdot
    dV_chart = (runtime.policy.potential(z + hz) - runtime.policy.potential(z - hz)) / (2 * h)
    flat = np.linalg.norm(z[:, 3:], axis=1) < np.arcsinh(10.0)
    assert flat.sum() > 250
    np.testing.assert_allclose(dV[flat], dV_chart[flat], rtol=1e-4, atol=1e-8)


def test_the_goal_pose_is_an_exact_zero(model):
    _, pose, runtime = model
    goal_p, goal_q = runtime.goal_position, runtime.goal_quaternion
    for q in (goal_q, -goal_q):
        v, omega = runtime.pose_velocity(goal_p, q)
        assert v.tolist() == [0.0] * 3 and omega.tolist() == [0.0] * 3
        assert runtime.potential(goal_p, q) == runtime.policy.potential(runtime.policy.goal)
        # JAX too, in a batch as well (the chart Policy alone is exact there only for one state)
        v, omega = _velocity(pose, np.stack([goal_p] * 2), np.stack([q] * 2))
        assert not np.any(np.asarray(v)) and not np.any(np.asarray(omega))
    p1, q1 = runtime.step(goal_p, goal_q, 0.01)
    assert p1.tolist() == goal_p.tolist()
    np.testing.assert_allclose(q1, goal_q, rtol=0, atol=1e-16)


def test_omega_is_the_rate_of_the_charts_motion_to_second_order(model):
    """ω against a central difference of quaternions along the chart flow (RK4, so the flow's error is O(h⁵))."""
    _, _, runtime = model
    p, q = random_poses(runtime, 5, seed=2, max_degrees=120.0)
    chart = runtime.policy

    def rk4(z, h):
        k1 = chart.velocity(z)
        k2 = chart.velocity(z + 0.5 * h * k1)
        k3 = chart.velocity(z + 0.5 * h * k2)
        k4 = chart.velocity(z + h * k3)
        return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    z = runtime.to_chart(p, q)
    goal = runtime.goal_quaternion
    q0 = posechart.from_chart(z, goal)[1]
    v, omega = runtime.pose_velocity(p, q0)
    h0 = 0.005 / np.abs(chart.velocity(z)).max()  # a step of ~0.005 in the chart
    errors = []
    for h in (h0, h0 / 2):
        q_plus = posechart.from_chart(rk4(z, h), goal)[1]
        q_minus = posechart.from_chart(rk4(z, -h), goal)[1]
        qdot = (q_plus - q_minus) / (2 * h)
        omega_fd = 2.0 * rotations.quat_multiply(qdot, rotations.quat_conjugate(q0))  # q̇ = ½ ω ⊗ q
        # a pure quaternion (0, ω): its scalar part's error is second order too
        errors.append(np.abs(omega_fd - np.concatenate([np.zeros((len(omega), 1)), omega], axis=1)).max())
        assert_close(v, (rk4(z, h)[:, :3] - rk4(z, -h)[:, :3]) / (2 * h), 1e-3)
    assert errors[1] < 1e-4 * np.abs(omega).max()
    assert 3.0 < errors[0] / errors[1] < 5.0, errors  # second order


def test_the_rollout_moves_g_at_the_chart_fields_rate_to_first_order(model):
    """Along a pose rollout (exp_step), the Gibbs vector of the quaternions changes at ż's rate: error O(dt)."""
    _, _, runtime = model
    p, q = random_poses(runtime, 1, seed=3, max_degrees=120.0)
    dt0 = 0.01 / np.abs(runtime.policy.velocity(runtime.to_chart(p, q))).max()
    errors = []
    for dt in (dt0, dt0 / 2):
        ps, qs = runtime.rollout(p[0], q[0], dt, steps=2)
        g = posechart.to_chart(ps, qs, runtime.goal_quaternion)[:, 3:]
        zdot = runtime.policy.velocity(runtime.to_chart(ps[0], qs[0]))
        errors.append(np.abs((g[1] - g[0]) / dt - zdot[3:]).max())
        np.testing.assert_allclose((ps[1] - ps[0]) / dt, zdot[:3], rtol=1e-9, atol=1e-9)  # Euler in position
        # the step's rotation is exp(½ ω dt), exactly
        delta = rotations.quat_multiply(qs[1], rotations.quat_conjugate(qs[0]))
        angle = 2 * np.arctan2(np.linalg.norm(delta[1:]), delta[0])
        omega = runtime.pose_velocity(ps[0], qs[0])[1]
        np.testing.assert_allclose(angle * delta[1:] / np.linalg.norm(delta[1:]) / dt, omega, rtol=1e-9, atol=1e-12)
    assert 1.6 < errors[0] / errors[1] < 2.4, errors  # first order


def test_q_and_minus_q_are_one_pose(model):
    _, _, runtime = model
    p, q = random_poses(runtime, 50, seed=4)
    for a, b in zip(runtime.pose_velocity(p, q), runtime.pose_velocity(p, -q)):
        assert np.array_equal(a, b)
    assert np.array_equal(runtime.potential(p, q), runtime.potential(p, -q))
    p1, q1 = runtime.step(p, q, 0.01)
    p2, q2 = runtime.step(p, -q, 0.01)
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_allclose(q2, -q1, atol=1e-15)
    for a, b in zip(runtime.pose_velocity(p[0], q[0]), runtime.pose_velocity(p[0], -q[0])):
        assert np.array_equal(a, b)


def test_rotations_near_pi_stay_finite(model):
    """θ = π − 1e-6 (‖g‖ = 2e6) and θ = π: finite, if large; a speed limit bounds them; monotone steps decrease V."""
    _, pose, runtime = model
    rng = np.random.default_rng(5)
    rel = axis_angle(rng.normal(size=(8, 3)), np.full(8, np.pi - 1e-6))
    rel[-1] = axis_angle([0.0, 0.0, 1.0], np.pi)  # exactly π: the chart's boundary, clipped but finite
    q = rotations.absolute(rel, runtime.goal_quaternion)
    p = runtime.goal_position + rng.uniform(-1, 1, (8, 3))
    v, omega = runtime.pose_velocity(p, q)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(omega)) and np.all(np.isfinite(runtime.potential(p, q)))
    for k in range(len(p)):
        assert all(np.all(np.isfinite(a)) for a in runtime.pose_velocity(p[k], q[k]))
    limited = runtime.with_max_speed(linear=0.5, angular=2.0)
    v_l, omega_l = limited.pose_velocity(p, q)
    assert np.all(np.linalg.norm(v_l, axis=1) <= 0.5 * (1 + 1e-12))
    assert np.all(np.linalg.norm(omega_l, axis=1) <= 2.0 * (1 + 1e-12))
    c = np.linalg.norm(v_l, axis=1) / np.linalg.norm(v, axis=1)  # one positive factor for both
    np.testing.assert_allclose(np.linalg.norm(omega_l, axis=1), c * np.linalg.norm(omega, axis=1), rtol=1e-9)
    for policy in (runtime, limited):
        p1, q1 = policy.step(p, q, 0.01, monotone=True)
        V0, V1 = runtime.potential(p, q), runtime.potential(p1, q1)
        moved = np.any(p1 != p, axis=1) | np.any(q1 != q, axis=1)
        assert np.all(V1[moved] < V0[moved]) and np.all(np.isfinite(runtime.to_chart(p1, q1)))
    # JAX: in float64 everywhere; in float32 (as fitted) up to π − 1e-6, while at π itself (‖g‖ = 1e12)
    # the far field's products overflow float32's range
    for cast, rows in ((_float64, slice(None)), (lambda x: x, slice(0, -1))):
        with jax.enable_x64(cast is _float64):
            v_j, omega_j = _velocity(cast(pose), p[rows], q[rows])
            assert np.all(np.isfinite(np.asarray(v_j))) and np.all(np.isfinite(np.asarray(omega_j)))


@pytest.mark.parametrize(
    "potential, weights, limit, monotone",
    [
        ("soft-l2", 0.2, None, False),  # explicit steps as they are
        # Far out too fast for explicit steps of 10 ms (up to ~75° per step at 170°, where plain steps
        # converge or not by the last bits of the weights): they need the speed limit.
        ("quadratic", 0.2, 2.0, False),
        ("quadratic", 0.3, 2.0, False),
        ("l2", 0.2, None, True),  # unit latent speed: explicit steps chatter about the goal, monotone ones do not
    ],
)
def test_rollouts_from_random_poses_converge_in_position_and_angle(potential, weights, limit, monotone):
    """40 starts in a ±1.5 box, orientations up to 170° from the goal (uniform axes); the runtime's batch rollout."""
    seed, n = 10 + POTENTIALS.index(potential), 40
    runtime = rt.RuntimePosePolicy(*_runtime_parts(pose_policy(potential, seed, weight_scale=weights)))
    runtime = runtime.with_max_speed(limit, limit)
    rng = np.random.default_rng(seed)
    rel = axis_angle(rng.normal(size=(n, 3)), rng.uniform(0.0, np.radians(170.0), n))
    q = rotations.absolute(rel, runtime.goal_quaternion)
    p = runtime.goal_position + rng.uniform(-1.5, 1.5, (n, 3))
    ps, qs = runtime.rollout(p, q, 0.01, until_goal=1e-3, until_angle=1e-3, max_steps=20_000, monotone=monotone)
    assert len(ps) < 20_001
    assert np.all(np.linalg.norm(ps[-1] - runtime.goal_position, axis=1) <= 1e-3)
    assert np.all(rotations.geodesic_angle(qs[-1], runtime.goal_quaternion) <= 1e-3)
    if monotone:
        V = runtime.potential(ps.reshape(-1, 3), qs.reshape(-1, 4)).reshape(len(ps), n)
        assert np.all(np.diff(V, axis=0) <= 0.0)
    # the single-state path (Python floats) follows the batch path
    ps, qs = runtime.rollout(p[:3], q[:3], 0.01, steps=30)
    p1, q1 = runtime.rollout(p[0], q[0], 0.01, steps=30)
    assert p1.shape == (31, 3) and q1.shape == (31, 4) and ps.shape == (31, 3, 3)
    np.testing.assert_allclose(p1, ps[:, 0], atol=1e-9)
    np.testing.assert_allclose(q1, qs[:, 0], atol=1e-9)


def _runtime_parts(pose: PosePolicy) -> tuple[rt.RuntimePolicy, np.ndarray, str]:
    """The runtime chart policy of ``pose`` (through its arrays, no file) and its goal quaternion."""
    structure, arrays = io.policy_arrays(pose.policy)
    header = {"model": structure, "format_version": 1}
    return rt.RuntimePolicy(header, arrays), np.asarray(pose.goal_quaternion), pose.quaternion_order


# -- JAX and the runtime ----------------------------------------------------------------------


def test_jax_and_the_runtime_agree_in_float64(model):
    path, _, runtime = model
    p, q = random_poses(runtime, 64, seed=6)
    p_near, q_near = random_poses(runtime, 8, seed=16, max_degrees=120.0)
    new_p = np.array([0.25, -0.125, 0.5])
    variants = {
        "as-loaded": lambda x: x,
        "with_goal": lambda x: x.with_goal(new_p, random_quats(np.random.default_rng(9), 1)[0]),
        # (each variant's static fields are a compile of its own: the rest are composed)
        "composed": lambda x: x.with_goal(new_p, preserve="field").with_speed(2.5).with_max_speed(1.0, 2.0),
    }
    loaded = io.load(path)
    with jax.enable_x64(True):
        for name, derive in variants.items():
            jax_pose, rt_pose = derive(_float64(loaded)), derive(runtime)
            v_j, omega_j, V_j = _evaluate(jax_pose, p, q)
            v_r, omega_r = rt_pose.pose_velocity(p, q)
            scale = 1.0 + np.abs(np.concatenate([v_r, omega_r])).max()
            assert np.abs(np.asarray(v_j) - v_r).max() <= 1e-9 * scale, name
            assert np.abs(np.asarray(omega_j) - omega_r).max() <= 1e-9 * scale, name
            np.testing.assert_allclose(np.asarray(V_j), rt_pose.potential(p, q), rtol=1e-9, err_msg=name)
            if name == "composed":
                continue
            # rollouts of 25 steps from 8 starts within 120°, steps of ~0.01 in the chart (not stiff)
            dt = 0.01 / np.abs(rt_pose.policy.velocity(rt_pose.to_chart(p_near, q_near))).max()
            ps_j, qs_j = jax_pose.rollout(p_near, q_near, dt, 25)
            ps_r, qs_r = rt_pose.rollout(p_near, q_near, dt, 25)
            np.testing.assert_allclose(np.asarray(ps_j), ps_r, atol=1e-9, err_msg=name)
            np.testing.assert_allclose(np.asarray(qs_j), qs_r, atol=1e-9, err_msg=name)
            np.testing.assert_allclose(rt_pose.goal_quaternion, np.asarray(jax_pose.goal_quaternion), atol=1e-15)
    for k in range(4):  # the runtime's single-state path (Python floats) against its batch path
        v1, omega1 = runtime.pose_velocity(p[k], q[k])
        v_b, omega_b = runtime.pose_velocity(p[k : k + 1], q[k : k + 1])
        assert_close(v1, v_b[0], 1e-10)
        assert_close(omega1, omega_b[0], 1e-10)
        p_s, q_s = runtime.step(p[k], q[k], 1e-3)
        p_b, q_b = runtime.step(p[k : k + 1], q[k : k + 1], 1e-3)
        assert_close(p_s, p_b[0], 1e-12)
        assert_close(q_s, q_b[0], 1e-12)


@jax.jit
def _velocity(pose: PosePolicy, p, q):
    return pose.pose_velocity(p, q)


@jax.jit
def _evaluate(pose: PosePolicy, p, q):
    """(v, ω, V) in one compiled call."""
    return *pose.pose_velocity(p, q), pose.potential(p, q)


def test_jax_float32_is_close_to_the_runtime(model):
    _, pose, runtime = model
    p, q = random_poses(runtime, 32, seed=7)
    v_j, omega_j, _ = _evaluate(pose, p, q)
    v_r, omega_r = runtime.pose_velocity(p, q)
    scale = np.abs(np.concatenate([v_r, omega_r])).max()
    assert np.abs(np.asarray(v_j) - v_r).max() < 1e-3 * scale
    assert np.abs(np.asarray(omega_j) - omega_r).max() < 1e-3 * scale


def test_with_goal_carries_every_motion_rigidly(model):
    """New goal (p*', q*'): the field at (p + p*' − p*, Δ ⊗ q), Δ = q*' ⊗ q*⁻¹, is (v, R(Δ) ω)."""
    _, _, runtime = model
    p, q = random_poses(runtime, 20, seed=8)
    new_p, new_q = np.array([2.0, -1.0, 0.5]), random_quats(np.random.default_rng(10), 1)[0]
    moved = runtime.with_goal(new_p, new_q)
    delta = rotations.quat_multiply(new_q, rotations.quat_conjugate(runtime.goal_quaternion))
    v, omega = runtime.pose_velocity(p, q)
    v2, omega2 = moved.pose_velocity(p - runtime.goal_position + new_p, rotations.quat_multiply(delta, q))
    np.testing.assert_allclose(v2, v, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(omega2, rotations.rotate(delta, omega), rtol=1e-9, atol=1e-12)
    assert moved.goal_quaternion.tolist() == new_q.tolist()  # a unit quaternion is kept as given
    assert not np.any(np.concatenate(moved.pose_velocity(new_p, new_q)))
    assert moved.with_goal().goal_position.tolist() == moved.goal_position.tolist()
    fast = runtime.with_speed(3.0)
    for a, b in zip(fast.pose_velocity(p, q), (v, omega)):
        np.testing.assert_allclose(a, 3.0 * b, rtol=1e-12, atol=1e-14)
    with pytest.raises(ConfigError, match="unit quaternion"):
        runtime.with_goal(q=[1.0, 0.1, 0.0, 0.0])


# -- the model file -------------------------------------------------------------------------------


def test_save_and_load_round_trip(model):
    path, pose, runtime = model
    loaded = sdsef.load(path)
    assert sdsef.PosePolicy is PosePolicy
    assert isinstance(loaded, PosePolicy) and isinstance(sdsef.load_pose(path), PosePolicy)
    assert loaded.goal_quaternion == pose.goal_quaternion and loaded.quaternion_order == "xyzw"
    assert jax.tree.structure(loaded) == jax.tree.structure(pose)
    for a, b in zip(jax.tree.leaves(loaded), jax.tree.leaves(pose)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    header = io.read_info(path)
    assert header["pose"] == {
        "chart": "asinh_gibbs",
        "goal_quaternion": list(pose.goal_quaternion),
        "quaternion_order": "xyzw",
    }
    assert runtime.goal_quaternion.tolist() == list(pose.goal_quaternion) and runtime.quaternion_order == "xyzw"
    again = path.parent / "again.sdsef"
    io.save(loaded, again)
    assert again.read_bytes() == path.read_bytes()
    # either loader gives a pose file's pose policy and a plain file's plain one; the strict ones refuse a plain one
    assert isinstance(rt.load(path), rt.RuntimePosePolicy) and rt.load(path).chart is pose.chart
    plain = path.parent / "plain.sdsef"
    io.save(pose.policy, plain)
    assert "pose" not in read_model_file(plain)[0] and not isinstance(io.load(plain), PosePolicy)
    assert type(rt.load(plain)) is rt.RuntimePolicy
    for loader in (io.load_pose, rt.load_pose):
        with pytest.raises(ModelFileError, match="not a pose model"):
            loader(plain)


def test_a_plain_header_has_only_the_keys_it_always_had(tmp_path):
    path = tmp_path / "plain.sdsef"
    io.save(pose_policy().policy, path)
    header, _ = read_model_file(path)
    assert set(header) == {
        "arrays",
        "config",
        "data",
        "extra",
        "format",
        "format_version",
        "model",
        "sdsef_version",
        "source",
    }


@pytest.fixture(scope="module")
def saved_pose(tmp_path_factory):
    path = tmp_path_factory.mktemp("hostile") / "pose.sdsef"
    io.save(pose_policy("l2", 3, n_layers=2, n_features=8), path)
    return read_model_file(path)


def _pose_changed(header, **changes):
    return {**header, "pose": {**header["pose"], **changes}}


def _refused_alike(path, *words) -> None:
    """Every loader (JAX, runtime plain and pose) raises the same one-line ModelFileError containing ``words``."""
    messages = []
    for loader in (io.load, rt.load, rt.load_pose):
        with pytest.raises(ModelFileError) as error:
            loader(path)
        messages.append(str(error.value))
    assert len(set(messages)) == 1, messages
    assert "\n" not in messages[0] and str(path) in messages[0]
    for w in words:
        assert w in messages[0], messages[0]


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(goal_quaternion=[1.0, 1e-4, 0.0, 0.0]), ["unit quaternion", "norm"]),
        (dict(goal_quaternion=[0.0, 0.0, 0.0, 0.0]), ["unit quaternion"]),
        (dict(goal_quaternion=[1.0, 0.0, 0.0]), ["pose.goal_quaternion must be a list of 4 numbers"]),
        (dict(goal_quaternion="1 0 0 0"), ["pose.goal_quaternion must be a list of 4 numbers"]),
        (dict(goal_quaternion=[True, 0, 0, 0]), ["must be a number"]),
        (dict(chart="rotvec"), ["unknown pose chart 'rotvec'"]),
        (dict(chart=1), ["unknown pose chart 1"]),
        (dict(quaternion_order="zyxw"), ["quaternion_order must be one of wxyz, xyzw"]),
        (dict(quaternion_order=None), ["quaternion_order"]),
        (dict(frame="body"), ["unknown key 'frame'"]),
    ],
)
def test_hostile_pose_records_are_refused_in_one_line(tmp_path, saved_pose, change, words):
    header, arrays = saved_pose
    path = tmp_path / "bad.sdsef"
    write_model_file(path, _pose_changed(header, **change), arrays)
    _refused_alike(path, *words)


def test_a_pose_record_needs_its_keys_a_6d_model_and_a_goal_at_g_0(tmp_path, saved_pose):
    header, arrays = saved_pose
    path = tmp_path / "bad.sdsef"
    pose = dict(header["pose"])
    del pose["chart"]
    write_model_file(path, {**header, "pose": pose}, arrays)
    _refused_alike(path, "lacks 'chart'")
    write_model_file(path, {**header, "pose": ["gibbs"]}, arrays)
    _refused_alike(path, "'pose' must be a JSON object")
    shifted = {**arrays, "goal": arrays["goal"] + np.array([0, 0, 0, 0.1, 0, 0])}
    write_model_file(path, header, shifted)
    _refused_alike(path, "orientation part g = 0")
    plain3 = tmp_path / "plain3.sdsef"
    io.save(random_policy(3, ModelConfig(n_layers=2, n_features=8)), plain3)
    header3, arrays3 = read_model_file(plain3)
    write_model_file(path, {**header3, "pose": header["pose"]}, arrays3)
    _refused_alike(path, "a pose model has n_dim 6", "got 3")


def test_pose_policies_refuse_bad_parts(tmp_path):
    pose = pose_policy(n_layers=2, n_features=8)
    policy = pose.policy
    # a model file stores the learned field: no speed factor or limit
    with pytest.raises(ConfigError, match="speed limits"):
        io.save(pose.with_max_speed(angular=1.0), tmp_path / "m.sdsef")
    with pytest.raises(ConfigError, match="speed factor"):
        io.save(pose.with_speed(2.0), tmp_path / "m.sdsef")
    with pytest.raises(ConfigError, match="the linear speed limit"):
        pose.with_max_speed(linear=0.0)
    assert not (tmp_path / "m.sdsef").exists()
    with pytest.raises(ConfigError, match="6-D"):
        PosePolicy.from_policy(random_policy(3, ModelConfig(n_layers=2, n_features=8)), [1, 0, 0, 0])
    with pytest.raises(ConfigError, match="orientation part g = 0"):
        PosePolicy.from_policy(policy.with_goal(policy.goal.at[4].set(0.01)), [1, 0, 0, 0])
    snapped = PosePolicy.from_policy(policy.with_goal(policy.goal.at[4].set(1e-7)), [1, 0, 0, 0])
    assert np.asarray(snapped.policy.goal[3:]).tolist() == [0.0, 0.0, 0.0]
    for q in ([1.0, 0.1, 0, 0], [0, 0, 0, 0], [1, 0, 0], [np.nan, 0, 0, 1], "wxyz"):
        with pytest.raises(ConfigError):
            PosePolicy.from_policy(policy, q)
    assert PosePolicy.from_policy(policy, [2e-4 + 1, 0, 0, 0]).goal_quaternion == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="unit norm"):
        PosePolicy(policy=policy, goal_quaternion=(1.0, 0.001, 0.0, 0.0))
    with pytest.raises(ConfigError, match="quaternion_order"):
        PosePolicy.from_policy(policy, [1, 0, 0, 0], quaternion_order="zyx")
    chart, goal_q, _ = _runtime_parts(pose)
    with pytest.raises(ConfigError, match="orientation part g = 0"):
        rt.RuntimePosePolicy(chart.with_goal(chart.goal + np.array([0, 0, 0, 0, 0.01, 0])), goal_q)
    runtime = rt.RuntimePosePolicy(chart.with_goal(chart.goal + np.array([0, 0, 0, 0, 1e-7, 0])), goal_q)
    assert runtime.policy.goal[3:].tolist() == [0.0, 0.0, 0.0]
    for p, q, words in (
        ([0, 0, np.nan], goal_q, "not finite"),
        ([0, 0, 0], goal_q * 1.01, "unit norm"),
        ([0, 0, 0], goal_q[:3], "expected a pose"),
        (np.zeros((2, 3)), np.stack([goal_q, 2 * goal_q]), "quaternion 1 of the batch"),
    ):
        with pytest.raises(ValueError, match=words):
            runtime.pose_velocity(p, q)
    with pytest.raises(ConfigError, match="steps"):
        runtime.rollout([0, 0, 0], goal_q, 0.01)


def test_the_runtime_package_stays_free_of_jax():
    import subprocess
    import sys

    code = "import sys, sdsef.runtime as rt; rt.RuntimePosePolicy; print(any(m.startswith('jax') for m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
