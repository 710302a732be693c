"""Numerical check of the convergence guarantee: do random starts reach the goal?

The theory says every solution of ẋ = f(x) converges to x*. Integrated
numerically and from far away, that is a claim worth testing on each model:
starts are drawn uniformly in the data's bounding box grown ``box_factor``
times about its centre, integrated with explicit Euler at the data's time step,
and each counts as converged once it comes within ``goal_radius`` of the goal.

:func:`monitored_rollouts` is what the certificate (:mod:`sdsef.analysis.certificate`)
runs: the same Euler rollouts with each step's displacement capped, watching
V at every step and V̇ = ∇V·f along the way. Its step is :class:`CappedEuler`
unless another is given: the pose certificate (:mod:`sdsef.analysis.pose_certificate`)
runs the same machinery on the pose chart with a step on SO(3).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import partial
from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.data.demos import Demonstrations
from sdsef.model.policy import Policy
from sdsef.model.rollouts import rollout

__all__ = [
    "CappedEuler",
    "MonitoredRollouts",
    "RolloutStep",
    "StabilityReport",
    "check_convergence",
    "monitored_rollouts",
    "random_starts",
]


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
    return goal_radius_for(*demos.bounds())


def goal_radius_for(lo, hi) -> float:
    """1 % of the largest axis range of the box [lo, hi]."""
    return 0.01 * float(np.max(np.asarray(hi, float) - np.asarray(lo, float)))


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


# -- monitored rollouts ---------------------------------------------------

# V̇ is evaluated by autodiff at every VDOT_EVERY-th visited state: a forward-mode
# pass costs about as much as the step itself, and states 8 steps apart are
# close together, so this checks the whole path at 1/8 of the price.
VDOT_EVERY = 8
# Stragglers move to a batch this small once no start waits for a slot.
TAIL = 32


class RolloutStep(Protocol):
    """How :func:`monitored_rollouts` moves a state and when it has arrived (a JAX pytree: its
    leaves are traced, so one compilation serves every value)."""

    def advance(self, x: jax.Array, f: jax.Array, dt, max_step) -> tuple[jax.Array, jax.Array]:
        """``(x', h)``: the states ``[C, n]`` after one step along ``f`` ``[C, n]``, and its duration ``[C]`` (≤ dt)."""
        ...

    def arrived(self, x, goal, radius, xp) -> jax.Array:
        """``[C]``: whether ``x`` counts as at ``goal`` (``xp``: numpy or jax.numpy, as ``x`` is)."""
        ...


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class CappedEuler:
    """x' = x + h f(x) with h = min(dt, max_step / ‖f(x)‖); arrived once ‖x − x*‖ ≤ radius."""

    def advance(self, x: jax.Array, f: jax.Array, dt, max_step) -> tuple[jax.Array, jax.Array]:
        speed = jnp.linalg.norm(f, axis=-1)
        h = jnp.minimum(dt, max_step / jnp.maximum(speed, 1e-30))
        return x + h[:, None] * f, h

    def arrived(self, x, goal, radius, xp) -> jax.Array:
        return xp.linalg.norm(x - goal, axis=-1) <= radius


@dataclass(frozen=True)
class MonitoredRollouts:
    """Per start, what :func:`monitored_rollouts` saw (data units, seconds).

    Attributes:
        final: ``[B, n]`` last positions.
        reached: ``[B]`` came within the goal radius.
        nonfinite: ``[B]`` met a state where f or V was not finite.
        steps: ``[B]`` Euler steps taken.
        capped: ``[B]`` steps whose displacement was capped (:func:`monitored_rollouts`).
        v_rises: ``[B]`` steps that raised V by more than ``rtol`` (relative).
        worst_rise: ``[B]`` the largest relative rise of V in one step.
        worst_vdot: ``[B]`` the largest V̇ = ∇V·f seen (autodiff; negative is right).
        v_start, v_end: ``[B]`` V at the start and at the last position.
    """

    final: np.ndarray
    reached: np.ndarray
    nonfinite: np.ndarray
    steps: np.ndarray
    capped: np.ndarray
    v_rises: np.ndarray
    worst_rise: np.ndarray
    worst_vdot: np.ndarray
    v_start: np.ndarray
    v_end: np.ndarray


class _Slots(NamedTuple):
    """A batch of rollouts in flight, one row per slot."""

    x: jax.Array  # [C, n] position
    f: jax.Array  # [C, n] f(x)
    v: jax.Array  # [C] V(x)
    done: jax.Array  # [C] reached, failed, out of steps, or an empty slot
    reached: jax.Array
    nonfinite: jax.Array
    steps: jax.Array
    capped: jax.Array
    v_rises: jax.Array
    worst_rise: jax.Array
    worst_vdot: jax.Array


def _vdot(policy: Policy, x, f):
    """V̇(x) = ∇V(x)·f(x) by forward-mode autodiff of V, independent of the closed form."""
    return jax.jvp(policy.potential, (x,), (f,))[1]


@partial(jax.jit, static_argnames=("blocks",))
def _monitored_piece(
    policy: Policy, rule: RolloutStep, slots: _Slots, dt, max_step, radius, rtol, max_steps, blocks: int
):
    """``blocks × VDOT_EVERY`` steps of ``rule`` (:class:`CappedEuler`: x' = x + h f(x) with
    h = min(dt, max_step / ‖f(x)‖)) for every live slot.

    f(x') and V(x') come from one evaluation that the next step reuses, so
    watching V costs nothing; V̇ is evaluated once per block.
    """
    goal = policy.goal

    def step(s: _Slots, _):
        live = ~s.done
        moved, h = rule.advance(s.x, s.f, dt, max_step)
        x = jnp.where(live[:, None], moved, s.x)
        f, v = policy.velocity_and_potential(x)
        finite = jnp.isfinite(v) & jnp.all(jnp.isfinite(f), axis=-1)
        rise = jnp.where(live & finite, (v - s.v) / jnp.maximum(jnp.abs(s.v), 1e-30), 0.0)
        reached = s.reached | (live & finite & rule.arrived(x, goal, radius, jnp))
        nonfinite = s.nonfinite | (live & ~finite)
        steps = s.steps + live
        return s._replace(
            x=x,
            f=jnp.where(live[:, None], f, s.f),
            v=jnp.where(live, v, s.v),
            done=s.done | reached | nonfinite | (steps >= max_steps),
            reached=reached,
            nonfinite=nonfinite,
            steps=steps,
            capped=s.capped + (live & (h < dt)),
            v_rises=s.v_rises + (rise > rtol),
            worst_rise=jnp.maximum(s.worst_rise, rise),
        ), None

    def block(s: _Slots, _):
        s, _ = jax.lax.scan(step, s, None, length=VDOT_EVERY)
        away = jnp.linalg.norm(s.x - goal, axis=-1) > 0
        vdot = jnp.where(~s.nonfinite & away, _vdot(policy, s.x, s.f), -jnp.inf)
        return s._replace(worst_vdot=jnp.maximum(s.worst_vdot, vdot)), None

    slots, _ = jax.lax.scan(block, slots, None, length=blocks)
    return slots


_field = jax.jit(lambda policy, x: policy.velocity_and_potential(x))
_vdot_jit = jax.jit(_vdot)


def monitored_rollouts(
    policy: Policy,
    starts,
    dt: float,
    max_steps: int,
    goal_radius: float,
    max_step: float,
    rtol: float = 1e-5,
    batch: int = 512,
    blocks: int = 8,
    step: RolloutStep | None = None,
) -> MonitoredRollouts:
    """Euler rollouts from every start until it reaches the goal, watching V on the way.

    Each step moves by ``h f(x)`` with ``h = min(dt, max_step / ‖f(x)‖)``: at
    most ``max_step`` data units. That is the field with its speed clamped to
    ``max_step / dt``, a positive rescaling, so V remains a Lyapunov function
    of it; it keeps Euler from jumping across the stiff far field of a
    model, where a step of dt at the local speed would overshoot by a data range.

    The starts are worked through ``batch`` at a time in fixed slots: every
    ``blocks × VDOT_EVERY`` steps, slots whose rollout has ended (reached, met a
    non-finite value, or took ``max_steps`` steps) take the next waiting start.
    One compiled program serves any number of starts, and no work is spent on
    rollouts that have already arrived. Starts are handed out in order of
    decreasing V: V (the latent distance to the goal) predicts how long a
    rollout runs, so the longest start first and the last slots to empty hold
    short ones, not a tail of long rollouts in a batch of finished slots.

    Args:
        rtol: a step counts as raising V when V rises by more than this
            fraction (float32 rounding of V is ~1e-6 of it).
        step: the step and arrival test (default :class:`CappedEuler`); ``dt``,
            ``max_step`` and ``goal_radius`` are handed to it.
    """
    rule = CappedEuler() if step is None else step
    starts = np.atleast_2d(np.asarray(starts, np.float64))
    fresh = _start_states(policy, starts, goal_radius, rule)
    order = np.argsort(-np.nan_to_num(fresh["v"], nan=np.inf), kind="stable")
    pool = _SlotPool({name: a[order] for name, a in fresh.items()}, np.asarray(policy.goal, np.float64), batch)
    while pool.refill():
        pool.shrink_to_stragglers()
        pool.advance(
            policy, rule, (float(dt), float(max_step), float(goal_radius), float(rtol), int(max_steps)), blocks
        )
    results = {name: a[np.argsort(order)] for name, a in pool.results.items()}  # back in the order of the starts
    return MonitoredRollouts(
        final=results["x"],
        reached=results["reached"],
        nonfinite=results["nonfinite"],
        steps=results["steps"],
        capped=results["capped"],
        v_rises=results["v_rises"],
        worst_rise=results["worst_rise"],
        worst_vdot=results["worst_vdot"],
        v_start=fresh["v"],
        v_end=results["v"],
    )


def _start_states(policy: Policy, starts: np.ndarray, goal_radius: float, rule: RolloutStep) -> dict[str, np.ndarray]:
    """The slot fields a rollout from each of ``starts`` ``[B, n]`` begins with: f, V and V̇ there,
    and whether it has already ended (at the goal, or f or V not finite); the others start empty."""
    dtype = policy.goal.dtype
    f0, v0 = (np.asarray(a, np.float64) for a in _field(policy, jnp.asarray(starts, dtype)))
    vdot0 = np.asarray(_vdot_jit(policy, jnp.asarray(starts, dtype), jnp.asarray(f0, dtype)), np.float64)
    goal = np.asarray(policy.goal, np.float64)
    finite0 = np.isfinite(v0) & np.all(np.isfinite(f0), axis=-1)
    reached0 = finite0 & rule.arrived(starts, goal, goal_radius, np)
    return dict(
        x=starts,
        f=f0,
        v=v0,
        reached=reached0,
        nonfinite=~finite0,
        done=reached0 | ~finite0,
        worst_vdot=np.where(finite0, vdot0, -np.inf),
    )


class _SlotPool:
    """The rollouts in flight, on the host: ``batch`` slots that the starts pass through in order.

    ``slot_of[i]`` is the start in slot i, or -1 for an empty slot (done,
    parked at the goal); ``waiting`` counts the starts already given a slot;
    ``results`` holds, per start, the slot fields as its rollout ended.
    """

    def __init__(self, fresh: dict[str, np.ndarray], goal: np.ndarray, batch: int) -> None:
        self.fresh, self.goal = fresh, goal
        self.n_starts = len(fresh["x"])
        self.results = {
            name: np.zeros((self.n_starts, *a.shape[1:]), a.dtype) for name, a in _empty(1, goal)._asdict().items()
        }
        self.host, self.slot_of, self.waiting = _empty(batch, goal), np.full(batch, -1), 0

    def refill(self) -> bool:
        """Record the rollouts that have ended, give their slots to the next starts; False once none is live."""
        host, slot_of = self.host, self.slot_of
        ended = np.flatnonzero(host.done & (slot_of >= 0))
        for name, a in host._asdict().items():
            self.results[name][slot_of[ended]] = a[ended]
        slot_of[ended] = -1
        free = np.flatnonzero(slot_of < 0)[: self.n_starts - self.waiting]
        new = np.arange(self.waiting, self.waiting + len(free))
        self.waiting += len(free)
        slot_of[free] = new
        empty = _empty(len(slot_of), self.goal)
        self.host = _Slots(
            **{
                name: _put(a, free, self.fresh[name][new] if name in self.fresh else getattr(empty, name)[free])
                for name, a in host._asdict().items()
            }
        )
        return bool(np.any(slot_of >= 0))

    def shrink_to_stragglers(self) -> None:
        """Once no start waits and at most ``TAIL`` rollouts are live, keep ``TAIL`` slots only.

        The last few stragglers move to a small batch rather than carry
        hundreds of finished slots through their long rollouts.
        """
        live = np.flatnonzero(self.slot_of >= 0)
        if self.waiting == self.n_starts and len(live) <= TAIL < len(self.slot_of):
            keep = np.concatenate([live, np.flatnonzero(self.slot_of < 0)[: TAIL - len(live)]])
            self.host = _Slots(*(a[keep] for a in self.host))
            self.slot_of = self.slot_of[keep]

    def advance(self, policy: Policy, rule: RolloutStep, limits: tuple, blocks: int) -> None:
        """Run :func:`_monitored_piece` on the slots, on the device in the policy's dtype, and bring them back.

        ``limits``: (dt, max_step, radius, rtol, max_steps).
        """
        dtype = policy.goal.dtype
        host = self.host
        device = _Slots(*(jnp.asarray(a, dtype) if a.dtype.kind == "f" else jnp.asarray(a) for a in host))
        device = _monitored_piece(policy, rule, device, *limits, blocks)
        self.host = _Slots(*(np.asarray(a).astype(e.dtype) for a, e in zip(device, host)))


def _empty(size: int, goal: np.ndarray) -> _Slots:
    """``size`` empty slots (done, parked at the goal)."""
    return _Slots(
        x=np.repeat(goal[None], size, axis=0),
        f=np.zeros((size, len(goal))),
        v=np.zeros(size),
        done=np.ones(size, bool),
        reached=np.zeros(size, bool),
        nonfinite=np.zeros(size, bool),
        steps=np.zeros(size, np.int32),
        capped=np.zeros(size, np.int32),
        v_rises=np.zeros(size, np.int32),
        worst_rise=np.full(size, -np.inf),
        worst_vdot=np.full(size, -np.inf),
    )


def _put(a: np.ndarray, rows: np.ndarray, values) -> np.ndarray:
    a = a.copy()
    a[rows] = values
    return a
