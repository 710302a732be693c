"""How well a policy reproduces its demonstrations, in the data's own units.

The protocol is the paper's (and ../shared/reference/lasa_reference.md's): from
each demonstration's first point, integrate the policy with explicit Euler at
the data time step for as many steps as the demonstration has points, then
compare the two curves with RMSE, average DTW distance and discrete Fréchet
distance (:mod:`sdsef.analysis.metrics`).

The work is that of the demonstrations: demos of similar length are rolled out together
(:func:`length_groups`), so the states computed are fewer than twice the samples given, whatever
mix of lengths a file holds, and never more than :data:`MAX_BATCH_STATES` at once; the model's cost
is checked first (:func:`sdsef.model.rollouts.check_rollout_cost`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from sdsef.analysis.metrics import trajectory_metrics
from sdsef.core.errors import DataError
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import Policy
from sdsef.model.rollouts import check_rollout_cost, rollout

__all__ = [
    "MAX_BATCH_STATES",
    "Evaluation",
    "evaluate",
    "finite_json",
    "json_report",
    "length_groups",
    "reproduce",
    "rollout_groups",
]

METRICS = ("rmse", "dtwd", "frechet")
#: The most states one batched rollout holds (demos × steps): 2²² states, 1 GiB at n = 64 in float32.
#: One demo of 10,000 samples beside 10⁴ demos of two used to be rolled out as 10⁴ × 10,000 states.
MAX_BATCH_STATES = 1 << 22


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


def length_groups(lengths, max_states: int = MAX_BATCH_STATES) -> list[np.ndarray]:
    """Indices of the demos to roll out together, longest first: each group's lengths are more than
    half its longest, and its size × its longest is at most ``max_states`` (or it holds one demo).

    So a batch padded to its longest demo computes less than twice its samples.
    """
    order = np.argsort(-np.asarray(lengths), kind="stable")
    groups, current = [], []
    for i in order:
        longest = lengths[current[0]] if current else 0
        if current and (2 * lengths[i] <= longest or (len(current) + 1) * longest > max_states):
            groups.append(np.asarray(current))
            current = []
        current.append(int(i))
    return groups + ([np.asarray(current)] if current else [])


def rollout_groups(policy: Policy, lengths: list[int], where: str) -> list[np.ndarray]:
    """:func:`length_groups` of demos this long, once their rollouts' cost is within the budget.

    The states rolled out (each group padded to its longest) go to :func:`sdsef.model.rollouts.check_rollout_cost`:
    beyond it, a one-line ConfigError naming ``where`` before anything is compiled.
    """
    groups = length_groups(lengths)
    states = sum(len(g) * lengths[g[0]] for g in groups)
    check_rollout_cost(policy, states, f"{where}: reproducing {len(lengths)} demos", "evaluate fewer or shorter demos")
    return groups


def reproduce(policy: Policy, demos: Demonstrations, where: str = "policy") -> tuple[np.ndarray, ...]:
    """Euler rollouts from every demonstration's start, each as long as its demo.

    Refused in one line (ConfigError naming ``where``) beyond :func:`sdsef.model.rollouts.check_rollout_cost`.
    """
    if demos.n_dim != policy.n_dim:
        raise DataError(f"{demos.name or 'data'}: has dimension {demos.n_dim} but the model has {policy.n_dim}")
    lengths = list(demos.lengths)
    groups = rollout_groups(policy, lengths, where)
    paths: list = [None] * len(lengths)
    for group in groups:  # one batched rollout per group, as long as its longest demo, cut to each demo's length
        starts = np.stack([demos.trajectories[i][0] for i in group])
        positions = rollout(policy, starts, demos.dt, max(lengths[group[0]] - 1, 1)).positions
        for i, p in zip(group, positions):
            paths[i] = p[: lengths[i]]
    return tuple(paths)


def finite_json(value: object) -> object:
    """``value`` (JSON-able: dicts, lists, numbers, strings) with every non-finite float written as None.

    A report's numbers may be NaN or ±inf (a model whose field is not finite somewhere); JSON has
    no such numbers, so they are written ``null`` (the report's text says what was measured).
    """
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def json_report(doc: dict) -> bytes:
    """The bytes of a ``--json`` report: :func:`finite_json` of ``doc``, indented, strictly valid JSON."""
    return (json.dumps(finite_json(doc), indent=2, allow_nan=False) + "\n").encode()


def evaluate(policy: Policy, demos: Demonstrations, where: str = "policy") -> Evaluation:
    """RMSE, average DTW distance and Fréchet distance of ``policy`` on ``demos``."""
    reproductions = reproduce(policy, demos, where)
    per_demo = tuple(
        {k: float(v) for k, v in trajectory_metrics(r, d).items()} for r, d in zip(reproductions, demos.trajectories)
    )
    return Evaluation(per_demo=per_demo, reproductions=reproductions, units=demos.units)
