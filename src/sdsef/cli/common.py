"""What several subcommands share: the data options, the data a model was fitted on, the files written."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sdsef.errors import SdsefError

if TYPE_CHECKING:  # the data loaders, the model and training are imported where a command needs them
    from sdsef.data.demos import Demonstrations

__all__ = [
    "add_data_options",
    "data_spec",
    "fit_default",
    "load_data",
    "load_position_model",
    "model_default",
    "print_metrics",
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


def print_metrics(evaluation, name: str) -> None:
    """The metrics table of an :class:`~sdsef.evaluation.Evaluation`: one row per demo, then the mean."""
    units = evaluation.units
    print(f"{name}  (units: {units})")
    print(f"  {'demo':>4}  {'RMSE':>9}  {'avg DTWD':>9}  {'Frechet':>9}")
    for i, d in enumerate(evaluation.per_demo):
        print(f"  {i:>4}  {d['rmse']:9.3f}  {d['dtwd']:9.3f}  {d['frechet']:9.3f}")
    print(f"  {'mean':>4}  {evaluation.rmse:9.3f}  {evaluation.dtwd:9.3f}  {evaluation.frechet:9.3f}")
