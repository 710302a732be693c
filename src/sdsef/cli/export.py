"""``sdsef export MODEL --c OUTDIR``: the policy as self-contained C99 source (:mod:`sdsef.export_c`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from sdsef.cli.common import wrote
from sdsef.core.errors import SdsefError
from sdsef.core.outputs import check_output

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write the policy as self-contained C99 source")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("--c", required=True, metavar="OUTDIR", help="folder for <name>_model.h/.c")
    p.add_argument("--name", default="sdsef", help="C prefix of the exported symbols")
    p.add_argument(
        "--exact", action="store_true", help="no Chebyshev tables: a source several times smaller, queries ~10x slower"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef import runtime
    from sdsef.export_c import export_c

    outdir = Path(args.c)
    if outdir.exists() and not outdir.is_dir():
        raise SdsefError(f"--c {outdir} is a file, not a folder")
    if outdir.is_dir():  # else export_c creates it, and nothing in it can be an input
        for suffix in (".h", ".c"):
            check_output(outdir / f"{args.name}_model{suffix}", [args.model], what="--c output")
    policy = runtime.load(args.model, tables=not args.exact)  # a pose skill's C files get the pose functions too
    for path in export_c(policy, args.c, name=args.name, source=Path(args.model).name):
        wrote(path)
        print(f"wrote {path}")
    return 0
