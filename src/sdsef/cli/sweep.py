"""``sdsef sweep SPEC.toml --out DIR``: a grid of fits, resumable, here or on a cluster (:mod:`sdsef.sweep`)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from sdsef.core.errors import SdsefError

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    from sdsef.parallel.executors import DEFAULT_RETRIES

    p = sub.add_parser(
        "sweep",
        help="fit data sets x seeds x settings from a TOML spec; resumable; here or on a cluster",
        description="Fit every cell of a sweep spec (docs/guide/sweeps.md has the format); cells finished by an "
        "earlier run of the same spec are skipped.",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep: data, seeds, [fit] and [model] grids")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (cells/, cells.csv, results.*)")
    p.add_argument(
        "--cluster",
        metavar="ADDRESS",
        help="fit on a Dask cluster: local[:N] (N worker processes here), tcp://HOST:PORT or a scheduler "
        "FILE.json (needs sdsef[cluster]); default: in this process. A cluster is trusted like code (Dask "
        "sends pickles): a warning is printed for any address beyond this machine's loopback",
    )
    p.add_argument(
        "--retries",
        type=int,
        default=DEFAULT_RETRIES,
        metavar="N",
        help=f"submit a cell again at most N times when its worker is lost (default {DEFAULT_RETRIES})",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.cli.common import wrote
    from sdsef.sweep import load_spec, run_sweep

    if args.retries < 0:
        raise SdsefError(f"--retries must be >= 0, got {args.retries}")
    spec = load_spec(args.spec)  # a bad spec fails before a cluster is started

    fitted = 0

    def on_cell(row: dict, _) -> None:
        nonlocal fitted
        if row["status"] == "ok":  # one entry however many cells: the same command fits the rest
            fitted += 1
            wrote(f"{args.out}/cells/", f" ({fitted} cell(s) fitted; the same command again fits the rest)")

    options: dict[str, Any] = dict(retries=args.retries, progress=not args.quiet, on_cell=on_cell)
    if args.cluster is None:
        summary = run_sweep(spec, args.out, **options)
    else:
        from sdsef.parallel.cluster import open_cluster

        with open_cluster(args.cluster) as cluster:
            print(f"sdsef: {cluster.describe()}", file=sys.stderr)
            summary = run_sweep(spec, args.out, executor=cluster.executor, **options)
    print(summary.text())
    print(f"wrote {args.out}/results.md (and results.csv, cells.csv, cells/)")
    if summary.failed:
        print(f"sdsef: {summary.failed} cell(s) failed; their errors are in {args.out}/results.md", file=sys.stderr)
        return 1
    return 0
