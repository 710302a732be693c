"""The scenarios: reproduce the demos, a push, a goal moved mid-motion, starts outside the demos, an obstacle.

Each takes the policy (``velocity(x)`` and ``goal``, in metres, in the frame of the robot's
base: :mod:`sdsef.sim.world`) and the demonstrations' positions (m), runs the closed loop
(:mod:`sdsef.sim.loop`) from each start and returns a :class:`ScenarioResult`:

* ``reproduce``: from every demo's start.
* ``push``: from every demo's start; at ``mid_motion`` of the policy's own time to the goal the
  arm is shoved ``push_distance`` (10 cm) horizontally, across the line from the start to the
  goal — a sudden joint-space offset, or with ``push_force`` a force on the hand for
  ``push_duration``.
* ``moved-goal``: from every demo's start; at ``mid_motion`` the goal moves by ``goal_shift``
  (default 10 cm horizontally towards the base), ``policy.with_goal`` (a rigid translation).
* ``outside``: from the corners of the demonstrations' bounding box pushed out by
  ``outside_margin`` of its span along every axis (the corners the arm cannot reach, or below
  ``MIN_HEIGHT``, are skipped and named).
* ``obstacle``: from every demo's start, with a sphere on the demonstrated path: halfway along
  the demos' mean path, its radius ``obstacle_size`` (0.1) × the data's largest axis range
  (:func:`sdsef.sim.obstacle_placement.obstacles_on_path`), avoided by the modulated field
  (``policy.with_obstacles``, :mod:`sdsef.runtime.avoidance`). The modulation keeps the end
  effector, the point the policy moves, out of the sphere; the other links are not modulated, and
  how close they came is reported (``arm_clearance``), not judged. A start inside is skipped.

Acceptance (issue 16): final error ≤ :data:`FINAL_ERROR` and no joint limit reached, for every
scenario; for ``reproduce``, ``moved-goal`` and ``obstacle`` also the achieved path within
:data:`PATH_DEVIATION` of the policy's own rollout (reported for the others, whose disturbances the
policy does not see); for ``obstacle`` also the end effector outside the sphere at every tick (Γ > 1).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from sdsef.core.errors import ConfigError, SdsefError
from sdsef.runtime import stepping
from sdsef.sim.controller import TaskSpaceController
from sdsef.sim.loop import (
    ExternalForce,
    JointOffset,
    LoopConfig,
    Report,
    SimPolicy,
    SwitchPolicy,
    Trace,
    check_ticks,
    report,
    run_loop,
)
from sdsef.sim.world import PandaWorld, side_camera

__all__ = [
    "FINAL_ERROR",
    "MAX_FRAMES",
    "MAX_MARGIN",
    "MAX_OBSTACLE_SIZE",
    "MAX_OFFSET",
    "MAX_PUSH_DISTANCE",
    "MAX_PUSH_DURATION",
    "MAX_PUSH_FORCE",
    "MIN_HEIGHT",
    "MOTION_LIMIT",
    "PATH_DEVIATION",
    "PATH_JUDGED",
    "SCENARIOS",
    "ScenarioResult",
    "SimConfig",
    "moved_goal",
    "obstacle",
    "outside",
    "push",
    "reproduce",
    "run_scenario",
]

#: The caps of :class:`SimConfig`'s numbers (beyond them a run is not what the scenarios measure):
MAX_FRAMES = 200  # filmstrip / GIF images (each a render of ~0.1 s and ~1 MB)
MAX_PUSH_FORCE = 1000.0  # N (the tests push with 200 N)
MAX_PUSH_DISTANCE = 1.0  # m
MAX_PUSH_DURATION = 10.0  # s
MAX_MARGIN = 10.0  # the outside starts' margin, in spans of the demos' box
MAX_OBSTACLE_SIZE = 1.0  # the sphere's radius, in the data's largest axis range
MAX_OFFSET = 100.0  # m: |base_position| and |goal_shift| on every axis
#: The longest a policy's own rollout is followed to find its time to the goal (:func:`motion_time`).
MOTION_LIMIT = 60.0  # s
FINAL_ERROR = 0.005  # m
PATH_DEVIATION = 0.01  # m
MIN_HEIGHT = 0.1  # m above the base: an outside start lower than this is skipped (the floor)
# The scenarios whose acceptance includes the path deviation. After a push or from far outside the arm
# starts (again) at the wrong speed, so the motors' transient is not the policy's; there the bar is
# convergence within the limits (issue 16: "after a push of 10 cm the arm converges again").
PATH_JUDGED = ("reproduce", "moved-goal", "obstacle")


@dataclass(frozen=True)
class SimConfig:
    """How the scenarios run; lengths in m, times in s, forces in N (module docstring).

    Every number finite and within its cap (``MAX_*`` of this module), ``frames`` a whole number,
    and the longest run a scenario may stretch to within :data:`~sdsef.sim.loop.MAX_TICKS`:
    a ConfigError naming the field before the simulation starts.
    """

    loop: LoopConfig = field(default_factory=LoopConfig)
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frames: int = 6  # filmstrip images of the first start's run
    mid_motion: float = 0.4
    push_distance: float = 0.10
    push_force: float | None = None
    push_duration: float = 0.1
    goal_shift: tuple[float, float, float] | None = None
    outside_margin: float = 0.25
    obstacle_size: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 < self.mid_motion < 1.0:
            raise ConfigError(f"mid_motion must be in (0, 1), got {self.mid_motion!r}")
        if isinstance(self.frames, bool) or not isinstance(self.frames, (int, np.integer)):
            raise ConfigError(f"frames must be a whole number, got {self.frames!r}")
        _in_range("frames", self.frames, 0, MAX_FRAMES, low_open=False)
        _in_range("push_distance", self.push_distance, 0.0, MAX_PUSH_DISTANCE)
        if self.push_force is not None:
            _in_range("push_force", self.push_force, 0.0, MAX_PUSH_FORCE)
        _in_range("push_duration", self.push_duration, 0.0, MAX_PUSH_DURATION)
        _in_range("outside_margin", self.outside_margin, 0.0, MAX_MARGIN, low_open=False)
        _in_range("obstacle_size", self.obstacle_size, 0.0, MAX_OBSTACLE_SIZE)
        for name in ("base_position", "goal_shift"):
            value = getattr(self, name)
            if value is not None and (np.shape(value) != (3,) or not np.all(np.abs(value) <= MAX_OFFSET)):
                raise ConfigError(f"{name} must be 3 finite numbers within ±{MAX_OFFSET:g} m, got {value!r}")
        # A run stretches to 1.5x the motion's end (_run_starts): the longest must fit too.
        longest = max(self.loop.duration, 1.5 * (MOTION_LIMIT + self.push_duration))
        check_ticks(longest, self.loop.control_dt, "a scenario's longest run,")


def _in_range(name: str, value: object, lo: float, hi: float, low_open: bool = True) -> None:
    """A ConfigError unless ``value`` is a finite number above ``lo`` (or at it, ``low_open=False``) and <= ``hi``."""
    ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and (value > lo if low_open else value >= lo) and value <= hi):  # type: ignore[operator]
        raise ConfigError(f"{name} must be a finite number in {'(' if low_open else '['}{lo:g}, {hi:g}], got {value!r}")


@dataclass
class ScenarioResult:
    """The scenario's starts, one :class:`~sdsef.sim.loop.Report` and trace per start, its wall and CPU time."""

    name: str
    starts: np.ndarray
    reports: list[Report]
    traces: list[Trace]
    wall_seconds: float
    cpu_seconds: float  # this process's CPU time: the cost on a machine shared with others
    skipped: list[str] = field(default_factory=list)
    goals: list[np.ndarray] = field(default_factory=list)  # the goals driven to (a moved goal too)
    obstacles: list = field(default_factory=list)  # the policy's obstacles (sdsef.runtime.Sphere)

    @property
    def judges_path(self) -> bool:
        """Whether the path deviation is part of this scenario's acceptance (:data:`PATH_JUDGED`)."""
        return self.name in PATH_JUDGED

    def misses(self) -> list[str]:
        """What of the acceptance each start misses (empty: all pass)."""
        out = []
        for i, r in enumerate(self.reports):
            if r.final_error > FINAL_ERROR:
                out.append(f"start {i}: final error {r.final_error * 1000:.1f} mm > {FINAL_ERROR * 1000:g} mm")
            if self.judges_path and r.path_deviation > PATH_DEVIATION:
                out.append(
                    f"start {i}: path {r.path_deviation * 1000:.1f} mm from the rollout > {PATH_DEVIATION * 1000:g} mm"
                )
            if r.min_joint_margin <= 0.0 or r.max_speed_fraction > 1.0:
                out.append(f"start {i}: a joint limit was reached")
            if r.hand_gamma is not None and r.hand_gamma <= 1.0:
                out.append(f"start {i}: the end effector entered an obstacle (Gamma {r.hand_gamma:.4f} <= 1)")
        return out


def motion_time(
    policy: SimPolicy, start: np.ndarray, radius: float, dt: float = 0.01, limit: float = MOTION_LIMIT
) -> float:
    """Seconds the policy's own Euler rollout takes from ``start`` to within ``radius`` of its goal."""
    path = stepping.rollout(
        policy.velocity,
        lambda x: 0.0,
        np.array(start, float),
        dt,
        int(limit / dt),
        goal=np.asarray(policy.goal),
        radius=radius,
        method="euler",
        monotone=False,
    )
    return (path.shape[0] - 1) * dt


def _across(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """A horizontal unit vector across the line from ``start`` to ``goal`` (x where that line is vertical)."""
    side = np.cross(goal - start, [0.0, 0.0, 1.0])
    n = np.linalg.norm(side)
    return side / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def _run_starts(
    policy: SimPolicy,
    starts: np.ndarray,
    config: SimConfig,
    name: str,
    events_of: Callable[[np.ndarray, float], list],
    skipped=(),
    goals=(),
    obstacles=(),
) -> ScenarioResult:
    """Run the loop from each start with ``events_of(start, motion time)``; the first run is filmed."""
    begun, cpu = time.perf_counter(), time.process_time()
    if np.shape(policy.goal) != (3,):
        raise SdsefError(f"the Panda client drives 3-D end-effector positions; the policy has {np.size(policy.goal)}")
    loop = config.loop
    reports, traces = [], []
    with PandaWorld(physics_dt=loop.physics_dt, base_position=config.base_position) as world:
        controller = TaskSpaceController(world.limits, world.rest)
        world.camera = side_camera(world.base_position, np.mean(starts, axis=0), policy.goal)
        world.solve_ik(policy.goal)  # refuses an unreachable goal before any run
        for goal in (policy.goal, *goals):
            world.mark(goal)
        for ob in obstacles:
            world.add_sphere(ob.center, ob.radius)
        for i, start in enumerate(starts):
            q0 = world.solve_ik(start)
            motion = motion_time(policy, start, loop.goal_radius)
            events = events_of(start, motion)
            end = max([motion, *(e.at + getattr(e, "duration", 0.0) for e in events)])
            # A slow field (one that creeps round an obstacle, say) gets its own rollout's time and half again.
            run = replace(loop, duration=max(loop.duration, 1.5 * end))
            film = np.linspace(0.0, 1.1 * end, config.frames) if i == 0 and config.frames > 0 else ()
            trace = run_loop(world, controller, policy, q0, run, events, film)
            traces.append(trace)
            reports.append(report(trace, world.limits, loop.goal_radius))
    return ScenarioResult(
        name,
        np.asarray(starts),
        reports,
        traces,
        time.perf_counter() - begun,
        time.process_time() - cpu,
        list(skipped),
        [np.asarray(policy.goal), *goals],
        list(obstacles),
    )


def _starts(demos: Sequence[np.ndarray]) -> np.ndarray:
    if not len(demos):
        raise SdsefError("the scenarios need at least one demonstration")
    starts = np.array([np.asarray(d, float)[0] for d in demos])
    if starts.shape[1] != 3:
        raise SdsefError(f"the Panda scenarios drive 3-D end-effector positions; the demos have {starts.shape[1]} axes")
    return starts


def reproduce(policy: SimPolicy, demos: Sequence[np.ndarray], config: SimConfig = SimConfig()) -> ScenarioResult:
    """From every demonstration's start, undisturbed."""
    return _run_starts(policy, _starts(demos), config, "reproduce", lambda start, motion: [])


def push(policy: SimPolicy, demos: Sequence[np.ndarray], config: SimConfig = SimConfig()) -> ScenarioResult:
    """From every demonstration's start; shoved ``push_distance`` across the motion at ``mid_motion``."""
    goal = np.asarray(policy.goal, float)

    def events(start, motion):
        at, direction = config.mid_motion * min(motion, config.loop.duration), _across(start, goal)
        if config.push_force is not None:
            return [ExternalForce(at, config.push_duration, tuple(config.push_force * direction))]
        return [JointOffset(at, tuple(config.push_distance * direction))]

    return _run_starts(policy, _starts(demos), config, "push", events)


def default_goal_shift(goal: np.ndarray, distance: float = 0.10) -> np.ndarray:
    """``distance`` horizontally towards the base's vertical axis (inside the reach of any goal that was)."""
    toward = -np.array([goal[0], goal[1], 0.0])
    n = np.linalg.norm(toward)
    return distance * (toward / n if n > 1e-9 else np.array([1.0, 0.0, 0.0]))


def moved_goal(policy, demos: Sequence[np.ndarray], config: SimConfig = SimConfig()) -> ScenarioResult:
    """From every demonstration's start; the goal moves by ``goal_shift`` at ``mid_motion`` (``policy.with_goal``).

    ``policy`` needs ``with_goal`` (:class:`~sdsef.runtime.RuntimePolicy`,
    :class:`~sdsef.export_c.library.CompiledPolicy`); the moved policy is built once, before
    the runs (for the C policy that is an export and a compilation).
    """
    goal = np.asarray(policy.goal, float)
    shift = (
        default_goal_shift(goal - np.asarray(config.base_position)) if config.goal_shift is None else config.goal_shift
    )
    moved = policy.with_goal(goal + np.asarray(shift, float))

    def events(start, motion):
        return [SwitchPolicy(config.mid_motion * min(motion, config.loop.duration), moved)]

    return _run_starts(policy, _starts(demos), config, "moved-goal", events, goals=[np.asarray(moved.goal)])


def outside_candidates(demos: Sequence[np.ndarray], margin: float) -> np.ndarray:
    """The 8 corners of the demonstrations' bounding box pushed out by ``margin`` of its span on every axis."""
    points = np.concatenate([np.asarray(d, float) for d in demos])
    lo, hi = points.min(0), points.max(0)
    pad = margin * (hi - lo)
    return np.array(list(itertools.product(*zip(lo - pad, hi + pad))))


def outside(policy: SimPolicy, demos: Sequence[np.ndarray], config: SimConfig = SimConfig()) -> ScenarioResult:
    """From the reachable corners of the demonstrations' box, enlarged by ``outside_margin``."""
    _starts(demos)
    base = np.asarray(config.base_position, float)
    starts, skipped = [], []
    with PandaWorld(physics_dt=config.loop.physics_dt, base_position=base) as world:
        for corner in outside_candidates(demos, config.outside_margin):
            where = np.round(corner, 3).tolist()
            if corner[2] - base[2] < MIN_HEIGHT:
                skipped.append(f"{where}: below {MIN_HEIGHT} m")
                continue
            try:
                world.solve_ik(corner)
            except SdsefError:
                skipped.append(f"{where}: out of reach")
                continue
            starts.append(corner)
    if not starts:
        raise SdsefError("no corner of the enlarged demonstration box is reachable; lower the outside margin")
    return _run_starts(policy, np.array(starts), config, "outside", lambda start, motion: [], skipped)


def obstacle(policy, demos: Sequence[np.ndarray], config: SimConfig = SimConfig()) -> ScenarioResult:
    """From every demonstration's start, a sphere halfway along the demonstrated path avoided (module docstring).

    ``policy`` needs ``with_obstacles``: :class:`~sdsef.runtime.RuntimePolicy`, or
    :class:`~sdsef.export_c.library.CompiledPolicy`, which passes the sphere to the C code's
    ``<name>_velocity_obstacles`` at every tick.
    """
    from sdsef.sim.obstacle_placement import obstacles_on_path

    if not hasattr(policy, "with_obstacles"):
        raise SdsefError(f"the obstacle scenario needs a policy with with_obstacles; {type(policy).__name__} has none")
    starts = _starts(demos)
    spheres = obstacles_on_path(demos, kinds=("sphere",), fractions=(0.5,), size=config.obstacle_size)
    avoiding = policy.with_obstacles(spheres)  # refuses a sphere that contains the goal
    inside = np.array([any(ob.contains(s) for ob in spheres) for s in starts])
    skipped = [f"{np.round(s, 3).tolist()}: inside the obstacle" for s in starts[inside]]
    if inside.all():
        raise SdsefError("every demo start is inside the obstacle; lower the obstacle size")
    return _run_starts(
        avoiding, starts[~inside], config, "obstacle", lambda start, motion: [], skipped, obstacles=spheres
    )


SCENARIOS: dict[str, Callable[..., ScenarioResult]] = {
    "reproduce": reproduce,
    "push": push,
    "moved-goal": moved_goal,
    "outside": outside,
    "obstacle": obstacle,
}


def run_scenario(name: str, policy, demos: Sequence[np.ndarray], config: SimConfig = SimConfig()) -> ScenarioResult:
    """The scenario called ``name`` (a key of :data:`SCENARIOS`)."""
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    return SCENARIOS[name](policy, demos, config)
