"""Fitting K LASA shapes one after the other vs in worker processes; prints the ratio.

    python benchmarks/fit_many.py [--shapes A B ...] [--steps N] [--workers 2] [--modes seq pool ...]

Modes (each starts cold: the persistent compilation cache is off here):

* ``seq``: :func:`sdsef.training.train` shape after shape in this process (one
  compilation, then the shapes share it): what ``fit_many(workers=1)`` does;
* ``pool``: :func:`sdsef.parallel.fits.fit_many` with ``--workers`` spawned
  processes, each compiling once (XLA's default threading in each);
* ``pool-single-thread``: the same pool with XLA limited to one thread per
  worker, to see whether that helps (it did not, on 2 cores);
* ``pool1``: one worker process, to see what a process of its own costs;
* ``batched``: ``fit_many(batched=True)``, all shapes as one vmapped step in
  this process (:mod:`sdsef.training.batched`, the path meant for GPUs; its
  per-fit CPU column is the whole batch's).

For every fit it prints the wall time and the CPU time of its process (all
threads), so that a machine shared with other jobs shows as wall >> CPU.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from sdsef.data import load_lasa
from sdsef.parallel.fits import fit_many, map_in_workers, to_host
from sdsef.training import FitConfig, train

# One thread for XLA's CPU operations in each worker (the "pool-single-thread" mode).
SINGLE_THREAD_FLAGS = "--xla_cpu_multi_thread_eigen=false"

DEFAULT_SHAPES = ["Angle", "Leaf_2", "CShape", "GShape"]


def timed_fit(demos, config):
    """``(result with numpy arrays, CPU seconds of this process during the fit)``."""
    cpu = time.process_time()
    result = train(demos, config)
    return to_host(result), time.process_time() - cpu


def _max_difference(a, b) -> float:
    import jax

    return max(
        float(np.max(np.abs(np.asarray(la) - np.asarray(lb)), initial=0.0))
        for ra, rb in zip(a, b)
        for la, lb in zip(jax.tree.leaves(ra.policy), jax.tree.leaves(rb.policy))
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=DEFAULT_SHAPES)
    parser.add_argument("--steps", type=int, default=FitConfig().steps)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--modes", nargs="+", default=["seq", "pool"], choices=["seq", "pool", "pool-single-thread", "pool1", "batched"]
    )
    args = parser.parse_args()

    demos = [load_lasa(name) for name in args.shapes]
    config = FitConfig(steps=args.steps, progress=False)
    jobs = [(d, config) for d in demos]
    print(
        f"{len(demos)} shapes ({', '.join(args.shapes)}), {args.steps or 'data-sized'} steps, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start"
    )
    walls, results = {}, {}
    for mode in args.modes:
        start = time.perf_counter()
        if mode == "seq":
            out = [timed_fit(*job) for job in jobs]
        elif mode == "batched":
            cpu = time.process_time()
            batch = fit_many(demos, config, batched=True)
            out = [(r, time.process_time() - cpu) for r in batch]
        else:
            workers = 1 if mode == "pool1" else args.workers
            flags = SINGLE_THREAD_FLAGS if mode == "pool-single-thread" else None
            out = map_in_workers(timed_fit, jobs, workers, xla_flags=flags)
        walls[mode] = time.perf_counter() - start
        results[mode] = [r for r, _ in out]
        fits = ", ".join(f"{n} {r.seconds:.1f}/{cpu:.1f}" for n, (r, cpu) in zip(args.shapes, out))
        print(f"{mode:>21}: {walls[mode]:6.1f} s wall; per fit wall/CPU s: {fits}", flush=True)

    if "seq" in walls:
        seq = results["seq"]
        print(f"single-shape fit: {seq[0].seconds:.1f} s with compilation, "
              f"then {np.mean([r.seconds for r in seq[1:]] or [np.nan]):.1f} s per shape")  # fmt: skip
        for mode in walls:
            if mode != "seq":
                print(
                    f"sequential / {mode} = {walls['seq'] / walls[mode]:.2f} (above 1: {mode} is faster); "
                    f"max |parameter difference| {_max_difference(seq, results[mode]):.2g}"
                )


if __name__ == "__main__":
    main()
