"""Tests of sdsef.plot.policy on untrained policies (ψ = identity: a straight-line field)."""

from __future__ import annotations

import jax
import matplotlib.image
import numpy as np
import pytest
from matplotlib.figure import Figure

from sdsef.core.errors import DataError
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import ModelConfig
from sdsef.plot.policy import (
    field_on_grid,
    plot_grid,
    plot_metric_boxplot,
    plot_policy,
    plot_policy_2d,
    plot_policy_nd,
)
from sdsef.training import FitConfig, initial_policy

CONFIG = FitConfig(model=ModelConfig(n_layers=2, n_features=16))
RES = 31  # one grid size throughout, so the grid evaluation compiles once


def _demos(n_dim: int, n_demos: int = 3, length: int = 40, seed: int = 0) -> Demonstrations:
    """Curved paths from random starts to a goal away from the origin, in cm."""
    rng = np.random.default_rng(seed)
    goal = np.arange(1, n_dim + 1, dtype=np.float64)
    s = np.linspace(0.0, 1.0, length)[:, None]
    trajs = tuple(
        goal + (1 - s) * rng.uniform(-10, 10, n_dim) + np.sin(np.pi * s) * rng.normal(size=n_dim)
        for _ in range(n_demos)
    )
    return Demonstrations(trajs, dt=0.05, name=f"synthetic-{n_dim}d", units="cm")


@pytest.fixture(scope="module")
def case2d():
    demos = _demos(2)
    return initial_policy(demos, CONFIG), demos


@pytest.fixture(scope="module")
def ax2d(case2d):
    policy, demos = case2d
    return plot_policy_2d(policy, demos, resolution=RES, title="my title")


@pytest.fixture(scope="module")
def case3d():
    demos = _demos(3)
    policy = initial_policy(demos, CONFIG)
    return policy, demos, plot_policy_nd(policy, demos)


def _check_png(path, min_side: int = 200) -> np.ndarray:
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    assert min(image.shape[:2]) >= min_side
    assert image[..., :3].std() > 0.05, "the image is (nearly) uniform"
    return image


def _gid_lines(ax, gid: str):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


# -- the grid evaluation -----------------------------------------------------


def test_field_on_grid_matches_pointwise_evaluation(case2d):
    policy, _ = case2d
    lo, hi = np.array([-3.0, 0.0]), np.array([5.0, 4.0])
    xs, ys, potential, velocity = field_on_grid(policy, lo, hi, 7)
    assert xs.shape == ys.shape == (7,)
    assert potential.shape == (7, 7) and velocity.shape == (7, 7, 2)
    # Index [i_x2, i_x1], as pcolormesh/contour/streamplot expect.
    rows, cols = np.array([0, 2, 6, 6]), np.array([0, 5, 1, 6])
    x = np.stack([xs[cols], ys[rows]], axis=-1).astype(np.float32)
    reference = jax.jit(lambda p, x: (p.potential(x), p(x)))(policy, x)
    np.testing.assert_allclose(potential[rows, cols], reference[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(velocity[rows, cols], reference[1], rtol=1e-5, atol=1e-5)


def test_heat_map_is_lowest_at_the_goal(case2d, ax2d):
    policy, demos = case2d
    potential = np.asarray(ax2d.collections[0].get_array()).reshape(RES, RES)
    i, j = np.unravel_index(np.argmin(potential), potential.shape)
    lo, hi = demos.bounds()
    span = hi - lo
    xs = np.linspace(lo[0] - 0.1 * span[0], hi[0] + 0.1 * span[0], RES)
    ys = np.linspace(lo[1] - 0.1 * span[1], hi[1] + 0.1 * span[1], RES)
    cell = 1.2 * span / (RES - 1)  # the grid spacing, with the margin
    goal = np.asarray(policy.goal)
    assert abs(xs[j] - goal[0]) <= cell[0] and abs(ys[i] - goal[1]) <= cell[1]


# -- the 2-D figure ----------------------------------------------------------


def test_2d_figure_labels_legend_and_curves(case2d, ax2d):
    _, demos = case2d
    ax = ax2d
    assert isinstance(ax.figure, Figure)
    assert "cm" in ax.get_xlabel() and "x1" in ax.get_xlabel()
    assert "cm" in ax.get_ylabel() and "x2" in ax.get_ylabel()
    assert ax.get_title() == "my title"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["demonstrations", "reproductions", "goal"]
    assert len(_gid_lines(ax, "demo")) == demos.n_demos
    assert len(_gid_lines(ax, "reproduction")) == demos.n_demos
    (goal,) = _gid_lines(ax, "goal")
    np.testing.assert_allclose(np.ravel(goal.get_xydata()), demos.goal, atol=1e-4)
    assert len(ax.figure.axes) == 2  # the plot and its colour bar
    # The view covers the demos plus the margin.
    lo, hi = demos.bounds()
    assert ax.get_xlim()[0] < lo[0] and ax.get_xlim()[1] > hi[0]
    assert ax.get_ylim()[0] < lo[1] and ax.get_ylim()[1] > hi[1]


def test_2d_given_reproductions_are_drawn_as_given(case2d):
    policy, demos = case2d
    reps = [t[::-1] + 0.5 for t in demos.trajectories[:2]]
    ax = plot_policy_2d(policy, demos, resolution=RES, reproductions=reps, colorbar=False, legend=False)
    drawn = _gid_lines(ax, "reproduction")
    assert len(drawn) == 2
    for line, rep in zip(drawn, reps):
        np.testing.assert_allclose(line.get_xydata(), rep)
    assert ax.get_legend() is None
    assert len(ax.figure.axes) == 1


def test_2d_draws_into_a_given_axes(case2d):
    policy, demos = case2d
    fig = Figure()
    ax = fig.add_subplot()
    assert plot_policy_2d(policy, demos, ax, resolution=RES) is ax


def test_plot_policy_2d_png(case2d, tmp_path):
    policy, demos = case2d
    path = tmp_path / "sub" / "policy.png"
    assert plot_policy(policy, demos, path, resolution=RES) == str(path)
    _check_png(path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["policy.png"]  # no temp file left


def test_plot_policy_is_atomic(case2d, tmp_path, monkeypatch):
    policy, demos = case2d
    path = tmp_path / "policy.png"
    path.write_bytes(b"old")

    def fail(*args, **kwargs):
        raise RuntimeError("render failed")

    monkeypatch.setattr(Figure, "savefig", fail)
    with pytest.raises(RuntimeError):
        plot_policy(policy, demos, path, resolution=RES)
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["policy.png"]


def test_dimension_mismatch_is_a_data_error(case2d):
    policy, _ = case2d
    with pytest.raises(DataError, match="dimension"):
        plot_policy_2d(policy, _demos(3))
    demos3 = _demos(3)
    with pytest.raises(DataError, match="2-D"):
        plot_policy_2d(initial_policy(demos3, CONFIG), demos3)
    with pytest.raises(DataError, match="dimension"):
        plot_policy_nd(policy, demos3)


# -- n-D figures -------------------------------------------------------------


def test_3d_figure(case3d, tmp_path):
    policy, demos, fig = case3d
    axes = fig.get_axes()
    (view,) = [ax for ax in axes if ax.name == "3d"]
    time_axes = [ax for ax in axes if ax.name != "3d"]
    assert len(time_axes) == 3
    for i, ax in enumerate(time_axes):
        assert ax.get_ylabel() == f"x{i + 1} [cm]"
        assert len(_gid_lines(ax, "demo")) == len(_gid_lines(ax, "reproduction")) == demos.n_demos
    assert time_axes[-1].get_xlabel() == "time [s]"
    assert "cm" in view.get_xlabel() and "cm" in view.get_ylabel() and "cm" in view.get_zlabel()
    perturbed = _gid_lines(view, "perturbed")
    assert len(perturbed) == 5
    # Rolled out for three times the longest demo.
    assert all(len(line.get_data_3d()[0]) == 3 * max(demos.lengths) + 1 for line in perturbed)
    labels = [t.get_text() for t in view.get_legend().get_texts()]
    assert labels == ["demonstrations", "reproductions", "perturbed starts", "goal"]
    _check_png(plot_policy(policy, demos, tmp_path / "p3.png"))


def test_7d_figure_is_a_per_axis_grid(tmp_path):
    demos = _demos(7, n_demos=2)
    policy = initial_policy(demos, CONFIG)
    fig = plot_policy_nd(policy, demos)
    assert not any(ax.name == "3d" for ax in fig.get_axes())
    visible = [ax for ax in fig.get_axes() if ax.get_visible()]
    assert [ax.get_ylabel() for ax in visible] == [f"x{i} [cm]" for i in range(1, 8)]
    for ax in visible:
        (_goal,) = _gid_lines(ax, "goal")
        assert len(_gid_lines(ax, "reproduction")) == 2
    (legend,) = fig.legends  # one, above the grid
    assert [t.get_text() for t in legend.get_texts()] == ["demonstrations", "reproductions", "goal"]
    _check_png(plot_policy(policy, demos, tmp_path / "p7.png"))


# -- overviews ---------------------------------------------------------------


def test_plot_grid(case2d, tmp_path):
    policy, demos = case2d
    other = _demos(2, seed=1)
    items = [
        ("first", policy, demos, None),
        ("second", initial_policy(other, CONFIG), other, None),
        ("third", policy, demos, list(demos.trajectories)),
    ]
    path = tmp_path / "grid.png"
    fig = plot_grid(items, path, ncols=2)
    _check_png(path)
    panels = [ax for ax in fig.get_axes() if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["first", "second", "third"]
    assert len(fig.get_axes()) == 4  # 2 × 2, one hidden, no colour bars
    assert all(ax.get_legend() is None for ax in panels)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["demonstrations", "reproductions", "goal"]
    with pytest.raises(DataError):
        plot_grid([], tmp_path / "empty.png")


def test_plot_metric_boxplot(tmp_path):
    values = {"rmse": [1.0, 2.0, 4.0], "dtwd": [0.5, 0.7, 0.6], "frechet": [3.0, 1.0, 2.0]}
    path = tmp_path / "metrics.png"
    fig = plot_metric_boxplot(values, path, units="cm")
    _check_png(path, min_side=150)
    axes = fig.get_axes()
    assert [ax.get_title() for ax in axes] == ["RMSE", "average DTWD", "Fréchet distance"]
    assert all("cm" in ax.get_ylabel() for ax in axes)
    for ax, vals in zip(axes, values.values()):
        lo, hi = ax.get_ylim()
        assert lo <= min(vals) and hi >= max(vals)
