"""Obstacles placed on the demonstrated path by a rule from the data (for benchmarks, tests and simulations).

    >>> from sdsef.sim.obstacle_placement import obstacles_on_path
    >>> obstacles = obstacles_on_path(demos.trajectories)      # a sphere, an ellipsoid, a rounded box
    >>> policy = sdsef.runtime.load("angle.sdsef").with_obstacles(obstacles)

The rule, nothing tuned per data set: the demos' *mean path* is the mean of the demonstrations
resampled at equal arc-length fractions; obstacle j sits on it at the fraction ``fractions[j]`` of
its length, its axes along the mean path's tangent there (the first axis) and an orthonormal
completion, sized by ``size`` × the data's largest axis range s:

* ``"sphere"``: radius s;
* ``"ellipsoid"``: semi-axes 1.5 s along the path and 0.75 s across;
* ``"box"``: a rounded box of half-extents s, its corners rounded with radius s / 2.

Numpy only (the obstacles are :mod:`sdsef.runtime.obstacles`), so a robot can place them too.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sdsef.core.errors import ConfigError
from sdsef.runtime.obstacles import Ellipsoid, Obstacle, RoundedBox, Sphere

__all__ = ["DEFAULT_FRACTIONS", "DEFAULT_KINDS", "mean_path", "obstacles_on_path", "point_on_path"]

DEFAULT_KINDS = ("sphere", "ellipsoid", "box")
DEFAULT_FRACTIONS = (0.3, 0.5, 0.7)
SAMPLES = 400  # points of the resampled paths


def _arc_fractions(path: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    if not s[-1] > 0:
        raise ConfigError("a demonstration does not move (zero path length)")
    return s / s[-1]


def _resampled(path: np.ndarray, u: np.ndarray) -> np.ndarray:
    s = _arc_fractions(path)
    return np.stack([np.interp(u, s, path[:, i]) for i in range(path.shape[1])], axis=1)


def mean_path(trajectories: Sequence[np.ndarray], samples: int = SAMPLES) -> np.ndarray:
    """The mean of the demonstrations resampled at ``samples`` equal arc-length fractions, ``[samples, n]``."""
    u = np.linspace(0.0, 1.0, samples)
    return np.mean([_resampled(np.asarray(t, dtype=np.float64), u) for t in trajectories], axis=0)


def point_on_path(path: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The point of ``path`` ``[T, n]`` at ``fraction`` of its length and the unit tangent there."""
    s = _arc_fractions(path)
    point = np.array([np.interp(fraction, s, path[:, i]) for i in range(path.shape[1])])
    k = int(np.clip(np.searchsorted(s, fraction), 1, len(s) - 1))
    tangent = path[k] - path[k - 1]
    return point, tangent / np.linalg.norm(tangent)


def _frame(tangent: np.ndarray) -> np.ndarray:
    """An orthonormal matrix whose first column is ``tangent`` (a Householder reflection, so any n works)."""
    n = tangent.shape[0]
    e = np.zeros(n)
    e[0] = 1.0
    v = e - tangent
    if np.linalg.norm(v) < 1e-12:
        return np.eye(n)
    v /= np.linalg.norm(v)
    return np.eye(n) - 2.0 * np.outer(v, v)  # maps e_0 to the tangent


def obstacles_on_path(
    trajectories: Sequence[np.ndarray],
    kinds: Sequence[str] = DEFAULT_KINDS,
    fractions: Sequence[float] = DEFAULT_FRACTIONS,
    size: float = 0.1,
) -> list[Obstacle]:
    """One obstacle of each of ``kinds`` at the matching ``fractions`` of the mean path (module docstring)."""
    if len(kinds) != len(fractions):
        raise ConfigError(f"got {len(kinds)} kinds of obstacle but {len(fractions)} fractions")
    stacked = np.concatenate([np.asarray(t, dtype=np.float64) for t in trajectories])
    s = size * float(np.max(stacked.max(axis=0) - stacked.min(axis=0)))
    path = mean_path(trajectories)
    n = path.shape[1]
    out: list[Obstacle] = []
    for kind, fraction in zip(kinds, fractions):
        center, tangent = point_on_path(path, float(fraction))
        R = _frame(tangent)
        if kind == "sphere":
            out.append(Sphere(center, s))
        elif kind == "ellipsoid":
            out.append(Ellipsoid(center, np.r_[1.5 * s, np.full(n - 1, 0.75 * s)], R))
        elif kind == "box":
            out.append(RoundedBox(center, np.full(n, s), 0.5 * s, R))
        else:
            raise ConfigError(f"unknown kind of obstacle {kind!r}; choose sphere, ellipsoid or box")
    return out
