"""Figures of a scenario: a filmstrip of the arm (TinyRenderer frames), the 3-D end-effector paths over the demos,
and optionally the frames as an animated GIF.

Built on :class:`matplotlib.figure.Figure` (no pyplot state, no window) and written atomically
with :func:`sdsef.plot.policy.save_png`; the GIF with Pillow (matplotlib's own image library).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from sdsef.sim.scenarios import ScenarioResult

__all__ = ["filmstrip_figure", "gif_bytes", "paths_figure", "save_figures"]


def filmstrip_figure(result: ScenarioResult) -> Figure:
    """The first start's run as a row of camera frames, each titled with its time."""
    frames = result.traces[0].frames if result.traces else []
    if not frames:
        raise ValueError(f"scenario {result.name!r} recorded no frames (SimConfig.frames = 0)")
    h, w = frames[0][1].shape[:2]
    fig = Figure(figsize=(2.0 * len(frames) * w / h, 2.3))
    for i, (t, image) in enumerate(frames):
        ax = fig.add_subplot(1, len(frames), i + 1)
        ax.imshow(image)
        ax.set_title(f"t = {t:.2f} s", fontsize=8)
        ax.set_axis_off()
    fig.suptitle(f"{result.name}: start 0", fontsize=9)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.02, top=0.82, wspace=0.03)
    return fig


def _broken(path: np.ndarray, restarts: Sequence[int]) -> np.ndarray:
    """``path`` with a NaN row before each restart, so that a jump (a push) is not drawn as a line."""
    cuts = [k for k in restarts if k > 0]
    return np.insert(path, cuts, np.nan, axis=0) if cuts else path


def paths_figure(result: ScenarioResult, demos: Sequence[np.ndarray]) -> Figure:
    """Demos (dotted), the achieved end-effector paths (solid), the policy's rollouts (dashed), starts, goals and
    obstacles (wireframe spheres)."""
    fig = Figure(figsize=(6.4, 5.6))
    ax = fig.add_subplot(projection="3d")
    for k, demo in enumerate(demos):
        ax.plot(
            *np.asarray(demo).T, color="black", linestyle=":", linewidth=1.2, label="demonstrations" if k == 0 else None
        )
    for k, trace in enumerate(result.traces):
        color = f"C{k % 10}"
        ax.plot(
            *_broken(trace.x, trace.restarts).T,
            color=color,
            linewidth=1.4,
            label="achieved (Panda)" if k == 0 else None,
        )
        if trace.reference is not None:
            ref = np.where(trace.compared[:, None], trace.reference, np.nan)
            ax.plot(
                *_broken(ref, trace.restarts).T,
                color=color,
                linestyle="--",
                linewidth=0.9,
                alpha=0.8,
                label="policy rollout" if k == 0 else None,
            )
        ax.plot(*trace.x[0], marker="o", markersize=4, color=color, linestyle="none")
        for tick in trace.restarts[1:]:
            ax.plot(*trace.x[tick], marker="x", markersize=6, color=color, linestyle="none")
    for k, goal in enumerate(result.goals):
        ax.plot(
            *goal,
            marker="*",
            markersize=14,
            markerfacecolor="gold",
            markeredgecolor="black",
            linestyle="none",
            label=("goal" if k == 0 else "moved goal"),
        )
    u, v = np.meshgrid(np.linspace(0.0, 2.0 * np.pi, 25), np.linspace(0.0, np.pi, 13))
    for k, ob in enumerate(result.obstacles):
        c, r = ob.center, ob.radius
        ax.plot_wireframe(
            c[0] + r * np.cos(u) * np.sin(v),
            c[1] + r * np.sin(u) * np.sin(v),
            c[2] + r * np.cos(v),
            color="firebrick",
            linewidth=0.5,
            alpha=0.6,
            label="obstacle" if k == 0 else None,
        )
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    limits = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()])
    ax.set_box_aspect(tuple(np.ptp(limits, axis=1)))  # true geometry: one metre is one metre on every axis
    ax.legend(loc="upper left", fontsize="small")
    ax.set_title(f"{result.name}: {len(result.traces)} starts (x: where a disturbance ended)", fontsize=9)
    return fig


def gif_bytes(result: ScenarioResult) -> bytes:
    """The first start's camera frames as an animated GIF, each shown for the simulated time to the next one."""
    import io

    from PIL import Image

    frames = result.traces[0].frames if result.traces else []
    if len(frames) < 2:
        raise ValueError(f"scenario {result.name!r} recorded {len(frames)} frame(s); a GIF needs at least 2")
    times = [t for t, _ in frames]
    # Real time: a frame lasts until the next one (the last as long as the one before it); GIF counts in ms.
    durations = [max(20, round(1000 * (b - a))) for a, b in itertools.pairwise(times)]
    images = [Image.fromarray(np.asarray(image, dtype=np.uint8)[..., :3]) for _, image in frames]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=[*durations, durations[-1]],
                   loop=0)  # fmt: skip
    return buf.getvalue()


def save_figures(result: ScenarioResult, demos: Sequence[np.ndarray], stem, gif: bool = False) -> list[str]:
    """Write ``<stem>_filmstrip.png`` (when frames were recorded), ``<stem>_paths.png`` and, with ``gif``,
    ``<stem>.gif``; returns the paths."""
    from sdsef.core.modelfile import atomic_write_bytes
    from sdsef.plot.policy import save_png  # matplotlib's writer for every figure of sdsef (atomic)

    written = []
    if result.traces and result.traces[0].frames:
        written.append(save_png(filmstrip_figure(result), f"{stem}_filmstrip.png"))
    written.append(save_png(paths_figure(result, demos), f"{stem}_paths.png"))
    if gif:
        atomic_write_bytes(f"{stem}.gif", gif_bytes(result))
        written.append(f"{stem}.gif")
    return written
