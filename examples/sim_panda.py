"""Drive a simulated Franka Panda (PyBullet, headless) with a learned policy: reproduce the demos, then push the arm.

    pip install -e ".[sim]"
    python examples/sim_panda.py [OUTDIR] [--model MODEL --data DATA.npz]      # or set SDSEF_EXAMPLES_OUT

Without --model it writes three synthetic reaches inside the Panda's workspace (metres, the robot's
base frame) to OUTDIR/reach.npz and fits them with the CLI (a short fit). Writes OUTDIR/reproduce_*.png
and OUTDIR/push_*.png and prints a line per run and `final_distance=<the largest final error, m>`.
"""

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import sdsef.runtime  # numpy only: what a robot runs
import sdsef.sim  # PyBullet: the sim extra
from sdsef.sim.demos import reach_demos
from sdsef.sim.figures import save_figures

ap = argparse.ArgumentParser()
ap.add_argument("outdir", nargs="?", default=os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
ap.add_argument("--model", help="a .sdsef file fitted on positions in metres (default: fit one)")
ap.add_argument("--data", help="its demonstrations, an .npz with `positions` [demos, T, 3] in metres")
args = ap.parse_args()
out = Path(args.outdir)
out.mkdir(parents=True, exist_ok=True)
if args.model:
    model, data = args.model, args.data
else:  # 300 steps for speed; `sdsef fit reach.npz --out reach.sdsef` (no --steps) is the default fit
    model, data = str(out / "reach.sdsef"), str(out / "reach.npz")
    np.savez(data, positions=reach_demos(3), dt=0.01)
    cli = [sys.executable, "-m", "sdsef", "fit", data, "--out", model, "--steps", "300", "-q", "--no-check"]
    subprocess.run(cli, check=True)
if data is None:
    sys.exit("--model needs --data (the demonstrations, in metres)")
with np.load(data) as npz:
    demos = list(npz["positions"][:, :, :3])

policy = sdsef.runtime.load(model)  # or sdsef.export_c.library.CompiledPolicy.build(policy, folder): the C code
config = sdsef.sim.SimConfig(frames=5)  # 1 kHz control, 1 kHz physics, 5 mm goal radius, a 10 cm push
worst = 0.0
for scenario in (sdsef.sim.reproduce, sdsef.sim.push):
    result = scenario(policy, demos, config)
    for i, r in enumerate(result.reports):
        print(
            f"{result.name} start {i}: reached in {r.time_to_goal:.2f} s, final error {r.final_error * 1000:.2f} mm, "
            f"path {r.path_deviation * 1000:.2f} mm from the policy's rollout, closest joint limit "
            f"{r.min_joint_margin:.2f} rad, fastest joint {r.max_speed_fraction:.0%} of its limit"
        )
        worst = max(worst, r.final_error)
    print(
        f"{result.name}: {'all starts pass' if not result.misses() else result.misses()} ({result.wall_seconds:.1f} s)"
    )
    for path in save_figures(result, demos, out / result.name):
        print(f"wrote {path}")
print(f"final_distance={worst:.6g}")
