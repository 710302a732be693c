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

__all__ = ["KINDS", "ModelKind", "certify", "evaluate", "kind_of"]


@dataclass(frozen=True)
class ModelKind:
    """What the commands do with a model of one chart kind.

    Attributes:
        noun: what messages call such a model (``"model"``, ``"pose model"``).
        load_data: ``(policy, spec, dt, columns, max_samples) ↦ demos`` to compare the policy
            with (a pose model's data read in its recorded quaternion order, :func:`load_pose_data`).
        print_metrics: ``(evaluation, name) ↦ None``: the tables ``sdsef evaluate`` prints.
        plot: ``(policy, demos, out) ↦ None``: the figure of ``sdsef plot``.
        region_from_data: whether DATA may give ``sdsef check`` the data region (a pose model is
            checked over the chart region its file records only).
        simulated: whether ``sdsef sim`` drives it (the simulated arm follows positions).
    """

    noun: str
    load_data: Callable[..., Any]
    print_metrics: Callable[[Any, str], None]
    plot: Callable[..., Any]
    region_from_data: bool
    simulated: bool


def evaluate(policy, demos, where: str) -> Any:
    """The evaluation of a skill of either kind (``.to_json()`` for ``--json``): :func:`sdsef.analysis.skills.evaluate`."""
    from sdsef.analysis import skills

    return skills.evaluate(policy, demos, where=where)


def _print_pose_metrics(evaluation, name: str) -> None:
    print_metrics(evaluation.position, name)
    print_orientation_metrics(evaluation, name)


def certify(policy, region, n_starts: int, n_far: int, where: str) -> Any:
    """Starts in the data's box (a pose skill's: all over SO(3), steps on the manifold): :mod:`sdsef.analysis.skills`."""
    from sdsef.analysis import skills

    return skills.certify(policy, region, n_starts=n_starts, n_far=n_far, where=where)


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
        print_metrics=print_metrics,
        plot=_plot,
        region_from_data=True,
        simulated=True,
    ),
    "pose": ModelKind(
        noun="pose model",
        load_data=load_pose_data,
        print_metrics=_print_pose_metrics,
        plot=_plot_pose,
        region_from_data=False,
        simulated=False,
    ),
}


def kind_of(policy) -> ModelKind:
    """The :class:`ModelKind` of a policy (JAX or runtime, plain or pose): the row of its chart's kind."""
    return KINDS[chart_of(policy).kind]
