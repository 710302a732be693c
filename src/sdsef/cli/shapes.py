"""``sdsef shapes``: the LASA shapes, as the DATA specs that name them."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("shapes", help="list the LASA shapes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.data import LASA_SHAPES

    print("\n".join(f"lasa:{name}" for name in LASA_SHAPES))
    return 0
