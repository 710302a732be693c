"""Fitting K LASA shapes one after the other vs in worker processes; prints the ratio.

    python benchmarks/fit_many.py [--shapes A B ...] [--steps N] [--workers 2] [--no-flags-too]

The sequential fit runs in this process (one compilation, then the shapes share
it); the batched fit uses :func:`sdsef.fit_many.fit_many` with ``--workers``
spawned processes, each compiling once. Both start cold: the persistent
compilation cache is off here. ``--no-flags-too`` adds a pool run whose workers
keep XLA's default threading, to see whether limiting it to one thread helps.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from sdsef.data import load_lasa
from sdsef.fit import FitConfig, train
from sdsef.fit_many import _train_in_worker, fit_many, map_in_workers

DEFAULT_SHAPES = ["Angle", "Leaf_2", "CShape", "GShape"]


def _check_same(a, b) -> float:
    """Largest absolute difference between two lists of results' parameters."""
    import jax

    worst = 0.0
    for ra, rb in zip(a, b):
        for la, lb in zip(jax.tree.leaves(ra.policy), jax.tree.leaves(rb.policy)):
            worst = max(worst, float(np.max(np.abs(np.asarray(la) - np.asarray(lb)), initial=0.0)))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shapes", nargs="+", default=DEFAULT_SHAPES)
    parser.add_argument("--steps", type=int, default=FitConfig().steps)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-flags-too", action="store_true", help="also time workers without the XLA flags")
    args = parser.parse_args()

    demos = [load_lasa(name) for name in args.shapes]
    config = FitConfig(steps=args.steps, progress=False)
    print(f"{len(demos)} shapes ({', '.join(args.shapes)}), {args.steps} steps max, {os.cpu_count()} CPUs")

    start, cpu = time.perf_counter(), time.process_time()
    sequential = [train(d, config) for d in demos]
    seq_wall, seq_cpu = time.perf_counter() - start, time.process_time() - cpu
    per_shape = ", ".join(f"{n} {r.seconds:.1f} s/{r.n_steps}" for n, r in zip(args.shapes, sequential))
    print(f"sequential: {seq_wall:.1f} s wall, {seq_cpu / seq_wall:.2f} cores busy; per shape: {per_shape}")
    print(f"  single-shape fit: first {sequential[0].seconds:.1f} s (compiles), "
          f"later mean {np.mean([r.seconds for r in sequential[1:]] or [np.nan]):.1f} s")  # fmt: skip

    start = time.perf_counter()
    pooled = fit_many(demos, config, workers=args.workers)
    pool_wall = time.perf_counter() - start
    print(
        f"workers={args.workers} (XLA single-threaded): {pool_wall:.1f} s wall; "
        f"sequential / pooled = {seq_wall / pool_wall:.2f}; "
        f"max |param difference| {_check_same(sequential, pooled):.2g}"
    )

    if args.no_flags_too:
        start = time.perf_counter()
        map_in_workers(_train_in_worker, [(d, config) for d in demos], args.workers, xla_flags=None)
        plain_wall = time.perf_counter() - start
        print(
            f"workers={args.workers} (XLA default threads): {plain_wall:.1f} s wall; "
            f"sequential / pooled = {seq_wall / plain_wall:.2f}"
        )


if __name__ == "__main__":
    main()
