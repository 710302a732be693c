"""Inference latency of one policy three ways: JAX, the numpy runtime, the C export.

    python benchmarks/latency.py [MODEL] [--repeats N] [--native]

(with ``PYTHONPATH=src`` when sdsef is not installed). MODEL is a ``.sdsef``
file; without one, a 2-D model of the paper's size (K = 10 coupling layers,
m = 200 features, learned speed) with random weights is built. Reported: the
median time of one query ``f(x)`` and of a batch of 10,000 queries for

- JAX: ``jax.jit(policy)``, float32 (the training precision), ``block_until_ready``;
- ``sdsef.runtime``: numpy, float64, ``velocity(x)`` on ``[2]`` and on ``[10000, 2]``;
- the C export, compiled with ``cc -O2 -std=c99`` (``--native`` adds a
  ``-O2 -march=native`` build): a driver times many single calls, and the batch
  is 10,000 successive calls.

and the speed-up over the authors' PyTorch implementation as reported, 8.3 ms
per query and 0.62 s per 10,000-point batch. The machine's load average is
printed too: the numbers are only comparable between runs on an idle machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

try:
    import sdsef  # noqa: F401
except ImportError:  # run from a checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

AUTHORS_SINGLE_S = 8.3e-3
AUTHORS_BATCH_S = 0.62
BATCH = 10_000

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

/* argv: number of queries per timing, number of timings, points file (n doubles per line).
   Prints the median seconds per query. */
int main(int argc, char **argv)
{
    int per = atoi(argv[1]), reps = atoi(argv[2]), npts = 0, i, r, k;
    static double pts[10000][SDSEF_DIM];
    double f[SDSEF_DIM], *times = malloc(sizeof(double) * (size_t)reps);
    volatile double sink = 0.0;
    FILE *in = fopen(argv[3], "r");
    while (npts < 10000) {
        for (i = 0; i < SDSEF_DIM; ++i)
            if (fscanf(in, "%lf", &pts[npts][i]) != 1) goto done;
        ++npts;
    }
done:
    fclose(in);
    for (r = 0; r < reps; ++r) {
        double t0 = now();
        for (k = 0; k < per; ++k) {
            sdsef_velocity(pts[k % npts], f);
            sink += f[0];
        }
        times[r] = (now() - t0) / per;
    }
    qsort(times, (size_t)reps, sizeof(double), cmp);
    printf("%.9g\n", times[reps / 2]);
    (void)sink;
    return 0;
}
"""


def default_model(path: Path, seed: int = 0, n_dim: int = 2) -> None:
    """An ``n_dim``-D (default 2), K = 10, m = 200 policy with random weights, saved to ``path``."""
    import jax.numpy as jnp

    from sdsef.data.demos import Demonstrations
    from sdsef.model import io
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig, initial_policy

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, 100)[:, None]
    start = np.resize(np.array([-30.0, 10.0]), n_dim)
    trajs = tuple(start * (1 - t) ** 2 + rng.uniform(-8, 8, n_dim) * np.sin(np.pi * t) * (1 - t) for _ in range(7))
    demos = Demonstrations(trajs, dt=0.02, name="synthetic")
    config = FitConfig(model=ModelConfig(n_layers=10, n_features=200), progress=False, seed=seed)
    policy = initial_policy(demos, config)

    def rand(a, s=0.1):
        return jnp.asarray(s * rng.standard_normal(np.shape(a)), jnp.float32)

    layers = tuple(
        dataclasses.replace(layer, scale_weights=rand(layer.scale_weights), shift_weights=rand(layer.shift_weights))
        for layer in policy.flow.layers
    )
    speed = dataclasses.replace(policy.speed, weights=rand(policy.speed.weights))
    policy = dataclasses.replace(policy, flow=dataclasses.replace(policy.flow, layers=layers), speed=speed)
    io.save(policy, path, source={"spec": "random weights (benchmarks/latency.py)"})


def median_time(fn, number: int, repeats: int) -> float:
    return float(np.median(np.array(timeit.repeat(fn, number=number, repeat=repeats)) / number))


def bench_jax(model: Path, x1: np.ndarray, xb: np.ndarray, repeats: int) -> tuple[float, float]:
    import jax
    import jax.numpy as jnp

    from sdsef.model import io

    policy = io.load(model)
    f = jax.jit(lambda p, x: p(x))
    x1j, xbj = jnp.asarray(x1, jnp.float32), jnp.asarray(xb, jnp.float32)
    f(policy, x1j).block_until_ready()
    f(policy, xbj).block_until_ready()
    single = median_time(lambda: f(policy, x1j).block_until_ready(), 200, repeats)
    batch = median_time(lambda: f(policy, xbj).block_until_ready(), 1, repeats)
    return single, batch


def bench_runtime(model: Path, x1: np.ndarray, xb: np.ndarray, repeats: int) -> tuple[float, float]:
    import sdsef.runtime

    policy = sdsef.runtime.load(model)
    policy.velocity(x1)
    single = median_time(lambda: policy.velocity(x1), 500, repeats)
    batch = median_time(lambda: policy.velocity(xb), 1, max(3, repeats // 3))
    return single, batch


def bench_c(model: Path, xb: np.ndarray, repeats: int, flags: list[str]) -> tuple[float, float] | None:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    from sdsef.export_c import export_c

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        export_c(model, tmp)
        (tmp / "timing.c").write_text(TIMING_DRIVER)
        np.savetxt(tmp / "points.txt", xb, fmt="%.17g")
        exe = tmp / "timing"
        subprocess.run(
            [
                cc,
                *flags,
                "-std=c99",
                f"-I{tmp}",
                str(tmp / "timing.c"),
                str(tmp / "sdsef_model.c"),
                "-o",
                str(exe),
                "-lm",
            ],
            check=True,
        )

        def timed(per: int, reps: int) -> float:
            out = subprocess.run(
                [str(exe), str(per), str(reps), str(tmp / "points.txt")], check=True, capture_output=True, text=True
            ).stdout
            return float(out)

        single = timed(2000, max(repeats, 5))
        batch_per_query = timed(BATCH, max(3, repeats // 3))
    return single, batch_per_query * BATCH


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", help=".sdsef file (default: a random K=10, m=200, 2-D model)")
    ap.add_argument("--repeats", type=int, default=15, help="timings per measurement (median reported)")
    ap.add_argument("--native", action="store_true", help="also time a -O2 -march=native build of the C export")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        if args.model:
            model = Path(args.model)
        else:
            model = Path(tmp) / "random_k10_m200.sdsef"
            default_model(model)
        import sdsef.runtime

        rp = sdsef.runtime.load(model)
        # Queries uniform in the demonstrations' bounding box, where a controller works.
        rng = np.random.default_rng(0)
        lo, hi = rp.data_box
        xb = rng.uniform(lo, hi, (BATCH, rp.n_dim))
        x1 = xb[0]

        rows = []
        rows.append(("JAX jit (float32)", *bench_jax(model, x1, xb, args.repeats)))
        rows.append(("sdsef.runtime (numpy, float64)", *bench_runtime(model, x1, xb, args.repeats)))
        builds = [["-O2"]] + ([["-O2", "-march=native"]] if args.native else [])
        for flags in builds:
            res = bench_c(model, xb, args.repeats, flags)
            if res is None:
                rows.append((f"C export ({' '.join(flags)}): no C compiler", float("nan"), float("nan")))
            else:
                rows.append((f"C export (cc {' '.join(flags)})", *res))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"model: {model.name if args.model else 'random weights'}, n = {rp.n_dim}, "
        f"K = {rp.n_layers}, m = {rp.compiled.layers[0].n_features}, speed = {rp.compiled.speed is not None}"
    )
    print(f"machine: {os.cpu_count()} CPUs, load average {load:.2f}")
    print()
    head = f"{'implementation':34s} {'single query':>14s} {'vs 8.3 ms':>10s} {'10,000 batch':>14s} {'vs 0.62 s':>10s}"
    print(head)
    print("-" * len(head))
    for name, single, batch in rows:
        print(
            f"{name:34s} {single * 1e6:11.1f} us {AUTHORS_SINGLE_S / single:9.1f}x "
            f"{batch * 1e3:11.2f} ms {AUTHORS_BATCH_S / batch:9.1f}x"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
