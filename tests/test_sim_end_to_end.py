"""``sdsef sim`` end to end: a fitted model drives the simulated Panda and meets issue 16's acceptance (slow: fits)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import CC, NO_CC, robottasks_file, saved

pytest.importorskip("pybullet", reason="sdsef.sim needs the sim extra (pip install -e '.[sim]')")

from sdsef.sim import FINAL_ERROR, PATH_DEVIATION
from sdsef.sim.demos import reach_demos


def sdsef(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdsef", *map(str, args)], capture_output=True, text=True)


def assert_accepted(doc: dict, starts: int) -> None:
    """Issue 16's acceptance for every start: final error, joint limits, the path against the rollout."""
    assert len(doc["reports"]) == starts and doc["misses"] == []
    for r in doc["reports"]:
        assert r["final_error"] <= FINAL_ERROR
        assert r["path_deviation"] <= PATH_DEVIATION
        assert r["min_joint_margin"] > 0.0 and r["max_speed_fraction"] <= 1.0
        assert r["time_to_goal"] is not None


@pytest.fixture(scope="module")
def reach_model(tmp_path_factory) -> Path:
    """A short fit (300 steps) of three synthetic reaches inside the Panda's workspace, in metres."""
    folder = tmp_path_factory.mktemp("reach")
    np.savez(folder / "reach.npz", positions=reach_demos(3), dt=0.01)
    res = sdsef("fit", folder / "reach.npz", "--out", folder / "reach.sdsef", "--steps", "300", "-q", "--no-check")
    assert res.returncode == 0, res.stderr
    return folder / "reach.sdsef"


@pytest.mark.slow
def test_reproduce_from_every_demo_start_meets_the_acceptance(reach_model, tmp_path):
    res = sdsef("sim", reach_model, "--scenario", "reproduce", "--out", tmp_path, "--frames", "3", "--gif")
    assert res.returncode == 0, res.stdout + res.stderr
    assert_accepted(json.loads((tmp_path / "reproduce.json").read_text()), starts=3)
    for name in ("reproduce_filmstrip.png", "reproduce_paths.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "reproduce.gif").read_bytes()[:6] == b"GIF89a"


@pytest.mark.slow
def test_after_a_10_cm_push_the_arm_converges_again(reach_model, tmp_path):
    res = sdsef("sim", reach_model, "--scenario", "push", "--out", tmp_path, "--frames", "0")
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads((tmp_path / "push.json").read_text())
    assert_accepted(doc, starts=3)
    assert not (tmp_path / "push_filmstrip.png").exists()  # --frames 0


def numpy_and_c(model: Path, scenario: str, out: Path) -> tuple[dict, dict]:
    """The JSON documents of one start of ``scenario`` driven by the numpy runtime and by the C policy."""
    runs = []
    for flag in ((), ("--c",)):
        folder = out / ("c" if flag else "numpy")
        res = sdsef("sim", model, "--scenario", scenario, "--starts", "1", "--frames", "0", "--out", folder, *flag)
        assert res.returncode == 0, res.stdout + res.stderr
        runs.append(json.loads((folder / f"{scenario}.json").read_text()))
    assert runs[1]["policy"].startswith("C export")
    return runs[0], runs[1]


@pytest.mark.slow
@pytest.mark.skipif(CC is None, reason=NO_CC)
def test_the_compiled_c_policy_drives_the_same_loop(reach_model, tmp_path):
    numpy_doc, c_doc = numpy_and_c(reach_model, "moved-goal", tmp_path)
    numpy_run, c_run = numpy_doc["reports"][0], c_doc["reports"][0]
    # C and numpy agree to ~1e-11 in f: the same simulation, to far below a micrometre
    for key in ("final_error", "path_deviation", "tick_deviation"):
        assert c_run[key] == pytest.approx(numpy_run[key], abs=1e-6)
    assert c_run["duration"] == numpy_run["duration"]


@pytest.mark.slow
def test_a_sphere_on_the_demonstrated_path_is_avoided_and_the_goal_still_reached(reach_model, tmp_path):
    res = sdsef("sim", reach_model, "--scenario", "obstacle", "--starts", "2", "--frames", "0", "--out", tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr
    doc = json.loads((tmp_path / "obstacle.json").read_text())
    assert_accepted(doc, starts=2)
    (sphere,) = doc["obstacles"]
    center, radius = np.array(sphere["center"]), sphere["radius"]
    demos = np.load(reach_model.parent / "reach.npz")["positions"]
    assert (np.linalg.norm(demos - center, axis=2) < radius).any()  # it is in the way of the demonstrations
    for r in doc["reports"]:
        assert r["hand_gamma"] > 1.0  # the end effector never entered it
        assert r["arm_clearance"] < 1.0  # measured (the links are not modulated: reported, not judged)


@pytest.mark.slow
@pytest.mark.skipif(CC is None, reason=NO_CC)
def test_the_compiled_c_policy_avoids_the_same_sphere(reach_model, tmp_path):
    numpy_doc, c_doc = numpy_and_c(reach_model, "obstacle", tmp_path)
    assert c_doc["obstacles"] == numpy_doc["obstacles"]
    numpy_run, c_run = numpy_doc["reports"][0], c_doc["reports"][0]
    assert c_run["hand_gamma"] > 1.0  # the C code's modulation kept the hand out of the sphere
    for key in ("final_error", "path_deviation", "hand_gamma"):
        assert c_run[key] == pytest.approx(numpy_run[key], abs=1e-6)


def test_a_model_out_of_reach_is_refused_with_the_position_named(tmp_path):
    """A model whose positions are not metres in the base frame (here made-up units metres wide): refused, never
    rescaled or moved silently."""
    path, demos = saved(tmp_path, 3)
    np.savez(tmp_path / "demos.npz", positions=np.array(demos.trajectories), dt=demos.dt)
    res = sdsef("sim", path, tmp_path / "demos.npz", "--scenario", "reproduce", "--out", tmp_path / "out")
    assert res.returncode == 2, res.stdout + res.stderr
    assert "out of the Panda's reach" in res.stderr and "metres in the robot's base frame" in res.stderr
    assert not (tmp_path / "out" / "reproduce.json").exists()


@pytest.mark.slow
def test_robottasks_openbox_default_fit_meets_the_acceptance(tmp_path):
    """The issue's own bar on a real skill: default fit, cm -> m (skipped without the data). Three of the nine starts,
    to keep CI short; benchmarks/sim_robottasks.py runs every start of every skill (docs/design/sim.md)."""
    positions = 0.01 * np.load(robottasks_file("openbox"))[:, :, :3]
    np.savez(tmp_path / "openbox_m.npz", positions=positions)
    res = sdsef("fit", tmp_path / "openbox_m.npz", "--dt", "0.01", "--out", tmp_path / "m.sdsef", "-q", "--no-check")
    assert res.returncode == 0, res.stderr
    res = sdsef(
        "sim", tmp_path / "m.sdsef", "--scenario", "reproduce", "--starts", "3", "--out", tmp_path, "--frames", "0"
    )
    assert res.returncode == 0, res.stdout + res.stderr
    assert_accepted(json.loads((tmp_path / "reproduce.json").read_text()), starts=3)


def test_a_gif_without_frames_is_refused(tmp_path):
    path, _ = saved(tmp_path, 3)
    res = sdsef("sim", path, "--scenario", "reproduce", "--out", tmp_path / "out", "--frames", "0", "--gif")
    assert res.returncode == 2 and "--gif needs --frames 2 or more, got 0" in res.stderr
