"""``sdsef fit DATA --out MODEL``: fit a stable policy, save it, and run a quick certificate on it."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from sdsef.cli.common import (
    add_data_options,
    add_model_options,
    add_off_data_options,
    add_seed_option,
    add_steps_option,
    fit_default,
    funnel_width,
    load_data,
    model_default,
    number,
    spec_for_record,
    whole,
    wrote,
)
from sdsef.cli.kinds import certify
from sdsef.core.outputs import check_output, data_inputs

if TYPE_CHECKING:  # JAX is imported when a fit starts, not with the command line
    from sdsef.training import TrainingResult

__all__ = ["QUICK_STARTS", "add_parser", "fit_and_save", "run"]

# Starts of the check that `sdsef fit` runs at its end (`sdsef check` defaults to 10,000).
QUICK_STARTS = 1000


def add_parser(sub) -> None:
    from sdsef.core.potentials import POTENTIALS
    from sdsef.training.config import MAX_RESTARTS

    p = sub.add_parser("fit", help="fit a stable policy to demonstrations")
    p.add_argument("data", metavar="DATA", help="lasa:NAME or a data file / folder")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.sdsef)")
    add_data_options(p)
    p.add_argument(
        "--quat",
        choices=("wxyz", "xyzw"),
        help="fit a pose skill: DATA's 7 columns (after --columns) are x, y, z and a unit quaternion in "
        "this order (never guessed; docs/guide/pose.md)",
    )
    g = p.add_argument_group("training (defaults are the library's)")
    add_steps_option(g, "optimiser steps")
    g.add_argument(
        "--lr", type=number(0.0, above=True), default=fit_default("learning_rate"), help="peak learning rate"
    )
    g.add_argument("--batch-size", type=whole(0), default=fit_default("batch_size"), help="0 = full batch")
    g.add_argument("--loss", choices=("mse", "smooth-l1"), default=fit_default("loss"))
    add_seed_option(g)
    g.add_argument(
        "--restarts",
        type=whole(1, MAX_RESTARTS),
        default=fit_default("restarts"),
        help=f"fits with other seeds; the best is kept (at most {MAX_RESTARTS})",
    )
    g = p.add_argument_group("model")
    add_model_options(g)
    g.add_argument("--length-scale", type=number(0.0, above=True), default=model_default("length_scale"))
    g.add_argument("--potential", choices=POTENTIALS, default=model_default("potential"))
    add_off_data_options(g)
    g.add_argument(
        "--epsilon", type=number(0.0, above=True), default=model_default("epsilon"),
        help="smoothing radius of the soft-l2 potential, normalised units",
    )  # fmt: skip
    g.add_argument("--no-speed", action="store_true", help="do not learn the speed factor")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--checkpoint",
        metavar="FILE",
        help="write the best parameters so far to FILE (atomically) every 30 s and when interrupted",
    )
    p.add_argument(
        "--no-check", action="store_true", help=f"skip the quick certificate ({QUICK_STARTS} starts) at the end"
    )
    p.set_defaults(func=run)


def _fit_config(args: argparse.Namespace):
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig

    model = ModelConfig(
        n_layers=args.layers,
        n_features=args.features,
        length_scale=args.length_scale,
        potential=args.potential,
        epsilon=args.epsilon,
        learn_speed=not args.no_speed,
        normalization=args.normalization,
    )
    return FitConfig(
        model=model,
        steps=args.steps,
        funnel_width=funnel_width(args),
        learning_rate=args.lr,
        batch_size=None if args.batch_size == 0 else args.batch_size,
        loss=args.loss,
        seed=args.seed,
        restarts=args.restarts,
        progress=not args.quiet,
    )


def fit_and_save(demos, config, out: str, source: dict, checkpoint: str | None = None) -> TrainingResult:
    """Fit ``demos`` of either kind (:func:`sdsef.training.train`), save the policy to ``out`` (and the
    best so far to ``checkpoint`` as it goes), with the data region of their field demos."""
    from sdsef.model.io import save
    from sdsef.training import train

    recorded = demos.field_demos()  # their region goes into every file; a pose set's chart demos, mapped once

    def write_checkpoint(policy):
        save(policy, checkpoint, config=config, source=source, demos=recorded, extra={"checkpoint": True})
        wrote(checkpoint, " (the best parameters so far)")

    result = train(demos, config, checkpoint=write_checkpoint if checkpoint else None)
    save(result.policy, out, config=config, source=source, demos=recorded, extra=result.record())
    wrote(out)
    return result


def run(args: argparse.Namespace) -> int:
    inputs = data_inputs(args.data)
    check_output(args.out, inputs, what="--out")
    if args.checkpoint:
        check_output(args.checkpoint, [*inputs, args.out], what="--checkpoint")
    config = _fit_config(args)
    demos = load_data(args.data, args.dt, args.columns, args.max_samples, quat=args.quat)
    source = {"spec": spec_for_record(args.data), "dt": args.dt, "columns": args.columns}
    result = fit_and_save(demos, config, args.out, source, checkpoint=args.checkpoint)
    field = demos.field_demos()  # what was fitted: a pose skill's 6-D chart demos
    print(
        f"fitted {field.name}: {field.n_demos} demos, n={field.n_dim}, "
        f"{result.n_steps} steps in {result.seconds:.1f} s ({result.stop_reason}), "
        f"kept step {result.best_step}, loss {result.best_loss:.4g} -> {args.out}"
    )
    if args.no_check:
        return 0
    from sdsef.core.region import DataRegion

    region, n_far = DataRegion.from_demos(field), QUICK_STARTS // 10
    certificate = certify(result.policy, region, QUICK_STARTS, n_far, str(args.out))
    print(f"check ({QUICK_STARTS} starts): {certificate.verdict()}")
    if not certificate.passed:
        print(*certificate.lines(), sep="\n")
        print(f"sdsef: {args.out} was written but fails the check; see `sdsef check {args.out}`", file=sys.stderr)
        return 1
    return 0
