"""sdsef.sim: the controller's arithmetic, the Panda world, and the closed loop with a known policy (no fit)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pybullet", reason="sdsef.sim needs the sim extra (pip install -e '.[sim]')")

from sdsef.core.errors import SdsefError
from sdsef.sim import (
    SCENARIOS,
    JointLimits,
    LoopConfig,
    PandaWorld,
    SimConfig,
    TaskSpaceController,
    moved_goal,
    obstacle,
    push,
    reproduce,
)
from sdsef.sim.controller import damped_pseudoinverse, limit_factor
from sdsef.sim.demos import reach_demos
from sdsef.sim.world import READY

LIMITS = JointLimits(lower=np.full(7, -2.0), upper=np.full(7, 2.0), velocity=np.full(7, 2.0))


class LinearPolicy:
    """ẋ = −k (x − g), clamped to ``vmax``: a field whose own rollout is known, for the loop's tests."""

    def __init__(self, goal, k: float = 1.5, vmax: float = 0.3):
        self.goal, self.k, self.vmax = np.asarray(goal, float), k, vmax

    def velocity(self, x) -> np.ndarray:
        v = -self.k * (np.asarray(x) - self.goal)
        n = np.linalg.norm(v)
        return v if n <= self.vmax else v * (self.vmax / n)

    def with_goal(self, goal) -> LinearPolicy:
        return LinearPolicy(goal, self.k, self.vmax)


@pytest.fixture(scope="module")
def world():
    with PandaWorld() as w:
        yield w


# -- the controller (numpy only) -----------------------------------------------------


def test_importing_the_core_and_the_cli_does_not_import_pybullet():
    code = "import sys, sdsef, sdsef.runtime, sdsef.cli.app; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


@pytest.mark.parametrize("seed", range(5))
def test_away_from_singularities_the_end_effector_gets_exactly_the_commanded_velocity(seed):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(3, 7))
    assert np.linalg.svd(J, compute_uv=False)[-1] > 0.04  # no damping here
    q, v = rng.uniform(-0.5, 0.5, 7), rng.normal(size=3) * 0.01
    controller = TaskSpaceController(LIMITS, rest=np.zeros(7), null_gain=2.0)
    qdot = controller.unscaled(J, q, v)
    np.testing.assert_allclose(J @ qdot, v, rtol=1e-10, atol=1e-14)  # the null-space pull moves no end effector
    assert np.linalg.norm(qdot - np.linalg.pinv(J) @ v) > 1e-3  # ... but it does move the joints


def test_damping_acts_only_near_a_singularity():
    J = np.diag([1.0, 1.0, 1e-4]) @ np.eye(3, 7)  # the third direction is nearly lost
    pinv = damped_pseudoinverse(J, epsilon=0.04, max_damping=0.04)
    assert np.abs(pinv).max() < 1.0 / 0.04  # bounded, where the plain inverse gives 1e4
    np.testing.assert_allclose(damped_pseudoinverse(np.eye(3, 7), 0.04, 0.04), np.eye(3, 7).T, atol=1e-15)


def test_the_limit_factor_keeps_the_direction_and_every_limit():
    controller = TaskSpaceController(LIMITS, rest=np.zeros(7), null_gain=0.0)
    J = np.eye(3, 7)
    q = np.zeros(7)
    q[1] = 2.0 - 0.05 - 0.01  # joint 1 is 1 cm-rad from its limit less the margin
    cmd = controller.command(J, q, np.array([3.0, 0.5, 0.0]), dt=1e-3)  # joint 0 above its speed limit
    unscaled = controller.unscaled(J, q, np.array([3.0, 0.5, 0.0]))
    assert 0.0 < cmd.scale < 1.0
    np.testing.assert_allclose(cmd.qdot, cmd.scale * unscaled)  # one factor: the direction kept
    # joint 1 may close 20/s x 0.01 = 0.2 rad/s of its room: that binds before joint 0's 1.8 rad/s
    assert cmd.scale == pytest.approx(0.2 / 0.5)
    assert np.all(np.abs(cmd.qdot) <= 0.9 * LIMITS.velocity + 1e-12)


def test_a_joint_at_its_limit_stops_the_motion_into_it_but_not_out_of_it():
    q = np.zeros(7)
    q[2] = 2.0 - 0.05
    into, out_of = np.zeros(7), np.zeros(7)
    into[2], out_of[2] = 0.3, -0.3
    kw = dict(dt=1e-3, margin=0.05, gain=20.0, speed_fraction=0.9)
    assert limit_factor(q, into, LIMITS, **kw) == 0.0
    assert limit_factor(q, out_of, LIMITS, **kw) == 1.0


# -- the world -------------------------------------------------------------------------


def test_limits_come_from_the_urdf(world):
    assert world.limits.upper[3] == pytest.approx(0.0)  # the elbow only bends one way
    assert world.limits.velocity[0] == pytest.approx(2.175) and world.limits.velocity[6] == pytest.approx(2.61)
    assert np.all(world.limits.margins(READY) > 0.1)


def test_jacobian_matches_finite_differences(world):
    q = READY + np.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.2, 0.0])
    world.reset(q)
    J = world.jacobian(q)
    h, numeric = 1e-3, np.empty((3, 7))  # PyBullet reports link positions in float32: no tiny steps
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        world.reset(q + dq)
        plus = world.end_effector()
        world.reset(q - dq)
        numeric[:, j] = (plus - world.end_effector()) / (2 * h)
    np.testing.assert_allclose(J, numeric, atol=5e-5)  # float32 positions over 2h: ~2e-5


def test_ik_start_puts_the_end_effector_there_and_refuses_what_is_out_of_reach(world):
    target = np.array([0.45, -0.3, 0.35])
    q = world.solve_ik(target)
    world.reset(q)
    assert np.linalg.norm(world.end_effector() - target) < 1e-4
    assert np.all(world.limits.margins(q) > 0)
    with pytest.raises(SdsefError, match=r"out of the Panda's reach .*--base"):
        world.solve_ik([1.5, 0.0, 0.3])


def test_arm_clearance_measures_the_links_against_a_sphere_the_arm_does_not_collide_with():
    with PandaWorld() as w:
        assert not w.has_obstacles and w.arm_clearance() == 1.0  # nothing within 1 m
        hand = w.end_effector()
        w.add_sphere(hand + [0.0, 0.0, -0.20], 0.05)  # 15 cm below the fingertips' midpoint
        free = w.arm_clearance()
        assert 0.05 < free < 0.15  # the fingertips reach a little below the grasp point
        w.add_sphere(hand, 0.03)  # around the grasp point: the fingers are inside it
        assert w.arm_clearance() < 0.0
        w.command(np.zeros(7))
        before = w.joint_positions()
        for _ in range(50):
            w.step()
        np.testing.assert_allclose(w.joint_positions(), before, atol=1e-4)  # no contact force pushed the arm


def test_base_position_shifts_the_robot_in_the_demonstrations_frame():
    with PandaWorld(base_position=(1.0, 2.0, 0.0)) as moved, PandaWorld() as home:
        np.testing.assert_allclose(moved.end_effector(), home.end_effector() + [1.0, 2.0, 0.0], atol=1e-9)


# -- the loop with a known policy (no fit: a linear field) ------------------------------

FAST = SimConfig(frames=0, loop=LoopConfig(duration=6.0))


def demos():
    return list(reach_demos(2, samples=50))


@pytest.mark.slow  # seconds of simulated motion each
def test_reproduce_converges_on_the_policys_own_path():
    policy = LinearPolicy(demos()[0][-1])
    result = reproduce(policy, demos(), FAST)
    assert len(result.reports) == 2 and not result.misses()
    for r, trace in zip(result.reports, result.traces):
        assert r.final_error <= 0.005 and r.time_to_goal is not None
        assert r.path_deviation < 0.001  # converged motor constraints: the start's transient, ~0.4 mm here
        assert r.min_joint_margin > 0.0 and r.max_speed_fraction <= 0.9 + 1e-12
        # the rollout is the policy's: a straight line from the start to the goal
        line = policy.goal - trace.x[0]
        off = trace.reference - trace.x[0]
        np.testing.assert_allclose(np.cross(off, line), 0.0, atol=1e-12)


@pytest.mark.slow  # seconds of simulated motion each
def test_a_10_cm_push_moves_the_hand_10_cm_and_it_converges_again():
    policy = LinearPolicy(demos()[0][-1])
    result = push(policy, demos(), FAST)
    for r, trace in zip(result.reports, result.traces):
        k = trace.restarts[1]  # the push's tick: the rollout restarts there
        jump = np.linalg.norm(trace.x[k] - trace.x[k - 1])
        assert jump == pytest.approx(0.10, abs=0.002)  # 10 cm, less one tick of motion
        assert abs(trace.x[k] - trace.x[k - 1])[2] < 0.002  # horizontal
        assert r.final_error <= 0.005 and r.path_deviation < 0.01 and r.min_joint_margin > 0.0


@pytest.mark.slow  # seconds of simulated motion each
def test_an_external_force_deflects_the_arm_and_it_converges_again():
    policy = LinearPolicy(demos()[0][-1])
    strong = SimConfig(frames=0, loop=LoopConfig(duration=6.0), push_force=200.0, push_duration=0.1)
    result = push(policy, demos()[:1], strong)
    r, trace = result.reports[0], result.traces[0]
    assert (~trace.compared).sum() == 100  # 0.1 s at 1 kHz is not compared with the rollout
    k = trace.restarts[1]  # where the force ended: the rollout restarts from the deflected arm
    assert np.linalg.norm(trace.x[k] - trace.reference[k - 1]) > 0.01  # 200 N for 0.1 s was felt
    assert r.final_error <= 0.005 and r.min_joint_margin > 0.0


@pytest.mark.slow  # seconds of simulated motion each
def test_a_goal_moved_mid_motion_is_reached():
    goal = demos()[0][-1]
    policy = LinearPolicy(goal)
    result = moved_goal(policy, demos()[:1], FAST)
    trace = result.traces[0]
    moved = result.goals[1]
    assert np.linalg.norm(moved - goal) == pytest.approx(0.10)
    assert np.linalg.norm(trace.x[-1] - moved) <= 0.005
    assert len(trace.switches) == 2 and result.reports[0].path_deviation < 0.001


def test_an_unreachable_start_is_refused_by_name():
    far = [np.array([[1.6, 0.0, 0.3], [0.45, 0.0, 0.4]])]
    with pytest.raises(SdsefError, match=r"\[1\.6, 0\.0, 0\.3\] m is out of the Panda's reach"):
        reproduce(LinearPolicy(far[0][-1]), far, FAST)


def test_the_cli_offers_every_scenario():
    from sdsef.cli.sim import SCENARIO_NAMES  # kept apart so that `sdsef --help` never imports PyBullet

    assert SCENARIO_NAMES == tuple(SCENARIOS)


def test_the_obstacle_scenario_refuses_a_policy_that_cannot_avoid_obstacles():
    with pytest.raises(SdsefError, match=r"needs a policy with with_obstacles; LinearPolicy has none"):
        obstacle(LinearPolicy(demos()[0][-1]), demos(), FAST)


def test_a_policy_that_is_not_3_d_is_refused():
    with pytest.raises(SdsefError, match="3-D end-effector positions; the policy has 2"):
        reproduce(LinearPolicy([0.45, 0.1]), demos(), FAST)
    flat = [d[:, :2] for d in demos()]
    with pytest.raises(SdsefError, match="the demos have 2 axes"):
        reproduce(LinearPolicy([0.45, 0.1, 0.3]), flat, FAST)


@pytest.mark.slow  # a few seconds of simulated motion
def test_the_gif_holds_the_filmstrips_frames_at_their_simulated_times(tmp_path):
    import io

    from PIL import Image

    from sdsef.sim.figures import gif_bytes, save_figures

    one = demos()[:1]
    result = reproduce(LinearPolicy(one[0][-1]), one, SimConfig(frames=4, loop=LoopConfig(duration=6.0)))
    frames = result.traces[0].frames
    assert len(frames) == 4
    gif = Image.open(io.BytesIO(gif_bytes(result)))
    assert gif.n_frames == 4 and gif.size == frames[0][1].shape[1::-1]
    shown = []
    for k in range(gif.n_frames):
        gif.seek(k)
        shown.append(gif.info["duration"])
    gaps = np.diff([t for t, _ in frames]) * 1000
    np.testing.assert_allclose(shown[:-1], gaps, atol=10)  # GIF delays are kept in 10 ms units
    written = save_figures(result, one, tmp_path / "reproduce", gif=True)
    assert str(tmp_path / "reproduce.gif") in written and (tmp_path / "reproduce.gif").read_bytes()[:6] == b"GIF89a"
    result.traces[0].frames = frames[:1]
    with pytest.raises(ValueError, match="recorded 1 frame"):
        gif_bytes(result)


# -- configuration: every number finite and within its cap ----------------------------

INF, NAN = float("inf"), float("nan")


@pytest.mark.parametrize(
    "bad",
    [
        dict(push_force=INF),
        dict(push_force=NAN),
        dict(push_force=-10.0),
        dict(push_force=1e6),
        dict(push_distance=NAN),
        dict(push_distance=0.0),
        dict(push_duration=1e9),
        dict(outside_margin=-0.1),
        dict(outside_margin=INF),
        dict(obstacle_size=NAN),
        dict(obstacle_size=5.0),
        dict(frames=-1),
        dict(frames=10**6),
        dict(frames=2.5),
        dict(base_position=(0.0, 0.0, INF)),
        dict(base_position=(1e6, 0.0, 0.0)),
        dict(goal_shift=(NAN, 0.0, 0.0)),
        dict(loop=LoopConfig(control_dt=2e-5)),  # 10^6 ticks of 20 s, but a run may stretch to 90 s
    ],
    ids=lambda bad: next(iter(bad)) + "=" + str(next(iter(bad.values())))[:20],
)
def test_sim_config_refuses_what_is_not_finite_or_over_its_cap(bad):
    from sdsef.core.errors import ConfigError

    with pytest.raises(ConfigError) as e:
        SimConfig(**bad)
    assert "\n" not in str(e.value) and (next(iter(bad)) in str(e.value) or "ticks" in str(e.value))


@pytest.mark.parametrize(
    "bad", [dict(duration=1e7), dict(duration=INF), dict(control_dt=NAN), dict(physics_substeps=10**6)]
)
def test_loop_config_caps_the_run(bad):
    from sdsef.core.errors import ConfigError

    with pytest.raises(ConfigError):
        LoopConfig(**bad)


def test_importing_the_simulation_prints_nothing():
    # PyBullet's C module prints its build time on stderr: beside a command's one-line error.
    res = subprocess.run([sys.executable, "-c", "import sdsef.sim"], capture_output=True, text=True, check=True)
    assert res.stderr == "" and res.stdout == ""
