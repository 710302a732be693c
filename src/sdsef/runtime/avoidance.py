"""The learned field modulated around convex obstacles, and steps that never enter one.

One obstacle k (:mod:`sdsef.runtime.obstacles`: Γ_k, n_k = ∇Γ_k, centre c_k, velocity v_k)
modulates the velocity relative to it, u = f(x) − v_k (Khansari-Zadeh & Billard, "A dynamical
system approach to realtime obstacle avoidance", Auton. Robots 2012, with the reference
direction of Huber, Billard & Slotine, IEEE RA-L 2019):

    ẋ = M_k(x) (f(x) − v_k) + v_k,    M_k = E D E⁻¹,    E = [r, e_1, …, e_{n−1}],
    D = diag(λ_r, λ_e, …, λ_e),  λ_r = 1 − 1/Γ_k,  λ_e = 1 + 1/Γ_k,

r = (x − c_k)/‖x − c_k‖ the reference direction and e_i a basis of the tangent hyperplane
n_k⊥. Since every tangent direction has the same eigenvalue, M_k u = λ_e u + (λ_r − λ_e) b y
with y = x − c_k and b = (n_k·u)/(n_k·y) the component of u along y in that basis (n_k·y = Γ_k
by Euler's identity, positive outside): no basis is built, in any dimension. On ∂O_k
(Γ_k = 1, λ_r = 0) the normal component n_k·(M_k u) = λ_r (n_k·u) vanishes, so n_k·ẋ = n_k·v_k:
the state cannot cross the boundary. Tail effect (as in both papers): where u already leaves the
obstacle (b ≥ 0) λ_r = 1, the motion away is not slowed; the field stays continuous, since the
switch happens where b = 0 and the term it scales vanishes.

Several obstacles: the weighted sum of their modulated velocities,

    ẋ = Σ_k w_k [M_k (f − v_k) + v_k],   w_k = (d_min / d_k) / Σ_j (d_min / d_j),  d_k = Γ_k − 1,

(the inverse-distance weights of Huber et al., w_k ∝ Π_{j≠k} d_j, in a form that neither
overflows nor divides by zero): on the boundary of obstacle k, d_k = 0 and w_k = 1, so that
boundary is exactly as impenetrable as alone, provided no other obstacle touches it
(non-intersecting obstacles). Far from all obstacles every M_k → I (‖M_k − I‖ = O(1/Γ_k)), and
with the obstacles at rest f(x*) = 0 stays an exact zero. A policy's speed limit
(``with_max_speed``) also clamps the relative part Σ_k w_k M_k (f − v_k) (a positive factor,
which keeps every normal component's zero).

Inside an obstacle (not part of any guarantee: steps refuse to start there) the same formula
runs with Γ clamped at ``GAMMA_FLOOR`` for the eigenvalues: the radial approach is reversed, so
the state is pushed out, and the gains stay bounded. The velocity there is given, not refused
(``RuntimePolicy.velocity`` and C ``<name>_velocity_obstacles`` alike): a control loop whose sensed
state lands inside (noise, an obstacle that moved onto the robot) needs a command that leads out.

A step (:func:`avoiding_step`) is an Euler or RK4 step of the state and the time together, (x, t)
with ṫ = 1 (the obstacles move with t), whose length is halved — a positive rescaling of the step,
its direction kept — until the new state is outside every obstacle where it then is, Γ_k > 1 for
every k (at most :data:`~sdsef.runtime.stepping.MAX_HALVINGS` times; a state no step of which
stays outside stays put). So every state of a rollout is outside every obstacle, checked by the
integrator itself at its own step: a shortened step covers less time, and a rollout tracks each
start's time so that moving obstacles are where they should be.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from sdsef.core.errors import ConfigError
from sdsef.core.integrators import integrator_step
from sdsef.runtime.checks import step_overflow
from sdsef.runtime.obstacles import Ellipsoid, Obstacle, RoundedBox, Sphere
from sdsef.runtime.stepping import monotone_steps

__all__ = ["GAMMA_FLOOR", "ObstacleSet", "avoiding_rollout", "avoiding_step", "avoiding_steps", "weights"]

GAMMA_FLOOR = 0.5  # inside an obstacle, the eigenvalues use max(Γ, ½): λ_r ≥ −1, λ_e ≤ 3

VelocityAt = Callable[[np.ndarray, "np.ndarray | None"], np.ndarray]  # (X [B, n], times [B] or None) -> ẋ


class ObstacleSet:
    """Obstacles checked against a policy's dimension and goal: the modulation and Γ of them all."""

    __slots__ = ("obstacles", "velocities")
    obstacles: tuple[Obstacle, ...]
    velocities: np.ndarray  # [K, n]

    def __init__(self, obstacles: Sequence, n_dim: int, goal: np.ndarray):
        if isinstance(obstacles, Obstacle) or not isinstance(obstacles, (list, tuple)):
            raise ConfigError(
                f"obstacles must be a list of Sphere, Ellipsoid or RoundedBox, got {type(obstacles).__name__}"
            )
        for i, ob in enumerate(obstacles):
            if not isinstance(ob, (Sphere, Ellipsoid, RoundedBox)):
                raise ConfigError(f"obstacle {i} must be a Sphere, Ellipsoid or RoundedBox, got {type(ob).__name__}")
            if ob.n_dim != n_dim:
                raise ConfigError(f"obstacle {i}, {ob!r}, is {ob.n_dim}-D; the policy is {n_dim}-D")
        object.__setattr__(self, "obstacles", tuple(obstacles))
        object.__setattr__(self, "velocities", np.array([ob.velocity for ob in obstacles]).reshape(-1, n_dim))
        self.check_goal(goal)

    def __setattr__(self, name, value):
        raise AttributeError("an ObstacleSet is immutable")

    def check_goal(self, goal: np.ndarray) -> None:
        """ConfigError naming the first obstacle that contains ``goal`` (boundary included)."""
        for i, ob in enumerate(self.obstacles):
            gamma = float(ob.gauge(goal[None])[0][0])
            if not gamma > 1.0:
                raise ConfigError(
                    f"obstacle {i}, {ob!r}, contains the goal {goal.tolist()} (Gamma = {gamma:.4g} <= 1): "
                    "no path could reach it; move the obstacle or the goal"
                )

    def check_outside(self, X: np.ndarray, what: str) -> None:
        """ConfigError naming the first state of ``X`` ``[B, n]`` inside (or on) an obstacle, and which."""
        for i, ob in enumerate(self.obstacles):
            bad = np.flatnonzero(~(ob.gauge(X)[0] > 1.0))
            if bad.size:
                row = int(bad[0])
                where = f"{what} {row} of the batch" if X.shape[0] > 1 else what
                raise ConfigError(f"{where}, {X[row].tolist()}, is inside (or on) obstacle {i}, {ob!r}")

    def min_gamma(self, X: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
        """min_k Γ_k at the states ``X`` ``[B, n]``, the obstacles where they are at ``times`` ``[B]``."""
        return np.min([ob.gauge(X, times)[0] for ob in self.obstacles], axis=0)

    def modulate(
        self, X: np.ndarray, F: np.ndarray, times: np.ndarray | None = None, max_speed: float | None = None
    ) -> np.ndarray:
        """ẋ at the states ``X`` ``[B, n]`` whose learned velocities are ``F`` (module docstring)."""
        K = len(self.obstacles)
        d = np.empty((K, X.shape[0]))
        U = np.zeros_like(F)
        terms = []
        for k, ob in enumerate(self.obstacles):
            gamma, normal, offset = ob.gauge(X, times)
            rel = F - ob.velocity
            g = np.maximum(gamma, GAMMA_FLOOR)
            ny = np.einsum("bi,bi->b", normal, offset)
            b = np.divide(np.einsum("bi,bi->b", normal, rel), ny, out=np.zeros_like(ny), where=ny > 0)
            lam_e = 1.0 + 1.0 / g
            lam_r = np.where(b < 0.0, 1.0 - 1.0 / g, 1.0)
            terms.append(lam_e[:, None] * rel + ((lam_r - lam_e) * b)[:, None] * offset)
            d[k] = np.maximum(gamma - 1.0, 0.0)
        w = weights(d)
        for k in range(K):
            U += w[k][:, None] * terms[k]
        if max_speed is not None:
            norm = np.sqrt(np.einsum("bi,bi->b", U, U))
            over = norm > max_speed
            if np.any(over):
                U[over] *= (max_speed / norm[over])[:, None]
        return U + w.T @ self.velocities


def weights(d: np.ndarray) -> np.ndarray:
    """w_k = (d_min / d_k) / Σ_j (d_min / d_j) per column of ``d`` ``[K, B]`` (≥ 0); 1 where d_k = 0."""
    dmin = d.min(axis=0)
    w = np.divide(np.broadcast_to(dmin, d.shape), d, out=np.ones_like(d), where=d > 0)
    return w / w.sum(axis=0)


def avoiding_steps(
    velocity_at: VelocityAt, obstacles: ObstacleSet, X: np.ndarray, T: np.ndarray, h: float, method: str
) -> tuple[np.ndarray, np.ndarray]:
    """The states and times after one avoiding step each from ``X`` ``[B, n]`` at times ``T`` ``[B]``."""
    n = X.shape[1]

    def field(rows: np.ndarray) -> np.ndarray:  # (ẋ, ṫ = 1)
        return np.concatenate([velocity_at(rows[:, :n], rows[:, n]), np.ones((rows.shape[0], 1))], axis=1)

    def step(rows: np.ndarray, hs: np.ndarray) -> np.ndarray:
        new = integrator_step(field, rows, hs[:, None], method)
        bad = ~np.isfinite(new).all(axis=1)
        if bad.any():  # refused, not halved: the C steps' ERR_OVERFLOW
            raise step_overflow(rows[int(np.argmax(bad)), :n].tolist(), float(hs[int(np.argmax(bad))]))
        return new

    def below_one(rows: np.ndarray) -> np.ndarray:  # −min Γ < −1: outside every obstacle
        return -obstacles.min_gamma(rows[:, :n], rows[:, n])

    XT = np.concatenate([X, T[:, None]], axis=1)
    with np.errstate(over="ignore", invalid="ignore"):  # a step that overflows is refused above
        new, _, _ = monotone_steps(step, below_one, XT, h, np.full(X.shape[0], -1.0))
    return new[:, :n], new[:, n]


def avoiding_step(velocity_at: VelocityAt, obstacles: ObstacleSet, x: np.ndarray, dt: float, method: str) -> np.ndarray:
    """One step from ``x`` ``[n]`` or ``[B, n]`` (outside every obstacle, else ConfigError) that ends outside them all."""
    X = x[None] if x.ndim == 1 else x
    obstacles.check_outside(X, "the state")
    new = avoiding_steps(velocity_at, obstacles, X, np.zeros(X.shape[0]), dt, method)[0]
    return new[0] if x.ndim == 1 else new


def avoiding_rollout(
    velocity_at: VelocityAt,
    obstacles: ObstacleSet,
    x: np.ndarray,
    dt: float,
    n_steps: int,
    *,
    goal: np.ndarray,
    radius: float | None,
    method: str,
) -> np.ndarray:
    """The path of avoiding steps from ``x`` ``[n]`` (``[T + 1, n]``) or ``[B, n]`` (``[T + 1, B, n]``).

    As :func:`sdsef.runtime.stepping.rollout`: each start stops once within ``radius`` of
    ``goal``; the obstacles move with each start's own time (a shortened step covers less).
    """
    X = (x[None] if x.ndim == 1 else x).copy()
    obstacles.check_outside(X, "the start")
    T = np.zeros(X.shape[0])
    active = np.ones(X.shape[0], bool)
    path = np.empty((n_steps + 1, *X.shape))  # n_steps capped by the caller (checks.path_steps)
    path[0], k = X, 0
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(1, n_steps + 1):
            if radius is not None:
                active &= np.linalg.norm(X - goal, axis=1) > radius
                if not active.any():
                    k -= 1
                    break
            X[active], T[active] = avoiding_steps(velocity_at, obstacles, X[active], T[active], dt, method)
            path[k] = X
    out = path if k == n_steps else path[: k + 1].copy()
    return out[:, 0] if x.ndim == 1 else out
