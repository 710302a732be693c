"""Avoid obstacles placed on the demonstrated path, in numpy and in the exported C, obstacles given at run time.

    python examples/obstacle_avoidance.py [OUTDIR] [--model MODEL]      # or set SDSEF_EXAMPLES_OUT

Without --model it first fits lasa:Angle (a short CLI fit). A sphere, an ellipsoid and a rounded
box go on the demos' mean path (sdsef.sim.obstacle_placement); the policy ``with_obstacles`` rolls out
from every demo's start, every state checked outside every obstacle; then the same obstacles are
passed to the C functions ``sdsef_velocity_obstacles`` / ``sdsef_step_obstacles`` (through ctypes),
one of them moving, and the C loop is checked against the obstacles where they are at each step.
Writes OUTDIR/c/ (sdsef_model.h/.c, libsdsef.so).
"""

import argparse
import ctypes
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import sdsef
import sdsef.runtime
from sdsef.export_c.obstacles import c_obstacles
from sdsef.runtime import Sphere
from sdsef.sim.obstacle_placement import obstacles_on_path

ap = argparse.ArgumentParser()
ap.add_argument("outdir", nargs="?", default=os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
ap.add_argument("--model", help="a .sdsef file fitted on lasa:Angle (default: fit one)")
args = ap.parse_args()
out = Path(args.outdir)
out.mkdir(parents=True, exist_ok=True)
model = args.model or str(out / "angle.sdsef")
sdsef_cli = [sys.executable, "-m", "sdsef"]
if not args.model:  # 300 steps for speed; the default fit (no --steps) takes 1500 on a LASA shape
    subprocess.run([*sdsef_cli, "fit", "lasa:Angle", "--out", model, "--steps", "300", "-q", "--no-check"], check=True)

demos = sdsef.load_demos("lasa:Angle")
obstacles = obstacles_on_path(demos.trajectories)  # at 30 %, 50 % and 70 % of the mean path
policy = sdsef.runtime.load(model).with_obstacles(obstacles)
print("obstacles:", *obstacles, sep="\n  ")

# numpy: Euler at the data's time step; a step that would end inside an obstacle is shortened.
starts = np.stack([d[0] for d in demos.trajectories])
paths = policy.rollout(starts, demos.dt, 20 * max(demos.lengths), until_goal=0.5)
states = paths.reshape(-1, policy.n_dim)
min_gamma = min(float(ob.gamma(states).min()) for ob in obstacles)
final = float(np.linalg.norm(paths[-1] - policy.goal, axis=1).max())
print(
    f"numpy: {len(starts)} starts, smallest Gamma on the paths {min_gamma:.4f} (> 1: outside), worst final distance {final:.3g}"
)

# C: obstacles are an array of sdsef_obstacle structs, passed at every call (nothing is baked in).
subprocess.run([*sdsef_cli, "export", model, "--c", str(out / "c")], check=True)
cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
src, lib_path = out / "c" / "sdsef_model.c", out / "c" / "libsdsef.so"
subprocess.run([cc, "-O2", "-std=c99", "-shared", "-fPIC", str(src), "-o", str(lib_path), "-lm"], check=True)
lib = ctypes.CDLL(str(lib_path))
vec = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
for fn, last in (("sdsef_velocity_obstacles", vec), ("sdsef_step_obstacles", ctypes.c_double)):
    getattr(lib, fn).argtypes = [vec, ctypes.c_void_p, ctypes.c_int, last]
    getattr(lib, fn).restype = ctypes.c_int  # 0 ok, 3 a bad obstacle (or one holding the goal), 4 x inside one

table = c_obstacles(obstacles, policy.n_dim)
lo, hi = policy.data_box
X = np.random.default_rng(0).uniform(lo, hi, (1000, policy.n_dim))
X = X[np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)]
worst, xdot = 0.0, np.zeros(policy.n_dim)
for x in X:
    assert lib.sdsef_velocity_obstacles(x, ctypes.addressof(table), len(table), xdot) == 0
    want = policy.velocity(x)
    worst = max(worst, float(np.linalg.norm(xdot - want) / np.linalg.norm(want)))
print(f"C vs numpy, {len(X)} points around the obstacles: max relative difference {worst:.2e}")

# A control loop at 100 Hz whose sphere drifts across the path: the caller moves it each cycle.
drifting = Sphere(obstacles[0].center, obstacles[0].radius, velocity=[0.0, 2.0])  # data units / s
x, t, closest = starts[0].copy(), 0.0, np.inf
for _ in range(3000):
    now = [drifting.moved(t), *obstacles[1:]]
    table = c_obstacles(now, policy.n_dim)  # the obstacles where they are now, with their velocities
    assert lib.sdsef_step_obstacles(x, ctypes.addressof(table), len(table), 0.01) == 0
    t += 0.01
    closest = min(closest, *(float(ob.moved(0.01).gamma(x)) for ob in now))
    if np.linalg.norm(x - policy.goal) < 0.5:
        break
print(f"C loop with a moving sphere: smallest Gamma {closest:.4f} (> 1: outside)")
print(f"final_distance={np.linalg.norm(x - policy.goal):.6g}")
