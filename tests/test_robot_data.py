"""Robot recordings: time-stamped poses, column selection, uneven lengths, goals that differ."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import robottasks_file
from sdsef.core.errors import DataError
from sdsef.data import load_demos
from sdsef.data.demos import GOAL_SPREAD_LIMIT, Demonstrations, blend_onto_goal
from sdsef.model.policy import ModelConfig
from sdsef.training import FitConfig, train


def _pose_demo(length: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Time stamps (uneven, as a logger's) and an [x, y, z, qw, qx, qy, qz] pose path ending at (5, 6, 7)."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.007, 0.013, length - 1))])
    s = (t / t[-1])[:, None]
    start = rng.uniform(-20, 20, 3)
    position = (
        np.array([5.0, 6.0, 7.0]) + (start - [5.0, 6.0, 7.0]) * (1 - s) ** 2 + np.sin(np.pi * s) * [1.0, -2.0, 0.5]
    )
    quaternion = np.tile([1.0, 0.0, 0.0, 0.0], (length, 1))
    return t, np.hstack([position, quaternion])


def _expected(t: np.ndarray, pose: np.ndarray, step: float) -> np.ndarray:
    grid = t[-1] - step * np.arange(int(np.floor((t[-1] - t[0]) / step * (1 + 1e-9))) + 1)[::-1]
    return np.column_stack([np.interp(grid, t, pose[:, k]) for k in range(3)])


def test_npz_time_stamped_poses_of_different_lengths_with_columns(tmp_path):
    demos_raw = [_pose_demo(n, seed) for seed, n in enumerate((300, 260, 340))]
    arrays = {f"positions_{i}": pose for i, (_, pose) in enumerate(demos_raw)}
    arrays.update({f"time_{i}": t for i, (t, _) in enumerate(demos_raw)})
    np.savez(tmp_path / "arm.npz", **arrays)
    demos = load_demos(tmp_path / "arm.npz", columns="0:3", dt=0.01)
    assert demos.n_dim == 3 and demos.dt == 0.01
    assert len(set(demos.lengths)) == 3
    for got, (t, pose) in zip(demos.trajectories, demos_raw):
        # Uneven stamps resampled onto the uniform step, ending on the last (the goal) exactly.
        np.testing.assert_allclose(got, _expected(t, pose, 0.01), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got[-1], pose[-1, :3])


def test_npz_rectangular_time_rows(tmp_path):
    t0, pose0 = _pose_demo(200, 0)
    t1, pose1 = _pose_demo(200, 1)
    np.savez(tmp_path / "arm.npz", positions=np.stack([pose0, pose1]), time=np.stack([t0, t1]))
    demos = load_demos(tmp_path / "arm.npz", columns=[0, 1, 2])
    step = float(np.median(np.concatenate([np.diff(t0), np.diff(t1)])))
    assert demos.dt == pytest.approx(step)
    np.testing.assert_allclose(demos.trajectories[1], _expected(t1, pose1, step), atol=1e-12)


def test_csv_with_a_time_column_and_a_folder_of_demos(tmp_path):
    folder = tmp_path / "recordings"
    folder.mkdir()
    raw = [_pose_demo(n, seed) for seed, n in enumerate((150, 190))]
    for i, (t, pose) in enumerate(raw):
        rows = [",".join(repr(float(v)) for v in (ti, *p)) for ti, p in zip(t, pose)]
        (folder / f"take_{i}.csv").write_text("time,x,y,z,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
    demos = load_demos(folder, columns="0:3", dt=0.01)
    assert demos.lengths == tuple(len(_expected(t, p, 0.01)) for t, p in raw)
    for got, (t, pose) in zip(demos.trajectories, raw):
        np.testing.assert_allclose(got, _expected(t, pose, 0.01), atol=1e-12)
    # A single file of the same is one demonstration.
    one = load_demos(folder / "take_1.csv", columns="0:3", dt=0.01)
    np.testing.assert_array_equal(one.trajectories[0], demos.trajectories[1])


# -- one goal -----------------------------------------------------------------------------


def _apart(offsets) -> list[np.ndarray]:
    s = np.linspace(0.0, 1.0, 80)[:, None]
    base = np.array([10.0, 0.0, 5.0]) * (1 - s) ** 2 + np.sin(np.pi * s) * [0.0, 3.0, 0.0]
    return [base + i * np.array([0.5, -0.3, 0.2]) * (1 - s) + off * s for i, off in enumerate(offsets)]


def test_blend_moves_every_demo_onto_the_mean_final_point():
    offsets = [np.zeros(3), np.array([0.2, -0.1, 0.05]), np.array([-0.1, 0.3, 0.0])]
    trajs = _apart(offsets)
    goal = np.mean([t[-1] for t in trajs], axis=0)
    dt = 0.01
    for before, after in zip(trajs, blend_onto_goal(trajs)):
        np.testing.assert_allclose(after[-1], goal, atol=1e-12)
        np.testing.assert_array_equal(after[0], before[0])  # the start is kept
        # Velocity changes at most 1.5 |offset| / duration, and not at the ends.
        change = np.linalg.norm(np.diff(after - before, axis=0) / dt, axis=1)
        bound = 1.5 * np.linalg.norm(goal - before[-1]) / (dt * (len(before) - 1))
        assert change.max() <= bound * (1 + 1e-9)
        assert change[0] <= 0.05 * bound and change[-1] <= 0.05 * bound  # w' = 0 at the ends: O(1/T) here


def test_blend_leaves_demos_with_one_goal_alone_and_refuses_far_apart_goals():
    same = _apart([np.zeros(3)] * 3)
    for a, b in zip(same, blend_onto_goal(same)):
        np.testing.assert_array_equal(a, b)
    far = _apart([np.zeros(3), np.zeros(3), np.array([0.0, 0.0, 4.0])])  # range 10: the limit is 0.5
    assert GOAL_SPREAD_LIMIT == 0.05
    with pytest.raises(DataError, match=r"^arm\.npz: demo 2: ends 2\.667 from the mean final point"):
        blend_onto_goal(far, "arm.npz")


def test_a_fit_to_demos_ending_apart_stops_at_their_mean_final_point():
    trajs = _apart([np.zeros(3), np.array([0.2, -0.1, 0.05]), np.array([-0.1, 0.3, 0.0])])
    demos = Demonstrations(tuple(trajs), dt=0.01, name="apart")
    config = FitConfig(model=ModelConfig(n_layers=2, n_features=16), steps=20, progress=False)
    policy = train(demos, config).policy
    goal = np.mean([t[-1] for t in trajs], axis=0)
    np.testing.assert_allclose(np.asarray(policy.goal), goal, rtol=1e-6)
    assert np.all(np.asarray(policy(policy.goal)) == 0.0)


# -- the real recordings (../shared, where present) -----------------------------------------


@pytest.mark.parametrize("task", ["openbox", "bottle2shelf", "pouring", "scoop"])
def test_robottasks_load_as_3d_positions(task):
    path = robottasks_file(task)  # or skip, saying why
    raw = np.load(path)
    demos = load_demos(path, dt=0.01, columns="0:3")
    assert demos.n_demos == raw.shape[0] and demos.n_dim == 3 and demos.lengths == (raw.shape[1],) * raw.shape[0]
    for got, want in zip(demos.trajectories, raw[:, :, :3]):
        np.testing.assert_array_equal(got, want)
    # The demos of a task end at one goal: the blend has nothing to do.
    for a, b in zip(demos.trajectories, blend_onto_goal(demos.trajectories)):
        np.testing.assert_array_equal(a, b)
