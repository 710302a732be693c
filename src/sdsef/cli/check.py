"""``sdsef check MODEL``: the numerical stability certificate (exit 1 if it fails)."""

from __future__ import annotations

import argparse
import json

from sdsef.cli.common import add_data_options, data_spec, load_data, wrote
from sdsef.errors import SdsefError
from sdsef.outputs import check_output, data_inputs

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="numerical stability certificate of a model (exit 1 if it fails)")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="only for model files that do not record their data region")
    p.add_argument(
        "--starts",
        type=int,
        default=10_000,
        help="random starts in the 3x data box (default 10000; pose models: positions in the 3x position box, "
        "orientations uniform on SO(3))",
    )
    p.add_argument(
        "--far",
        type=int,
        default=1000,
        help="random starts in the 10x data box, advisory (default 1000; pose models: the 10x position box)",
    )
    p.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    add_data_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.certificate import certify
    from sdsef.io import load, read_info
    from sdsef.modelfile import atomic_write_bytes
    from sdsef.pose import PosePolicy
    from sdsef.region import DataRegion

    if args.starts < 1 or args.far < 0:
        raise SdsefError(f"--starts must be >= 1 and --far >= 0, got {args.starts} and {args.far}")
    policy = load(args.model)
    if isinstance(policy, PosePolicy):
        certificate = _certify_pose(args, policy)
    else:
        region = None if args.data else DataRegion.from_header(read_info(args.model), args.model)
        spec = None if region is not None else data_spec(args)
        if args.json:
            check_output(args.json, [args.model, *(data_inputs(spec[0]) if spec else [])], what="--json")
        if region is None:  # a file written without its data region: read the data
            demos = load_data(*spec)
            if demos.n_dim != policy.n_dim:
                raise SdsefError(
                    f"{args.model}: the model has dimension {policy.n_dim} but {demos.name} has {demos.n_dim}"
                )
            region = DataRegion.from_demos(demos)
        certificate = certify(policy, region, n_starts=args.starts, n_far=args.far)
    print(f"{args.model}: {certificate.verdict()}")
    print(*certificate.lines(), sep="\n")
    if args.json:
        doc = {"model": str(args.model), **certificate.to_json()}
        atomic_write_bytes(args.json, (json.dumps(doc, indent=2) + "\n").encode())
        wrote(args.json)
    return 0 if certificate.passed else 1


def _certify_pose(args: argparse.Namespace, pose):
    """The pose certificate (:func:`sdsef.pose_certificate.certify_pose`) over the chart region the file records."""
    from sdsef.io import read_info
    from sdsef.pose_certificate import certify_pose
    from sdsef.region import DataRegion

    if args.data is not None:
        raise SdsefError(f"{args.model}: a pose model is checked over the data region its file records; pass no DATA")
    region = DataRegion.from_header(read_info(args.model), args.model)
    if region is None:
        raise SdsefError(
            f"{args.model}: the pose model does not record its data region (saved without its demos); "
            "`sdsef check` needs it (`sdsef fit --quat` records it)"
        )
    if args.json:
        check_output(args.json, [args.model], what="--json")
    return certify_pose(pose, region, n_starts=args.starts, n_far=args.far)
