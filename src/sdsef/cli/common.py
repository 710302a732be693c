"""What several subcommands share: the data options, the data a model was fitted on, the files written."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from sdsef.core.errors import SdsefError

if TYPE_CHECKING:  # the data loaders, the model and training are imported where a command needs them
    from sdsef.core.rotations import QuatOrder
    from sdsef.data.demos import Demonstrations
    from sdsef.data.pose import PoseDemonstrations
    from sdsef.model.policy import Policy
    from sdsef.model.pose import PosePolicy

__all__ = [
    "MAX_SAMPLES_OPTION",
    "add_data_options",
    "add_model_options",
    "add_off_data_options",
    "add_seed_option",
    "add_steps_option",
    "data_spec",
    "fit_default",
    "funnel_width",
    "load_data",
    "load_model",
    "load_pose_data",
    "model_default",
    "number",
    "print_metrics",
    "print_orientation_metrics",
    "spec_for_record",
    "whole",
    "written",
    "wrote",
]

#: The highest ``--max-samples``: 10^8 samples of 7 axes are 5.6 GB as float64, as much as a
#: command should take however a file's time stamps ask to be resampled.
MAX_SAMPLES_OPTION = 100_000_000

#: Files written by this run (path -> what it holds), named in the message if it is interrupted.
written: dict[str, str] = {}


def wrote(path, note: str = "") -> None:
    """Record in :data:`written` that ``path`` was written; ``note`` says what it holds."""
    written[str(path)] = note


def number(lo: float | None = None, hi: float | None = None, *, above: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite float at least ``lo`` (more than ``lo`` with ``above``), at most ``hi``.

    ``float()`` reads ``inf``, ``nan`` and ``1e999``: each is refused by the parser, in one
    line naming the option, before any file is read.
    """
    if lo is None:
        bound = "" if hi is None else f" <= {hi:g}"
    else:
        bound = f" {'>' if above else '>='} {lo:g}" + ("" if hi is None else f" and <= {hi:g}")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        too_low = lo is not None and (value <= lo if above else value < lo)
        if not math.isfinite(value) or too_low or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be a finite number{bound}, got {text!r}")
        return value

    return parse


def whole(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: a whole number in ``lo..hi`` (``hi`` None: no cap), else one line naming the option.

    A count that drives work (steps, starts, frames) gets its documented cap as ``hi``, so
    one command line cannot ask for hours by a slip of the keyboard.
    """
    bound = f">= {lo}" if hi is None else f"in {lo}..{hi:,}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a whole number {bound}, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must be {bound}, got {text!r}")
        return value

    return parse


def add_data_options(p: argparse.ArgumentParser) -> None:
    """``--dt``, ``--columns`` and ``--max-samples``: how to read a data file."""
    from sdsef.data.files import MAX_SAMPLES

    p.add_argument("--dt", type=number(0.0, above=True), help="time step in seconds (needed for .npy files)")
    p.add_argument("--columns", help="position columns to use, e.g. 0:3 or 0,1,2")
    p.add_argument(
        "--max-samples",
        type=whole(1, MAX_SAMPLES_OPTION),
        metavar="N",
        help=f"most samples a demo may have, as read or resampled (default {MAX_SAMPLES:,}, "
        f"at most {MAX_SAMPLES_OPTION:,})",
    )


def load_model(path: str) -> Policy | PosePolicy:
    """The policy of the model file ``path``: a :class:`~sdsef.model.pose.PosePolicy` for a pose model, else a Policy."""
    from sdsef.model.io import load

    return load(path)


def load_pose_data(
    policy: PosePolicy, spec: str, dt: float | None, columns: str | None, max_samples: int | None = None
) -> PoseDemonstrations:
    """The pose demonstrations of ``spec``, read in the quaternion order ``policy`` was fitted on.

    A quaternion order is never guessed, and reading x, y, z, w as w, x, y, z keeps every norm
    and every angle between samples (docs/guide/pose.md, "Data"), so no check of the data alone can
    tell; what does tell is the goal: data whose goal orientation lies farther from the model's
    than the data loader lets a demo's end lie from the goal (25°) is refused in one line.
    """
    import numpy as np

    from sdsef.core import rotations
    from sdsef.core.errors import DataError
    from sdsef.data.files import MAX_SAMPLES
    from sdsef.data.pose import ORIENTATION_GOAL_TOLERANCE_DEG, load_pose_demos

    order = policy.quaternion_order
    cap = MAX_SAMPLES if max_samples is None else max_samples
    demos = load_pose_demos(spec, quat=cast("QuatOrder", order), columns=columns, dt=dt, max_samples=cap)
    angle = float(np.degrees(rotations.geodesic_angle(demos.goal_quaternion, np.asarray(policy.goal_quaternion))))
    if angle > ORIENTATION_GOAL_TOLERANCE_DEG:
        raise DataError(
            f"{demos.name}: the demos' goal orientation lies {angle:.1f}° from the model's (more than "
            f"{ORIENTATION_GOAL_TOLERANCE_DEG:g}°); read as {order}, the order the model was fitted on: "
            "are the quaternions in another order, or the data of another skill?"
        )
    return demos


def load_data(
    spec: str, dt: float | None, columns: str | None, max_samples: int | None = None, quat: QuatOrder | None = None
) -> Demonstrations | PoseDemonstrations:
    """The demonstrations of ``spec`` (:func:`sdsef.data.load_demos`: poses with ``quat``), the default cap where none is given."""
    from sdsef.data import load_demos
    from sdsef.data.files import MAX_SAMPLES

    cap = MAX_SAMPLES if max_samples is None else max_samples
    return load_demos(spec, dt=dt, columns=columns, max_samples=cap, quat=quat)


def data_spec(args) -> tuple:
    """``(spec, dt, columns, max_samples)``: the DATA on the command line, else the data the model was fitted on."""
    from sdsef.core.modelspec import source_record
    from sdsef.model.io import read_info

    if args.data is not None:
        return args.data, args.dt, args.columns, args.max_samples
    source = source_record(read_info(args.model), args.model)
    if source is None:
        raise SdsefError(f"{args.model}: the model does not record its data; pass DATA")
    # The same reader as for any data file (no pickles, bounded sizes): a
    # recorded path is as untrusted as the model that names it, and only a
    # --max-samples given here raises the cap.
    return source["spec"], source["dt"], source["columns"], args.max_samples


def spec_for_record(spec: str) -> str:
    """The data spec as a model file records it."""
    # A relative path would break once the model is used from another folder.
    return spec if spec.startswith("lasa:") else str(Path(spec).resolve())


def fit_default(name: str) -> Any:
    """The library's default of :class:`~sdsef.training.FitConfig` field ``name``."""
    from sdsef.training import FitConfig

    return getattr(FitConfig(), name)


def model_default(name: str) -> Any:
    """The library's default of :class:`~sdsef.model.policy.ModelConfig` field ``name``."""
    from sdsef.model.policy import ModelConfig

    return getattr(ModelConfig(), name)


def add_steps_option(parser, what: str) -> None:
    """``--steps`` (``what`` it counts), capped at ``FitConfig``'s :data:`~sdsef.training.config.MAX_STEPS`."""
    from sdsef.training.config import MAX_STEPS

    parser.add_argument(
        "--steps",
        type=whole(1, MAX_STEPS),
        default=fit_default("steps"),
        help=f"{what}, at most {MAX_STEPS:,} (default: by the data's size)",
    )


def add_seed_option(parser) -> None:
    """``--seed``, in ``FitConfig``'s range."""
    from sdsef.training.config import MAX_SEED

    parser.add_argument("--seed", type=whole(0, MAX_SEED), default=fit_default("seed"))


def add_model_options(parser) -> None:
    """``--layers`` and ``--features``, in ``ModelConfig``'s ranges (what sdsef compiles and a model file holds)."""
    from sdsef.core.modelspec import MAX_COMPILED_LAYERS, MAX_FEATURES

    parser.add_argument(
        "--layers", type=whole(1, MAX_COMPILED_LAYERS), default=model_default("n_layers"), help="coupling layers K"
    )
    parser.add_argument(
        "--features", type=whole(1, MAX_FEATURES), default=model_default("n_features"), help="Fourier features m"
    )


def add_off_data_options(parser) -> None:
    """``--normalization`` and ``--funnel``: how the field behaves off the demonstrations (docs/design/off-the-demos.md)."""
    from sdsef.core.normalization import NORMALIZATIONS
    from sdsef.training.config import MAX_FUNNEL_WIDTH

    parser.add_argument(
        "--normalization",
        choices=NORMALIZATIONS,
        default=model_default("normalization"),
        help="per-axis: every axis stretched to [-0.5, 0.5] (the paper's, the default); "
        "shared: one scale for the positions, so the data box keeps its shape",
    )
    parser.add_argument(
        "--funnel",
        type=number(0.0, MAX_FUNNEL_WIDTH),
        default=fit_default("funnel_width"),
        metavar="WIDTH",
        help="width of the funnel of samples that pull a pushed state back onto the demos, as a fraction of "
        f"the data box's widest span, at most {MAX_FUNNEL_WIDTH:g} (default %(default)s; 0: fit the demos "
        "alone, as the paper does)",
    )


def funnel_width(args: argparse.Namespace) -> float | None:
    """``--funnel`` as ``FitConfig.funnel_width``: 0 is None (no funnel); the parser has checked its range."""
    return args.funnel or None


def print_metrics(evaluation, name: str) -> None:
    """The metrics table of an :class:`~sdsef.analysis.evaluation.Evaluation`: one row per demo, then the mean."""
    from sdsef.analysis.evaluation import METRICS

    _print_table(f"{name}  (units: {evaluation.units})", evaluation, METRICS)


def print_orientation_metrics(evaluation, name: str) -> None:
    """The orientation table of a :class:`~sdsef.analysis.pose_evaluation.PoseEvaluation` (geodesic angle, degrees)."""
    from sdsef.analysis.pose_evaluation import ORIENTATION_METRICS

    title = f"{name}  orientation (units: {evaluation.angle_units}, geodesic angle)"
    _print_table(title, evaluation, ORIENTATION_METRICS)


def _print_table(title: str, evaluation, keys: tuple[str, ...]) -> None:
    """RMSE, average DTWD and Fréchet (``keys``, in that order) of each demo, then their means."""
    print(title)
    print(f"  {'demo':>4}  {'RMSE':>9}  {'avg DTWD':>9}  {'Frechet':>9}")
    for i, d in enumerate(evaluation.per_demo):
        print(f"  {i:>4}  " + "  ".join(f"{d[k]:9.3f}" for k in keys))
    print(f"  {'mean':>4}  " + "  ".join(f"{evaluation.mean(k):9.3f}" for k in keys))
