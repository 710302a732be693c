"""A closed-loop Franka Panda client: a learned policy drives a simulated arm (PyBullet, headless).

    >>> import sdsef.runtime, sdsef.sim
    >>> policy = sdsef.runtime.load("openbox_m.sdsef")          # fitted on positions in metres
    >>> result = sdsef.sim.reproduce(policy, demos)              # demos: [T, 3] arrays, m, base frame
    >>> result.reports[0].final_error, result.misses()

Install with ``pip install 'sdsef[sim]'`` (PyBullet, whose ``pybullet_data`` ships the Panda's
URDF and meshes: nothing is downloaded at run time). The core package never imports it.

The pieces, each usable alone: :mod:`~sdsef.sim.world` (the arm in PyBullet: joints, limits,
Jacobian, IK, velocity motors, camera), :mod:`~sdsef.sim.controller` (end-effector velocity to
joint velocities by damped least squares with a null-space posture pull and one limit factor;
numpy only, the same code on hardware), :mod:`~sdsef.sim.loop` (the 1 kHz loop, events, the
comparison with the policy's own rollout, the report), :mod:`~sdsef.sim.scenarios` (reproduce,
push, moved-goal, outside, obstacle) and :mod:`~sdsef.sim.figures` (filmstrip and 3-D paths). The policy
is anything with ``velocity(x)`` and ``goal``: a :class:`sdsef.runtime.RuntimePolicy` or the
compiled C policy, :class:`sdsef.export_c.library.CompiledPolicy`. Positions are metres in the
frame of the robot's base (``panda_link0``), which stands at ``base_position`` in the
demonstrations' frame (the origin by default).
"""

from sdsef.sim.controller import JointLimits, TaskSpaceController
from sdsef.sim.loop import ExternalForce, JointOffset, LoopConfig, Report, SwitchPolicy, Trace, report, run_loop
from sdsef.sim.scenarios import (
    FINAL_ERROR,
    PATH_DEVIATION,
    SCENARIOS,
    ScenarioResult,
    SimConfig,
    moved_goal,
    obstacle,
    outside,
    push,
    reproduce,
    run_scenario,
)
from sdsef.sim.world import Camera, PandaWorld

__all__ = [
    "FINAL_ERROR",
    "PATH_DEVIATION",
    "SCENARIOS",
    "Camera",
    "ExternalForce",
    "JointLimits",
    "JointOffset",
    "LoopConfig",
    "PandaWorld",
    "Report",
    "ScenarioResult",
    "SimConfig",
    "SwitchPolicy",
    "TaskSpaceController",
    "Trace",
    "moved_goal",
    "obstacle",
    "outside",
    "push",
    "report",
    "reproduce",
    "run_loop",
    "run_scenario",
]
