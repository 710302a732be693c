"""Latency and agreement of one pose query three ways: JAX, the numpy runtime, the C export (issue 15).

    python benchmarks/pose_latency.py [MODEL] [--repeats N]

MODEL is a pose ``.sdsef`` file (``sdsef fit DATA --quat wxyz``); without one, a pose model of the
default size (K = 10 coupling layers, m = 200 features, learned speed) with random weights on the
6-D chart is built. The queries are poses with positions uniform in the data box and orientations
up to 150° from the goal about uniform axes. Reported: the median time of one
``pose_velocity(p, q)`` for

- JAX: ``jax.jit`` of :meth:`sdsef.model.pose.PosePolicy.pose_velocity`, float32 (the training precision);
- ``sdsef.runtime``: :meth:`~sdsef.runtime.RuntimePosePolicy.pose_velocity`, numpy float64;
- the C export's ``sdsef_pose_velocity`` (``cc -O2 -std=c99``), timed by a driver over many calls;

and the largest relative difference of (v, ω) of the runtime and of C against JAX in float64 over
1000 poses (issue 15 asks ≤ 1e-9, with ≤ 100 µs for the runtime and ≤ 10 µs for C). The load
average is printed: absolute times are only comparable between runs on an idle machine.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

try:
    import sdsef  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from latency import default_model, median_time  # the sibling benchmark

N_AGREE = 1000
MAX_ANGLE_DEG = 150.0

TIMING_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "sdsef_model.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* argv: queries per timing, timings, poses file (7 doubles per line). Prints the median s per query. */
int main(int argc, char **argv)
{
    int per = atoi(argv[1]), reps = atoi(argv[2]), n = 0, i, r, k;
    static double pts[1000][7];
    double v[3], w[3], *times = malloc(sizeof(double) * (size_t)reps);
    volatile double sink = 0.0;
    FILE *in = fopen(argv[3], "r");
    while (n < 1000) {
        for (i = 0; i < 7; ++i)
            if (fscanf(in, "%lf", &pts[n][i]) != 1) goto done;
        ++n;
    }
done:
    fclose(in);
    for (r = 0; r < reps; ++r) {
        double t0 = now();
        for (k = 0; k < per; ++k) {
            sdsef_pose_velocity(pts[k % n], pts[k % n] + 3, v, w);
            sink += v[0] + w[0];
        }
        times[r] = (now() - t0) / per;
    }
    qsort(times, (size_t)reps, sizeof(double), cmp);
    printf("%.9g\n", times[reps / 2]);
    (void)sink;
    return 0;
}
"""


def random_pose_model(path: Path) -> None:
    """A default-size pose model with random weights: the 2-D benchmark model's recipe on a 6-D chart."""
    from sdsef.core import rotations
    from sdsef.model import io
    from sdsef.model.pose import PosePolicy

    chart = Path(path).with_suffix(".chart.sdsef")
    default_model(chart, n_dim=6)
    policy = io.load(chart)
    policy = policy.with_goal(policy.goal.at[3:].set(0.0))
    goal_q = rotations.quat_normalize(np.array([0.3, -0.5, 0.7, 0.2]))
    io.save(PosePolicy.from_policy(policy, goal_q), path, source={"spec": "random weights (pose_latency.py)"})


def poses(runtime, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` positions uniform in the data box and orientations up to 150° from the goal, either sign."""
    from sdsef.core import rotations

    rng = np.random.default_rng(seed)
    lo, hi = runtime.policy.data_box
    p = rng.uniform(lo[:3], hi[:3], (n, 3))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = np.radians(rng.uniform(0.0, MAX_ANGLE_DEG, n)) / 2
    rel = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], axis=1)
    return p, rotations.absolute(rel, runtime.goal_quaternion) * rng.choice([-1.0, 1.0], (n, 1))


def jax_reference(model: Path, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(v, ω) of the JAX pose policy in float64."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from sdsef.model import io

    pose = io.load(model)
    pose = jax.tree_util.tree_map(lambda a: a.astype(np.float64) if hasattr(a, "astype") else a, pose)
    v, w = jax.jit(lambda pp, a, b: pp.pose_velocity(a, b))(pose, p, q)
    jax.config.update("jax_enable_x64", False)
    return np.asarray(v), np.asarray(w)


def bench_jax(model: Path, p: np.ndarray, q: np.ndarray, repeats: int) -> float:
    import jax
    import jax.numpy as jnp

    from sdsef.model import io

    pose = io.load(model)
    f = jax.jit(lambda pp, a, b: pp.pose_velocity(a, b))
    a, b = jnp.asarray(p, jnp.float32), jnp.asarray(q, jnp.float32)
    jax.block_until_ready(f(pose, a, b))
    return median_time(lambda: jax.block_until_ready(f(pose, a, b)), 200, repeats)


def build_c(model: Path, tmp: Path, p: np.ndarray, q: np.ndarray) -> tuple[Path, ctypes.CDLL] | None:
    """The timing driver and a shared library of the exported model, or None without a C compiler."""
    import shutil

    from sdsef.export_c import export_c

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    export_c(model, tmp)
    (tmp / "timing.c").write_text(TIMING_DRIVER)
    np.savetxt(tmp / "poses.txt", np.concatenate([p, q], axis=1), fmt="%.17g")
    exe, lib = tmp / "timing", tmp / "libsdsef.so"
    base = [cc, "-O2", "-std=c99", f"-I{tmp}"]
    subprocess.run([*base, str(tmp / "timing.c"), str(tmp / "sdsef_model.c"), "-o", str(exe), "-lm"], check=True)
    subprocess.run([*base, "-shared", "-fPIC", str(tmp / "sdsef_model.c"), "-o", str(lib), "-lm"], check=True)
    return exe, ctypes.CDLL(str(lib))


def c_velocities(lib: ctypes.CDLL, p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    doubles = ctypes.POINTER(ctypes.c_double)
    lib.sdsef_pose_velocity.argtypes = [doubles] * 4
    v, w = np.zeros_like(p), np.zeros_like(p)
    for i in range(len(p)):
        vi, wi = np.zeros(3), np.zeros(3)
        args = (np.ascontiguousarray(a) for a in (p[i], q[i], vi, wi))
        if lib.sdsef_pose_velocity(*(a.ctypes.data_as(doubles) for a in args)) != 0:
            raise RuntimeError(f"sdsef_pose_velocity failed at pose {i}")
        v[i], w[i] = vi, wi
    return v, w


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """The largest ‖a − b‖ / max(‖b‖, 1e-12) over rows."""
    return float(np.max(np.linalg.norm(a - b, axis=1) / np.maximum(np.linalg.norm(b, axis=1), 1e-12)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", help="pose .sdsef file (default: a random K=10, m=200 pose model)")
    ap.add_argument("--repeats", type=int, default=15, help="timings per measurement (median reported)")
    args = ap.parse_args(argv)
    import sdsef.runtime

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = Path(args.model) if args.model else tmp / "random_pose.sdsef"
        if not args.model:
            random_pose_model(model)
        runtime = sdsef.runtime.load_pose(model)
        p, q = poses(runtime, N_AGREE)
        v_ref, w_ref = jax_reference(model, p, q)
        v_rt, w_rt = runtime.pose_velocity(p, q)
        agree = {"runtime": max(rel_err(v_rt, v_ref), rel_err(w_rt, w_ref))}
        rows = [("JAX jit (float32)", bench_jax(model, p[:1], q[:1], args.repeats))]
        runtime.pose_velocity(p[0], q[0])
        rows.append(
            (
                "sdsef.runtime (numpy, float64)",
                median_time(lambda: runtime.pose_velocity(p[0], q[0]), 500, args.repeats),
            )
        )
        built = build_c(model, tmp, p, q)
        if built is None:
            rows.append(("C export: no C compiler", float("nan")))
        else:
            exe, lib = built
            v_c, w_c = c_velocities(lib, p, q)
            agree["C"] = max(rel_err(v_c, v_ref), rel_err(w_c, w_ref))
            out = subprocess.run(
                [str(exe), "2000", str(max(args.repeats, 5)), str(tmp / "poses.txt")],
                check=True,
                capture_output=True,
                text=True,
            ).stdout
            rows.append(("C export (cc -O2)", float(out)))
    cm = runtime.policy.compiled
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"model: {Path(args.model).name if args.model else 'random weights'}, chart n = 6, K = {len(cm.layers)}, "
        f"m = {cm.layers[0].n_features}, speed = {cm.speed is not None}"
    )
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.2f}\n")
    print(f"{'implementation':34s} {'single pose query':>18s}")
    for name, seconds in rows:
        print(f"{name:34s} {seconds * 1e6:15.1f} us")
    print(f"\nagreement with JAX float64 over {N_AGREE} poses (largest relative difference of v and w):")
    for name, err in agree.items():
        print(f"  {name:10s} {err:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
