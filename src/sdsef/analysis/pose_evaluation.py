"""How well a pose policy reproduces its demonstrations: positions in data units, orientations in degrees.

The protocol of :mod:`sdsef.analysis.evaluation`, on the manifold: from each demonstration's first pose
(p₀, q₀), :meth:`PosePolicy.rollout <sdsef.model.pose.PosePolicy.rollout>` integrates the field at the
data time step for as many steps as the demonstration has samples,

    p ← p + v dt,        q ← exp(½ ω dt) ⊗ q  (renormalised),

and the two curves are compared twice: the positions with
:func:`sdsef.analysis.metrics.trajectory_metrics` (RMSE, average DTW distance, discrete Fréchet
distance, Euclidean point distance, data units) and the orientations with
:func:`sdsef.analysis.metrics.orientation_metrics` (the same three with the geodesic angle
2 atan2(‖vec(a* ⊗ b)‖, |w(a* ⊗ b)|) as the point distance, degrees). The demonstrations are
the recorded ones (:class:`~sdsef.data.pose.PoseDemonstrations`), not the chart demos the field
was fitted on (those are blended onto the goal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdsef.analysis.evaluation import METRICS, Evaluation, rollout_groups
from sdsef.analysis.metrics import orientation_metrics, trajectory_metrics
from sdsef.data.pose import PoseDemonstrations
from sdsef.model.pose import PosePolicy

__all__ = ["ANGLE_UNITS", "ORIENTATION_METRICS", "PoseEvaluation", "evaluate_pose", "reproduce_pose"]

#: The keys of :func:`sdsef.analysis.metrics.orientation_metrics`, and the unit of their values.
ORIENTATION_METRICS = ("angle_rmse", "angle_dtwd", "angle_frechet")
ANGLE_UNITS = "deg"


@dataclass(frozen=True)
class PoseEvaluation:
    """Per-demonstration and mean metrics of a pose policy, position and orientation.

    Attributes:
        per_demo: one dict per demonstration with the position metrics ``rmse``, ``dtwd``,
            ``frechet`` (data units) and the orientation metrics ``angle_rmse``,
            ``angle_dtwd``, ``angle_frechet`` (degrees).
        positions: the reproduced positions compared, one ``[T_i, 3]`` array per demo.
        quaternions: the reproduced orientations, one ``[T_i, 4]`` array (w, x, y, z) per demo.
        units: the data's position unit.
    """

    per_demo: tuple[dict[str, float], ...]
    positions: tuple[np.ndarray, ...]
    quaternions: tuple[np.ndarray, ...]
    units: str

    angle_units = ANGLE_UNITS

    def mean(self, metric: str) -> float:
        """The mean over the demonstrations of ``metric`` (a key of :attr:`per_demo`)."""
        return float(np.mean([d[metric] for d in self.per_demo]))

    @property
    def position(self) -> Evaluation:
        """The position part as an :class:`~sdsef.analysis.evaluation.Evaluation` (what ``sdsef evaluate`` prints for any model)."""
        per_demo = tuple({m: d[m] for m in METRICS} for d in self.per_demo)
        return Evaluation(per_demo=per_demo, reproductions=self.positions, units=self.units)

    @property
    def angle_rmse(self) -> float:
        return self.mean("angle_rmse")

    @property
    def angle_dtwd(self) -> float:
        return self.mean("angle_dtwd")

    @property
    def angle_frechet(self) -> float:
        return self.mean("angle_frechet")

    def to_json(self) -> dict:
        """The ``sdsef evaluate --json`` document: the position document of :meth:`Evaluation.to_json
        <sdsef.analysis.evaluation.Evaluation.to_json>` (same keys) plus the orientation means and ``angle_units``."""
        return {
            **{m: self.mean(m) for m in (*METRICS, *ORIENTATION_METRICS)},
            "per_demo": [dict(d) for d in self.per_demo],
            "units": self.units,
            "angle_units": ANGLE_UNITS,
        }


def reproduce_pose(
    pose_policy: PosePolicy, pose_demos: PoseDemonstrations, where: str = "pose policy"
) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """``(positions, quaternions)``: rollouts on the manifold from every demo's first pose, each as long as its demo.

    Positions ``[T_i, 3]`` and quaternions ``[T_i, 4]`` (w, x, y, z) as float64 arrays, the first
    sample the demo's own (rounded to the policy's dtype, float32 as fitted). Batched and budgeted
    as :func:`sdsef.analysis.evaluation.reproduce` is (a one-line ConfigError naming ``where`` beyond it).
    """
    lengths = list(pose_demos.lengths)
    groups = rollout_groups(pose_policy.policy, lengths, where)
    positions: list = [None] * len(lengths)
    quaternions: list = [None] * len(lengths)
    for group in groups:  # one batched rollout per group, as long as its longest demo, cut to each demo's length
        p0 = np.stack([pose_demos.positions[i][0] for i in group])
        q0 = np.stack([pose_demos.quaternions[i][0] for i in group])
        ps, qs = pose_policy.rollout(p0, q0, dt=pose_demos.dt, steps=lengths[group[0]] - 1)
        ps, qs = np.asarray(ps, np.float64), np.asarray(qs, np.float64)
        for k, i in enumerate(group):
            positions[i], quaternions[i] = ps[: lengths[i], k], qs[: lengths[i], k]
    return tuple(positions), tuple(quaternions)


def evaluate_pose(
    pose_policy: PosePolicy, pose_demos: PoseDemonstrations, where: str = "pose policy"
) -> PoseEvaluation:
    """Position metrics (data units) and orientation metrics (degrees) of ``pose_policy`` on ``pose_demos``."""
    positions, quaternions = reproduce_pose(pose_policy, pose_demos, where)
    per_demo = tuple(
        {**trajectory_metrics(p, dp), **orientation_metrics(q, dq)}
        for p, q, dp, dq in zip(positions, quaternions, pose_demos.positions, pose_demos.quaternions)
    )
    return PoseEvaluation(per_demo=per_demo, positions=positions, quaternions=quaternions, units=pose_demos.units)
