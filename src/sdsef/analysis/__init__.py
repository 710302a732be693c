"""Floor 2: how good a policy is and whether it is stable, measured.

- :mod:`~sdsef.analysis.metrics`: RMSE, DTW and discrete Fréchet distances (linear memory);
- :mod:`~sdsef.analysis.evaluation`, :mod:`~sdsef.analysis.pose_evaluation`: the paper's protocol,
  rollouts from each demonstration's start scored against it;
- :mod:`~sdsef.analysis.stability`: convergence of random starts;
- :mod:`~sdsef.analysis.certificate`, :mod:`~sdsef.analysis.pose_certificate`: the stability
  certificate (``sdsef check``), its checks, bounds and budget;
- :mod:`~sdsef.analysis.skills`: :func:`evaluate` and :func:`certify` for a skill of either kind (position or pose);
- :mod:`~sdsef.analysis.synthetic`: tasks whose true field is known, for tests.
"""

from sdsef.analysis.certificate import Certificate
from sdsef.analysis.evaluation import Evaluation
from sdsef.analysis.metrics import average_dtw_distance, dtw_distance, frechet_distance, rmse, trajectory_metrics
from sdsef.analysis.pose_certificate import certify_pose
from sdsef.analysis.pose_evaluation import PoseEvaluation, evaluate_pose
from sdsef.analysis.skills import certify, evaluate
from sdsef.analysis.stability import StabilityReport, check_convergence

__all__ = [
    "Certificate",
    "Evaluation",
    "PoseEvaluation",
    "StabilityReport",
    "average_dtw_distance",
    "certify",
    "certify_pose",
    "check_convergence",
    "dtw_distance",
    "evaluate",
    "evaluate_pose",
    "frechet_distance",
    "rmse",
    "trajectory_metrics",
]
