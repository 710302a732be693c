"""Evaluate and certify a skill of either kind: the library's one dispatch on the chart.

``sdsef.fit`` gives a :class:`~sdsef.model.policy.Policy` for position demos and a
:class:`~sdsef.model.pose.PosePolicy` for pose demos (:mod:`sdsef.core.charts`); these two
functions take either, look its chart's kind up in :data:`EVALUATORS` / :data:`CERTIFIERS`, and
call the position or the pose code. The command line goes through them too (:mod:`sdsef.cli.kinds`).
"""

from __future__ import annotations

from typing import Any

from sdsef.analysis.certificate import Certificate
from sdsef.analysis.certificate import certify as certify_position
from sdsef.analysis.evaluation import evaluate as evaluate_position
from sdsef.analysis.pose_certificate import certify_pose
from sdsef.analysis.pose_evaluation import evaluate_pose
from sdsef.core.charts import chart_of
from sdsef.core.errors import ConfigError
from sdsef.core.region import DataRegion

__all__ = ["CERTIFIERS", "EVALUATORS", "certify", "evaluate"]

#: By chart kind (:data:`sdsef.core.charts.KINDS`): ``(policy, demos, where) ↦ evaluation``.
EVALUATORS = {"position": evaluate_position, "pose": evaluate_pose}
#: By chart kind: ``(policy, region, n_starts, n_far, n_jacobian, seed, where) ↦ Certificate``.
CERTIFIERS = {"position": certify_position, "pose": certify_pose}


def evaluate(policy: Any, demos: Any, where: str = "policy") -> Any:
    """The paper's protocol for ``policy`` on ``demos``: an :class:`~sdsef.analysis.evaluation.Evaluation`
    for a position skill, a :class:`~sdsef.analysis.pose_evaluation.PoseEvaluation` (positions in
    data units, orientations in degrees) for a pose skill.

    A pose policy scored on position demos (or the reverse) is a ConfigError naming both kinds:
    the comparison would be between different things.
    """
    kind, data_kind = chart_of(policy).kind, chart_of(demos).kind
    if kind != data_kind:
        raise ConfigError(f"{where}: a {kind} skill cannot be evaluated on {data_kind} demonstrations")
    return EVALUATORS[kind](policy, demos, where=where)


def certify(
    policy: Any,
    region: DataRegion,
    n_starts: int = 10_000,
    n_far: int = 1000,
    n_jacobian: int = 1000,
    seed: int = 0,
    where: str = "policy",
) -> Certificate:
    """The stability certificate of a skill of either kind (``sdsef check``); see the two modules it dispatches to."""
    return CERTIFIERS[chart_of(policy).kind](
        policy, region, n_starts=n_starts, n_far=n_far, n_jacobian=n_jacobian, seed=seed, where=where
    )
