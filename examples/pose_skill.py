"""A pose skill: position and orientation learnt together, then run with a new goal orientation.

    python examples/pose_skill.py [OUTDIR]      # or set SDSEF_EXAMPLES_OUT

Makes five synthetic pouring motions (the hand moves on an arc while the cup tilts by ~90° about
its x axis, each demo a little different, one recorded with its quaternion's sign flipped half way,
as trackers do), saves them as OUTDIR/pour.npz ([demos, T, 7]: x, y, z, quaternion w, x, y, z),
fits them with the CLI (`sdsef fit ... --quat wxyz`; from Python, `sdsef.fit(sdsef.load_demos(path,
quat="wxyz"))` is the same fit), prints position and orientation metrics,
draws OUTDIR/pour.png (`sdsef plot`), then runs the numpy runtime in a 100 Hz loop towards a goal
orientation turned by 30° about the vertical and prints the final errors.
"""

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import sdsef
import sdsef.runtime
from sdsef.analysis.pose_evaluation import evaluate_pose
from sdsef.core import rotations

out = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
out.mkdir(parents=True, exist_ok=True)


def axis_angle(axis, angle) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of rotations by ``angle`` [T] about ``axis``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], axis=1)


rng = np.random.default_rng(0)
T, dt = 300, 0.01
s = np.linspace(0.0, 1.0, T)
ramp = s**2 * (3 - 2 * s)  # starts and stops at rest
demos = []
for i in range(5):
    start = np.array([0.4, -0.2, 0.3]) + rng.normal(0, 0.02, 3)
    goal = np.array([0.5, 0.1, 0.35])
    bulge = np.array([0.0, 0.0, 0.08 + rng.normal(0, 0.01)]) * np.sin(np.pi * ramp)[:, None]
    p = start + (goal - start) * ramp[:, None] + bulge
    tilt = axis_angle([1.0, 0.1 * rng.normal(), 0.0], np.radians(90.0 + rng.normal(0, 2)) * ramp)
    q = rotations.quat_multiply(tilt, axis_angle([0, 0, 1], np.full(T, np.radians(rng.normal(0, 3)))))
    if i == 2:
        q[T // 2 :] *= -1.0  # the same rotations: q and -q are one orientation
    demos.append(np.concatenate([p, q], axis=1))
np.savez(out / "pour.npz", positions=np.stack(demos), dt=dt)

model, sdsef_cli = out / "pour.sdsef", [sys.executable, "-m", "sdsef"]
# 400 steps keep the example quick; the default fit (no --steps) chooses by the data's size.
subprocess.run(
    [
        *sdsef_cli,
        "fit",
        out / "pour.npz",
        "--quat",
        "wxyz",
        "--dt",
        str(dt),
        "--steps",
        "400",
        "-q",
        "--no-check",
        "--out",
        model,
    ],
    check=True,
)
subprocess.run([*sdsef_cli, "plot", model, "--out", out / "pour.png"], check=True)

pose = sdsef.load(model)  # a PosePolicy (JAX)
evaluation = evaluate_pose(pose, sdsef.load_demos(out / "pour.npz", dt=dt, quat="wxyz"))  # PoseDemonstrations
print(f"position: avg DTWD {evaluation.position.dtwd:.4f} m; orientation: avg DTWD {evaluation.angle_dtwd:.2f} deg")

# The control loop: numpy only, float64. A new goal orientation turns every motion with it.
robot = sdsef.runtime.load(model)  # a RuntimePosePolicy: the policy a pose file calls for
turn = axis_angle([0, 0, 1], np.array([np.radians(30.0)]))[0]
robot = robot.with_goal(q=rotations.quat_multiply(turn, robot.goal_quaternion)).with_max_speed(1.0, 3.0)
p, q = demos[0][0, :3], demos[0][0, 3:]
for _ in range(1500):  # 15 s at 100 Hz
    p, q = robot.step(p, q, dt)
angle = np.degrees(rotations.geodesic_angle(q, robot.goal_quaternion))
print(f"final_distance={np.linalg.norm(p - robot.goal_position):.2e}")
print(f"final_angle_deg={float(angle):.2e}")
