"""``sdsef plot MODEL [DATA] --out FIG.png``: streamlines over the potential, the demos, the rollouts."""

from __future__ import annotations

import argparse

from sdsef.cli.common import add_data_options, data_spec, load_data, load_position_model, wrote
from sdsef.outputs import check_output, data_inputs

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="draw the policy: streamlines, potential, demos, rollouts")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="default: the data the model was fitted on")
    p.add_argument("--out", required=True, metavar="FIG.png")
    add_data_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.plot import plot_policy

    spec = data_spec(args)
    check_output(args.out, [args.model, *data_inputs(spec[0])], what="--out")
    policy = load_position_model(args.model, "plot")
    demos = load_data(*spec)
    plot_policy(policy, demos, args.out)
    wrote(args.out)
    print(f"wrote {args.out}")
    return 0
