"""Export a model as C99, compile it into a shared library and call it from Python through ctypes.

    python examples/export_c_ctypes.py [OUTDIR] [--model MODEL]      # or set SDSEF_EXAMPLES_OUT

Without --model it first fits lasa:Angle (a short CLI fit). Writes OUTDIR/c/: sdsef_model.h/.c, libsdsef.so.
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

import sdsef.runtime

ap = argparse.ArgumentParser()
ap.add_argument("outdir", nargs="?", default=os.environ.get("SDSEF_EXAMPLES_OUT") or tempfile.mkdtemp())
ap.add_argument("--model", help="a .sdsef file (default: fit one)")
args = ap.parse_args()
out = Path(args.outdir)
out.mkdir(parents=True, exist_ok=True)
model = args.model or str(out / "angle.sdsef")
sdsef_cli = [sys.executable, "-m", "sdsef"]  # the `sdsef` command, wherever the script is
if not args.model:  # 300 steps for speed; the default fit (no --steps) takes 1500 on a LASA shape
    subprocess.run([*sdsef_cli, "fit", "lasa:Angle", "--out", model, "--steps", "300", "-q", "--no-check"], check=True)

# sdsef_model.h/.c: only <math.h>, no heap, reentrant; --exact would give a small table-free source.
subprocess.run([*sdsef_cli, "export", model, "--c", str(out / "c")], check=True)
cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")  # -O2; never -ffast-math (IEEE sin/cos)
src, lib_path = out / "c" / "sdsef_model.c", out / "c" / "libsdsef.so"
subprocess.run([cc, "-O2", "-std=c99", "-shared", "-fPIC", str(src), "-o", str(lib_path), "-lm"], check=True)

lib = ctypes.CDLL(str(lib_path))
vec = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
lib.sdsef_velocity.argtypes, lib.sdsef_velocity.restype = [vec, vec], ctypes.c_int  # 0 = ok
lib.sdsef_step.argtypes, lib.sdsef_step.restype = [vec, ctypes.c_double], ctypes.c_int  # Euler, in place

policy = sdsef.runtime.load(model)  # the same field in numpy, for comparison
lo, hi = policy.data_box
worst, xdot = 0.0, np.zeros(policy.n_dim)
for x in np.random.default_rng(0).uniform(lo, hi, size=(1000, policy.n_dim)):
    assert lib.sdsef_velocity(x, xdot) == 0
    worst = max(worst, np.linalg.norm(xdot - policy.velocity(x)) / np.linalg.norm(policy.velocity(x)))
print(f"C vs numpy runtime, 1000 points in the data box: max relative difference {worst:.2e}")

code = lib.sdsef_velocity(np.full(policy.n_dim, np.nan), xdot)  # a sensor glitch: NaN state
print(f"NaN state -> code {code} (SDSEF_ERR_NONFINITE = 1), xdot = {xdot.tolist()} (zeroed)")

x = lo.copy()  # open loop at 100 Hz from a corner of the data box
for _ in range(3000):
    if lib.sdsef_step(x, 0.01) != 0 or np.linalg.norm(x - policy.goal) < 0.05:
        break
print(f"final_distance={np.linalg.norm(x - policy.goal):.6g}")
print(f"wrote {lib_path}")
