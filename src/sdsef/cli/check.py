"""``sdsef check MODEL``: the numerical stability certificate (exit 1 if it fails).

What it may spend is fixed by what is asked for (``--starts``, ``--far``, each at most
:data:`sdsef.core.region.MAX_STARTS`) and the caps of :func:`sdsef.analysis.certificate.rollout_budget`,
printed and written to ``--json`` as ``budget``; beyond them, one line and exit 2.
"""

from __future__ import annotations

import argparse

from sdsef.cli.common import add_data_options, data_spec, load_data, whole, wrote
from sdsef.cli.kinds import certify, kind_of
from sdsef.core.errors import SdsefError
from sdsef.core.outputs import check_output, data_inputs
from sdsef.core.region import MAX_STARTS

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="numerical stability certificate of a model (exit 1 if it fails)")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="only for model files that do not record their data region")
    p.add_argument(
        "--starts",
        type=whole(1, MAX_STARTS),
        default=10_000,
        help=f"random starts in the 3x data box (default 10000, at most {MAX_STARTS:,}; pose models: positions "
        "in the 3x position box, orientations uniform on SO(3))",
    )
    p.add_argument(
        "--far",
        type=whole(0, MAX_STARTS),
        default=1000,
        help=f"random starts in the 10x data box, advisory (default 1000, at most {MAX_STARTS:,}; pose models: "
        "the 10x position box)",
    )
    p.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    add_data_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.analysis.evaluation import json_report
    from sdsef.core.modelfile import atomic_write_bytes
    from sdsef.core.region import DataRegion
    from sdsef.model.io import load, read_info

    # The header first, then the model: each read holds the file's arrays, and one after the
    # other they are not held twice at once (a 760 MB model within the caps ran out of 3 GB).
    region = DataRegion.from_header(read_info(args.model), args.model)
    policy = load(args.model)
    kind = kind_of(policy)
    if kind.region_from_data:
        region = _data_region(args, policy, None if args.data else region)
    else:
        region = _recorded_region(args, kind.noun, region)
    certificate = certify(policy, region, n_starts=args.starts, n_far=args.far, where=str(args.model))
    print(f"{args.model}: {certificate.verdict()}")
    print(*certificate.lines(), sep="\n")
    if args.json:
        doc = {"model": str(args.model), **certificate.to_json()}
        atomic_write_bytes(args.json, json_report(doc))
        wrote(args.json)
    return 0 if certificate.passed else 1


def _data_region(args: argparse.Namespace, policy, region):
    """The data region of a position model: ``region`` (the file's), else that of DATA (checking ``--json`` first)."""
    from sdsef.core.region import DataRegion

    if region is not None:
        if args.json:
            check_output(args.json, [args.model], what="--json")
        return region
    spec = data_spec(args)  # a file written without its data region: read the data
    if args.json:
        check_output(args.json, [args.model, *data_inputs(spec[0])], what="--json")
    demos = load_data(*spec)
    if demos.n_dim != policy.n_dim:
        raise SdsefError(f"{args.model}: the model has dimension {policy.n_dim} but {demos.name} has {demos.n_dim}")
    return DataRegion.from_demos(demos)


def _recorded_region(args: argparse.Namespace, noun: str, region):
    """The data region the file records, for a kind checked over nothing else (a pose model: the chart box)."""
    if args.data is not None:
        raise SdsefError(f"{args.model}: a {noun} is checked over the data region its file records; pass no DATA")
    if region is None:
        raise SdsefError(
            f"{args.model}: the {noun} does not record its data region (saved without its demos); "
            "`sdsef check` needs it (`sdsef fit --quat` records it)"
        )
    if args.json:
        check_output(args.json, [args.model], what="--json")
    return region
