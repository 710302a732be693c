"""``sdsef bench lasa``: fit, score, stability-check and draw every LASA shape (:mod:`sdsef.bench`)."""

from __future__ import annotations

import argparse
from typing import Any

from sdsef.cli.common import (
    add_model_options,
    add_off_data_options,
    add_seed_option,
    add_steps_option,
    funnel_width,
    whole,
)
from sdsef.core.errors import SdsefError

__all__ = ["BENCH_SUITES", "MAX_BENCH_STARTS", "MAX_WORKERS", "add_parser", "run"]

BENCH_SUITES = ("lasa",)
#: The most random starts per shape's stability check (`sdsef check`'s default is 10,000; 30 shapes
#: of 100,000 starts take about as long as their fits).
MAX_BENCH_STARTS = 100_000
#: The most worker processes (never more than the shapes are used).
MAX_WORKERS = 256


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="fit, score, stability-check and draw a benchmark suite")
    p.add_argument("suite", metavar="SUITE", help="the benchmark: lasa (all LASA shapes)")
    p.add_argument("--shapes", nargs="+", metavar="NAME", help="only these shapes (default: all)")
    p.add_argument("--out", default="runs/lasa", metavar="DIR", help="output folder (default runs/lasa)")
    add_steps_option(p, "optimiser steps per fit")
    add_seed_option(p)
    add_model_options(p)
    add_off_data_options(p)
    p.add_argument(
        "--workers",
        type=whole(1, MAX_WORKERS),
        help="processes working on shapes side by side (default: 2 on a CPU, 1 on a GPU)",
    )
    p.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="run the shapes on a Dask cluster: local[:N] (N worker processes here), tcp://HOST:PORT or a "
        "scheduler FILE.json; --out must be a folder the workers share (needs sdsef[cluster], docs/guide/sweeps.md)",
    )
    p.add_argument(
        "--starts",
        type=whole(1, MAX_BENCH_STARTS),
        default=1000,
        help=f"random starts per stability check (default %(default)s, at most {MAX_BENCH_STARTS:,})",
    )
    p.add_argument(
        "--reference",
        metavar="FILE",
        help="markdown table of reference numbers to put side by side (default: none)",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _on_cluster(args: argparse.Namespace, options: dict) -> dict:
    import sys

    from sdsef.bench import run_lasa_bench
    from sdsef.parallel.cluster import open_cluster

    with open_cluster(args.cluster) as cluster:
        print(f"sdsef: {cluster.describe()}", file=sys.stderr)
        workers = max(1, cluster.n_workers())
        return run_lasa_bench(args.shapes, args.out, workers=workers, executor=cluster.executor, **options)


def run(args: argparse.Namespace) -> int:
    from sdsef.bench import run_lasa_bench
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig

    if args.suite not in BENCH_SUITES:
        raise SdsefError(f"unknown benchmark suite {args.suite!r}; the suites are: {', '.join(BENCH_SUITES)}")
    config = FitConfig(
        model=ModelConfig(n_layers=args.layers, n_features=args.features, normalization=args.normalization),
        steps=args.steps,
        seed=args.seed,
        funnel_width=funnel_width(args),
    )
    options: dict[str, Any] = dict(
        config=config, n_starts=args.starts, progress=not args.quiet, reference=args.reference
    )
    if args.cluster is None:
        doc = run_lasa_bench(args.shapes, args.out, workers=args.workers, **options)
    else:
        if args.workers is not None:
            raise SdsefError("--workers and --cluster: give one (a cluster has its own workers)")
        doc = _on_cluster(args, options)
    summary = doc["summary"]
    print(
        f"{len(doc['shapes'])} shapes in {doc['timing']['wall_seconds']:.1f} s; "
        + ", ".join(f"{m} median {summary[m]['median']:.2f} mean {summary[m]['mean']:.2f}" for m in summary)
        + f" ({doc['units']})"
    )
    converged = len(doc["shapes"]) - len(doc["unstable"])
    print(f"stability: {converged}/{len(doc['shapes'])} shapes converged from every start")
    print(f"wrote {args.out}/results.md (and .json, .csv, boxplot.png, fields.png, shape_*.png, model_*.sdsef)")
    return 0
