"""Integration of the field: explicit steps, steps that decrease V, and rollouts.

A step is one of :mod:`sdsef.core.integrators` (explicit Euler, ``x + dt·f(x)``, or
classic RK4). A monotone step is halved, per state, until it decreases V (at
most ``MAX_HALVINGS`` times; a state no step of which decreases V stays put):
the flow decreases V, but a finite step need not where the field turns quickly
— far from the data, say; halving makes the guarantee hold for the discrete
path itself, V(x_{k+1}) < V(x_k) at every step that moves.

The functions take the policy's (checking) ``velocity`` and ``potential``. A step
(:func:`explicit_step`) whose stage or new state leaves the finite numbers raises
ValueError (the C steps' ``<NAME>_ERR_OVERFLOW``), never returns inf or NaN; a
monotone step takes such a candidate as one that does not decrease V and halves it.
numpy's overflow warnings are silenced where the step checks the result itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sdsef.core.integrators import integrator_step
from sdsef.runtime.checks import step_overflow
from sdsef.runtime.numerics import TAME

__all__ = ["MAX_HALVINGS", "explicit_step", "monotone_step", "monotone_steps", "rollout"]

MAX_HALVINGS = 40  # of a monotone step: 2^-40 dt is ~1e-12 dt

Velocity = Callable[[np.ndarray], np.ndarray]
Potential = Callable[[np.ndarray], "np.ndarray | float"]


def _finite(a: np.ndarray) -> bool:
    # One state on Python floats (~0.4 µs), a batch in one numpy pass.
    return all(map(math.isfinite, a.tolist())) if a.ndim == 1 else bool(np.isfinite(a).all())


def explicit_step(velocity: Velocity, x: np.ndarray, dt: float, method: str) -> np.ndarray:
    """One step of ``method`` from the finite ``x`` ``[n]`` or ``[B, n]``.

    ValueError naming the start (and dt) where a stage or the new state is not finite,
    as the C steps return ``<NAME>_ERR_OVERFLOW``: a huge dt must not become an inf state.
    """

    if x.ndim == 1 and sum(map(abs, x.tolist())) < TAME:
        try:
            return integrator_step(_bounded(velocity, dt), x, dt, method)
        except _Unbounded:  # a stage too fast for this dt: the careful path below names any overflow
            pass

    def stage(y: np.ndarray) -> np.ndarray:
        if y is not x and not _finite(y):
            raise _overflowed(x, y, dt)
        return velocity(y)

    with np.errstate(over="ignore", invalid="ignore"):  # reported below instead
        new = integrator_step(stage, x, dt, method)
    if not _finite(new):
        raise _overflowed(x, new, dt)
    return new


class _Unbounded(Exception):
    pass


def _bounded(velocity: Velocity, dt: float) -> Velocity:
    """``velocity`` for one state that raises _Unbounded unless dt·Σ|f| < TAME.

    From Σ|x| < TAME every stage state and the new state are then below 2·TAME in each
    component: finite, and no numpy call can overflow (or warn). This spares one state's
    step an np.errstate and the finiteness checks (~5 µs of a ~25 µs Euler step).
    """

    def stage(y: np.ndarray) -> np.ndarray:
        f = velocity(y)
        if not dt * sum(map(abs, f.tolist())) < TAME:
            raise _Unbounded
        return f

    return stage


def _overflowed(x: np.ndarray, y: np.ndarray, dt: float) -> ValueError:
    """The step_overflow error of the first state of ``x`` whose stage or new state ``y`` is not finite."""
    if x.ndim == 1:
        return step_overflow(x.tolist(), dt)
    row = int(np.flatnonzero(~np.isfinite(y).all(axis=1))[0])
    return step_overflow(x[row].tolist(), dt)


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
        def field(y: np.ndarray) -> np.ndarray:
            return velocity(y) if y is rows else _stage_velocity(velocity, y)

        return integrator_step(field, rows, hs[:, None], method)

    return monotone_steps(step, potential, x, h, V0)


def _stage_velocity(velocity: Velocity, y: np.ndarray) -> np.ndarray:
    """f at an RK4 stage's rows ``y``, NaN in the rows that are not finite or where f overflows.

    A monotone step halves such a candidate (see :func:`monotone_steps`); at the start itself
    (the first stage) an overflow is raised, as a plain step raises it.
    """
    finite = np.isfinite(y).all(axis=1)
    if finite.all():
        try:
            return velocity(y)
        except ValueError:  # some row overflows: find which, one by one (only on this path)
            pass
    out = np.full_like(y, np.nan)
    for i in np.flatnonzero(finite):
        try:
            out[i] = velocity(y[i])
        except ValueError:
            pass
    return out


def monotone_steps(
    step: Callable[[np.ndarray, np.ndarray], np.ndarray], potential: Potential, x: np.ndarray, h, V0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row of ``x`` ``[B, d]``, the first of ``step(x, h)``, ``step(x, h/2)``, … whose V is below ``V0``.

    ``step(rows, lengths)`` advances some rows by their own step lengths; a row whose step
    no longer moves it (h below its resolution) is taken as it is, one that is not finite
    (overflow) is halved. Returns the new rows, their V and the lengths used; at most
    :data:`MAX_HALVINGS` halvings.
    """
    hs = np.broadcast_to(np.asarray(h, dtype=np.float64), x.shape[:1]).copy()
    out, V_out = x.copy(), np.array(V0, dtype=np.float64)
    todo = np.arange(x.shape[0])
    with np.errstate(over="ignore", invalid="ignore"):  # a non-finite candidate is halved, not reported
        for _ in range(MAX_HALVINGS + 1):
            todo = _halving_round(step, potential, x, hs, V0, todo, out, V_out)
            if todo.size == 0:
                break
            hs[todo] *= 0.5
    return out, V_out, hs


def _halving_round(step, potential: Potential, x, hs, V0, todo, out, V_out) -> np.ndarray:
    """One try of the rows ``todo``: the accepted ones written to ``out`` and ``V_out``; returns the others."""
    new = step(x[todo], hs[todo])
    finite = np.isfinite(new).all(axis=1)
    V1 = np.full(todo.size, np.inf)
    if finite.all():
        V1 = np.asarray(potential(new), dtype=np.float64)
    elif finite.any():
        V1[finite] = potential(new[finite])
    ok = finite & ((V1 < V0[todo]) | np.all(new == x[todo], axis=1))
    out[todo[ok]], V_out[todo[ok]] = new[ok], V1[ok]
    return todo[~ok]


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
    The path is allocated once, ``[n_steps + 1, ...]`` (the caller caps n_steps:
    :func:`sdsef.runtime.checks.path_steps`), and cut where every start arrived.
    """
    path = np.empty((n_steps + 1, *x.shape))
    path[0] = x
    with np.errstate(over="ignore", invalid="ignore"):  # the steps check what they compute
        if x.ndim == 1:
            k = _rollout_one(velocity, potential, path, dt, goal, radius, method, monotone)
        else:
            k = _rollout_batch(velocity, potential, path, dt, goal, radius, method, monotone)
    return path if k == n_steps else path[: k + 1].copy()


def _rollout_one(velocity, potential, path, dt, goal, radius, method, monotone) -> int:
    """Fills ``path[1:]`` from ``path[0]`` (one state); returns the number of steps taken."""
    x, goal_list = path[0].copy(), goal.tolist()
    V1, h1 = (potential(x) if monotone else 0.0), dt
    for k in range(1, path.shape[0]):
        if radius is not None and math.dist(x.tolist(), goal_list) <= radius:
            return k - 1
        if monotone:
            x, V1, used1 = monotone_step(velocity, potential, x, h1, method, V1)
            h1 = min(dt, 2.0 * used1)
        else:
            x = explicit_step(velocity, x, dt, method)
        path[k] = x
    return path.shape[0] - 1


def _rollout_batch(velocity, potential, path, dt, goal, radius, method, monotone) -> int:
    """Fills ``path[1:]`` from ``path[0]`` (a batch); returns the number of steps taken."""
    x = path[0].copy()
    V = np.asarray(potential(x)) if monotone else np.zeros(x.shape[0])
    h = np.full(x.shape[0], dt)
    active = np.ones(x.shape[0], bool)
    for k in range(1, path.shape[0]):
        if radius is not None:
            active &= np.linalg.norm(x - goal, axis=1) > radius
            if not active.any():
                return k - 1
        if monotone:
            x[active], V[active], used = monotone_step(velocity, potential, x[active], h[active], method, V[active])
            h[active] = np.minimum(dt, 2.0 * used)
        else:
            x[active] = explicit_step(velocity, x[active], dt, method)
        path[k] = x
    return path.shape[0] - 1
