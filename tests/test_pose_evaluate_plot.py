"""Evaluating and drawing pose skills: `sdsef.analysis.pose_evaluation`, `sdsef.plot.pose`, `sdsef evaluate` / `plot` of a pose model."""

from __future__ import annotations

import json

import numpy as np
import pytest

import sdsef
from sdsef.analysis.metrics import orientation_metrics, trajectory_metrics
from sdsef.analysis.pose_evaluation import ORIENTATION_METRICS, evaluate_pose, reproduce_pose
from sdsef.cli import main
from sdsef.cli.common import load_model
from sdsef.core import rotations
from sdsef.core.rotations import QuatOrder
from sdsef.data.pose import PoseDemonstrations, load_pose_demos
from sdsef.model.pose import PosePolicy
from sdsef.plot.pose import plot_pose_policy, pose_figure, rotation_from_goal_deg

GOAL = rotations.quat_normalize(np.array([0.3, -0.5, 0.7, 0.4]))
DT = 0.02


def turn(axis, degrees) -> np.ndarray:
    """exp(½ θ n): the rotation by ``degrees`` (one or ``[T]``) about ``axis``, ``[..., 4]``."""
    n = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    half = np.radians(np.asarray(degrees, np.float64))[..., None] / 2.0
    return np.concatenate([np.cos(half), np.sin(half) * n], axis=-1)


def write_poses(path, order: QuatOrder, n_demos: int = 4, length: int = 80) -> np.ndarray:
    """Demos ``[n_demos, length, 7]`` (quaternion in ``order``): bent paths onto (0, 0, 0) and turns of 40–70° onto GOAL."""
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, length)[:, None]
    demos = []
    for _ in range(n_demos):
        start, bend = rng.uniform(1.0, 3.0, 3), rng.uniform(-0.5, 0.5, 3)
        p = start * (1 - s) ** 2 + bend * np.sin(np.pi * s) * (1 - s)
        angle = rng.uniform(40.0, 70.0) * (1 - s[:, 0]) ** 2
        q = rotations.quat_multiply(GOAL, turn(rng.normal(size=3), angle))
        demos.append(np.concatenate([p, rotations.from_wxyz(q, order)], axis=1))
    arr = np.stack(demos)
    np.save(path, arr)
    return arr


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A tiny pose model fitted by the CLI on :func:`write_poses` (wxyz): its path, the data file, the demos."""
    folder = tmp_path_factory.mktemp("pose-eval")
    data, model = folder / "poses.npy", folder / "pose.sdsef"
    write_poses(data, "wxyz")
    fit = ["fit", str(data), "--quat", "wxyz", "--dt", str(DT), "--out", str(model), "--steps", "300"]
    assert main([*fit, "--layers", "2", "--features", "16", "-q", "--no-check"]) == 0
    return model, data, load_pose_demos(data, "wxyz", dt=DT)


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdsef: error: "), err
    return err[0]


# -- the metrics ---------------------------------------------------------------------


def test_a_reproduction_against_itself_scores_zero():
    q = rotations.quat_multiply(GOAL, turn([1.0, 2.0, -1.0], np.linspace(60.0, 0.0, 50)))
    p = np.cumsum(np.random.default_rng(0).normal(size=(50, 3)), axis=0)
    signs = np.where(np.arange(50) % 7 == 3, -1.0, 1.0)[:, None]  # q and −q are one orientation
    # q* ⊗ q leaves a rounding error of ~1e-16 in its vector part: an angle of ~1e-14 degrees.
    assert all(0.0 <= v < 1e-12 for v in orientation_metrics(q, signs * q).values())
    assert all(v == 0.0 for v in trajectory_metrics(p, p).values())


def test_the_orientation_metrics_are_the_hand_computed_geodesic_angle():
    base = rotations.quat_multiply(GOAL, turn([0.0, 1.0, 1.0], np.linspace(30.0, 0.0, 40)))
    # Constant offset: every cost is alpha, so RMSE, average DTWD and Frechet are all alpha.
    alpha = 17.0
    offset = orientation_metrics(rotations.quat_multiply(base, turn([2.0, -1.0, 0.5], alpha)), base)
    np.testing.assert_allclose(list(offset.values()), alpha, rtol=1e-12)
    # A varying offset a_t about any axis: RMSE is sqrt(mean a_t^2).
    a = 20.0 * np.sin(np.linspace(0.0, np.pi, 40))
    varying = orientation_metrics(base, rotations.quat_multiply(base, turn([0.3, 0.0, -1.0], a)))
    np.testing.assert_allclose(varying["angle_rmse"], np.sqrt(np.mean(a**2)), rtol=1e-12)
    assert varying["angle_dtwd"] <= varying["angle_rmse"] + 1e-12  # DTW may pair samples better than time does


# -- evaluate_pose -----------------------------------------------------------------


def test_evaluate_pose_scores_the_policys_own_rollouts_zero_and_a_hand_made_turn_exactly(fitted):
    model, _, demos = fitted
    policy = sdsef.load(model)
    assert isinstance(policy, PosePolicy)
    positions, quaternions = reproduce_pose(policy, demos)
    own = PoseDemonstrations(positions, quaternions, dt=DT)
    for d in evaluate_pose(policy, own).per_demo:
        assert max(d.values()) < 1e-4, d
    # The same demos turned by a_t about the body x axis after the start: the reproduction is
    # unchanged, so the orientation error at t is exactly a_t.
    a = 12.0 * np.sin(np.linspace(0.0, np.pi, len(quaternions[0])))
    turned = tuple(rotations.quat_multiply(q, turn([1.0, 0.0, 0.0], a[: len(q)])) for q in quaternions)
    evaluation = evaluate_pose(policy, PoseDemonstrations(positions, turned, dt=DT))
    for d, q in zip(evaluation.per_demo, quaternions):
        assert d["rmse"] < 1e-5
        np.testing.assert_allclose(d["angle_rmse"], np.sqrt(np.mean(a[: len(q)] ** 2)), rtol=1e-4)


def test_reproductions_start_at_the_demos_starts_and_end_near_the_goal(fitted):
    model, _, demos = fitted
    policy = load_model(str(model))
    assert isinstance(policy, PosePolicy)
    evaluation = evaluate_pose(policy, demos)
    span = np.ptp(np.concatenate(demos.positions), axis=0).max()
    goal_p, goal_q = np.asarray(policy.goal_position), np.asarray(policy.goal_quaternion)
    for p, q, dp, dq in zip(evaluation.positions, evaluation.quaternions, demos.positions, demos.quaternions):
        assert p.shape == dp.shape and q.shape == dq.shape
        np.testing.assert_allclose(p[0], dp[0], rtol=1e-6)
        assert np.degrees(rotations.geodesic_angle(q[0], dq[0])) < 1e-3
        assert np.linalg.norm(p[-1] - goal_p) < 0.02 * span
        assert np.degrees(rotations.geodesic_angle(q[-1], goal_q)) < 1.0
    # The means are the means of the per-demo numbers, and the position part is an Evaluation.
    assert evaluation.angle_dtwd == pytest.approx(np.mean([d["angle_dtwd"] for d in evaluation.per_demo]))
    assert evaluation.position.dtwd == pytest.approx(evaluation.mean("dtwd"))


# -- sdsef evaluate ------------------------------------------------------------------


def test_cli_evaluate_prints_and_writes_position_and_orientation_metrics(fitted, tmp_path, capsys):
    model, _, demos = fitted
    out = tmp_path / "metrics.json"
    assert main(["evaluate", str(model), "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    doc = json.loads(out.read_text())
    reference = evaluate_pose(sdsef.load(model), demos).to_json()  # type: ignore[arg-type]
    assert doc.pop("model") == str(model) and doc.pop("data") == "poses.npy"
    assert doc == reference  # the same numbers, bit for bit
    assert doc["angle_units"] == "deg" and len(doc["per_demo"]) == demos.n_demos
    assert set(ORIENTATION_METRICS) | {"rmse", "dtwd", "frechet"} <= set(doc["per_demo"][0])
    # Two tables, positions then orientations, each ending in the printed means of the JSON.
    titles = [i for i, line in enumerate(lines) if line.startswith("poses.npy")]
    assert len(titles) == 2 and "orientation (units: deg" in lines[titles[1]]
    means = [line.split()[1:] for line in lines if line.split()[0] == "mean"]
    assert means == [
        [f"{doc[k]:.3f}" for k in ("rmse", "dtwd", "frechet")],
        [f"{doc[k]:.3f}" for k in ORIENTATION_METRICS],
    ]


def test_cli_evaluate_refuses_pose_data_in_the_wrong_quaternion_order(fitted, tmp_path, capsys):
    model, _, _ = fitted
    data = tmp_path / "xyzw.npy"
    write_poses(data, "xyzw")  # the same poses, quaternions x, y, z, w: unit norm, so only the goal tells
    assert main(["evaluate", str(model), str(data), "--dt", str(DT)]) == 2
    err = one_line_error(capsys)
    assert "xyzw.npy" in err and "goal orientation" in err and "wxyz" in err


def test_cli_evaluate_and_plot_refuse_non_unit_quaternions_in_one_line(fitted, tmp_path, capsys):
    model, _, _ = fitted
    data = tmp_path / "bad.npy"
    arr = write_poses(data, "wxyz")
    arr[2, 33, 3:] *= 1.05
    np.save(data, arr)
    for command in (["evaluate"], ["plot", "--out", str(tmp_path / "f.png")]):
        assert main([*command, str(model), str(data), "--dt", str(DT)]) == 2
        err = one_line_error(capsys)
        assert "demo 2" in err and "sample 33" in err and "norm" in err
    assert not (tmp_path / "f.png").exists()


# -- the figure --------------------------------------------------------------------


def test_rotation_from_goal_is_the_rotation_vector_in_degrees():
    r = np.array([[0.0, 0.0, 0.0], [30.0, -20.0, 10.0], [0.0, 0.0, 170.0], [-1e-7, 0.0, 2e-7]])
    q = rotations.quat_multiply(GOAL, rotations.exp_step(np.array([1.0, 0.0, 0.0, 0.0]), np.radians(r), 1.0))
    np.testing.assert_allclose(rotation_from_goal_deg(q, GOAL), r, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(rotation_from_goal_deg(-q, -GOAL), r, rtol=1e-10, atol=1e-13)
    norms = np.linalg.norm(rotations.rotation_vector(q), axis=-1)
    np.testing.assert_allclose(norms, rotations.rotation_angle(q), rtol=1e-12)


def test_the_pose_figure_has_triads_for_demos_and_reproductions(fitted, tmp_path):
    model, _, demos = fitted
    policy = sdsef.load(model)
    assert isinstance(policy, PosePolicy)
    fig = pose_figure(policy, demos, triads=5)
    gids = [a.get_gid() for ax in fig.get_axes() for a in ax.get_children()]
    for kind in ("demo", "reproduction", "goal"):
        assert all(f"triad-{kind}-{axis}" in gids for axis in "xyz"), kind
    # One rotation-vector row per component, each with every demo and every reproduction.
    rows = [ax for ax in fig.get_axes() if ax.name != "3d"]
    assert len(rows) == 3
    for ax in rows:
        kinds = [line.get_gid() for line in ax.get_lines()]
        assert kinds.count("demo") == kinds.count("reproduction") == demos.n_demos
    out = plot_pose_policy(policy, demos, tmp_path / "pose.png", triads=5)
    assert open(out, "rb").read(8) == b"\x89PNG\r\n\x1a\n"


def test_cli_plot_writes_a_png_and_never_onto_the_model(fitted, tmp_path, capsys):
    model, _, _ = fitted
    out = tmp_path / "pose.png"
    assert main(["plot", str(model), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert f"wrote {out}" in capsys.readouterr().out
    before = model.read_bytes()
    assert main(["plot", str(model), "--out", str(model)]) == 2
    assert "never overwrites its inputs" in one_line_error(capsys)
    assert model.read_bytes() == before
