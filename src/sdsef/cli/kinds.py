"""What each command does with a model of each chart kind: the one table the commands dispatch on.

A model is a plain position skill or a pose skill (:mod:`sdsef.core.charts`: the kind of its
chart, ``"position"`` or ``"pose"``). ``sdsef evaluate``, ``check``, ``plot``, ``fit`` (its closing
check) and ``sim`` ask :func:`kind_of` for the policy's :class:`ModelKind` and call what it holds,
instead of asking for a class; ``sdsef export`` needs no entry (:func:`sdsef.export_c.export_c`
takes either kind). A new kind is a row of :data:`KINDS`.

The functions import the analysis, the plots and the data loaders when they run (JAX and
matplotlib are not imported with the command line).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sdsef.cli.common import load_data, load_pose_data, print_metrics, print_orientation_metrics
from sdsef.core.charts import chart_of

__all__ = ["KINDS", "ModelKind", "kind_of"]


@dataclass(frozen=True)
class ModelKind:
    """What the commands do with a model of one chart kind.

    Attributes:
        noun: what messages call such a model (``"model"``, ``"pose model"``).
        load_data: ``(policy, spec, dt, columns, max_samples) ↦ demos`` to compare the policy
            with (a pose model's data read in its recorded quaternion order, :func:`load_pose_data`).
        evaluate: ``(policy, demos, where) ↦ evaluation`` (``.to_json()`` for ``--json``).
        print_metrics: ``(evaluation, name) ↦ None``: the tables ``sdsef evaluate`` prints.
        certify: ``(policy, region, n_starts, n_far, where) ↦ Certificate``.
        plot: ``(policy, demos, out) ↦ None``: the figure of ``sdsef plot``.
        region_from_data: whether DATA may give ``sdsef check`` the data region (a pose model is
            checked over the chart region its file records only).
        simulated: whether ``sdsef sim`` drives it (the simulated arm follows positions).
    """

    noun: str
    load_data: Callable[..., Any]
    evaluate: Callable[..., Any]
    print_metrics: Callable[[Any, str], None]
    certify: Callable[..., Any]
    plot: Callable[..., Any]
    region_from_data: bool
    simulated: bool


def _evaluate(policy, demos, where: str):
    from sdsef.analysis.evaluation import evaluate

    return evaluate(policy, demos, where=where)


def _evaluate_pose(policy, demos, where: str):
    from sdsef.analysis.pose_evaluation import evaluate_pose

    return evaluate_pose(policy, demos, where=where)


def _print_pose_metrics(evaluation, name: str) -> None:
    print_metrics(evaluation.position, name)
    print_orientation_metrics(evaluation, name)


def _certify(policy, region, n_starts: int, n_far: int, where: str):
    from sdsef.analysis.certificate import certify

    return certify(policy, region, n_starts=n_starts, n_far=n_far, where=where)


def _certify_pose(policy, region, n_starts: int, n_far: int, where: str):
    """Starts all over SO(3), steps on the manifold (:func:`sdsef.analysis.pose_certificate.certify_pose`)."""
    from sdsef.analysis.pose_certificate import certify_pose

    return certify_pose(policy, region, n_starts=n_starts, n_far=n_far, where=where)


def _plot(policy, demos, out) -> None:
    from sdsef.plot.policy import plot_policy

    plot_policy(policy, demos, out)


def _plot_pose(policy, demos, out) -> None:
    from sdsef.plot.pose import plot_pose_policy

    plot_pose_policy(policy, demos, out)


#: By chart kind (:data:`sdsef.core.charts.KINDS`).
KINDS: dict[str, ModelKind] = {
    "position": ModelKind(
        noun="model",
        load_data=lambda policy, *spec: load_data(*spec),
        evaluate=_evaluate,
        print_metrics=print_metrics,
        certify=_certify,
        plot=_plot,
        region_from_data=True,
        simulated=True,
    ),
    "pose": ModelKind(
        noun="pose model",
        load_data=load_pose_data,
        evaluate=_evaluate_pose,
        print_metrics=_print_pose_metrics,
        certify=_certify_pose,
        plot=_plot_pose,
        region_from_data=False,
        simulated=False,
    ),
}


def kind_of(policy) -> ModelKind:
    """The :class:`ModelKind` of a policy (JAX or runtime, plain or pose): the row of its chart's kind."""
    return KINDS[chart_of(policy).kind]
