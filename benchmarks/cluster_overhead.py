"""What the cluster engine costs: per-task overhead against this process, and LASA-30 on local:2 against the pool.

    python benchmarks/cluster_overhead.py overhead [--tasks 200] [--fits 6] [--cluster local:2]
    python benchmarks/cluster_overhead.py lasa [--shapes A B ...] [--workers 2] [--cluster local:2]

``overhead``: through :func:`sdsef.parallel.executors.iter_outcomes` (what ``sdsef sweep``
and ``fit_many(executor=)`` use), ms per task of

* a near-empty task, one at a time (round trip) and ``--tasks`` submitted at
  once (throughput), in this process (:class:`~sdsef.parallel.executors.InlineExecutor`)
  and on the cluster;
* a tiny fit (2 layers, 16 features, 600 steps on LASA Angle's 7 demos; each
  process compiles once in a warm-up first), ``--fits`` one at a time: wall
  per fit, and wall minus the fit's own time (``TrainingResult.seconds``),
  which is the engine's share (submission, scheduling, moving the demos there
  and the policy back).

``lasa``: :func:`sdsef.parallel.fits.fit_many` over the LASA shapes (default all 30,
default configuration), once with the current process pool (``workers=2``)
and once on ``--cluster`` (default ``local:2``), in that order, each starting
cold (no persistent compilation cache); prints both wall times and their ratio,
and the largest parameter difference between the two (0: bit for bit).
Both runs fit the same shapes with the same seed.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from sdsef.parallel.executors import InlineExecutor, iter_outcomes


def _noop(x):
    return x


def _tiny_fit(demos, config):
    from sdsef.parallel.fits import to_host
    from sdsef.training import train

    return to_host(train(demos, config))


def _per_task_ms(executor, fn, args_list, in_flight: int) -> float:
    start = time.perf_counter()
    outcomes = list(iter_outcomes(executor, fn, args_list, retries=0, max_in_flight=in_flight))
    assert all(o.ok for o in outcomes), [o.message for o in outcomes if not o.ok]
    return 1e3 * (time.perf_counter() - start) / len(args_list)


def _fits(executor, demos, config, n: int) -> tuple[float, float]:
    """(wall ms per fit, wall minus the fit's own seconds, ms per fit), fits one at a time."""
    start = time.perf_counter()
    outcomes = list(iter_outcomes(executor, _tiny_fit, [(demos, config)] * n, retries=0, max_in_flight=1))
    wall = time.perf_counter() - start
    inside = sum(o.value.seconds for o in outcomes)
    return 1e3 * wall / n, 1e3 * (wall - inside) / n


def overhead(args) -> None:
    from sdsef.data import load_lasa
    from sdsef.model.policy import ModelConfig
    from sdsef.parallel.cluster import open_cluster
    from sdsef.training import FitConfig

    demos = load_lasa("Angle")
    config = FitConfig(model=ModelConfig(n_layers=2, n_features=16), steps=600, progress=False)
    here = InlineExecutor()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start", flush=True)
    rows = {"in-process": {}, args.cluster: {}}
    rows["in-process"]["empty, one at a time"] = _per_task_ms(here, _noop, [(i,) for i in range(args.tasks)], 1)
    rows["in-process"]["empty, all at once"] = _per_task_ms(here, _noop, [(i,) for i in range(args.tasks)], 1 << 20)
    _fits(here, demos, config, 1)  # compile
    rows["in-process"]["tiny fit"], rows["in-process"]["tiny fit, minus the fit"] = _fits(
        here, demos, config, args.fits
    )

    start = time.perf_counter()
    with open_cluster(args.cluster) as cluster:
        _per_task_ms(cluster.executor, _noop, [(0,)], 1)
        print(f"{cluster.describe()}; up and answering in {time.perf_counter() - start:.2f} s", flush=True)
        empty = [(i,) for i in range(args.tasks)]
        rows[args.cluster]["empty, one at a time"] = _per_task_ms(cluster.executor, _noop, empty, 1)
        rows[args.cluster]["empty, all at once"] = _per_task_ms(cluster.executor, _noop, empty, 1 << 20)
        n = max(1, cluster.n_workers())
        list(iter_outcomes(cluster.executor, _tiny_fit, [(demos, config)] * n, retries=0))  # each worker compiles
        fit_ms, engine_ms = _fits(cluster.executor, demos, config, args.fits)
        rows[args.cluster]["tiny fit"], rows[args.cluster]["tiny fit, minus the fit"] = fit_ms, engine_ms
    for name in rows["in-process"]:
        a, b = rows["in-process"][name], rows[args.cluster][name]
        print(f"{name:>26}: in-process {a:9.2f} ms, {args.cluster} {b:9.2f} ms per task (difference {b - a:+.2f} ms)")


def _max_difference(a, b) -> float:
    import jax

    return max(
        float(np.max(np.abs(np.asarray(la) - np.asarray(lb)), initial=0.0))
        for ra, rb in zip(a, b)
        for la, lb in zip(jax.tree.leaves(ra.policy), jax.tree.leaves(rb.policy))
    )


def _fit_seconds(results) -> str:
    seconds = [r.seconds for r in results]
    return f"fits {np.sum(seconds):.1f} s in all, median {np.median(seconds):.1f} s (compilation included)"


def lasa(args) -> None:
    from sdsef.data import LASA_SHAPES, load_lasa
    from sdsef.parallel.cluster import open_cluster
    from sdsef.parallel.fits import fit_many
    from sdsef.training import FitConfig

    shapes = args.shapes or list(LASA_SHAPES)
    demos = [load_lasa(name) for name in shapes]
    config = FitConfig(progress=False)
    print(f"{len(shapes)} LASA shapes, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}", flush=True)
    start = time.perf_counter()
    pooled = fit_many(demos, config, workers=args.workers)
    pool_s = time.perf_counter() - start
    print(f"process pool, {args.workers} workers: {pool_s:.1f} s; {_fit_seconds(pooled)}", flush=True)
    start = time.perf_counter()
    with open_cluster(args.cluster) as cluster:
        remote = fit_many(demos, config, executor=cluster.executor)
    cluster_s = time.perf_counter() - start
    print(f"{args.cluster} (start and shutdown included): {cluster_s:.1f} s; {_fit_seconds(remote)}", flush=True)
    print(
        f"{args.cluster} / process pool = {cluster_s / pool_s:.3f} (below 1: the cluster is faster); "
        f"max |parameter difference| {_max_difference(pooled, remote):.2g}; "
        f"load average {os.getloadavg()[0]:.1f} at the end"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    p = sub.add_parser("overhead")
    p.add_argument("--tasks", type=int, default=200)
    p.add_argument("--fits", type=int, default=6)
    p.add_argument("--cluster", default="local:2")
    p.set_defaults(func=overhead)
    p = sub.add_parser("lasa")
    p.add_argument("--shapes", nargs="+")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--cluster", default="local:2")
    p.set_defaults(func=lasa)
    args = parser.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
