"""How much the demonstrations contradict each other: a floor under any fitted field's error.

A policy ẋ = f(x) gives one velocity per state. Where two demonstrations pass
close to each other with different velocities, no field can follow both; it
can at best average them. :func:`disagreement` measures this in the space the
policy is learnt in (every axis scaled to [-0.5, 0.5]): for each sample, the
samples of the *other* demonstrations within ``radius`` are its neighbours,
and

    relative = mean over samples with neighbours of ‖v − mean(v_neighbours)‖²
               ────────────────────────────────────────────────────────────────
                            mean over all samples of ‖v‖²

with ``fraction`` the share of samples that have neighbours. Identical
demonstrations give 0 (up to their resting final samples, velocity 0, among
the neighbours of the last few); one line traversed both ways gives 4 (v
against −v).

Measured (radius 0.03): the 30 LASA shapes have a median of 0.049 (from 0.022,
DoubleBendedLine, to 0.205, Saeghe); the four RoboTasks skills 0.114–0.326
(scoop). It is one reason those fit worse with the same model; see docs/design/robot-data.md.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sdsef.core.errors import ConfigError
from sdsef.core.normalization import Normalizer
from sdsef.data.demos import Demonstrations

__all__ = ["Disagreement", "disagreement"]


class Disagreement(NamedTuple):
    """What :func:`disagreement` returns."""

    relative: float  # mean squared velocity disagreement / mean squared speed
    fraction: float  # share of the samples that have another demo's sample within the radius


def disagreement(demos: Demonstrations, radius: float = 0.03) -> Disagreement:
    """How far the demonstrations' velocities disagree where they pass within ``radius``.

    ``radius`` is in normalised units (the data box spans 1 on every axis).
    With one demonstration, or none passing close to another, both numbers are 0.
    """
    from scipy.spatial import KDTree

    if not radius > 0:
        raise ConfigError(f"radius must be > 0, got {radius}")
    normalizer = Normalizer.fit(np.concatenate(demos.trajectories), demos.axis_groups or None)
    x = normalizer.normalize(np.concatenate(demos.trajectories))
    v = normalizer.normalize_velocity(np.concatenate(demos.velocities))
    owner = np.concatenate([np.full(n, i) for i, n in enumerate(demos.lengths)])
    mean_square_speed = float(np.mean(np.sum(v**2, axis=1)))
    if mean_square_speed == 0.0:
        return Disagreement(0.0, 0.0)

    pairs = KDTree(x).query_pairs(radius, output_type="ndarray")
    pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
    # Each pair makes each of its samples a neighbour of the other.
    i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
    count = np.bincount(i, minlength=len(x))
    has = count > 0
    if not has.any():
        return Disagreement(0.0, 0.0)
    neighbour_sum = np.zeros_like(v)
    np.add.at(neighbour_sum, i, v[j])
    squared = np.sum((v[has] - neighbour_sum[has] / count[has, None]) ** 2, axis=1)
    return Disagreement(float(np.mean(squared)) / mean_square_speed, float(np.mean(has)))
