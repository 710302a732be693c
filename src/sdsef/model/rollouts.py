"""Integrating a policy forward in time, from many starts at once.

Explicit Euler at the data's time step is what the paper evaluates with (a
demonstration sampled at dt is reproduced by x_{t+1} = x_t + dt f(x_t)); RK4 is
there for accurate long rollouts. A start that comes within ``goal_radius`` of
the goal stops there, so reaching it is a recorded event, not a threshold
applied afterwards.

What a rollout may cost is fixed before it is compiled (:func:`check_rollout_cost`). JAX unrolls
the flow, one copy of every layer per evaluation in the program, so compiling costs time and
memory in proportion to K and to the model's numbers: no policy beyond
:func:`sdsef.core.modelspec.compile_limit_problem`'s limits is ever made (a fit) or loaded
(``sdsef.load``). A command's rollouts visit at most :data:`MAX_ROLLOUT_STATES` states, and every step reads every number of the model once
(``Policy.n_numbers``), so S states cost S × n_numbers (at most :data:`MAX_ROLLOUT_WORK`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.core.errors import ConfigError
from sdsef.core.integrators import METHODS, integrator_step
from sdsef.model.policy import Policy

__all__ = [
    "MAX_ROLLOUT_STATES",
    "MAX_ROLLOUT_WORK",
    "METHODS",
    "Rollout",
    "check_rollout_cost",
    "integrator_step",
    "rollout",
]

#: The most states one command's rollouts may visit. ``sdsef check`` of a default LASA or RoboTasks
#: model (1,000 samples per demo) asks for at most 11,000 starts × 20,000 steps = 2.2e8 (a start
#: that has arrived takes no more steps); the cap leaves 4.5× that. A 30 s recording at 1 kHz
#: (horizon 600,000 steps) is checked with up to 1,666 starts.
MAX_ROLLOUT_STATES = 10**9
#: The most work one command's rollouts may take, in states × ``Policy.n_numbers`` (numbers of the
#: model read). The default check of a LASA model (K = 10, m = 200, n = 2: 8,807 numbers) is at most
#: 1.9e12, of a pose model (n = 6: 21,619) 4.8e12; the cap leaves 20× that, and refuses e.g. the
#: default check of a K = 64, m = 4096 model (1.06e6 numbers: 2.3e14).
MAX_ROLLOUT_WORK = 10**14


@dataclass(frozen=True)
class Rollout:
    """Trajectories integrated from a batch of starts.

    Attributes:
        positions: ``[B, steps + 1, n]`` in data units; a start that reached the
            goal radius stays where it entered it.
        reached: ``[B]`` whether each start came within the goal radius.
        final_distance: ``[B]`` distance of the last position to the goal.
    """

    positions: np.ndarray
    reached: np.ndarray
    final_distance: np.ndarray


def check_rollout_cost(policy: Policy, states: int, what: str, advice: str) -> int:
    """Refuse, before anything is compiled, rollouts the caps above do not allow; the work (states × step cost).

    ``what`` names the model and the rollouts in the one-line :class:`~sdsef.core.errors.ConfigError`,
    ``advice`` says how to ask for less.
    """
    cost = policy.n_numbers
    if states > MAX_ROLLOUT_STATES:
        raise ConfigError(
            f"{what}: up to {states:.3g} rollout states, over the budget of {MAX_ROLLOUT_STATES:.0e}; {advice}"
        )
    if states * cost > MAX_ROLLOUT_WORK:
        raise ConfigError(
            f"{what}: up to {states:.3g} rollout states x {cost:,} model numbers each = {states * cost:.2g}, "
            f"over the budget of {MAX_ROLLOUT_WORK:.0e}; {advice}"
        )
    return states * cost


@partial(jax.jit, static_argnames=("steps", "method"))
def _integrate(policy: Policy, x0, dt, steps: int, method: str, radius):
    goal = policy.goal

    def body(x, _):
        arrived = jnp.linalg.norm(x - goal, axis=-1, keepdims=True) <= radius
        x_next = integrator_step(policy, x, dt, method)
        x = jnp.where(arrived, x, x_next)
        return x, x

    _, xs = jax.lax.scan(body, x0, None, length=steps)
    return jnp.concatenate([x0[None], xs], axis=0).swapaxes(0, 1)


def rollout(
    policy: Policy,
    starts,
    dt: float,
    steps: int,
    method: str = "euler",
    goal_radius: float | None = None,
) -> Rollout:
    """Integrate ``policy`` from ``starts`` (``[n]`` or ``[B, n]``, data units).

    Args:
        dt: the time step, seconds.
        steps: the number of steps (the horizon is ``steps * dt``).
        method: ``"euler"`` or ``"rk4"``.
        goal_radius: stop a start once it is this close to the goal (data
            units); None never stops early.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown integration method {method!r}; choose {' or '.join(METHODS)}")
    if not (dt > 0 and steps >= 1):
        raise ConfigError(f"rollout needs dt > 0 and steps >= 1, got dt={dt}, steps={steps}")
    x0 = jnp.atleast_2d(jnp.asarray(starts, dtype=policy.goal.dtype))
    if x0.shape[-1] != policy.n_dim:
        raise ConfigError(f"starts have dimension {x0.shape[-1]} but the policy has {policy.n_dim}")
    radius = -1.0 if goal_radius is None else float(goal_radius)
    positions = np.asarray(_integrate(policy, x0, float(dt), int(steps), method, radius))
    final_distance = np.linalg.norm(positions[:, -1] - np.asarray(policy.goal), axis=-1)
    reached = final_distance <= radius if goal_radius is not None else np.zeros(len(x0), bool)
    return Rollout(positions=positions, reached=reached, final_distance=final_distance)
