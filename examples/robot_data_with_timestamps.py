"""Robot-style recordings: a 3-D reach with uneven time stamps, saved as .npz, loaded, fitted, evaluated.

    python examples/robot_data_with_timestamps.py [OUTDIR]      # or set SDSEF_EXAMPLES_OUT

Writes OUTDIR/reach.npz (the recording) and OUTDIR/reach.sdsef (the model); prints the metrics.
"""

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

import sdsef

out = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
out.mkdir(parents=True, exist_ok=True)
rng = np.random.default_rng(0)

# Four demos of a reach in metres, ~100 Hz with jittered stamps and different lengths. They end
# within a few mm of each other: the loader takes the mean end point as the goal and the fit
# blends each demo onto it (more than 5 % of the data's range apart would be refused).
goal = np.array([0.55, 0.10, 0.25])
arrays = {}
for i in range(4):
    t = np.cumsum(rng.uniform(0.007, 0.013, size=150 + 20 * i))  # uneven steps, seconds
    t -= t[0]
    tau = (t / t[-1])[:, None]
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # minimum-jerk timing: at rest at both ends
    start = np.array([0.30, -0.20, 0.10]) + rng.uniform(-0.05, 0.05, 3)
    lift = np.array([0.0, 0.0, 0.15]) * np.sin(np.pi * s)  # up and over
    end = goal + rng.normal(0, 0.002, 3)
    arrays[f"positions_{i}"] = start + (end - start) * s + lift  # [T_i, 3]
    arrays[f"time_{i}"] = t  # [T_i], strictly increasing
# Demos of one length could be stored as positions [demos, T, n] and time [demos, T] instead; a
# CSV with a header "demo,t,x,y,z" (or a folder with one CSV per demo) works the same way.
np.savez(out / "reach.npz", **arrays)

# Uneven stamps are resampled by linear interpolation to one uniform step: the median time
# difference (or dt=...), on a grid that ends on each demo's last stamp, so the goal sample is kept.
demos = sdsef.load_demos(str(out / "reach.npz"))
print(f"{demos.n_demos} demos, n = {demos.n_dim}, dt = {demos.dt:.4f} s, lengths {demos.lengths}")

# A short fit for speed. With the defaults (FitConfig(), steps=None) this data gets 1500 steps
# (at least 1500 and at least 85 passes over the samples, at most 4000).
config = sdsef.FitConfig(steps=400, progress=False)
policy = sdsef.train(demos, config).policy
# demos= records the data box (for `sdsef check`), source= the data (for `sdsef evaluate reach.sdsef`).
source = {"spec": str((out / "reach.npz").resolve()), "dt": None, "columns": None}
sdsef.save(policy, out / "reach.sdsef", config=config, source=source, demos=demos)

result = sdsef.evaluate(policy, demos)
lo, hi = demos.bounds()
print(
    f"RMSE {result.rmse * 1000:.1f} mm, avg DTWD {result.dtwd * 1000:.1f} mm "
    f"({100 * result.dtwd / (hi - lo).max():.2f} % of the largest range), Frechet {result.frechet * 1000:.1f} mm"
)
print(f"wrote {out / 'reach.npz'} and {out / 'reach.sdsef'}")
