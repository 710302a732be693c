"""The closed loop: read the arm, ask the policy, command the joints, step the physics; and what it measured.

Each control tick (1 kHz by default) reads the joint positions q and the end-effector position
x, queries the policy once, v = f(x), turns v into joint velocities
(:class:`~sdsef.sim.controller.TaskSpaceController`) and holds them for ``physics_substeps``
physics steps. The policy is anything with ``velocity(x)`` and ``goal``: a
:class:`sdsef.runtime.RuntimePolicy`, or the compiled C policy
(:class:`sdsef.export_c.library.CompiledPolicy`) — the code a robot would run.

Events change the run at given times: :class:`SwitchPolicy` (a new goal, say), :class:`JointOffset`
(the arm is shoved: its joints jump so that the end effector moves by a given displacement) and
:class:`ExternalForce` (a force on the end effector for a while).

The comparison path is the policy's own rollout from the same start, with the same policy
switches at the same ticks: classical RK4 at ``REFERENCE_STRIDE`` control steps (10 ms at 1 kHz,
the data's rate), linearly interpolated at the ticks in between. That follows the continuous flow
ẋ = f(x) more closely than Euler at the control step would (RK4's error is O(h⁴), the
interpolation's at most ‖ẍ‖ h²/8; 0.04 mm at most from RK4 at every tick on a RoboTasks run) for
0.4 policy queries per tick instead of one (8 % of a run's CPU time there instead of ~19 %). A
disturbance is not part of the policy, so the rollout restarts from the arm's state where each
disturbance ends, and the ticks while a force acts are not compared.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from sdsef.core.errors import ConfigError, SdsefError, positive_finite
from sdsef.runtime import stepping
from sdsef.sim.controller import JointLimits, TaskSpaceController, damped_pseudoinverse

__all__ = [
    "CLEARANCE_STRIDE",
    "MAX_SUBSTEPS",
    "MAX_TICKS",
    "REFERENCE_STRIDE",
    "ExternalForce",
    "JointOffset",
    "LoopConfig",
    "Report",
    "SimPolicy",
    "SwitchPolicy",
    "Trace",
    "check_ticks",
    "path_deviation",
    "reference_path",
    "report",
    "run_loop",
]


#: The most control ticks one run may take (1000 s at 1 kHz): a run's trace is kept tick by tick,
#: ~1 kB a tick, so this bounds a run's memory (~1 GB) and time (~10 min), whatever was asked.
MAX_TICKS = 1_000_000
#: The most physics steps per control tick.
MAX_SUBSTEPS = 100
REFERENCE_STRIDE = 10  # control steps per RK4 step of the comparison rollout
# Ticks per measurement of the arm's clearance to obstacles: PyBullet's closest points of every link cost ~0.05 ms,
# ~7 % of a tick; at 0.3 m/s the hand moves 3 mm in 10 ticks, so a closest approach is missed by 1.5 mm at most.
CLEARANCE_STRIDE = 10


class SimPolicy(Protocol):
    """What the loop drives: ``velocity(x)`` (m/s at x in m) and the ``goal`` (m)."""

    @property
    def goal(self) -> np.ndarray: ...

    def velocity(self, x) -> np.ndarray: ...


@dataclass(frozen=True)
class SwitchPolicy:
    """From ``at`` seconds on, drive ``policy`` (e.g. ``policy.with_goal(moved)``)."""

    at: float
    policy: SimPolicy


@dataclass(frozen=True)
class JointOffset:
    """At ``at`` s the joints jump so that the end effector moves by ``displacement`` (m, 3 numbers)."""

    at: float
    displacement: tuple[float, float, float]


@dataclass(frozen=True)
class ExternalForce:
    """A ``force`` (N, world frame) on the end effector from ``at`` for ``duration`` seconds."""

    at: float
    duration: float
    force: tuple[float, float, float]


Event = SwitchPolicy | JointOffset | ExternalForce


@dataclass(frozen=True)
class LoopConfig:
    """Rates and stopping: control every ``control_dt`` s, ``physics_substeps`` physics steps per tick;
    stop once within ``goal_radius`` (m) of the goal for ``settle`` s after the last event, or at ``duration``.

    Every time finite and > 0, at most :data:`MAX_TICKS` ticks (``duration / control_dt``) and
    :data:`MAX_SUBSTEPS` physics steps a tick, else a ConfigError.
    """

    control_dt: float = 1e-3
    physics_substeps: int = 1
    duration: float = 20.0
    goal_radius: float = 0.005
    settle: float = 1.0

    def __post_init__(self) -> None:
        for name in ("control_dt", "duration", "goal_radius", "settle"):
            positive_finite(getattr(self, name), name)
        substeps = self.physics_substeps
        if not (math.isfinite(substeps) and int(substeps) == substeps and 1 <= substeps <= MAX_SUBSTEPS):
            raise ConfigError(f"physics_substeps must be a whole number in 1..{MAX_SUBSTEPS}, got {substeps!r}")
        check_ticks(self.duration, self.control_dt, "duration")
        if self.physics_dt > 1.0 / 240.0:
            raise ConfigError(f"physics at {1 / self.physics_dt:.0f} Hz; it needs 240 Hz or more")

    @property
    def physics_dt(self) -> float:
        return self.control_dt / self.physics_substeps


def check_ticks(duration: float, control_dt: float, what: str) -> None:
    """A ConfigError where a run of ``duration`` s at ``control_dt`` would take more than :data:`MAX_TICKS` ticks."""
    if duration / control_dt > MAX_TICKS:
        raise ConfigError(
            f"{what} {duration:g} s at {control_dt:g} s a tick is {duration / control_dt:,.0f} ticks, "
            f"more than the {MAX_TICKS:,} a run may take"
        )


@dataclass
class Trace:
    """One run, tick by tick: time, end effector, joints, commands, the active goal, the comparison mask."""

    t: np.ndarray  # [T] s
    x: np.ndarray  # [T, 3] m, measured at the tick
    q: np.ndarray  # [T, 7] rad
    qdot: np.ndarray  # [T, 7] rad/s, commanded
    scale: np.ndarray  # [T] the limit factor applied
    goal: np.ndarray  # [T, 3] the active policy's goal
    compared: np.ndarray  # [T] bool: the tick is compared with the rollout (no force acting)
    restarts: list[int]  # ticks the rollout (re)starts from
    switches: list[tuple[int, SimPolicy]]  # the tick each policy takes over (the first at 0)
    frames: list[tuple[float, np.ndarray]] = field(default_factory=list)
    arm_clearance: np.ndarray | None = None  # m, the arm's closest approach to an obstacle every CLEARANCE_STRIDE ticks
    settled_from: float = 0.0  # s: the end of the last event
    reference: np.ndarray | None = None  # [T, 3] the policy's own rollout (reference_path)


def _last_event_end(events) -> float:
    return max((e.at + getattr(e, "duration", 0.0) for e in events), default=0.0)


def _offset_joints(world, q: np.ndarray, displacement: np.ndarray, limits: JointLimits) -> np.ndarray:
    """Joints near ``q`` that put the end effector ``displacement`` away (Newton on the DLS inverse)."""
    target = world.end_effector() + displacement
    new = q.copy()
    for _ in range(20):
        world.offset(new)
        error = target - world.end_effector()
        if np.linalg.norm(error) < 1e-5:
            return new
        new = new + damped_pseudoinverse(world.jacobian(new), 0.04, 0.04) @ error
        if np.any(limits.margins(new) <= 0.0):
            break
    raise SdsefError(
        f"a push of {np.linalg.norm(displacement) * 100:.1f} cm cannot be realised within the joint limits from here"
    )


def _tick(at: float, dt: float) -> int:
    """The first control tick at or after ``at`` s (a hair of rounding forgiven)."""
    return math.ceil(at / dt - 1e-9)


def _forcing(e: ExternalForce, k: int, dt: float) -> bool:
    start = _tick(e.at, dt)
    return start <= k < start + max(1, round(e.duration / dt))


def _apply_events(world, events, k: int, dt: float, limits: JointLimits) -> tuple[SimPolicy | None, bool, list]:
    """Events due at tick ``k``: the policy switched to (or None), whether the arm jumped, the forces acting."""
    switched, jumped, forces = None, False, []
    for e in events:
        if isinstance(e, SwitchPolicy) and _tick(e.at, dt) == k:
            switched = e.policy
        elif isinstance(e, JointOffset) and _tick(e.at, dt) == k:
            world.offset(_offset_joints(world, world.joint_positions(), np.asarray(e.displacement), limits))
            jumped = True
        elif isinstance(e, ExternalForce) and _forcing(e, k, dt):
            forces.append(np.asarray(e.force, float))
    return switched, jumped, forces


def run_loop(
    world,
    controller: TaskSpaceController,
    policy: SimPolicy,
    q0,
    config: LoopConfig = LoopConfig(),
    events=(),
    frame_times=(),
) -> Trace:
    """Drive the arm of ``world`` from joint positions ``q0`` with ``policy``; returns the :class:`Trace`."""
    if abs(world.physics_dt - config.physics_dt) > 1e-12:
        raise ConfigError(f"the world steps {world.physics_dt} s, the loop expects {config.physics_dt} s")
    world.reset(q0)
    dt, end = config.control_dt, _last_event_end(events)
    rows, restarts, switches, frames, clearance = [], [0], [(0, policy)], [], []
    pending_frames, inside_since = sorted(frame_times), None
    was_forced = False
    for k in range(math.ceil(config.duration / dt) + 1):
        t = k * dt
        switched, jumped, pushes = _apply_events(world, events, k, dt, world.limits)
        forced = bool(pushes)
        if switched is not None:
            policy = switched
            switches.append((k, policy))
        if jumped or (was_forced and not forced):
            restarts.append(k)
        was_forced = forced
        q, x = world.joint_positions(), world.end_effector()
        cmd = controller.command(world.jacobian(q), q, policy.velocity(x), dt)
        goal = np.asarray(policy.goal)
        rows.append((t, x, q, cmd.qdot, cmd.scale, goal, not forced))
        if world.has_obstacles and k % CLEARANCE_STRIDE == 0:
            clearance.append(world.arm_clearance())
        while pending_frames and pending_frames[0] <= t:
            frames.append((t, world.render()))
            pending_frames.pop(0)
        if t >= end and np.linalg.norm(x - goal) <= config.goal_radius:
            inside_since = t if inside_since is None else inside_since
            if t - inside_since >= config.settle and not pending_frames:
                break
        else:
            inside_since = None
        world.command(cmd.qdot)
        for _ in range(config.physics_substeps):
            for f in pushes:
                world.push(f)
            world.step()
    columns = list(zip(*rows))
    trace = Trace(
        t=np.array(columns[0]),
        x=np.array(columns[1]),
        q=np.array(columns[2]),
        qdot=np.array(columns[3]),
        scale=np.array(columns[4]),
        goal=np.array(columns[5]),
        compared=np.array(columns[6], bool),
        restarts=restarts,
        switches=switches,
        frames=frames,
        settled_from=end,
        arm_clearance=np.array(clearance) if clearance else None,
    )
    trace.reference = reference_path(trace, dt)
    return trace


def reference_path(trace: Trace, dt: float, stride: int = REFERENCE_STRIDE) -> np.ndarray:
    """The policy's own rollout along the trace (RK4 every ``stride`` ticks of ``dt``, interpolated at the ticks),
    restarted at each restart, switched at each switch."""
    T = trace.t.shape[0]
    cuts = sorted({0, T, *trace.restarts, *(k for k, _ in trace.switches)})
    out = np.empty_like(trace.x)
    active, state = trace.switches[0][1], trace.x[0]
    for a, b in itertools.pairwise(cuts):
        active = next((p for k, p in reversed(trace.switches) if k <= a), active)
        state = trace.x[a] if a in trace.restarts else state
        steps = -(-(b - a) // stride)
        # No monotone steps, so the potential is never evaluated.
        coarse = stepping.rollout(
            active.velocity,
            lambda x: 0.0,
            np.array(state, float),
            stride * dt,
            steps,
            goal=active.goal,
            radius=None,
            method="rk4",
            monotone=False,
        )
        ticks, knots = np.arange(b - a + 1), stride * np.arange(steps + 1)
        fine = np.stack([np.interp(ticks, knots, coarse[:, i]) for i in range(coarse.shape[1])], axis=1)
        out[a:b] = fine[:-1]
        state = fine[-1]
    return out


def _segments(trace: Trace) -> list[tuple[int, int]]:
    """The runs of compared ticks between restarts: ``[(a, b), ...]``, half-open."""
    cuts = sorted({0, trace.t.shape[0], *trace.restarts})
    out = []
    for a, b in itertools.pairwise(cuts):
        ticks = np.nonzero(trace.compared[a:b])[0]
        if ticks.size:
            out.append((a + int(ticks[0]), a + int(ticks[-1]) + 1))
    return out


def path_deviation(trace: Trace) -> float:
    """The Hausdorff distance between the achieved and the rollout paths, segment by segment (m).

    Both are sampled every control tick, a fraction of a millimetre apart, so the distance
    between the point sets is that between the curves to within half a sample spacing. Unlike
    the same-tick distance it ignores timing: an arm that the limits slowed down but that
    kept to the policy's path has a small path deviation.
    """
    from scipy.spatial import KDTree

    assert trace.reference is not None
    worst = 0.0
    for a, b in _segments(trace):
        achieved, wanted = trace.x[a:b], trace.reference[a:b]
        there = KDTree(wanted).query(achieved)[0].max()
        back = KDTree(achieved).query(wanted)[0].max()
        worst = max(worst, float(there), float(back))
    return worst


@dataclass(frozen=True)
class Report:
    """What a run measured (m, s, rad, rad/s)."""

    time_to_goal: float | None  # first time within the goal radius after the last event; None: never
    final_error: float  # ‖x − goal‖ at the end
    path_deviation: float  # Hausdorff distance of the achieved path from the rollout's (path_deviation)
    tick_deviation: float  # the largest ‖x_k − r_k‖ over the compared ticks (the same instant)
    min_joint_margin: float  # the closest any joint came to a position limit (negative: violated)
    max_joint_speed: float  # the largest commanded |q̇_i|
    max_speed_fraction: float  # ... as a fraction of that joint's URDF limit
    min_scale: float  # the smallest limit factor applied (1: the limits never acted)
    duration: float  # simulated seconds
    hand_gamma: float | None = None  # the smallest Γ of the end effector to the policy's obstacles (> 1: outside)
    arm_clearance: float | None = None  # m, the closest any link came to an obstacle (negative: overlap)

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def report(trace: Trace, limits: JointLimits, goal_radius: float) -> Report:
    """The :class:`Report` of ``trace``."""
    distance = np.linalg.norm(trace.x - trace.goal, axis=1)
    inside = np.nonzero((distance <= goal_radius) & (trace.t >= trace.settled_from))[0]
    assert trace.reference is not None
    deviation = np.linalg.norm(trace.x - trace.reference, axis=1)[trace.compared]
    margins = limits.margins(trace.q)
    speeds = np.abs(trace.qdot)
    obstacles = [ob for _, policy in trace.switches for ob in getattr(policy, "obstacles", ())]
    return Report(
        time_to_goal=float(trace.t[inside[0]]) if inside.size else None,
        final_error=float(distance[-1]),
        path_deviation=path_deviation(trace),
        tick_deviation=float(deviation.max()) if deviation.size else 0.0,
        min_joint_margin=float(margins.min()),
        max_joint_speed=float(speeds.max()),
        max_speed_fraction=float((speeds / limits.velocity).max()),
        min_scale=float(trace.scale.min()),
        duration=float(trace.t[-1]),
        hand_gamma=min(float(np.min(ob.gamma(trace.x))) for ob in obstacles) if obstacles else None,
        arm_clearance=None if trace.arm_clearance is None else float(trace.arm_clearance.min()),
    )
