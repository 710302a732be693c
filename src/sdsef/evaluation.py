"""How well a policy reproduces its demonstrations, in the data's own units.

The protocol is the paper's (and ../shared/reference/lasa_reference.md's): from
each demonstration's first point, integrate the policy with explicit Euler at
the data time step for as many steps as the demonstration has points, then
compare the two curves with RMSE, average DTW distance and discrete Fréchet
distance (:mod:`sdsef.metrics`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdsef.data.demos import Demonstrations
from sdsef.errors import DataError
from sdsef.metrics import trajectory_metrics
from sdsef.model.policy import Policy
from sdsef.rollouts import rollout

__all__ = ["Evaluation", "evaluate", "reproduce"]

METRICS = ("rmse", "dtwd", "frechet")


@dataclass(frozen=True)
class Evaluation:
    """Per-demonstration and mean metrics.

    Attributes:
        per_demo: one ``{"rmse", "dtwd", "frechet"}`` dict per demonstration.
        reproductions: the rollouts compared, one ``[T_i, n]`` array per demo.
        units: the data's position unit.
    """

    per_demo: tuple[dict[str, float], ...]
    reproductions: tuple[np.ndarray, ...]
    units: str

    def mean(self, metric: str) -> float:
        return float(np.mean([d[metric] for d in self.per_demo]))

    @property
    def rmse(self) -> float:
        return self.mean("rmse")

    @property
    def dtwd(self) -> float:
        return self.mean("dtwd")

    @property
    def frechet(self) -> float:
        return self.mean("frechet")

    def to_json(self) -> dict:
        """The ``sdsef evaluate --json`` document."""
        return {
            **{m: self.mean(m) for m in METRICS},
            "per_demo": [dict(d) for d in self.per_demo],
            "units": self.units,
        }


def reproduce(policy: Policy, demos: Demonstrations) -> tuple[np.ndarray, ...]:
    """Euler rollouts from every demonstration's start, each as long as its demo."""
    if demos.n_dim != policy.n_dim:
        raise DataError(f"{demos.name or 'data'}: has dimension {demos.n_dim} but the model has {policy.n_dim}")
    starts = np.stack([t[0] for t in demos.trajectories])
    # One batched rollout for the longest demo, cut to each demo's length.
    paths = rollout(policy, starts, demos.dt, max(demos.lengths) - 1).positions
    return tuple(p[:n] for p, n in zip(paths, demos.lengths))


def evaluate(policy: Policy, demos: Demonstrations) -> Evaluation:
    """RMSE, average DTW distance and Fréchet distance of ``policy`` on ``demos``."""
    reproductions = reproduce(policy, demos)
    per_demo = tuple(
        {k: float(v) for k, v in trajectory_metrics(r, d).items()} for r, d in zip(reproductions, demos.trajectories)
    )
    return Evaluation(per_demo=per_demo, reproductions=reproductions, units=demos.units)
