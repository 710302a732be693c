"""Run a saved model with the numpy runtime in a simulated 100 Hz control loop; the goal moves mid-run.

    python examples/runtime_control_loop.py [OUTDIR] [--model MODEL]      # or set SDSEF_EXAMPLES_OUT

Without --model it first fits lasa:Angle with the CLI (short fit) into OUTDIR/angle.sdsef.
Writes OUTDIR/loop.csv (t, x0.., goal0..) and prints `final_distance=<value>`.
"""

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import sdsef.runtime  # numpy only: this import does not load JAX (a robot needs no JAX)

ap = argparse.ArgumentParser()
ap.add_argument("outdir", nargs="?", default=os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
ap.add_argument("--model", help="a .sdsef file (default: fit one)")
args = ap.parse_args()
out = Path(args.outdir)
out.mkdir(parents=True, exist_ok=True)
model = args.model or str(out / "angle.sdsef")
if not args.model:  # 300 steps for speed; `sdsef fit lasa:Angle --out angle.sdsef` (1500 steps) is the default
    cli = [sys.executable, "-m", "sdsef", "fit", "lasa:Angle", "--out", model, "--steps", "300", "-q", "--no-check"]
    subprocess.run(cli, check=True)

policy = sdsef.runtime.load(model)  # Chebyshev tables built at load time; immutable, thread-safe
lo, hi = policy.data_box
x = lo.copy()  # start at a corner of the training data's box
dt = 0.01  # 100 Hz
moved = policy.goal + 0.2 * (hi - lo)  # the object was moved: a new goal, 20 % of the range away

rows = []
active = policy
for tick in range(3000):  # at most 30 s
    t = tick * dt
    if tick == 100:  # after 1 s the goal moves: a new policy, the learned field translated rigidly
        # (with_goal(g, preserve="field") would keep ψ in place and move only the attractor). The speed
        # limit scales fast commands down by a positive factor: still globally stable.
        active = policy.with_goal(moved).with_max_speed(200.0)
    xdot = active.velocity(x)  # desired velocity, data units / s (raises ValueError on a NaN state)
    # On a robot: send xdot to the velocity controller, wait for the next tick, read x back.
    # Here a perfect velocity-controlled robot: explicit Euler.
    x = x + dt * xdot
    rows.append((t + dt, *x, *active.goal))
    if tick > 100 and np.linalg.norm(x - moved) < 0.05:
        break

header = ",".join(["t", *(f"x{i}" for i in range(policy.n_dim)), *(f"goal{i}" for i in range(policy.n_dim))])
np.savetxt(out / "loop.csv", rows, delimiter=",", header=header, comments="", fmt="%.6g")
print(f"{len(rows)} ticks ({rows[-1][0]:.2f} s), final state {x.round(3).tolist()}, goal {moved.round(3).tolist()}")
print(f"final_distance={np.linalg.norm(x - moved):.6g}")
print(f"wrote {out / 'loop.csv'}")
