"""``sdsef plot MODEL [DATA] --out FIG.png``: streamlines over the potential, the demos, the rollouts.

For a pose model (docs/guide/pose.md): the positions in 3-D with orientation triads, and the rotation
from the goal against time (:func:`sdsef.plot.pose.plot_pose_policy`).
"""

from __future__ import annotations

import argparse

from sdsef.cli.common import add_data_options, data_spec, load_model, wrote
from sdsef.cli.kinds import kind_of
from sdsef.core.outputs import check_output, data_inputs

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="draw the policy: streamlines, potential, demos, rollouts (pose models: triads)")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="default: the data the model was fitted on")
    p.add_argument("--out", required=True, metavar="FIG.png")
    add_data_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    spec = data_spec(args)
    check_output(args.out, [args.model, *data_inputs(spec[0])], what="--out")
    policy = load_model(args.model)
    kind = kind_of(policy)
    kind.plot(policy, kind.load_data(policy, *spec), args.out)
    wrote(args.out)
    print(f"wrote {args.out}")
    return 0
