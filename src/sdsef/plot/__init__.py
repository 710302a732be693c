"""Floor 3: figures of a policy: streamlines, potential contours, rollouts against the demos (matplotlib).

:mod:`~sdsef.plot.policy` draws position skills (2-D fields, n-D projections, metric box plots),
:mod:`~sdsef.plot.pose` pose skills (the path, and the rotation from the goal over time).
"""

from sdsef.plot.policy import (
    data_label,
    field_on_grid,
    plot_grid,
    plot_metric_boxplot,
    plot_policy,
    plot_policy_2d,
    plot_policy_nd,
    save_png,
)
from sdsef.plot.pose import plot_pose_policy, pose_figure, rotation_from_goal_deg

__all__ = [
    "data_label",
    "field_on_grid",
    "plot_grid",
    "plot_metric_boxplot",
    "plot_policy",
    "plot_policy_2d",
    "plot_policy_nd",
    "plot_pose_policy",
    "pose_figure",
    "rotation_from_goal_deg",
    "save_png",
]
