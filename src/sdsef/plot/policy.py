"""Figures of learned policies, in the data's own units.

The 2-D figure is the paper's (Rana et al. 2020, Fig. 1): the potential V(x) as
a heat map with iso-contours, streamlines of the field f, the demonstrations,
the policy's reproductions from each demonstration's start, and the goal. For
n > 2 the demonstrations and reproductions are drawn per axis against time,
and for n = 3 also in a 3-D view together with rollouts from perturbed starts.

Figures are built on :class:`matplotlib.figure.Figure` directly, so nothing
here touches pyplot's global state or opens a window. Every function that
writes a file writes it atomically: a PNG on disk is always complete.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure
from matplotlib.patheffects import withStroke
from matplotlib.ticker import MaxNLocator

from sdsef.analysis.evaluation import reproduce
from sdsef.core.errors import DataError
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import Policy
from sdsef.model.rollouts import rollout

__all__ = [
    "data_label",
    "field_on_grid",
    "plot_grid",
    "plot_metric_boxplot",
    "plot_policy",
    "plot_policy_2d",
    "plot_policy_nd",
    "save_png",
]

DPI = 150

# One look per kind of curve, shared by every figure. The gid lets a caller
# (and the tests) find the artists of a kind again.
_DEMO = dict(color="black", linestyle=":", linewidth=1.6, gid="demo")
_REPRODUCTION = dict(color="red", linestyle="-", linewidth=1.4, gid="reproduction")
_PERTURBED = dict(color="tab:blue", linestyle="-", linewidth=1.0, alpha=0.8, gid="perturbed")
_GOAL = dict(marker="*", markersize=15, markerfacecolor="gold", markeredgecolor="black",
             markeredgewidth=1.0, linestyle="none", gid="goal", zorder=5)  # fmt: skip
_STREAMS = dict(color="0.92", linewidth=0.6, arrowsize=0.7, density=1.2)

_METRIC_NAMES = {"rmse": "RMSE", "dtwd": "average DTWD", "frechet": "Fréchet distance"}


def data_label(name: str) -> str:
    """A data set's name as text a figure can draw: a file name that is not UTF-8 is shown escaped."""
    return os.fsencode(name).decode("utf-8", "backslashreplace")


@jax.jit
def _potential_and_velocity(policy: Policy, points):
    return policy.potential(points), policy(points)


def field_on_grid(policy: Policy, lo, hi, resolution: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """V and f on a ``resolution``² grid over the box [lo, hi] (2-D, data units).

    The whole grid is evaluated in one batched, jitted call.

    Returns:
        ``(xs, ys, V, U)``: the grid's coordinates ``[R]`` along x1 and x2, the
        potential ``[R, R]`` and the velocity ``[R, R, 2]``, indexed ``[i_x2, i_x1]``
        (the layout of ``pcolormesh``, ``contour`` and ``streamplot``).
    """
    xs = np.linspace(lo[0], hi[0], resolution)
    ys = np.linspace(lo[1], hi[1], resolution)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    v, u = _potential_and_velocity(policy, jnp.asarray(grid, dtype=policy.goal.dtype))
    shape = (resolution, resolution)
    return xs, ys, np.asarray(v).reshape(shape), np.asarray(u).reshape(shape + (2,))


def _check_dims(policy: Policy, demos: Demonstrations) -> None:
    if demos.n_dim != policy.n_dim:
        raise DataError(f"{demos.name or 'data'}: has dimension {demos.n_dim} but the model has {policy.n_dim}")


def _spans(demos: Demonstrations):
    """The demos' bounding box and its per-axis span (1 where an axis is constant)."""
    lo, hi = demos.bounds()
    return lo, hi, np.where(hi > lo, hi - lo, 1.0)


def _axis_label(i: int, units: str) -> str:
    return f"x{i + 1} [{units}]"


def _emptiest_corner(curves: Sequence[np.ndarray], lo, hi) -> str:
    """The corner of the box [lo, hi] that the fewest points of ``curves`` fall near.

    A cheap stand-in for ``loc="best"``, which is slow over the many streamline arrows.
    """
    points = (np.concatenate(curves) - lo) / (hi - lo)
    near = {
        "upper right": (points[:, 0] > 0.6) & (points[:, 1] > 0.7),
        "upper left": (points[:, 0] < 0.4) & (points[:, 1] > 0.7),
        "lower left": (points[:, 0] < 0.4) & (points[:, 1] < 0.3),
        "lower right": (points[:, 0] > 0.6) & (points[:, 1] < 0.3),
    }
    return min(near, key=lambda corner: np.count_nonzero(near[corner]))


def plot_policy_2d(
    policy: Policy,
    demos: Demonstrations,
    ax: Axes | None = None,
    *,
    reproductions: Sequence[np.ndarray] | None = None,
    resolution: int = 200,
    margin: float = 0.1,
    title: str | None = None,
    colorbar: bool = True,
    legend: bool = True,
    compact: bool = False,
) -> Axes:
    """Draw a 2-D policy: potential, iso-contours, streamlines, demos, reproductions, goal.

    Args:
        ax: the Axes to draw into; None makes a new Figure.
        reproductions: the curves to draw in red, one ``[T, 2]`` per demo;
            None rolls the policy out from each demo's start (:func:`~sdsef.analysis.evaluation.reproduce`).
        resolution: grid points per axis for the potential and the streamlines.
        margin: how far the grid extends beyond the demos' bounding box, as a
            fraction of its span on each axis.
        title: the Axes title; None uses ``demos.name``.
        colorbar: add a colour bar for V.
        legend: add a legend of demonstrations, reproductions and goal.
        compact: thinner curves and a smaller goal marker, for small panels.

    Returns:
        The Axes drawn into.
    """
    _check_dims(policy, demos)
    if policy.n_dim != 2:
        raise DataError(f"plot_policy_2d needs 2-D data, got dimension {policy.n_dim}")
    if reproductions is None:
        reproductions = reproduce(policy, demos)
    if ax is None:
        ax = Figure(figsize=(6.4, 5.2), layout="constrained").add_subplot()

    lo, hi, span = _spans(demos)
    lo, hi = lo - margin * span, hi + margin * span
    xs, ys, potential, velocity = field_on_grid(policy, lo, hi, resolution)

    # Over the heat map the demonstrations are white dashes outlined in black,
    # visible on any colour of it.
    width = 0.5 if compact else 1.0
    demo_style = dict(color="white", linestyle=(0, (1.5, 1.5)), linewidth=2.0 * width, gid="demo",
                      path_effects=[withStroke(linewidth=3.2 * width, foreground="black")])  # fmt: skip
    rep_style = {**_REPRODUCTION, "linewidth": _REPRODUCTION["linewidth"] * width}
    goal_style = {**_GOAL, "markersize": _GOAL["markersize"] * (0.6 if compact else 1.0)}

    mesh = ax.pcolormesh(xs, ys, potential, cmap="viridis", shading="nearest", rasterized=True)
    ax.contour(xs, ys, potential, levels=20, colors="black", linewidths=0.5, alpha=0.35)
    ax.streamplot(xs, ys, velocity[..., 0], velocity[..., 1], **_STREAMS)
    for i, demo in enumerate(demos.trajectories):
        ax.plot(demo[:, 0], demo[:, 1], label="demonstrations" if i == 0 else None, **demo_style)
    for i, rep in enumerate(reproductions):
        ax.plot(rep[:, 0], rep[:, 1], label="reproductions" if i == 0 else None, **rep_style)
    goal = np.asarray(policy.goal)
    ax.plot(goal[0], goal[1], label="goal", **goal_style)

    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel(_axis_label(0, demos.units))
    ax.set_ylabel(_axis_label(1, demos.units))
    ax.set_title(data_label(demos.name) if title is None else title)
    if colorbar:
        ax.figure.colorbar(mesh, ax=ax, label="potential V(x)")
    if legend:
        curves = (*demos.trajectories, *reproductions, goal[None])
        ax.legend(loc=_emptiest_corner(curves, lo, hi), framealpha=0.85)
    return ax


def _perturbed_rollouts(policy: Policy, demos: Demonstrations, count: int) -> np.ndarray:
    """Rollouts ``[count, T, n]`` from demo starts moved by noise of 10% of the data's span.

    They run for three times the longest demo, long enough to see them converge.
    """
    _, _, span = _spans(demos)
    starts = np.stack([demos.trajectories[k % demos.n_demos][0] for k in range(count)])
    starts = starts + np.random.default_rng(0).normal(scale=0.1 * span, size=starts.shape)
    return rollout(policy, starts, demos.dt, 3 * max(demos.lengths)).positions


def plot_policy_nd(
    policy: Policy,
    demos: Demonstrations,
    fig: Figure | None = None,
    *,
    reproductions: Sequence[np.ndarray] | None = None,
    perturbed_starts: int = 5,
) -> Figure:
    """Draw a policy of any dimension: each axis against time, plus a 3-D view when n = 3.

    Args:
        fig: the (empty) Figure to draw into; None makes a new one.
        reproductions: as in :func:`plot_policy_2d`.
        perturbed_starts: for n = 3, how many extra rollouts to draw in the
            3-D view from demo starts plus noise (10% of the data's span).

    Returns:
        The Figure.
    """
    _check_dims(policy, demos)
    if reproductions is None:
        reproductions = reproduce(policy, demos)
    n = policy.n_dim
    view_3d = n == 3
    ncols = 1 if view_3d else min(n, 4)
    nrows = math.ceil(n / ncols)
    if fig is None:
        width = 10.0 if view_3d else 3.2 * ncols
        fig = Figure(figsize=(width, 2.4 * nrows + (1.2 if view_3d else 0.6)), layout="constrained")

    if view_3d:
        left, right = fig.subfigures(1, 2, width_ratios=[1.2, 1.0])
        axes = right.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    else:
        left, axes = None, fig.subplots(nrows, ncols, sharex=True, squeeze=False).ravel()
        for ax in axes[n:]:
            ax.set_visible(False)
    goal = np.asarray(policy.goal)

    _plot_axes_against_time(axes[:n], demos, reproductions, goal, ncols)
    if left is None:
        # Above the grid, not over a panel's curves (with 7 joints every panel is busy).
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center", ncols=3, fontsize="small")
    else:
        axes[0].legend(loc="best", fontsize="small")
        _plot_3d_view(left, policy, demos, reproductions, goal, perturbed_starts)
    fig.suptitle(data_label(demos.name))
    return fig


def _plot_axes_against_time(
    axes: Sequence[Axes], demos: Demonstrations, reproductions: Sequence[np.ndarray], goal: np.ndarray, ncols: int
) -> None:
    """Axis i of the demonstrations, the reproductions and the goal against time in ``axes[i]``;
    the time label on the bottom row (the last ``ncols`` panels)."""
    for i, ax in enumerate(axes):
        for k, demo in enumerate(demos.trajectories):
            t = np.arange(len(demo)) * demos.dt
            ax.plot(t, demo[:, i], label="demonstrations" if k == 0 else None, **_DEMO)
        for k, rep in enumerate(reproductions):
            t = np.arange(len(rep)) * demos.dt
            ax.plot(t, rep[:, i], label="reproductions" if k == 0 else None, **_REPRODUCTION)
        ax.axhline(goal[i], color="0.4", linewidth=0.8, linestyle="--", label="goal", gid="goal")
        ax.set_ylabel(_axis_label(i, demos.units))
    for ax in axes[-ncols:]:
        ax.set_xlabel("time [s]")
        ax.xaxis.set_tick_params(labelbottom=True)


def _plot_3d_view(
    panel: Figure | SubFigure,
    policy: Policy,
    demos: Demonstrations,
    reproductions: Sequence[np.ndarray],
    goal: np.ndarray,
    perturbed_starts: int,
) -> None:
    """A 3-D view in ``panel``: demonstrations, reproductions, ``perturbed_starts`` rollouts from noisy
    demo starts (:func:`_perturbed_rollouts`) and the goal, in the data's true geometry."""
    ax3 = panel.add_subplot(projection="3d")
    for k, demo in enumerate(demos.trajectories):
        ax3.plot(*demo.T, label="demonstrations" if k == 0 else None, **_DEMO)
    for k, rep in enumerate(reproductions):
        ax3.plot(*rep.T, label="reproductions" if k == 0 else None, **_REPRODUCTION)
    if perturbed_starts > 0:
        for k, path in enumerate(_perturbed_rollouts(policy, demos, perturbed_starts)):
            ax3.plot(*path.T, label="perturbed starts" if k == 0 else None, **_PERTURBED)
            ax3.plot(*path[0], marker="o", markersize=4, color=_PERTURBED["color"], linestyle="none")
    ax3.plot(*goal, label="goal", **_GOAL)
    ax3.set_xlabel(_axis_label(0, demos.units), labelpad=10)
    ax3.set_ylabel(_axis_label(1, demos.units), labelpad=10)
    ax3.set_zlabel(_axis_label(2, demos.units), labelpad=4)
    # True geometry (the units are shared): box sides in proportion to
    # the axis ranges, as set_aspect("equal") makes them, but zoomed out
    # a little so the z label stays in the panel instead of spilling
    # over the per-axis plots.
    limits = np.array([ax3.get_xlim3d(), ax3.get_ylim3d(), ax3.get_zlim3d()])
    ax3.set_box_aspect(np.ptp(limits, axis=1), zoom=0.8)
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax3.legend(loc="upper left", fontsize="small")


def save_png(fig: Figure, path) -> str:
    """Render ``fig`` to PNG bytes, then write them atomically to ``path``."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    atomic_write_bytes(path, buf.getvalue())
    return os.fspath(path)


def plot_policy(policy: Policy, demos: Demonstrations, path, **kw) -> str:
    """Save the figure of ``policy`` as a PNG at ``path``; returns ``path``.

    2-D policies get :func:`plot_policy_2d`, others :func:`plot_policy_nd`;
    ``kw`` (``reproductions=``, ``resolution=``, ...) goes to that function.
    """
    if policy.n_dim == 2:
        fig = plot_policy_2d(policy, demos, **kw).figure
    else:
        fig = plot_policy_nd(policy, demos, **kw)
    return save_png(fig, path)


def plot_grid(
    items: Sequence[tuple[str, Policy, Demonstrations, Sequence[np.ndarray] | None]],
    path,
    ncols: int = 6,
) -> Figure:
    """Save an overview of many 2-D policies, one compact panel each, as a PNG at ``path``.

    Args:
        items: ``(title, policy, demos, reproductions)`` per panel; reproductions
            may be None (rolled out as in :func:`plot_policy_2d`).
        ncols: panels per row.

    Returns:
        The Figure saved.
    """
    if not items:
        raise DataError("plot_grid needs at least one policy")
    ncols = min(ncols, len(items))
    nrows = math.ceil(len(items) / ncols)
    with matplotlib.rc_context({"font.size": 6, "axes.titlesize": 8}):
        fig = Figure(figsize=(2.3 * ncols, 2.2 * nrows), layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for i, (title, policy, demos, reproductions) in enumerate(items):
            plot_policy_2d(
                policy, demos, axes[i], reproductions=reproductions, resolution=100,
                title=title, colorbar=False, legend=False, compact=True,
            )  # fmt: skip
        for ax in axes[len(items) :]:
            ax.set_visible(False)
        fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center", ncols=3)
        save_png(fig, path)
    return fig


def plot_metric_boxplot(values: dict[str, Sequence[float]], path, units: str = "") -> Figure:
    """Save box plots of reproduction metrics, one panel per metric, as a PNG at ``path``.

    Args:
        values: metric name (``"rmse"``, ``"dtwd"``, ``"frechet"`` or any
            other label) → its values, e.g. one per demonstration; each value
            is also drawn as a dot.
        units: the data's position unit, for the y labels.

    Returns:
        The Figure saved.
    """
    if not values:
        raise DataError("plot_metric_boxplot needs at least one metric")
    fig = Figure(figsize=(2.4 * len(values), 3.4), layout="constrained")
    axes = fig.subplots(1, len(values), squeeze=False)[0]
    jitter = np.random.default_rng(0)
    for ax, (name, vals) in zip(axes, values.items()):
        vals = np.asarray(vals, dtype=np.float64)
        ax.boxplot(vals, widths=0.5, showfliers=False)
        ax.plot(1.0 + jitter.uniform(-0.12, 0.12, len(vals)), vals, "o", color="tab:blue",
                markersize=3, alpha=0.6)  # fmt: skip
        ax.set_xticks([])
        ax.set_title(_METRIC_NAMES.get(name, name))
        ax.set_ylabel(f"[{units}]" if units else "value")
    save_png(fig, path)
    return fig
