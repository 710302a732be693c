"""Fit one LASA handwriting shape and draw its streamlines, demonstrations and reproductions.

    python examples/fit_and_plot_lasa.py [OUTDIR]      # or set SDSEF_EXAMPLES_OUT

Writes OUTDIR/angle.png (default OUTDIR: a new temporary folder) and prints the metrics.
"""

import os
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display needed
import matplotlib.pyplot as plt
import numpy as np

import sdsef

out = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
out.mkdir(parents=True, exist_ok=True)

demos = sdsef.load_demos("lasa:Angle")  # 7 demos, preprocessed as in the paper, LASA units

# A short fit (300 steps) keeps the example quick. The defaults, sdsef.FitConfig(), take 1500 steps
# on a LASA shape (steps=None: by the data's size) and reach the accuracy of the authors' code.
config = sdsef.FitConfig(steps=300, progress=False)
policy = sdsef.train(demos, config).policy

result = sdsef.evaluate(policy, demos)  # reproductions by Euler from each demo's start, at the data's dt
print(f"RMSE {result.rmse:.2f}  avg DTWD {result.dtwd:.2f}  Frechet {result.frechet:.2f} ({result.units})")

# The field on a grid over the data box grown by 25 % (the policy takes a batch [B, n], data units).
lo, hi = demos.bounds()
lo, hi = lo - 0.25 * (hi - lo), hi + 0.25 * (hi - lo)
xs, ys = np.linspace(lo[0], hi[0], 60), np.linspace(lo[1], hi[1], 60)
X, Y = np.meshgrid(xs, ys)
V = np.asarray(policy(np.stack([X.ravel(), Y.ravel()], axis=1)))

fig, ax = plt.subplots(figsize=(6, 5))
ax.streamplot(X, Y, V[:, 0].reshape(X.shape), V[:, 1].reshape(X.shape), color="0.7", density=1.2)
for demo, repro in zip(demos.trajectories, result.reproductions):
    ax.plot(demo[:, 0], demo[:, 1], "k:", lw=1.6)
    ax.plot(repro[:, 0], repro[:, 1], "r-", lw=1.2)
ax.plot(*policy.goal, marker="*", ms=14, mfc="gold", mec="k")
ax.set_title("Angle: demos (dotted), reproductions (red)")
ax.set_aspect("equal")
fig.savefig(out / "angle.png", dpi=120)
print(f"wrote {out / 'angle.png'}")
