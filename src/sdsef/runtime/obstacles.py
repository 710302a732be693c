"""Convex obstacles for the modulated field: spheres, ellipsoids and boxes with rounded corners.

    >>> from sdsef.runtime import Sphere, Ellipsoid, RoundedBox
    >>> table = RoundedBox(center=[0.5, 0.0, 0.2], half_extents=[0.3, 0.4, 0.02], rounding=0.01)
    >>> ball = Sphere(center=[-20.0, 5.0], radius=3.0, velocity=[1.0, 0.0])   # moving, data units / s
    >>> ball.gamma([-10.0, 5.0])                                            # 10 / 3

Each obstacle is a closed convex set O with its centre c inside (the reference point of the
modulation), given in its own frame y = Rᵀ(x − c), R orthogonal (its columns are the obstacle's
axes in the world frame). Its distance function is the gauge (Minkowski functional) of O about c,

    Γ(x) = min {λ ≥ 0 : x − c ∈ λ (O − c)},

so Γ = 1 on the boundary ∂O, Γ > 1 outside, Γ < 1 inside and Γ(c + s(x − c)) = s Γ(x) for
s ≥ 0: Γ grows linearly along every ray from c, without bound. Its gradient n = ∇Γ is the
outward normal of the level set through x (a copy of ∂O scaled about c, so on ∂O the normal of
O itself), and (x − c)·∇Γ = Γ (Euler's identity for a function homogeneous of degree 1):

* :class:`Sphere` (radius r): Γ = ‖y‖ / r.
* :class:`Ellipsoid` (semi-axes a): Γ = ‖y / a‖.
* :class:`RoundedBox` (half-extents h, corner radius ρ): O is the set of points within ρ of the
  box of half-extents h − ρ (so the outer half-extents are h, and the boundary is smooth), and
  Γ = λ is the root of ‖max(|y| − λ(h − ρ), 0)‖ = λρ, solved exactly: on each interval between
  the breakpoints |y_i| / (h_i − ρ) the equation is a quadratic in λ. Then
  ∇_y Γ = sign(y) m / (Σ_i m_i (h_i − ρ) + λρ²) with m = max(|y| − λ(h − ρ), 0).

An obstacle may move: ``velocity`` (data units / s, default zero) is its linear velocity, which the
modulation takes into account (:mod:`sdsef.runtime.avoidance`) and :meth:`Obstacle.moved`
applies. :meth:`Obstacle.contains` tests membership from the definition of each shape, not
through Γ, so that the two can check each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdsef.core.errors import ConfigError, positive_finite
from sdsef.runtime.checks import real_array
from sdsef.runtime.numerics import frozen

__all__ = ["ROTATION_TOLERANCE", "Ellipsoid", "Obstacle", "RoundedBox", "Sphere"]

ROTATION_TOLERANCE = 1e-9  # on max |RᵀR − I|: a rotation must be orthogonal to about this


def _vector(value, what: str, n: int | None = None) -> np.ndarray:
    """``value`` as a finite read-only float64 vector (of ``n`` numbers if given); ConfigError otherwise."""
    a = real_array(value, what, ConfigError)
    if a.ndim != 1 or a.size == 0 or (n is not None and a.shape != (n,)):
        want = f"({n},)" if n is not None else "(n,)"
        raise ConfigError(f"{what} must have shape {want}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{what} must be finite, got {a.tolist()}")
    return frozen(a)


def _positive_vector(value, what: str, n: int) -> np.ndarray:
    a = _vector(value, what, n)
    if not np.all(a > 0):
        raise ConfigError(f"{what} must be > 0, got {a.tolist()}")
    return a


def _rotation(value, what: str, n: int) -> np.ndarray:
    """``value`` as an orthogonal ``[n, n]`` matrix (identity for None); ConfigError otherwise."""
    if value is None:
        return frozen(np.eye(n))
    R = real_array(value, what, ConfigError)
    if R.shape != (n, n):
        raise ConfigError(f"{what} must have shape ({n}, {n}), got shape {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ConfigError(f"{what} must be finite")
    err = float(np.abs(R.T @ R - np.eye(n)).max())
    if not err <= ROTATION_TOLERANCE:
        raise ConfigError(f"{what} must be orthogonal (max |R^T R - I| = {err:.3g} > {ROTATION_TOLERANCE:g})")
    return frozen(R)


def _states(x, n: int) -> tuple[np.ndarray, bool]:
    """``x`` as a batch ``[B, n]`` and whether it was one state ``[n]``."""
    X = real_array(x, "a state")
    if X.shape == (n,):
        return X[None], True
    if X.ndim != 2 or X.shape[1] != n:
        raise ValueError(f"expected a state of shape ({n},) or a batch (B, {n}) for this {n}-D obstacle, got {X.shape}")
    return X, False


def _short(a: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in a.tolist()) + "]"


class Obstacle:
    """What every obstacle offers: Γ, its gradient, membership, motion (see the module docstring)."""

    center: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray

    @property
    def n_dim(self) -> int:
        return self.center.shape[0]

    def gauge(self, X: np.ndarray, times: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Γ [B], ∇Γ [B, n], x − c [B, n])`` at the states ``X`` ``[B, n]``, the obstacle where it is at ``times`` ``[B]``.

        ``times`` (seconds from now, one per state) move the centre to c + t·velocity; None: now.
        """
        offset = self.offset(X, times)
        gamma, grad_local = self.local_gauge(offset @ self.rotation)
        return gamma, grad_local @ self.rotation.T, offset

    def offset(self, X: np.ndarray, times: np.ndarray | None = None) -> np.ndarray:
        """x − c for the states ``X`` ``[B, n]``, the centre where it is at ``times`` ``[B]`` (None: now)."""
        return X - (self.center if times is None else self.center + times[:, None] * self.velocity)

    def local_gauge(self, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Γ, ∇_y Γ)`` at the points ``Y`` ``[B, n]`` of the obstacle's frame."""
        raise NotImplementedError

    def local_contains(self, Y: np.ndarray) -> np.ndarray:
        """Whether the points ``Y`` of the obstacle's frame lie in O (boundary included), by O's definition."""
        raise NotImplementedError

    def gamma(self, x) -> np.ndarray | float:
        """Γ at a state ``[n]`` (a float) or a batch ``[B, n]`` (``[B]``)."""
        X, single = _states(x, self.n_dim)
        g = self.gauge(X)[0]
        return float(g[0]) if single else g

    def normal(self, x) -> np.ndarray:
        """∇Γ (the outward normal, not of unit length) at a state ``[n]`` or a batch ``[B, n]``."""
        X, single = _states(x, self.n_dim)
        n = self.gauge(X)[1]
        return n[0] if single else n

    def contains(self, x) -> np.ndarray | bool:
        """Whether a state ``[n]`` (a bool) or each state of ``[B, n]`` lies in the obstacle, boundary included."""
        X, single = _states(x, self.n_dim)
        inside = self.local_contains((X - self.center) @ self.rotation)
        return bool(inside[0]) if single else inside

    def moved(self, t: float) -> Obstacle:
        """The obstacle ``t`` seconds later: its centre moved by ``t · velocity`` (the same velocity)."""
        raise NotImplementedError


def _moving(velocity, n: int, name: str) -> np.ndarray:
    return frozen(np.zeros(n)) if velocity is None else _vector(velocity, f"{name} velocity", n)


@dataclass(frozen=True, eq=False)
class Sphere(Obstacle):
    """The ball of ``radius`` about ``center`` (a circle in 2-D); Γ = ‖x − c‖ / r."""

    center: np.ndarray
    radius: float
    velocity: np.ndarray = None  # type: ignore[assignment]  # None: at rest

    def __post_init__(self):
        center = _vector(self.center, "Sphere center")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", positive_finite(self.radius, "Sphere radius"))
        object.__setattr__(self, "velocity", _moving(self.velocity, center.shape[0], "Sphere"))

    @property
    def rotation(self) -> np.ndarray:  # type: ignore[override]
        return np.eye(self.n_dim)

    def gauge(self, X, times=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # no rotation to apply
        offset = self.offset(X, times)
        gamma, grad = self.local_gauge(offset)
        return gamma, grad, offset

    def local_gauge(self, Y) -> tuple[np.ndarray, np.ndarray]:
        norm = np.sqrt(np.einsum("bi,bi->b", Y, Y))
        den = (norm * self.radius)[:, None]
        return norm / self.radius, np.divide(Y, den, out=np.zeros_like(Y), where=den > 0)

    def local_contains(self, Y) -> np.ndarray:
        return np.einsum("bi,bi->b", Y, Y) <= self.radius**2

    def moved(self, t: float) -> Sphere:
        return Sphere(self.center + t * self.velocity, self.radius, self.velocity)

    def __repr__(self) -> str:
        return f"Sphere(center={_short(self.center)}, radius={self.radius:.4g})"


@dataclass(frozen=True, eq=False)
class Ellipsoid(Obstacle):
    """The ellipsoid of semi-axes ``axes`` about ``center``, its axes the columns of ``rotation``; Γ = ‖y / a‖."""

    center: np.ndarray
    axes: np.ndarray
    rotation: np.ndarray = None  # type: ignore[assignment]  # None: the identity
    velocity: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self):
        center = _vector(self.center, "Ellipsoid center")
        n = center.shape[0]
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "axes", _positive_vector(self.axes, "Ellipsoid axes", n))
        object.__setattr__(self, "rotation", _rotation(self.rotation, "Ellipsoid rotation", n))
        object.__setattr__(self, "velocity", _moving(self.velocity, n, "Ellipsoid"))

    def local_gauge(self, Y) -> tuple[np.ndarray, np.ndarray]:
        Z = Y / self.axes
        gamma = np.sqrt(np.einsum("bi,bi->b", Z, Z))
        den = gamma[:, None] * self.axes
        return gamma, np.divide(Z, den, out=np.zeros_like(Z), where=den > 0)

    def local_contains(self, Y) -> np.ndarray:
        Z = Y / self.axes
        return np.einsum("bi,bi->b", Z, Z) <= 1.0

    def moved(self, t: float) -> Ellipsoid:
        return Ellipsoid(self.center + t * self.velocity, self.axes, self.rotation, self.velocity)

    def __repr__(self) -> str:
        return f"Ellipsoid(center={_short(self.center)}, axes={_short(self.axes)})"


@dataclass(frozen=True, eq=False)
class RoundedBox(Obstacle):
    """The box of outer ``half_extents`` about ``center``, edges and corners rounded with radius ``rounding``.

    0 < ``rounding`` ≤ min(half_extents); ``rounding`` = every half-extent is a sphere. Its axes
    are the columns of ``rotation`` (None: the world's).
    """

    center: np.ndarray
    half_extents: np.ndarray
    rounding: float
    rotation: np.ndarray = None  # type: ignore[assignment]
    velocity: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self):
        center = _vector(self.center, "RoundedBox center")
        n = center.shape[0]
        h = _positive_vector(self.half_extents, "RoundedBox half_extents", n)
        rho = positive_finite(self.rounding, "RoundedBox rounding")
        if rho > float(h.min()):
            raise ConfigError(f"RoundedBox rounding must be <= the smallest half-extent {h.min():g}, got {rho:g}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "half_extents", h)
        object.__setattr__(self, "rounding", rho)
        object.__setattr__(self, "rotation", _rotation(self.rotation, "RoundedBox rotation", n))
        object.__setattr__(self, "velocity", _moving(self.velocity, n, "RoundedBox"))

    @property
    def core(self) -> np.ndarray:
        """The half-extents h − ρ of the inner box whose ρ-neighbourhood the obstacle is."""
        return np.maximum(self.half_extents - self.rounding, 0.0)

    def local_gauge(self, Y) -> tuple[np.ndarray, np.ndarray]:
        gamma = rounded_box_gauge(np.abs(Y), self.core, self.rounding)
        m = np.maximum(np.abs(Y) - gamma[:, None] * self.core, 0.0)
        den = (np.einsum("bi,i->b", m, self.core) + gamma * self.rounding**2)[:, None]
        return gamma, np.divide(np.sign(Y) * m, den, out=np.zeros_like(Y), where=den > 0)

    def local_contains(self, Y) -> np.ndarray:
        m = np.maximum(np.abs(Y) - self.core, 0.0)
        return np.einsum("bi,bi->b", m, m) <= self.rounding**2

    def moved(self, t: float) -> RoundedBox:
        c = self.center + t * self.velocity
        return RoundedBox(c, self.half_extents, self.rounding, self.rotation, self.velocity)

    def __repr__(self) -> str:
        return f"RoundedBox(center={_short(self.center)}, half_extents={_short(self.half_extents)}, rounding={self.rounding:.4g})"


def rounded_box_gauge(U: np.ndarray, core: np.ndarray, rho: float) -> np.ndarray:
    """λ ≥ 0 with ‖max(U − λ·core, 0)‖ = λρ per row of ``U`` ``[B, n]`` (≥ 0); 0 where U = 0.

    The left side falls and the right side rises with λ, so the root is unique. Sorted by the
    breakpoints β_i = U_i / core_i (∞ where core_i = 0) from the largest, the first k
    coordinates are the active ones on (β_(k+1), β_(k)]; there the equation is the quadratic
    A λ² − 2Bλ + C = 0 (A = Σ core² − ρ², B = Σ U·core, C = Σ U² over the active ones),
    whose relevant root C / (B + √(B² − AC)) is the one in its interval. The root of each k is
    computed and the first whose interval holds it (least violation, in rounding) is taken;
    the C export (:mod:`sdsef.export_c.obstacles`) does the same, in the same order.
    """
    rows = U.shape[0]
    beta = np.where(U > 0, np.inf, 0.0)
    np.divide(U, core, out=beta, where=np.broadcast_to(core > 0, U.shape))
    order = np.argsort(-beta, axis=1, kind="stable")
    Us, cs, bs = np.take_along_axis(U, order, 1), core[order], np.take_along_axis(beta, order, 1)
    A = np.cumsum(cs * cs, axis=1) - rho * rho
    Bq = np.cumsum(Us * cs, axis=1)
    Cq = np.cumsum(Us * Us, axis=1)
    den = Bq + np.sqrt(np.maximum(Bq * Bq - A * Cq, 0.0))
    lam = np.divide(Cq, den, out=np.full_like(Cq, np.inf), where=den > 0)
    lower = np.concatenate([bs[:, 1:], np.zeros((rows, 1))], axis=1)
    with np.errstate(invalid="ignore"):  # inf − inf where both are infinite: not a candidate anyway
        viol = np.maximum(lower - lam, 0.0) + np.where(lam > bs, lam - bs, 0.0)
    viol[~np.isfinite(lam)] = np.inf
    gamma = lam[np.arange(rows), np.argmin(viol, axis=1)]
    gamma[Cq[:, -1] == 0.0] = 0.0
    return gamma
