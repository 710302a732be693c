"""The figure of a pose policy: where the demos and reproductions go, and how they turn.

Two panels, in the data's units:

(a) a 3-D view of the demonstrated positions (thin lines) and the reproductions
    (:func:`sdsef.analysis.pose_evaluation.reproduce_pose`, thicker), with orientation triads at
    evenly spaced samples of each: short segments from p along the columns of the rotation
    matrix R(q), x red, y green, z blue, each 5 % of the positions' largest span long
    (the box keeps the data's true proportions, so a triad's segments look orthogonal);
(b) the rotation from the goal against time, one row per component of the rotation vector

        r = log(q*⁻¹ ⊗ q) = θ n   (degrees; :func:`sdsef.core.rotations.rotation_vector`),

    q* the policy's goal orientation, so every reproduction ends at r = 0; demos thin,
    reproductions thicker, in the colour of the triad axis.

As :mod:`sdsef.plot.policy`, the figure is a :class:`matplotlib.figure.Figure` (Agg, no pyplot state)
and the PNG is written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from matplotlib.figure import Figure, SubFigure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from sdsef.analysis.pose_evaluation import reproduce_pose
from sdsef.core import rotations
from sdsef.data.pose import PoseDemonstrations
from sdsef.model.pose import PosePolicy
from sdsef.plot.policy import data_label, save_png

__all__ = ["plot_pose_policy", "pose_figure", "rotation_from_goal_deg"]

#: The colours of the x, y and z axes (triads and rotation-vector components).
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
#: A triad's segment length as a fraction of the positions' largest span.
TRIAD_FRACTION = 0.05

_DEMO: dict[str, Any] = dict(color="0.45", linewidth=0.8, alpha=0.6, gid="demo")
_REPRODUCTION: dict[str, Any] = dict(color="black", linewidth=1.6, gid="reproduction")
_GOAL: dict[str, Any] = dict(marker="*", markersize=14, markerfacecolor="gold", markeredgecolor="black",
             linestyle="none", gid="goal", zorder=5)  # fmt: skip
# Demo triads are thin and pale, reproduction triads (and the goal's) bold.
_TRIAD_WIDTH = {"demo": 0.8, "reproduction": 1.8, "goal": 2.6}
_TRIAD_ALPHA = {"demo": 0.55, "reproduction": 1.0, "goal": 1.0}


def rotation_from_goal_deg(quaternions: np.ndarray, goal_quaternion) -> np.ndarray:
    """log(q*⁻¹ ⊗ q) in degrees, ``[..., 3]``: the rotation vector of each orientation seen from the goal."""
    q_rel = rotations.relative(np.asarray(quaternions, np.float64), np.asarray(goal_quaternion, np.float64))
    return np.degrees(rotations.rotation_vector(q_rel))


def _triad_segments(positions: np.ndarray, quaternions: np.ndarray, count: int, length: float) -> np.ndarray:
    """Segments ``[3, k, 2, 3]`` (axis, sample, end, xyz): p → p + length · R(q) e_axis at ``count`` evenly spaced samples."""
    idx = np.unique(np.round(np.linspace(0, len(positions) - 1, count)).astype(int))
    p, r = positions[idx], rotations.matrix_from_quat(quaternions[idx])
    return np.stack([np.stack([p, p + length * r[:, :, axis]], axis=1) for axis in range(3)])


def _draw_triads(ax3, curves, count: int, length: float, kind: str) -> None:
    """One :class:`Line3DCollection` per axis colour for the triads of all ``curves`` ((positions, quaternions) pairs)."""
    segments = np.concatenate([_triad_segments(p, q, count, length) for p, q in curves], axis=1)
    for axis, colour in enumerate(AXIS_COLOURS):
        ax3.add_collection3d(
            Line3DCollection(
                list(segments[axis]),
                colors=colour,
                linewidths=_TRIAD_WIDTH[kind],
                alpha=_TRIAD_ALPHA[kind],
                gid=f"triad-{kind}-{'xyz'[axis]}",
            )
        )


def _plot_positions(
    panel: Figure | SubFigure,
    pose_policy: PosePolicy,
    demos: PoseDemonstrations,
    reproductions: tuple[Sequence[np.ndarray], Sequence[np.ndarray]],
    triads: int,
) -> None:
    """Panel (a): demos, reproductions, their triads and the goal pose in a 3-D view of true proportions."""
    ax3 = panel.add_subplot(projection="3d")
    lo = np.min([p.min(axis=0) for p in demos.positions], axis=0)
    hi = np.max([p.max(axis=0) for p in demos.positions], axis=0)
    length = TRIAD_FRACTION * float(np.max(hi - lo) if np.max(hi - lo) > 0 else 1.0)
    for k, p in enumerate(demos.positions):
        ax3.plot(*p.T, label="demonstrations" if k == 0 else None, **_DEMO)
    for k, p in enumerate(reproductions[0]):
        ax3.plot(*p.T, label="reproductions" if k == 0 else None, **_REPRODUCTION)
    _draw_triads(ax3, zip(demos.positions, demos.quaternions), triads, length, "demo")
    _draw_triads(ax3, zip(*reproductions), triads, length, "reproduction")
    goal_p = np.asarray(pose_policy.goal_position, np.float64)
    goal_q = np.asarray(pose_policy.goal_quaternion, np.float64)
    _draw_triads(ax3, [(goal_p[None], goal_q[None])], 1, 1.5 * length, "goal")
    ax3.plot(*goal_p, label="goal", **_GOAL)
    for set_label, name in zip((ax3.set_xlabel, ax3.set_ylabel, ax3.set_zlabel), "xyz"):
        set_label(f"{name} [{demos.units}]", labelpad=8)
    # The triads are drawn in data units: equal scales on all three axes keep them orthogonal.
    limits = np.array([ax3.get_xlim(), ax3.get_ylim(), ax3.get_zlim()])
    ax3.set_box_aspect(np.ptp(limits, axis=1), zoom=0.9)  # pyright: ignore[reportArgumentType] (stub: int)
    ax3.view_init(elev=20, azim=-35)
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    handles, labels = ax3.get_legend_handles_labels()
    axes_handles = [Line2D([], [], color=c, linewidth=2.0) for c in AXIS_COLOURS]
    ax3.legend(handles + axes_handles, labels + ["R(q) x", "R(q) y", "R(q) z"], loc="upper left", fontsize="small")
    ax3.set_title("(a) positions, orientation triads", fontsize="medium")


def _plot_rotation(
    panel: Figure | SubFigure,
    pose_policy: PosePolicy,
    demos: PoseDemonstrations,
    reproduced_quaternions: Sequence[np.ndarray],
) -> None:
    """Panel (b): the components of log(q*⁻¹ ⊗ q) in degrees against time, one row each."""
    axes = panel.subplots(3, 1, sharex=True, squeeze=False)[:, 0]
    goal = pose_policy.goal_quaternion
    curves = [(q, _DEMO, "demonstrations") for q in demos.quaternions]
    curves += [(q, _REPRODUCTION, "reproductions") for q in reproduced_quaternions]
    for k, (q, style, label) in enumerate(curves):
        r = rotation_from_goal_deg(q, goal)
        t = np.arange(len(q)) * demos.dt
        first = k == 0 or k == demos.n_demos
        for axis, ax in enumerate(axes):
            ax.plot(t, r[:, axis], label=label if first else None, **{**style, "color": AXIS_COLOURS[axis]})
    for axis, ax in enumerate(axes):
        ax.axhline(0.0, color="0.4", linewidth=0.8, linestyle="--", gid="goal")
        ax.set_ylabel(f"{'xyz'[axis]} [deg]")
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title(r"(b) rotation from the goal, $\log(q^{*-1} \otimes q)$", fontsize="medium")
    axes[-1].set_xlabel("time [s]")


def pose_figure(
    pose_policy: PosePolicy,
    pose_demos: PoseDemonstrations,
    *,
    reproductions: tuple[Sequence[np.ndarray], Sequence[np.ndarray]] | None = None,
    triads: int = 8,
) -> Figure:
    """The figure of ``pose_policy`` on ``pose_demos`` (module docstring).

    Args:
        reproductions: ``(positions, quaternions)``, one array per demo, as
            :func:`~sdsef.analysis.pose_evaluation.reproduce_pose` returns them (or
            :class:`~sdsef.analysis.pose_evaluation.PoseEvaluation`'s); None rolls the policy out.
        triads: how many evenly spaced samples of each curve get a triad.
    """
    if reproductions is None:
        reproductions = reproduce_pose(pose_policy, pose_demos)
    fig = Figure(figsize=(13.0, 6.0), layout="constrained")
    left, right = cast(np.ndarray, fig.subfigures(1, 2, width_ratios=[1.0, 1.0]))
    _plot_positions(left, pose_policy, pose_demos, reproductions, triads)
    _plot_rotation(right, pose_policy, pose_demos, reproductions[1])
    fig.suptitle(data_label(pose_demos.name))
    return fig


def plot_pose_policy(pose_policy: PosePolicy, pose_demos: PoseDemonstrations, out, **kw) -> str:
    """Save :func:`pose_figure` (``kw`` goes to it) as a PNG at ``out``, atomically; returns ``out``."""
    return save_png(pose_figure(pose_policy, pose_demos, **kw), out)
