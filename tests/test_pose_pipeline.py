"""Pose is a variant, not a copy: one loader, one fit, one save and one runtime loader for either kind (issue 25).

From Python, a pose recording goes ``sdsef.load_demos(path, quat=...)`` → ``sdsef.fit`` →
``sdsef.save`` → ``sdsef.runtime.load``, and the runtime's velocities are the JAX policy's to 1e-9
in float64; ``sdsef fit --quat`` goes through the same :func:`sdsef.train` and writes the same
arrays. The chart registry (:mod:`sdsef.core.charts`) names functions that exist, and every kind
table covers every kind.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sdsef
import sdsef.runtime as rt
from sdsef.cli import main
from sdsef.cli.kinds import KINDS, kind_of
from sdsef.core import posechart, rotations
from sdsef.core.charts import ASINH_GIBBS, CHARTS, IDENTITY, chart_of, get_chart, pose_formulas
from sdsef.core.errors import ConfigError
from sdsef.core.modelfile import read_model_file
from sdsef.core.modelspec import POSE_CHARTS
from sdsef.data import Demonstrations, PoseDemonstrations
from sdsef.export_c.pose import EMITTERS
from sdsef.model.policy import ModelConfig
from sdsef.model.pose import PosePolicy
from sdsef.runtime.posemath import ONE_STATE_FUNCTIONS, one_state
from sdsef.training import FitConfig
from sdsef.training.loop import WRAPPERS

GOAL_Q = rotations.quat_normalize(np.array([0.8, -0.2, 0.4, 0.3]))
DT = 0.02
SMALL = FitConfig(model=ModelConfig(n_layers=2, n_features=16), steps=300, progress=False)


def write_poses(path, n_demos: int = 4, length: int = 60) -> np.ndarray:
    """Demos ``[n_demos, length, 7]`` (w, x, y, z): positions and orientations decaying onto one goal pose."""
    rng = np.random.default_rng(1)
    s = np.linspace(0.0, 1.0, length)[:, None]
    demos = []
    for _ in range(n_demos):
        p0, g0 = rng.uniform(1.0, 3.0, 3), rng.uniform(-0.6, 0.6, 3)
        q = rotations.absolute(rotations.quat_from_gibbs(g0 * (1 - s) ** 2), GOAL_Q)
        demos.append(np.concatenate([p0 * (1 - s) ** 2, q], axis=1))
    arr = np.stack(demos)
    np.save(path, arr)
    return arr


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A pose recording, its demos as loaded, and the policy ``sdsef.fit`` gives, saved with ``sdsef.save``."""
    folder = tmp_path_factory.mktemp("pipeline")
    data, path = folder / "poses.npy", folder / "p.sdsef"
    write_poses(data)
    demos = sdsef.load_demos(data, dt=DT, quat="wxyz")
    policy = sdsef.fit(demos, SMALL)
    sdsef.save(policy, path)
    return data, demos, policy, path


def test_load_fit_save_and_run_a_pose_skill_from_python(fitted):
    _, demos, policy, path = fitted
    assert isinstance(demos, PoseDemonstrations) and demos.chart is ASINH_GIBBS and demos.quaternion_order == "wxyz"
    assert isinstance(policy, PosePolicy) and policy.chart is ASINH_GIBBS
    np.testing.assert_allclose(policy.goal_quaternion, demos.goal_quaternion, atol=1e-15)
    runtime = sdsef.runtime.load(path)
    assert isinstance(runtime, rt.RuntimePosePolicy) and runtime.chart is ASINH_GIBBS
    # The runtime's velocities are the JAX policy's, both in float64, at every recorded pose but the
    # last ones: those are the goal pose up to rounding, where the l2 field jumps (a unit latent
    # speed in whatever direction the rounding points).
    p = np.concatenate([d[:-1] for d in demos.positions])
    q = np.concatenate([d[:-1] for d in demos.quaternions])
    with jax.enable_x64(True):
        jax_pose = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), policy)
        v_j, w_j = (np.asarray(a) for a in jax_pose.pose_velocity(p, q))
    v_r, w_r = runtime.pose_velocity(p, q)
    scale = np.abs(np.concatenate([v_r, w_r])).max()
    assert scale > 0.0
    assert np.abs(v_j - v_r).max() <= 1e-9 * scale and np.abs(w_j - w_r).max() <= 1e-9 * scale
    one = [runtime.pose_velocity(p[k], q[k]) for k in range(0, len(p), 23)]
    np.testing.assert_allclose(np.array([o[1] for o in one]), w_r[::23], rtol=1e-9, atol=1e-12 * scale)
    # ... and it runs the skill: from every demo's start onto the goal pose.
    starts_p, starts_q = np.stack([d[0] for d in demos.positions]), np.stack([d[0] for d in demos.quaternions])
    ps, qs = runtime.rollout(starts_p, starts_q, DT, until_goal=1e-2, until_angle=np.radians(1.0), max_steps=20_000)
    assert np.linalg.norm(ps[-1] - runtime.goal_position, axis=1).max() <= 1e-2
    assert np.degrees(rotations.geodesic_angle(qs[-1], runtime.goal_quaternion)).max() <= 1.0


def test_the_cli_and_the_library_fit_the_same_model(fitted, tmp_path):
    data, _, _, path = fitted
    out = tmp_path / "cli.sdsef"
    fit = ["fit", str(data), "--quat", "wxyz", "--dt", str(DT), "--out", str(out), "--steps", "300"]
    assert main([*fit, "--layers", "2", "--features", "16", "-q", "--no-check"]) == 0
    (cli_header, cli_arrays), (lib_header, lib_arrays) = read_model_file(out), read_model_file(path)
    assert cli_arrays.keys() == lib_arrays.keys()
    assert all(np.array_equal(cli_arrays[k], lib_arrays[k]) for k in cli_arrays)
    assert cli_header["pose"] == lib_header["pose"] and cli_header["data"] is not None
    assert isinstance(sdsef.load(out), PosePolicy) and isinstance(rt.load(out), rt.RuntimePosePolicy)


def test_train_wraps_the_result_and_every_checkpoint_by_the_demos_chart(fitted):
    _, demos, _, _ = fitted
    seen = []
    config = FitConfig(model=ModelConfig(n_layers=1, n_features=8), steps=20, progress=False)
    result = sdsef.train(demos, config, checkpoint=seen.append, checkpoint_seconds=0.0)
    assert isinstance(result.policy, PosePolicy) and seen and all(isinstance(p, PosePolicy) for p in seen)
    plain = Demonstrations(demos.field_demos().trajectories, dt=DT)
    assert type(sdsef.train(plain, config).policy) is sdsef.Policy


def test_save_records_the_field_demos_region_of_either_kind(fitted, tmp_path):
    _, demos, policy, _ = fitted
    a, b = tmp_path / "a.sdsef", tmp_path / "b.sdsef"
    sdsef.save(policy, a, demos=demos)
    sdsef.save(policy, b, demos=demos.field_demos())
    assert read_model_file(a)[0]["data"] == read_model_file(b)[0]["data"]
    assert len(read_model_file(a)[0]["data"]["lo"]) == 6


def test_load_demos_without_quat_reads_positions_and_refuses_a_hook_with_one(fitted):
    data, _, _, _ = fitted
    positions = sdsef.load_demos(data, dt=DT, columns="0:3")
    assert type(positions) is Demonstrations and positions.chart is IDENTITY
    assert positions.field_demos() is positions and chart_of(positions) is IDENTITY
    from sdsef.data.assemble import ReadHook

    with pytest.raises(ConfigError, match="hook"):
        sdsef.load_demos(data, dt=DT, quat="wxyz", hook=ReadHook(prepare=lambda demo: None))


def test_the_chart_registry_names_what_exists():
    assert set(CHARTS) == {"identity", "asinh_gibbs"} and POSE_CHARTS == ("asinh_gibbs",)
    assert get_chart("asinh_gibbs") is ASINH_GIBBS and repr(ASINH_GIBBS) == "Chart('asinh_gibbs')"
    with pytest.raises(ValueError, match="unknown chart 'mrp'; choose one of identity, asinh_gibbs"):
        get_chart("mrp")
    for chart in CHARTS.values():
        assert chart.kind in KINDS and chart.kind in WRAPPERS
        if chart.kind == "pose":
            assert chart.one_state is not None and chart.c_emitter in EMITTERS
            assert set(chart.one_state) <= set(ONE_STATE_FUNCTIONS)
            assert chart.columns == 7 and chart.field_dim == 6
        else:
            assert chart.formulas is None and chart.one_state is None and chart.c_emitter is None
    with pytest.raises(ConfigError, match="pose chart"):
        pose_formulas(IDENTITY)
    with pytest.raises(ConfigError, match="pose chart"):
        one_state(IDENTITY)


def test_the_one_state_functions_are_the_xp_formulas_on_one_pose():
    chart_one, omega_one = one_state(ASINH_GIBBS)
    formulas = pose_formulas(ASINH_GIBBS)
    assert formulas.to_chart is posechart.to_chart and formulas.pose_velocity is posechart.pose_velocity
    rng = np.random.default_rng(4)
    for _ in range(20):
        p, q = rng.normal(size=3), rotations.quat_normalize(rng.normal(size=4))
        z = formulas.to_chart(p, q, GOAL_Q)
        np.testing.assert_allclose(chart_one(p.tolist(), q.tolist(), tuple(GOAL_Q)), z, rtol=1e-13, atol=1e-15)
        zdot = rng.normal(size=6)
        _, omega = formulas.pose_velocity(z, zdot, GOAL_Q)
        np.testing.assert_allclose(omega_one(list(z[3:]), list(zdot[3:]), tuple(GOAL_Q)), omega, rtol=1e-12)


def test_every_kind_table_dispatches_on_the_policy_chart(fitted):
    _, _, policy, path = fitted
    assert kind_of(policy) is KINDS["pose"] and kind_of(rt.load(path)) is KINDS["pose"]
    assert (
        kind_of(policy.policy) is KINDS["position"] and kind_of(rt.RuntimePolicy.from_file(path)) is KINDS["position"]
    )
    assert not KINDS["pose"].simulated and not KINDS["pose"].region_from_data


def test_sim_refuses_a_pose_model_in_one_line(fitted, tmp_path, capsys):
    pytest.importorskip("pybullet", reason="sdsef sim needs the sim extra")
    data, _, _, path = fitted
    code = main(["sim", str(path), str(data), "--dt", str(DT), "--scenario", "reproduce", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "pose model" in err and str(path) in err


def test_sdsef_evaluate_and_certify_take_either_kind(fitted, demos2d):
    from sdsef.analysis import skills
    from sdsef.analysis.pose_certificate import certify_pose
    from sdsef.analysis.pose_evaluation import PoseEvaluation, evaluate_pose
    from sdsef.core.region import DataRegion

    _, demos, policy, _ = fitted
    scores = sdsef.evaluate(policy, demos)
    assert isinstance(scores, PoseEvaluation) and scores.position.rmse >= 0.0
    direct = evaluate_pose(policy, demos, where="policy")
    assert scores.per_demo == direct.per_demo  # the dispatch adds nothing of its own
    with pytest.raises(ConfigError, match="a pose skill cannot be evaluated on position demonstrations"):
        sdsef.evaluate(policy, demos2d)
    region = DataRegion.from_demos(demos.field_demos())
    certificate = skills.certify(policy, region, n_starts=20, n_far=5, n_jacobian=5)
    direct_certificate = certify_pose(policy, region, n_starts=20, n_far=5, n_jacobian=5)
    assert [(c.name, c.passed, c.summary) for c in certificate.checks] == [
        (c.name, c.passed, c.summary) for c in direct_certificate.checks
    ]
    assert set(skills.EVALUATORS) == set(skills.CERTIFIERS) == set(KINDS)
