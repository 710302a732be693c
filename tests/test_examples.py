"""Every script in examples/ runs as written, writes what it says, and its control loops arrive (slow: real fits)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CC = shutil.which("cc") or shutil.which("gcc")


def run_example(name: str, outdir: Path, *args: str) -> str:
    """Run ``examples/<name>`` from the repository root with ``outdir`` as its output folder; return stdout."""
    res = subprocess.run(
        [sys.executable, str(EXAMPLES / name), str(outdir), *args],
        cwd=EXAMPLES.parent,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, f"{name} exited {res.returncode}\n{res.stdout}\n{res.stderr}"
    return res.stdout


def assert_files(outdir: Path, *names: str) -> None:
    for name in names:
        path = outdir / name
        assert path.is_file() and path.stat().st_size > 0, f"{path} missing or empty"


def final_distance(stdout: str) -> float:
    match = re.search(r"^final_distance=(\S+)$", stdout, re.MULTILINE)
    assert match, f"no final_distance line in\n{stdout}"
    return float(match.group(1))


def test_every_example_is_tested():
    tested = {"fit_and_plot_lasa.py", "robot_data_with_timestamps.py", "runtime_control_loop.py", "export_c_ctypes.py"}
    tested |= {"sim_panda.py", "pose_skill.py"}
    tested |= {"obstacle_avoidance.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


@pytest.mark.slow
def test_fit_and_plot_lasa(tmp_path):
    out = run_example("fit_and_plot_lasa.py", tmp_path)
    assert_files(tmp_path, "angle.png")
    assert re.search(r"RMSE \d+\.\d+ +avg DTWD \d+\.\d+", out)


@pytest.mark.slow
def test_robot_data_with_timestamps(tmp_path):
    out = run_example("robot_data_with_timestamps.py", tmp_path)
    assert_files(tmp_path, "reach.npz", "reach.sdsef")
    assert "4 demos, n = 3" in out
    # The synthetic reach is easy: the short fit reproduces it within a few % of its range.
    percent = float(re.search(r"\(([0-9.]+) % of the largest range\)", out).group(1))
    assert percent < 5.0


@pytest.fixture(scope="module")
def control_loop(tmp_path_factory) -> tuple[Path, str]:
    """The control-loop example, run once: it fits the model the C example reuses (one fit fewer)."""
    outdir = tmp_path_factory.mktemp("control_loop")
    return outdir, run_example("runtime_control_loop.py", outdir)


@pytest.mark.slow
def test_runtime_control_loop(control_loop):
    outdir, out = control_loop
    assert_files(outdir, "angle.sdsef", "loop.csv")
    assert final_distance(out) < 0.05  # LASA units; Angle's demos span ~50


@pytest.mark.slow
@pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
def test_export_c_ctypes(tmp_path, control_loop):
    out = run_example("export_c_ctypes.py", tmp_path, "--model", str(control_loop[0] / "angle.sdsef"))
    assert_files(tmp_path, "c/sdsef_model.h", "c/sdsef_model.c", "c/libsdsef.so")
    difference = float(re.search(r"max relative difference (\S+)", out).group(1))
    assert difference < 1e-9  # C and numpy compute the same field (~1e-15 here)
    assert final_distance(out) < 0.05


@pytest.mark.slow
def test_sim_panda(tmp_path):
    pytest.importorskip("pybullet", reason="the sim example needs the sim extra (pip install -e '.[sim]')")
    out = run_example("sim_panda.py", tmp_path)
    assert_files(tmp_path, "reach.sdsef", "reproduce_filmstrip.png", "reproduce_paths.png", "push_paths.png")
    assert out.count("all starts pass") == 2
    assert final_distance(out) <= 0.005  # m: issue 16's bar on the final end-effector error


@pytest.mark.slow
def test_pose_skill(tmp_path):
    out = run_example("pose_skill.py", tmp_path)
    assert_files(tmp_path, "pour.npz", "pour.sdsef", "pour.png")
    assert float(re.search(r"orientation: avg DTWD (\S+) deg", out).group(1)) < 5.0  # the tilt spans 90°
    assert final_distance(out) < 0.01  # m; the arc spans ~0.3
    assert float(re.search(r"^final_angle_deg=(\S+)$", out, re.MULTILINE).group(1)) < 1.0


@pytest.mark.slow
@pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
def test_obstacle_avoidance(tmp_path, control_loop):
    out = run_example("obstacle_avoidance.py", tmp_path, "--model", str(control_loop[0] / "angle.sdsef"))
    assert_files(tmp_path, "c/sdsef_model.h", "c/sdsef_model.c", "c/libsdsef.so")
    gammas = [float(g) for g in re.findall(r"smallest Gamma(?: on the paths)? (\S+)", out)]
    assert len(gammas) == 2 and min(gammas) > 1.0  # numpy's rollouts and the C loop stayed outside
    assert float(re.search(r"max relative difference (\S+)", out).group(1)) < 1e-9
    assert final_distance(out) < 0.5  # the goal radius, 1 % of Angle's range
