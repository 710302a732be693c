"""The simulated Franka Panda: PyBullet, headless, the URDF and meshes that ship with ``pybullet_data``.

The only module of sdsef that imports :mod:`pybullet` (the ``sim`` extra). The demonstrations'
frame is the simulation's world frame; the robot's base (``panda_link0``) stands at
``base_position`` in it, (0, 0, 0) by default: the RoboTasks skills were recorded in the base
frame of a Panda, so their positions are the end effector's in ``panda_link0`` as they are. A
skill recorded in another frame needs the base placed explicitly (``--base X,Y,Z``); nothing
is fitted or moved silently.

The end effector is ``panda_grasptarget`` (the point between the fingertips, 0.105 m past the
hand; the positional Jacobian is taken there). Joint limits and speed limits are read from the
URDF. Each :meth:`PandaWorld.step` is one physics step; the joints are driven by PyBullet's
velocity motors with the URDF's effort limits as their forces, against gravity.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from sdsef.core.errors import ConfigError, SdsefError
from sdsef.sim.controller import JointLimits


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """File descriptor 2 pointed at /dev/null for a while, and back.

    PyBullet's C module prints ``pybullet build time: ...`` on the process's stderr when it
    is imported: a line beside a command's own (``sdsef sim``'s one-line error, say).
    """
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to keep quiet
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


try:
    with _quiet_stderr():
        import pybullet
        import pybullet_data
except ImportError as e:  # the core package never needs it
    raise ImportError(f"sdsef.sim needs PyBullet: pip install 'sdsef[sim]' ({e})") from None

__all__ = ["ARM_JOINTS", "END_EFFECTOR", "READY", "Camera", "PandaWorld", "side_camera"]

ARM_JOINTS = 7
END_EFFECTOR = "panda_grasptarget"
# Franka's "ready" posture: elbow up, hand pointing down, well inside every limit.
READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
FINGER_OPENING = 0.02  # m per finger, held by position control
IK_TOLERANCE = 1e-4  # m, of an end-effector start solved by IK
SOLVER_ITERATIONS = 300  # PyBullet's constraint solver: iterations per step, and the residual it stops at
SOLVER_RESIDUAL = 1e-12


@dataclass(frozen=True)
class Camera:
    """A fixed TinyRenderer camera (works headless): where it looks, from how far, and the image size."""

    target: tuple[float, float, float] = (0.3, -0.15, 0.35)
    distance: float = 1.4
    yaw: float = 50.0
    pitch: float = -25.0
    width: int = 320
    height: int = 240


def side_camera(base, start, goal) -> Camera:
    """A :class:`Camera` on the motion (between base, start and goal), looking across the line from start to goal.

    Its horizontal viewing direction is perpendicular to that line, from the side away from the
    base, so the motion runs across the image and the arm does not hide it behind its base.
    (PyBullet puts the eye at yaw ψ in the horizontal direction (sin ψ, −cos ψ) from the target.)
    """
    base, start, goal = (np.asarray(a, np.float64) for a in (base, start, goal))
    target = (base + start + goal) / 3.0
    target[2] = 0.5 * (start[2] + goal[2]) + 0.1  # the motion's height and the arm above it, not the floor
    motion = goal[:2] - start[:2]
    across = np.array([-motion[1], motion[0]]) if np.linalg.norm(motion) > 1e-9 else np.array([1.0, 0.0])
    if np.dot(across, target[:2] - base[:2]) < 0.0:
        across = -across
    yaw = float(np.degrees(np.arctan2(across[0], -across[1])))
    return Camera(target=(float(target[0]), float(target[1]), float(target[2])), yaw=yaw, distance=1.7, pitch=-20.0)


class PandaWorld:
    """A Panda on a floor in its own headless PyBullet client (several may exist at once).

    Args:
        physics_dt: the physics time step, s (240 Hz or finer).
        base_position: where ``panda_link0`` stands in the demonstrations' frame, m.
        rest: the posture the arm starts in and IK is seeded from (rad).
    """

    def __init__(self, physics_dt: float = 1e-3, base_position=(0.0, 0.0, 0.0), rest=READY):
        if not (0.0 < physics_dt <= 1.0 / 240.0):
            raise ConfigError(f"physics_dt must be in (0, 1/240] s, got {physics_dt!r}")
        base = np.asarray(base_position, np.float64)
        if base.shape != (3,) or not np.all(np.isfinite(base)):
            raise ConfigError(f"base_position must be 3 finite numbers (m), got {base_position!r}")
        self.physics_dt = float(physics_dt)
        self.base_position = base
        self.rest = np.asarray(rest, np.float64)
        self.camera = Camera()
        self._client = pybullet.connect(pybullet.DIRECT)
        self._markers: list[int] = []
        self._obstacles: list[int] = []
        try:
            self._load()
        except Exception:
            pybullet.disconnect(physicsClientId=self._client)
            raise

    def _load(self) -> None:
        c = self._client
        pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        pybullet.setTimeStep(self.physics_dt, physicsClientId=c)
        pybullet.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        # PyBullet's default solver (50 iterations, residual 1e-7) leaves the velocity motors ~1e-3 rad/s
        # short under gravity: ~1 cm of drift from the commanded path within a second near full reach.
        # Converged constraints track to ~6e-6 rad/s (docs/design/sim.md) at a few µs more per step.
        pybullet.setPhysicsEngineParameter(
            numSolverIterations=SOLVER_ITERATIONS, solverResidualThreshold=SOLVER_RESIDUAL, physicsClientId=c
        )
        pybullet.loadURDF("plane.urdf", [0.0, 0.0, self.base_position[2]], physicsClientId=c)
        self.robot = pybullet.loadURDF(
            "franka_panda/panda.urdf", self.base_position.tolist(), useFixedBase=True, physicsClientId=c
        )
        n = pybullet.getNumJoints(self.robot, physicsClientId=c)
        info = [pybullet.getJointInfo(self.robot, j, physicsClientId=c) for j in range(n)]
        self._movable = [j for j, i in enumerate(info) if i[2] != pybullet.JOINT_FIXED]
        self._fingers = [j for j, i in enumerate(info) if i[2] == pybullet.JOINT_PRISMATIC]
        arm = [j for j, i in enumerate(info) if i[2] == pybullet.JOINT_REVOLUTE]
        if len(arm) != ARM_JOINTS or arm != self._movable[:ARM_JOINTS]:
            raise SdsefError(f"panda.urdf: expected {ARM_JOINTS} revolute arm joints first, found {len(arm)}")
        self._arm = arm
        self.limits = JointLimits(
            lower=np.array([info[j][8] for j in arm]),
            upper=np.array([info[j][9] for j in arm]),
            velocity=np.array([info[j][11] for j in arm]),
        )
        self._efforts = [info[j][10] for j in arm]
        links = {i[12].decode(): j for j, i in enumerate(info)}
        self._ee = links[END_EFFECTOR]
        self.reset(self.rest)

    # -- state ----------------------------------------------------------------
    def reset(self, q) -> None:
        """Put the arm at joint positions ``q`` (rad), at rest, fingers half open."""
        q = np.asarray(q, np.float64)
        if q.shape != (ARM_JOINTS,):
            raise ConfigError(f"a Panda configuration has {ARM_JOINTS} joint positions, got shape {q.shape}")
        for j, qj in zip(self._arm, q):
            pybullet.resetJointState(self.robot, j, float(qj), 0.0, physicsClientId=self._client)
        for j in self._fingers:
            pybullet.resetJointState(self.robot, j, FINGER_OPENING, 0.0, physicsClientId=self._client)
        # The fingers hold their opening by position control (a motor target persists until replaced).
        pybullet.setJointMotorControlArray(
            self.robot,
            self._fingers,
            pybullet.POSITION_CONTROL,
            targetPositions=[FINGER_OPENING] * len(self._fingers),
            physicsClientId=self._client,
        )

    def joint_positions(self) -> np.ndarray:
        states = pybullet.getJointStates(self.robot, self._arm, physicsClientId=self._client)
        return np.array([s[0] for s in states])

    def end_effector(self) -> np.ndarray:
        """The end effector's position in the demonstrations' frame, m."""
        state = pybullet.getLinkState(self.robot, self._ee, computeForwardKinematics=True, physicsClientId=self._client)
        return np.array(state[4])

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The 3 × 7 positional Jacobian of the end effector at ``q`` (world frame, m/rad)."""
        fingers = [pybullet.getJointState(self.robot, j, physicsClientId=self._client)[0] for j in self._fingers]
        full = [*map(float, q), *fingers]
        zeros = [0.0] * len(full)
        # The link has no inertial offset of its own, so its frame origin is its centre of mass.
        linear, _ = pybullet.calculateJacobian(
            self.robot, self._ee, [0.0, 0.0, 0.0], full, zeros, zeros, physicsClientId=self._client
        )
        return np.array(linear)[:, :ARM_JOINTS]

    def solve_ik(self, x, seed=None) -> np.ndarray:
        """Joint positions that put the end effector at ``x`` (m), near the rest posture; SdsefError if none does."""
        x = np.asarray(x, np.float64)
        seed = self.rest if seed is None else np.asarray(seed, np.float64)
        lo, hi = self.limits.lower, self.limits.upper
        self.reset(seed)
        for _ in range(20):  # PyBullet's IK iterates from the current state: repeat until it sits still
            q = pybullet.calculateInverseKinematics(
                self.robot,
                self._ee,
                x.tolist(),
                lowerLimits=lo.tolist(),
                upperLimits=hi.tolist(),
                jointRanges=(hi - lo).tolist(),
                restPoses=self.rest.tolist(),
                maxNumIterations=200,
                residualThreshold=1e-7,
                physicsClientId=self._client,
            )
            self.reset(np.clip(q[:ARM_JOINTS], lo, hi))
            if np.linalg.norm(self.end_effector() - x) < 0.1 * IK_TOLERANCE:
                break
        error = float(np.linalg.norm(self.end_effector() - x))
        if error > IK_TOLERANCE:
            raise SdsefError(
                f"end-effector position {np.round(x, 4).tolist()} m is out of the Panda's reach from a base at "
                f"{self.base_position.tolist()} (IK misses it by {error * 1000:.1f} mm): positions are metres in "
                "the robot's base frame (fit data in other units converted to metres), or place the base (--base)"
            )
        return self.joint_positions()

    # -- actuation ------------------------------------------------------------
    def command(self, qdot: np.ndarray) -> None:
        """Velocity targets for the arm joints (rad/s), held until the next command."""
        c = self._client
        pybullet.setJointMotorControlArray(
            self.robot,
            self._arm,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=[float(v) for v in qdot],
            forces=self._efforts,
            physicsClientId=c,
        )

    def push(self, force) -> None:
        """An external force (N, world frame) at the end effector during the next physics step."""
        pybullet.applyExternalForce(
            self.robot,
            self._ee,
            [float(f) for f in force],
            self.end_effector().tolist(),
            pybullet.WORLD_FRAME,
            physicsClientId=self._client,
        )

    def offset(self, q) -> None:
        """Move the arm to ``q`` at once (a sudden joint-space offset), keeping the joints' velocities."""
        c = self._client
        velocities = [s[1] for s in pybullet.getJointStates(self.robot, self._arm, physicsClientId=c)]
        for j, qj, vj in zip(self._arm, q, velocities):
            pybullet.resetJointState(self.robot, j, float(qj), vj, physicsClientId=c)

    def step(self) -> None:
        pybullet.stepSimulation(physicsClientId=self._client)

    # -- looks ----------------------------------------------------------------
    def mark(self, x, rgba=(0.1, 0.7, 0.2, 1.0), radius: float = 0.025) -> None:
        """A small sphere at ``x`` that is drawn but does not collide (the goal, a moved goal)."""
        c = self._client
        shape = pybullet.createVisualShape(pybullet.GEOM_SPHERE, radius=radius, rgbaColor=list(rgba), physicsClientId=c)
        body = pybullet.createMultiBody(
            baseMass=0.0, baseVisualShapeIndex=shape, basePosition=list(map(float, x)), physicsClientId=c
        )
        self._markers.append(body)

    def add_sphere(self, center, radius: float, rgba=(0.85, 0.3, 0.2, 0.6)) -> None:
        """A spherical obstacle at ``center`` (m): drawn, and measured by :meth:`arm_clearance`.

        Its contacts with the arm are switched off: the policy's modulation keeps the end effector
        out of it, and a contact force would hide what the controller did (the arm's other links
        are not modulated; :meth:`arm_clearance` says how close they came).
        """
        c = self._client
        shape = pybullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=float(radius), physicsClientId=c)
        look = pybullet.createVisualShape(
            pybullet.GEOM_SPHERE, radius=float(radius), rgbaColor=list(rgba), physicsClientId=c
        )
        body = pybullet.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=look,
            basePosition=list(map(float, center)),
            physicsClientId=c,
        )
        for link in range(-1, pybullet.getNumJoints(self.robot, physicsClientId=c)):
            pybullet.setCollisionFilterPair(self.robot, body, link, -1, 0, physicsClientId=c)
        self._obstacles.append(body)

    def arm_clearance(self, within: float = 1.0) -> float:
        """The smallest distance (m) between any link of the arm and any obstacle (negative: overlap); ``within``
        if none is closer than that, or there are no obstacles."""
        c = self._client
        distances = [
            point[8]
            for body in self._obstacles
            for point in pybullet.getClosestPoints(self.robot, body, within, physicsClientId=c)
        ]
        return min(distances, default=within)

    @property
    def has_obstacles(self) -> bool:
        return bool(self._obstacles)

    def render(self, camera: Camera | None = None) -> np.ndarray:
        """An RGB image ``[height, width, 3]`` (uint8) from ``camera`` (default: :attr:`camera`), by the
        TinyRenderer (no display needed)."""
        c = self._client
        camera = self.camera if camera is None else camera
        view = pybullet.computeViewMatrixFromYawPitchRoll(
            list(camera.target), camera.distance, camera.yaw, camera.pitch, 0.0, 2, physicsClientId=c
        )
        projection = pybullet.computeProjectionMatrixFOV(
            50.0, camera.width / camera.height, 0.05, 5.0, physicsClientId=c
        )
        _, _, rgba, _, _ = pybullet.getCameraImage(
            camera.width, camera.height, view, projection, renderer=pybullet.ER_TINY_RENDERER, physicsClientId=c
        )
        return np.asarray(rgba, np.uint8).reshape(camera.height, camera.width, 4)[:, :, :3]

    # -- lifetime -------------------------------------------------------------
    def close(self) -> None:
        if self._client >= 0 and pybullet.isConnected(self._client):
            pybullet.disconnect(physicsClientId=self._client)
        self._client = -1

    def __enter__(self) -> PandaWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
