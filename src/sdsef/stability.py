"""Numerical check of the convergence guarantee: do random starts reach the goal?

The theory says every solution of ẋ = f(x) converges to x*. Integrated
numerically and from far away, that is a claim worth testing on each model:
starts are drawn uniformly in the data's bounding box grown ``box_factor``
times about its centre, integrated with explicit Euler at the data's time step,
and each counts as converged once it comes within ``goal_radius`` of the goal.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sdsef.data.demos import Demonstrations
from sdsef.model.policy import Policy
from sdsef.rollout import rollout

__all__ = ["StabilityReport", "random_starts", "check_convergence"]


@dataclass(frozen=True)
class StabilityReport:
    """The outcome of :func:`check_convergence` (distances in data units)."""

    n_starts: int
    box_factor: float
    goal_radius: float
    horizon_s: float
    fraction_reached: float
    max_final_distance: float

    @property
    def passed(self) -> bool:
        return self.fraction_reached == 1.0

    def to_json(self) -> dict:
        return {**asdict(self), "passed": self.passed}


def random_starts(lo, hi, n: int, box_factor: float, seed: int = 0) -> np.ndarray:
    """``n`` points uniform in the box [lo, hi] scaled ``box_factor`` times about its centre."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * box_factor
    rng = np.random.default_rng(seed)
    return centre + half * rng.uniform(-1.0, 1.0, size=(n, len(lo)))


def default_goal_radius(demos: Demonstrations) -> float:
    """1 % of the data's largest axis range."""
    lo, hi = demos.bounds()
    return 0.01 * float(np.max(hi - lo))


def check_convergence(
    policy: Policy,
    demos: Demonstrations,
    n_starts: int = 1000,
    box_factor: float = 3.0,
    goal_radius: float | None = None,
    horizon_factor: float = 20.0,
    seed: int = 0,
) -> StabilityReport:
    """Roll out from random starts and report how many reach the goal.

    Integration goes in pieces of one demo length, and stops as soon as every
    start has arrived, so a well-behaved model is checked in a fraction of
    the horizon.

    Args:
        goal_radius: data units; default :func:`default_goal_radius`.
        horizon_factor: integrate for at most this many times the longest
            demo's duration.
    """
    radius = default_goal_radius(demos) if goal_radius is None else float(goal_radius)
    lo, hi = demos.bounds()
    x = random_starts(lo, hi, n_starts, box_factor, seed)
    # Pieces of a whole number of 64 steps: rollouts of other shapes reuse the compilation.
    piece = -(-max(demos.lengths) // 64) * 64
    pieces = int(np.ceil(horizon_factor))
    for _ in range(pieces):
        result = rollout(policy, x, demos.dt, piece, goal_radius=radius)
        x = result.positions[:, -1]
        if result.reached.all():
            break
    return StabilityReport(
        n_starts=n_starts,
        box_factor=box_factor,
        goal_radius=radius,
        horizon_s=pieces * piece * demos.dt,
        fraction_reached=float(np.mean(result.reached)),
        max_final_distance=float(np.max(result.final_distance)),
    )
