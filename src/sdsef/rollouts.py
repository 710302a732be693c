"""Integrating a policy forward in time, from many starts at once.

Explicit Euler at the data's time step is what the paper evaluates with (a
demonstration sampled at dt is reproduced by x_{t+1} = x_t + dt f(x_t)); RK4 is
there for accurate long rollouts. A start that comes within ``goal_radius`` of
the goal stops there, so reaching it is a recorded event, not a threshold
applied afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.errors import ConfigError
from sdsef.integrators import METHODS, integrator_step
from sdsef.model.policy import Policy

__all__ = ["METHODS", "Rollout", "integrator_step", "rollout"]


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
