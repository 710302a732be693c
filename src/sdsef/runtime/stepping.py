"""Integration of the field: explicit steps, steps that decrease V, and rollouts.

A step is one of :mod:`sdsef.integrators` (explicit Euler, ``x + dt·f(x)``, or
classic RK4). A monotone step is halved, per state, until it decreases V (at
most ``MAX_HALVINGS`` times; a state no step of which decreases V stays put):
the flow decreases V, but a finite step need not where the field turns quickly
— far from the data, say; halving makes the guarantee hold for the discrete
path itself, V(x_{k+1}) < V(x_k) at every step that moves.

The functions take the policy's (checking) ``velocity`` and ``potential``, so
that a stage of a step that leaves the finite numbers is reported as such.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sdsef.integrators import integrator_step

__all__ = ["MAX_HALVINGS", "monotone_step", "monotone_steps", "rollout"]

MAX_HALVINGS = 40  # of a monotone step: 2^-40 dt is ~1e-12 dt

Velocity = Callable[[np.ndarray], np.ndarray]
Potential = Callable[[np.ndarray], "np.ndarray | float"]


def monotone_step(velocity: Velocity, potential: Potential, x: np.ndarray, h, method: str, V0) -> tuple:
    """Steps from ``x`` that decrease V (given V0 = V(x)), halving ``h`` (a float, or one per row) until they do.

    Returns the new states, their V and the step lengths used (a state no
    step of which decreases V within ``MAX_HALVINGS`` halvings stays put).
    """
    if x.ndim == 1:  # not a hot path: one state is a batch of one
        new, V1, used = _monotone_batch(velocity, potential, x[None], h, method, np.array([V0]))
        return new[0], float(V1[0]), float(used[0])
    return _monotone_batch(velocity, potential, x, h, method, V0)


def _monotone_batch(
    velocity: Velocity, potential: Potential, x: np.ndarray, h, method: str, V0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    def step(rows: np.ndarray, hs: np.ndarray) -> np.ndarray:
        return integrator_step(velocity, rows, hs[:, None], method)

    return monotone_steps(step, potential, x, h, V0)


def monotone_steps(
    step: Callable[[np.ndarray, np.ndarray], np.ndarray], potential: Potential, x: np.ndarray, h, V0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row of ``x`` ``[B, d]``, the first of ``step(x, h)``, ``step(x, h/2)``, … whose V is below ``V0``.

    ``step(rows, lengths)`` advances some rows by their own step lengths; a row whose step
    no longer moves it (h below its resolution) is taken as it is. Returns the new rows,
    their V and the lengths used; at most :data:`MAX_HALVINGS` halvings.
    """
    hs = np.broadcast_to(np.asarray(h, dtype=np.float64), x.shape[:1]).copy()
    out, V_out = x.copy(), np.array(V0, dtype=np.float64)
    todo = np.arange(x.shape[0])
    for _ in range(MAX_HALVINGS + 1):
        new = step(x[todo], hs[todo])
        V1 = np.asarray(potential(new))
        ok = (V1 < V0[todo]) | np.all(new == x[todo], axis=1)
        out[todo[ok]], V_out[todo[ok]] = new[ok], V1[ok]
        todo = todo[~ok]
        if todo.size == 0:
            break
        hs[todo] *= 0.5
    return out, V_out, hs


def rollout(
    velocity: Velocity,
    potential: Potential,
    x: np.ndarray,
    dt: float,
    n_steps: int,
    *,
    goal: np.ndarray,
    radius: float | None,
    method: str,
    monotone: bool,
) -> np.ndarray:
    """The path of ``n_steps`` steps from ``x`` ``[n]`` (``[T + 1, n]``) or ``[B, n]`` (``[T + 1, B, n]``).

    Each start stops once within ``radius`` of ``goal`` (None: never); monotone
    steps carry V of the accepted states and each start's step length: halved
    where V would rise, doubled back (up to dt) after success, so a stiff
    stretch costs a few evaluations per step, not a halving cascade.
    """
    path = [x.copy()]
    if x.ndim == 1:
        goal_list = goal.tolist()
        V1, h1 = (potential(x) if monotone else 0.0), dt
        for _ in range(n_steps):
            if radius is not None and math.dist(x.tolist(), goal_list) <= radius:
                break
            if monotone:
                x, V1, used1 = monotone_step(velocity, potential, x, h1, method, V1)
                h1 = min(dt, 2.0 * used1)
            else:
                x = integrator_step(velocity, x, dt, method)
            path.append(x)
        return np.array(path)
    V = np.asarray(potential(x)) if monotone else np.zeros(x.shape[0])
    h = np.full(x.shape[0], dt)
    active = np.ones(x.shape[0], bool)
    for _ in range(n_steps):
        if radius is not None:
            active &= np.linalg.norm(x - goal, axis=1) > radius
            if not active.any():
                break
        x = x.copy()
        if monotone:
            x[active], V[active], used = monotone_step(velocity, potential, x[active], h[active], method, V[active])
            h[active] = np.minimum(dt, 2.0 * used)
        else:
            x[active] = integrator_step(velocity, x[active], dt, method)
        path.append(x)
    return np.array(path)
