"""Numpy-only inference: run a saved policy on a robot without JAX.

    >>> import sdsef.runtime
    >>> policy = sdsef.runtime.load("angle.sdsef")
    >>> xdot = policy.velocity([x, y])               # data units per second
    >>> path = policy.rollout([x, y], dt=0.01, until_goal=0.5)
    >>> fast = policy.with_goal(new_goal).with_speed(2.0).with_max_speed(40.0)

The field is the one :class:`sdsef.model.policy.Policy` computes,

    ẋ = f(x) = −k · α(x_n) · J_ψ(x_n)⁻¹ ∇Φ(ψ(x_n) − ψ(x*_n)) / scale,

evaluated in float64 with everything that does not depend on x computed once at
load time (:mod:`~sdsef.runtime.compiled`): the latent goal ψ(x*_n), the
feature amplitude √(2/m) folded into the weights, and per layer the matrices
arranged for the two code paths, one state on Python floats and batches in
whole-array chunks (:mod:`~sdsef.runtime.coupling`, :mod:`~sdsef.runtime.speed`, :mod:`~sdsef.runtime.sweeps`,
:mod:`~sdsef.runtime.field`). Importing this package imports numpy and, of
sdsef, :mod:`~sdsef.core.modelfile`, :mod:`~sdsef.core.modelspec`,
:mod:`~sdsef.core.potentials`, :mod:`~sdsef.runtime.chebyshev`,
:mod:`~sdsef.core.integrators`, :mod:`~sdsef.core.rotations`, :mod:`~sdsef.core.posechart`,
:mod:`~sdsef.core.charts` and :mod:`~sdsef.core.errors`: nothing of JAX.

Where a layer's conditioner u ↦ (s(u), t(u)) has one or two inputs (every
layer of a 2-D model, every layer of a 3-D one) and for the speed of a 2-D
model, the m-feature sums are evaluated from piecewise Chebyshev tables built
at load time (:mod:`sdsef.runtime.chebyshev`) over the region a 3× box around the
demonstrations visits: a cell lookup and a dot product instead of m sines and
cosines, within ~1e-14 of the exact values (relative; the Jacobian terms, the
tables' own derivatives, within ~1e-11). States outside the tabulated region
are computed exactly, and ``tables=False`` computes everything exactly. The
stability argument survives the tables: the tabulated s̃, t̃ define a coupling
flow ψ̃ (each layer still triangular with a positive diagonal, so invertible),
and the field inverts a Jacobian J̃ whose entries are tabulated on their own,
within ~1e-11 of ∂ψ̃. Then V̇ = −∇Φᵀ (J_ψ̃ J̃⁻¹) ∇Φ with J_ψ̃ J̃⁻¹ = I + E,
‖E‖ ~ 1e-11, so V = Φ∘ψ̃ still decreases wherever ∇Φ ≠ 0; the goal, computed
through the same ψ̃, is still an exact zero.

At a goal position exactly, the velocity is exactly zero (and V = Φ(0))
whatever the potential: positions are normalised *relative to the current
goal*, x_n = (x − g)·scale + x*_n, so x = g maps onto x*_n bit for bit.

:func:`load` loads any model file as the policy its chart calls for
(:mod:`sdsef.core.charts`): a pose skill's file (position and orientation, docs/design/pose.md)
as a :class:`RuntimePosePolicy` (:mod:`~sdsef.runtime.pose`), any other as a
:class:`RuntimePolicy`:

    >>> pose = sdsef.runtime.load("pour.sdsef")
    >>> v, omega = pose.pose_velocity(p, q)          # q = (w, x, y, z); ω world frame, rad/s
    >>> ps, qs = pose.rollout(p, q, dt=0.01, until_goal=1e-3, until_angle=1e-3)

The two answer different calls (``velocity(x)``, ``pose_velocity(p, q)``), so code written
for position fields never runs a pose model's chart field as one; :func:`load_pose` is the
strict variant that refuses a plain file.

A :class:`RuntimePolicy` is immutable: :meth:`~RuntimePolicy.with_goal`,
:meth:`~RuntimePolicy.with_speed` and :meth:`~RuntimePolicy.with_max_speed`
return new objects, and the evaluation keeps no state between calls, so one
policy may be used from several threads at once. Its integration (steps,
steps that decrease V, rollouts) is :mod:`~sdsef.runtime.stepping`.
"""

from sdsef.core.integrators import METHODS
from sdsef.core.potentials import POTENTIALS
from sdsef.runtime.compiled import TABLE_BOX, TABLE_MARGIN, CompiledModel
from sdsef.runtime.coupling import RuntimeCoupling
from sdsef.runtime.numerics import SINCOS_LIMIT, pi_split
from sdsef.runtime.obstacles import Ellipsoid, Obstacle, RoundedBox, Sphere
from sdsef.runtime.policy import RuntimePolicy
from sdsef.runtime.pose import RuntimePosePolicy, load, load_pose
from sdsef.runtime.posemath import QUATERNION_NORM_TOLERANCE
from sdsef.runtime.speed import RuntimeSpeed
from sdsef.runtime.stepping import MAX_HALVINGS

__all__ = [
    "MAX_HALVINGS",
    "METHODS",
    "POTENTIALS",
    "QUATERNION_NORM_TOLERANCE",
    "SINCOS_LIMIT",
    "TABLE_BOX",
    "TABLE_MARGIN",
    "CompiledLayer",
    "CompiledModel",
    "CompiledSpeed",
    "Ellipsoid",
    "Obstacle",
    "RoundedBox",
    "RuntimeCoupling",
    "RuntimePolicy",
    "RuntimePosePolicy",
    "RuntimeSpeed",
    "Sphere",
    "load",
    "load_pose",
    "pi_split",
]

#: The names version 0.1 exported for a compiled layer and speed: the same classes.
CompiledLayer = RuntimeCoupling
CompiledSpeed = RuntimeSpeed
