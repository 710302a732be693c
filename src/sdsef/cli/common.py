"""What several subcommands share: the data options, the data a model was fitted on, the files written."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from sdsef.errors import SdsefError

if TYPE_CHECKING:  # the data loaders, the model and training are imported where a command needs them
    from sdsef.data.demos import Demonstrations
    from sdsef.data.pose import PoseDemonstrations
    from sdsef.model.policy import Policy
    from sdsef.pose import PosePolicy
    from sdsef.rotations import QuatOrder

__all__ = [
    "add_data_options",
    "add_off_data_options",
    "data_spec",
    "fit_default",
    "funnel_width",
    "load_data",
    "load_model",
    "load_pose_data",
    "load_position_model",
    "model_default",
    "print_metrics",
    "print_orientation_metrics",
    "spec_for_record",
    "written",
    "wrote",
]

#: Files written by this run (path -> what it holds), named in the message if it is interrupted.
written: dict[str, str] = {}


def wrote(path, note: str = "") -> None:
    """Record in :data:`written` that ``path`` was written; ``note`` says what it holds."""
    written[str(path)] = note


def add_data_options(p: argparse.ArgumentParser) -> None:
    """``--dt``, ``--columns`` and ``--max-samples``: how to read a data file."""
    from sdsef.data.files import MAX_SAMPLES

    p.add_argument("--dt", type=float, help="time step in seconds (needed for .npy files)")
    p.add_argument("--columns", help="position columns to use, e.g. 0:3 or 0,1,2")
    p.add_argument(
        "--max-samples",
        type=int,
        metavar="N",
        help=f"most samples a demo may have, as read or resampled (default {MAX_SAMPLES:,})",
    )


def load_position_model(path: str, command: str) -> Any:
    """The :class:`~sdsef.Policy` of ``path`` for a command that does not handle pose skills yet.

    A pose model's field lives on the chart (p, g), not on positions: checking, evaluating or
    plotting it as a position field would report numbers about the wrong thing.
    """
    from sdsef.io import load
    from sdsef.pose import PosePolicy

    policy = load(path)
    if isinstance(policy, PosePolicy):
        raise SdsefError(
            f"{path}: a pose model (position and orientation); `sdsef {command}` does not handle pose models "
            "yet (docs/pose.md): use sdsef.load / sdsef.runtime.load_pose in Python"
        )
    return policy


def load_model(path: str) -> Policy | PosePolicy:
    """The policy of the model file ``path``: a :class:`~sdsef.pose.PosePolicy` for a pose model, else a Policy."""
    from sdsef.io import load

    return load(path)


def load_pose_data(
    policy: PosePolicy, spec: str, dt: float | None, columns: str | None, max_samples: int | None = None
) -> PoseDemonstrations:
    """The pose demonstrations of ``spec``, read in the quaternion order ``policy`` was fitted on.

    A quaternion order is never guessed, and reading x, y, z, w as w, x, y, z keeps every norm
    and every angle between samples (docs/pose.md, "Data"), so no check of the data alone can
    tell; what does tell is the goal: data whose goal orientation lies farther from the model's
    than the data loader lets a demo's end lie from the goal (25°) is refused in one line.
    """
    import numpy as np

    from sdsef import rotations
    from sdsef.data.files import MAX_SAMPLES
    from sdsef.data.pose import ORIENTATION_GOAL_TOLERANCE_DEG, load_pose_demos
    from sdsef.errors import DataError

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


def load_data(spec: str, dt: float | None, columns: str | None, max_samples: int | None = None) -> Demonstrations:
    """The demonstrations of ``spec`` (:func:`sdsef.data.load_demos`), the default cap where none is given."""
    from sdsef.data import load_demos
    from sdsef.data.files import MAX_SAMPLES

    return load_demos(spec, dt=dt, columns=columns, max_samples=MAX_SAMPLES if max_samples is None else max_samples)


def data_spec(args) -> tuple:
    """``(spec, dt, columns, max_samples)``: the DATA on the command line, else the data the model was fitted on."""
    from sdsef.io import read_info
    from sdsef.modelspec import source_record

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


def add_off_data_options(parser) -> None:
    """``--normalization`` and ``--funnel``: how the field behaves off the demonstrations (docs/off-the-demos.md)."""
    from sdsef.normalization import NORMALIZATIONS

    parser.add_argument(
        "--normalization",
        choices=NORMALIZATIONS,
        default=model_default("normalization"),
        help="per-axis: every axis stretched to [-0.5, 0.5] (the paper's, the default); "
        "shared: one scale for the positions, so the data box keeps its shape",
    )
    parser.add_argument(
        "--funnel",
        type=float,
        default=fit_default("funnel_width"),
        metavar="WIDTH",
        help="width of the funnel of samples that pull a pushed state back onto the demos, as a fraction of "
        "the data box's widest span (default %(default)s; 0: fit the demos alone, as the paper does)",
    )


def funnel_width(args: argparse.Namespace) -> float | None:
    """``--funnel`` as ``FitConfig.funnel_width``: 0 is None (no funnel); a negative width is refused."""
    if args.funnel < 0:
        raise SdsefError(f"--funnel must be >= 0 (0: no funnel), got {args.funnel}")
    return args.funnel or None


def print_metrics(evaluation, name: str) -> None:
    """The metrics table of an :class:`~sdsef.evaluation.Evaluation`: one row per demo, then the mean."""
    from sdsef.evaluation import METRICS

    _print_table(f"{name}  (units: {evaluation.units})", evaluation, METRICS)


def print_orientation_metrics(evaluation, name: str) -> None:
    """The orientation table of a :class:`~sdsef.pose_evaluation.PoseEvaluation` (geodesic angle, degrees)."""
    from sdsef.pose_evaluation import ORIENTATION_METRICS

    title = f"{name}  orientation (units: {evaluation.angle_units}, geodesic angle)"
    _print_table(title, evaluation, ORIENTATION_METRICS)


def _print_table(title: str, evaluation, keys: tuple[str, ...]) -> None:
    """RMSE, average DTWD and Fréchet (``keys``, in that order) of each demo, then their means."""
    print(title)
    print(f"  {'demo':>4}  {'RMSE':>9}  {'avg DTWD':>9}  {'Frechet':>9}")
    for i, d in enumerate(evaluation.per_demo):
        print(f"  {i:>4}  " + "  ".join(f"{d[k]:9.3f}" for k in keys))
    print(f"  {'mean':>4}  " + "  ".join(f"{evaluation.mean(k):9.3f}" for k in keys))
