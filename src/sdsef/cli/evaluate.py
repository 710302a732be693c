"""``sdsef evaluate MODEL [DATA]``: RMSE, average DTW and Fréchet distance of the model's reproductions.

For a pose model (docs/guide/pose.md) the same three of the positions, in data units, and of the
orientations, as the geodesic angle in degrees (:mod:`sdsef.analysis.pose_evaluation`).
"""

from __future__ import annotations

import argparse

from sdsef.cli.common import add_data_options, data_spec, load_model, wrote
from sdsef.cli.kinds import evaluate, kind_of
from sdsef.core.outputs import check_output, data_inputs

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="RMSE, average DTW and Frechet distance of a model (pose models: also in degrees)"
    )
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="default: the data the model was fitted on")
    p.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    add_data_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.analysis.evaluation import json_report
    from sdsef.core.modelfile import atomic_write_bytes

    spec = data_spec(args)
    if args.json:
        check_output(args.json, [args.model, *data_inputs(spec[0])], what="--json")
    policy = load_model(args.model)
    kind = kind_of(policy)
    demos = kind.load_data(policy, *spec)
    evaluation = evaluate(policy, demos, where=str(args.model))
    kind.print_metrics(evaluation, demos.name)
    if args.json:
        doc = {"model": str(args.model), "data": demos.name, **evaluation.to_json()}
        atomic_write_bytes(args.json, json_report(doc))
        wrote(args.json)
    return 0
