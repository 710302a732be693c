"""Pose demonstrations (issue 15, docs/design/pose.md "Data"): loading, checks, the goal orientation, the chart demos; grouped normalisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from helpers import robottasks_file
from sdsef.core import posechart, rotations
from sdsef.core.errors import ConfigError, DataError
from sdsef.core.normalization import Normalizer
from sdsef.data import (
    ORIENTATION_GOAL_TOLERANCE_DEG,
    Demonstrations,
    PoseDemonstrations,
    chart_demos,
    load_demos,
    load_pose_demos,
    pose_demos_from_arrays,
)
from sdsef.training import FitConfig, initial_policy

GOAL = rotations.quat_normalize(np.array([0.8, 0.2, -0.5, 0.25]))


def axis_angle(axis, degrees: float) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation by ``degrees`` about ``axis``."""
    n = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    half = np.radians(degrees) / 2.0
    return np.concatenate([[np.cos(half)], np.sin(half) * n])


def pose_arrays(end_angles=(0.0, 0.0, 0.0), length: int = 100, seed: int = 0) -> list[np.ndarray]:
    """Demos ``[length, 7]`` (x, y, z, w, qx, qy, qz): curved paths to one point, turning from ~60° off to
    ``GOAL ⊗ axis_angle(random axis, end_angles[i])``."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, length)[:, None]
    out = []
    for angle in end_angles:
        start = rng.uniform(-20.0, 20.0, 3)
        p = np.array([5.0, -3.0, 10.0]) + start * (1.0 - s) ** 2 + rng.uniform(-3, 3, 3) * np.sin(np.pi * s)
        end = rotations.absolute(axis_angle(rng.normal(size=3), angle), GOAL)
        g = (1.0 - s) ** 2 * rng.uniform(-0.6, 0.6, 3) + 0.1 * np.sin(np.pi * s) * rng.normal(size=3)
        q = rotations.absolute(rotations.quat_from_gibbs(g), end)
        out.append(np.concatenate([p, q], axis=1))
    return out


def assert_same_poses(a: PoseDemonstrations, b: PoseDemonstrations) -> None:
    assert a.n_demos == b.n_demos and a.dt == b.dt and a.name == b.name
    for x, y in zip(a.positions + a.quaternions, b.positions + b.quaternions):
        assert np.array_equal(x, y)
    assert np.array_equal(a.goal_quaternion, b.goal_quaternion)


def ramp(length: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, length)[:, None]
    return s**2 * (3.0 - 2.0 * s)


# -- unit norm, order, signs ---------------------------------------------------------------


def test_a_non_unit_quaternion_is_named_by_demo_and_sample():
    arrays = pose_arrays((0.0, 0.0, 0.0, 0.0))
    arrays[3][17, 3:] *= 0.9731
    with pytest.raises(DataError) as info:
        pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01, name="pouring.npy")
    assert str(info.value) == (
        "pouring.npy: demo 3: quaternion at sample 17 has norm 0.9731; expected unit quaternions (tolerance 1e-3)"
    )


def test_a_non_unit_quaternion_in_a_file_is_named_with_the_file(tmp_path: Path):
    arr = np.stack(pose_arrays((0.0, 0.0)))
    arr[1, 5, 3:] *= 1.01
    np.save(tmp_path / "pouring.npy", arr)
    with pytest.raises(DataError, match=r"^pouring\.npy: demo 1: quaternion at sample 5 has norm 1\.0100; "):
        load_pose_demos(tmp_path / "pouring.npy", quat="wxyz", dt=0.01)


def test_non_finite_values_are_named_by_demo_and_sample():
    arrays = pose_arrays()
    arrays[2][9, 5] = np.nan
    with pytest.raises(DataError, match=r"^x: demo 2: non-finite value \(NaN or inf\) at sample 9, column 5$"):
        pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01, name="x")


def test_quaternions_within_the_tolerance_are_accepted_and_normalised():
    arrays = pose_arrays()
    exact = pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01)
    scaled = [a.copy() for a in arrays]
    factors = 1.0 + np.random.default_rng(1).uniform(-9e-4, 9e-4, (len(arrays), len(arrays[0]), 1))
    for a, f in zip(scaled, factors):
        a[:, 3:] *= f
    loose = pose_demos_from_arrays(scaled, quat="wxyz", dt=0.01)
    for q, q0 in zip(loose.quaternions, exact.quaternions):
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-15)
        np.testing.assert_allclose(q, q0, rtol=0, atol=1e-15)


def test_xyzw_and_wxyz_of_the_same_rotations_give_identical_demos():
    arrays = pose_arrays()
    as_xyzw = [np.concatenate([a[:, :3], rotations.from_wxyz(a[:, 3:], "xyzw")], axis=1) for a in arrays]
    assert_same_poses(
        pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01), pose_demos_from_arrays(as_xyzw, quat="xyzw", dt=0.01)
    )
    # Read the wrong way round, the same numbers are other rotations.
    wrong = pose_demos_from_arrays(as_xyzw, quat="wxyz", dt=0.01, orientation_tolerance_deg=180.0)
    assert not np.allclose(wrong.quaternions[0], pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01).quaternions[0])


def test_the_quaternion_order_is_required_and_checked(tmp_path: Path):
    with pytest.raises(TypeError):
        pose_demos_from_arrays(pose_arrays(), dt=0.01)  # type: ignore[call-arg]
    with pytest.raises(ConfigError, match=r"quat must be 'wxyz' or 'xyzw'"):
        pose_demos_from_arrays(pose_arrays(), quat="xyz", dt=0.01)  # type: ignore[arg-type]
    with pytest.raises(DataError, match=r"LASA shapes are 2-D positions"):
        load_pose_demos("lasa:Angle", quat="wxyz")


def test_a_sign_flip_mid_recording_loads_like_the_unflipped_demo(tmp_path: Path):
    arrays = pose_arrays()
    flipped = [a.copy() for a in arrays]
    flipped[1][40:61, 3:] *= -1.0  # samples 40..60
    flipped[2][:, 3:] *= -1.0  # a whole demo on the other hemisphere
    plain = pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01)
    assert not np.array_equal(flipped[1], arrays[1])
    assert_same_poses(plain, pose_demos_from_arrays(flipped, quat="wxyz", dt=0.01))
    # From a file too, and through resampling (time stamps not uniform): continuity comes first.
    t = np.cumsum(np.random.default_rng(2).uniform(0.008, 0.012, (3, len(arrays[0]))), axis=1)
    np.savez(tmp_path / "a.npz", positions=np.stack(arrays), time=t)
    np.savez(tmp_path / "b.npz", positions=np.stack(flipped), time=t)
    a = load_pose_demos(tmp_path / "a.npz", quat="wxyz", dt=0.01)
    b = load_pose_demos(tmp_path / "b.npz", quat="wxyz", dt=0.01)
    for qa, qb in zip(a.quaternions, b.quaternions):
        assert np.array_equal(qa, qb)
        np.testing.assert_allclose(np.linalg.norm(qa, axis=1), 1.0, atol=1e-15)
        assert np.all(np.sum(qa[1:] * qa[:-1], axis=1) > 0.99)  # continuous


def test_quaternions_are_continuous_and_end_on_the_goal_hemisphere():
    arrays = pose_arrays()
    arrays[0][:, 3:] *= -1.0
    demos = pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01)
    goal = demos.goal_quaternion
    assert goal[0] >= 0.0
    for q in demos.quaternions:
        assert np.dot(q[-1], goal) > 0.0
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0.0)
    # Constructed directly, not loaded: the same canonical form.
    quats = [a[:, 3:].copy() for a in arrays]
    quats[1][30:50] *= -1.0
    direct = PoseDemonstrations(tuple(a[:, :3] for a in arrays), tuple(quats), dt=0.01)
    assert_same_poses(direct, demos)


# -- the goal orientation ----------------------------------------------------------------


def test_the_goal_is_markleys_mean_and_the_mean_final_position():
    demos = pose_demos_from_arrays(pose_arrays((5.0, 8.0, 3.0)), quat="wxyz", dt=0.01)
    ends = np.stack([q[-1] for q in demos.quaternions])
    assert np.array_equal(demos.goal_quaternion, rotations.markley_mean(ends))
    assert np.array_equal(demos.goal_position, np.mean([p[-1] for p in demos.positions], axis=0))
    assert np.degrees(rotations.geodesic_angle(demos.goal_quaternion, GOAL)) < 8.0
    assert demos.n_demos == 3 and demos.lengths == (100, 100, 100)


def test_demos_ending_30_degrees_off_are_refused_in_one_line():
    # Eight demos end at the goal, one 30° away: it lies ~27° from their mean.
    angles = (0.0,) * 8 + (30.0,)
    with pytest.raises(DataError) as info:
        pose_demos_from_arrays(pose_arrays(angles), quat="wxyz", dt=0.01, name="skill")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("skill: demo 8: final orientation lies 2")
    assert "more than the tolerance of 25°" in message
    assert ORIENTATION_GOAL_TOLERANCE_DEG == 25.0
    # A wider tolerance lets them through.
    pose_demos_from_arrays(pose_arrays(angles), quat="wxyz", dt=0.01, orientation_tolerance_deg=40.0)
    with pytest.raises(ConfigError, match="orientation_tolerance_deg"):
        pose_demos_from_arrays(pose_arrays(), quat="wxyz", dt=0.01, orientation_tolerance_deg=0.0)


def test_demos_ending_10_degrees_off_are_blended_onto_the_goal():
    arrays = pose_arrays((0.0,) * 8 + (10.0,))
    demos = pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01, name="skill", units="cm")
    chart = chart_demos(demos)
    goal_q = demos.goal_quaternion
    assert chart.n_dim == 6 and chart.axis_groups == ((3, 4, 5),)
    assert chart.units == "cm | Gibbs" and chart.name == "skill" and chart.dt == 0.01
    for z, p, q in zip(chart.trajectories, demos.positions, demos.quaternions):
        assert np.array_equal(z[-1, 3:], np.zeros(3))  # exactly at g = 0
        assert np.array_equal(z[0], posechart.to_chart(p[0], q[0], goal_q))  # the start as recorded
    assert all(np.array_equal(z[-1], chart.trajectories[0][-1]) for z in chart.trajectories)  # one common end
    assert np.array_equal(chart.goal[3:], np.zeros(3))
    np.testing.assert_allclose(chart.goal[:3], demos.goal_position, rtol=0, atol=1e-12)
    # The ramp is smooth: no chart step is much longer than the recorded ones.
    for z, p, q in zip(chart.trajectories, demos.positions, demos.quaternions):
        g = posechart.to_chart(p, q, goal_q)[:, 3:]
        assert (
            np.max(np.linalg.norm(np.diff(z[:, 3:], axis=0), axis=1))
            < np.max(np.linalg.norm(np.diff(g, axis=0), axis=1)) + 1.5 * np.linalg.norm(g[-1]) / (len(g) - 1) * 1.01
        )


def test_chart_demos_round_trip_to_the_poses_apart_from_the_ramp():
    arrays = pose_arrays((4.0, 0.0, 9.0, 6.0))
    arrays[1][:, :3] += np.linspace(0.0, 0.3, len(arrays[1]))[:, None]  # positions that end apart too
    demos = pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01)
    goal_q, goal_p = demos.goal_quaternion, demos.goal_position
    for z, p, q in zip(chart_demos(demos).trajectories, demos.positions, demos.quaternions):
        g_end = posechart.to_chart(p[-1], q[-1], goal_q)[3:]
        unblended = z.copy()
        unblended[:, 3:] += ramp(len(z)) * g_end
        unblended[:, :3] -= ramp(len(z)) * (goal_p - p[-1])
        p_back, q_back = posechart.from_chart(unblended, goal_q)
        np.testing.assert_allclose(p_back, p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(rotations.onto_hemisphere(q_back, q), q, rtol=0, atol=1e-9)
    # Demos that share their final pose are not blended: the chart maps straight back.
    shared = pose_demos_from_arrays(pose_arrays((0.0, 0.0)), quat="wxyz", dt=0.01)
    for i, z in enumerate(chart_demos(shared).trajectories):
        p_back, q_back = posechart.from_chart(z, shared.goal_quaternion)
        np.testing.assert_allclose(p_back, shared.positions[i], rtol=0, atol=1e-9)
        np.testing.assert_allclose(
            rotations.onto_hemisphere(q_back, shared.quaternions[i]), shared.quaternions[i], atol=1e-9
        )


def test_samples_near_180_degrees_from_the_goal_are_refused_by_the_chart():
    arrays = pose_arrays()
    turn = rotations.absolute(axis_angle([0.0, 0.0, 1.0], 179.0), GOAL)
    arrays[0][10, 3:] = turn  # a spike, continuous or not: it lies 179° off
    demos = pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01)
    with pytest.raises(DataError, match=r"demo 0: sample 10 lies 17\d\.\d° from the goal orientation"):
        chart_demos(demos)


# -- files ---------------------------------------------------------------------------------


def test_csv_with_time_demo_and_extra_columns_via_columns(tmp_path: Path):
    arrays = pose_arrays()
    lines = ["demo,t,x,y,z,qx,qy,qz,qw,gripper"]
    for i, a in enumerate(arrays):
        xyzw = rotations.from_wxyz(a[:, 3:], "xyzw")
        for k, (p, q) in enumerate(zip(a[:, :3], xyzw)):
            lines.append(",".join([str(i), repr(0.01 * k)] + [repr(float(v)) for v in (*p, *q)] + ["1"]))
    (tmp_path / "poses.csv").write_text("\n".join(lines) + "\n")
    demos = load_pose_demos(tmp_path / "poses.csv", quat="xyzw", columns="0:7", units="m")
    assert_same_poses(demos, pose_demos_from_arrays(arrays, quat="wxyz", dt=demos.dt, name="poses.csv"))
    assert demos.units == "m"
    with pytest.raises(DataError, match=r"^poses\.csv: demo 0: has 8 columns; a pose sample is 7: .*--columns"):
        load_pose_demos(tmp_path / "poses.csv", quat="xyzw")


def test_the_position_goal_check_ignores_the_quaternion_columns(tmp_path: Path):
    # Positions in metres (range ~0.5): the quaternion ends differ by more than 5 % of it,
    # which the position check must not see; positions ending far apart are still refused.
    arrays = pose_arrays((0.0, 10.0, 20.0))
    for a in arrays:
        a[:, :3] *= 0.01
    np.save(tmp_path / "m.npy", np.stack(arrays))
    assert load_pose_demos(tmp_path / "m.npy", quat="wxyz", dt=0.01).n_demos == 3
    arrays[2][:, :3] += np.linspace(0.0, 0.2, len(arrays[2]))[:, None]
    with pytest.raises(DataError, match=r"demo 2: ends .* from the mean final point"):
        pose_demos_from_arrays(arrays, quat="wxyz", dt=0.01)
    with pytest.raises(DataError, match=r"LASA shapes are 2-D positions only"):
        load_demos("lasa:Angle", hook=object())  # type: ignore[arg-type]


@pytest.mark.parametrize("task", ["openbox", "bottle2shelf", "pouring", "scoop"])
def test_robottasks_load_as_wxyz_and_give_6d_chart_demos(task: str):
    path = robottasks_file(task)
    demos = load_pose_demos(path, quat="wxyz", dt=0.01, units="cm")
    assert demos.n_demos == 9 and demos.lengths == (1000,) * 9
    positions = load_demos(path, dt=0.01, columns="0:3")
    for p, p0 in zip(demos.positions, positions.trajectories):
        assert np.array_equal(p, p0)
    spread = np.degrees(demos.final_angles()).max()
    assert 6.6 < spread < 13.2
    chart = chart_demos(demos)
    assert chart.n_dim == 6 and chart.units == "cm | Gibbs" and chart.dt == 0.01
    # The recorded demos share their final position exactly: the chart demos keep it, g = 0 exactly.
    for z, p in zip(chart.trajectories, demos.positions):
        assert np.array_equal(z[-1], np.concatenate([p[-1], np.zeros(3)]))
    assert np.array_equal(chart.goal, np.concatenate([demos.goal_position, np.zeros(3)]))
    policy = initial_policy(chart, FitConfig(progress=False))
    scale = np.asarray(policy.normalizer.scale)
    assert scale[3] == scale[4] == scale[5]


# -- grouped normalisation ---------------------------------------------------------------


def test_an_axis_with_a_tiny_span_is_not_blown_up_when_grouped():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-1, 4, 200), rng.uniform(2.0, 2.001, 200), rng.uniform(0, 10, 200)])
    lo, hi = points.min(axis=0), points.max(axis=0)
    alone = Normalizer.fit(points).normalize(points)
    np.testing.assert_allclose([alone.min(axis=0), alone.max(axis=0)], [[-0.5] * 3, [0.5] * 3], atol=1e-12)
    grouped = Normalizer.fit(points, groups=((1, 2),))
    x = grouped.normalize(points)
    assert grouped.scale[1] == grouped.scale[2] == 1.0 / (hi[2] - lo[2])
    # axis 1 spans 1e-3 / 10 = 1e-4, centred at 0; axis 2 the full interval; axis 0 on its own.
    np.testing.assert_allclose(x[:, 1].max() - x[:, 1].min(), (hi[1] - lo[1]) / (hi[2] - lo[2]), rtol=1e-9)
    np.testing.assert_allclose(x[:, 1].max() + x[:, 1].min(), 0.0, atol=1e-12)
    np.testing.assert_allclose([x[:, 2].min(), x[:, 2].max()], [-0.5, 0.5], atol=1e-12)
    assert np.array_equal(x[:, 0], alone[:, 0])
    np.testing.assert_allclose(grouped.denormalize(x), points, rtol=1e-12)


def test_the_default_normaliser_is_bit_identical_to_per_axis_scaling():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(500, 4)) * [1.0, 1e-3, 250.0, 3.0] + [0.0, 5.0, -40.0, 1e6]
    points[:, 3] = 7.0  # a constant axis keeps scale 1
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    for n in (Normalizer.fit(points), Normalizer.fit(points, groups=None), Normalizer.fit(points, groups=())):
        assert np.array_equal(n.scale, 1.0 / span)
        assert np.array_equal(n.offset, -lo * (1.0 / span) - 0.5)


def test_axis_groups_are_validated():
    points = np.random.default_rng(0).normal(size=(20, 4))
    for groups, message in [
        (((0, 1), (1, 2)), "axis 1 appears more than once"),
        (((0, 4),), "axis 4 out of range for 4 axes"),
        (((),), "empty"),
        (((0, 1.5),), "not an axis index"),
    ]:
        with pytest.raises(DataError, match=message):
            Normalizer.fit(points, groups=groups)
    base = Demonstrations((points[:10, :3], points[10:, :3]), dt=0.1, name="d")
    assert base.axis_groups == ()
    with pytest.raises(DataError, match=r"^d: axis group \(2, 3\): axis 3 out of range for 3 axes$"):
        Demonstrations(base.trajectories, dt=0.1, name="d", axis_groups=((2, 3),))
    grouped = Demonstrations(base.trajectories, dt=0.1, axis_groups=[[1, 2]])  # type: ignore[arg-type]
    assert grouped.axis_groups == ((1, 2),)
    scale = np.asarray(initial_policy(grouped, FitConfig(progress=False)).normalizer.scale)
    assert scale[1] == scale[2] != scale[0]


# -- hostile counts and values (issue 24) ----------------------------------------------------


def test_a_zero_byte_pose_array_of_many_demos_is_refused_before_the_loop():
    with pytest.raises(DataError, match=r"^pose arrays: the arrays given make 1000000000000 demonstrations, more than"):
        pose_demos_from_arrays(np.empty((10**12, 0, 7)), "wxyz", dt=0.1)


def test_a_gap_in_pose_time_stamps_is_refused_by_name(tmp_path: Path):
    demos = pose_arrays(length=20)
    t = np.arange(20) * 0.01
    t[12:] += 1e9  # a jump of 1e9 s between samples 11 and 12
    np.savez(
        tmp_path / "gap.npz", **{f"positions_{i}": d for i, d in enumerate(demos)}, **{f"time_{i}": t for i in range(3)}
    )
    with pytest.raises(DataError, match=r"^gap\.npz: demo 0: resampling at step 0\.01 s over .* would make") as error:
        load_pose_demos(tmp_path / "gap.npz", quat="wxyz")
    assert str(error.value).endswith("; its time stamps jump by 1e+09 s from sample 11 to 12")


def test_pose_positions_beyond_float32_are_refused_at_load(tmp_path: Path):
    demos = np.stack(pose_arrays(length=20))
    demos[1, 7, 2] = -1e39
    np.save(tmp_path / "big.npy", demos)
    with pytest.raises(
        DataError, match=r"^big\.npy: demo 1: value -1e\+39 at sample 7, column 2 is beyond the float32"
    ):
        load_pose_demos(tmp_path / "big.npy", quat="wxyz", dt=0.1)
