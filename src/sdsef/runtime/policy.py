"""The runtime's API: :class:`RuntimePolicy`, a saved policy evaluated and integrated with numpy."""

from __future__ import annotations

import math
import os

import numpy as np

from sdsef.core.errors import ConfigError, positive_finite
from sdsef.core.modelfile import read_model_file
from sdsef.core.modelspec import model_spec
from sdsef.runtime import stepping
from sdsef.runtime.avoidance import ObstacleSet, avoiding_rollout, avoiding_step
from sdsef.runtime.checks import as_point, as_states, check_method, overflow, path_steps
from sdsef.runtime.compiled import CompiledModel, affordable_tables, compile_model
from sdsef.runtime.field import Field
from sdsef.runtime.numerics import frozen
from sdsef.runtime.obstacles import Obstacle

__all__ = ["RuntimePolicy"]


class RuntimePolicy:
    """A saved SDS-EF policy evaluated with numpy in float64.

    Build it with :func:`~sdsef.runtime.load` or ``RuntimePolicy(header, arrays)``
    (the output of :func:`sdsef.core.modelfile.read_model_file`); ``goal``,
    ``speed_factor`` and ``max_speed`` are those of :meth:`with_goal`,
    :meth:`with_speed` and :meth:`with_max_speed`. All positions and velocities
    are in data units; see :mod:`sdsef.runtime` for the field. Its vocabulary is
    that of the JAX :class:`~sdsef.model.policy.Policy` (the same names for the
    same field: ``velocity``, ``potential``, ``with_goal``, ``with_speed``, ...);
    only the integration (:meth:`step`, :meth:`rollout`) is the runtime's own.

    A policy is immutable: the ``with_*`` methods return new ones (sharing the
    compiled layers and tables, so re-targeting costs nothing), and the
    evaluation keeps no state between calls, so one policy may be used from
    several threads at once.

    :meth:`with_obstacles` gives the policy whose field is modulated around convex obstacles
    (:mod:`sdsef.runtime.avoidance`); its steps and rollouts never enter one.
    """

    __slots__ = ("_field", "_header", "_obstacles", "_tables")
    _field: Field
    _header: dict
    _obstacles: ObstacleSet | None
    _tables: bool

    def __init__(
        self,
        header: dict,
        arrays: dict,
        *,
        goal=None,
        speed_factor: float = 1.0,
        max_speed: float | None = None,
        tables: bool = True,
        _where: str = "model",
    ):
        spec = model_spec(header, arrays, _where)
        tables = bool(tables) and affordable_tables(spec, _where)
        model = compile_model(
            spec, goal=goal, speed_factor=speed_factor, max_speed=max_speed, tables=tables, where=_where
        )
        self._init(Field.of(model), header, bool(tables))

    def _init(self, field: Field, header: dict, tables: bool, obstacles: ObstacleSet | None = None) -> None:
        # The one place the attributes are set (__setattr__ refuses everyone else).
        object.__setattr__(self, "_field", field)
        object.__setattr__(self, "_header", header)
        object.__setattr__(self, "_tables", tables)
        object.__setattr__(self, "_obstacles", obstacles)

    def _with(self, **changes) -> RuntimePolicy:
        """This policy with ``changes`` to its compiled model (see :meth:`Field.replaced`)."""
        new = object.__new__(RuntimePolicy)
        new._init(self._field.replaced(**changes), self._header, self._tables, self._obstacles)
        if self._obstacles is not None:
            self._obstacles.check_goal(new._field.model.target)
        return new

    @classmethod
    def from_file(cls, path: str | os.PathLike, *, tables: bool = True) -> RuntimePolicy:
        header, arrays = read_model_file(path)
        return cls(header, arrays, tables=tables, _where=str(path))

    def __setattr__(self, name, value):
        raise AttributeError("RuntimePolicy is immutable; use with_goal / with_speed / with_max_speed")

    def __repr__(self) -> str:
        m = self._field.model
        extra = f", speed_factor={m.speed_factor:g}" if m.speed_factor != 1.0 else ""
        if m.max_speed is not None:
            extra += f", max_speed={m.max_speed:g}"
        if self._obstacles is not None:
            extra += f", obstacles={len(self._obstacles.obstacles)}"
        return (
            f"RuntimePolicy(n_dim={m.n_dim}, layers={len(m.layers)}, "
            f"potential={m.potential.name!r}, goal={m.target.tolist()}{extra})"
        )

    # -- derived policies -----------------------------------------------------
    def with_goal(self, goal, preserve: str = "shape") -> RuntimePolicy:
        """A policy whose attractor is ``goal`` (data units); globally stable either way.

        ``preserve="shape"`` (default) translates the learned field rigidly;
        ``preserve="field"`` keeps ψ and moves only the potential's minimum:
        the same two policies as :meth:`sdsef.model.policy.Policy.with_goal`,
        whose docstring says what each does to the paths.
        """
        field = self._field
        m = field.model
        goal = frozen(as_point(goal, "goal", m.n_dim))
        if preserve == "shape":
            return self._with(anchor=frozen(m.anchor + (goal - m.target)), target=goal)
        if preserve == "field":
            latent = field.latent_one(field.normalize_one(goal))
            return self._with(target=goal, latent_goal=frozen(latent))
        raise ConfigError(f"preserve must be 'shape' or 'field', got {preserve!r}")

    def with_speed(self, factor: float) -> RuntimePolicy:
        """The field times ``factor`` > 0 (on top of any factor already set).

        The paths are the same, traversed ``factor`` times faster.
        """
        m = self._field.model
        k = positive_finite(m.speed_factor * positive_finite(factor, "speed factor"), "the combined speed factor")
        return self._with(speed_factor=k)

    def with_max_speed(self, max_speed: float | None) -> RuntimePolicy:
        """Clamp ‖ẋ‖ (data units / s) to ``max_speed`` (None: no clamp).

        Velocities above the limit are scaled down by a positive factor, which
        keeps V decreasing along every path: the policy stays globally stable.
        """
        limit = None if max_speed is None else positive_finite(max_speed, "max_speed")
        return self._with(max_speed=limit)

    def with_obstacles(self, obstacles: list[Obstacle] | tuple[Obstacle, ...]) -> RuntimePolicy:
        """This policy avoiding ``obstacles`` (Sphere, Ellipsoid, RoundedBox; they replace any set before).

        ẋ = Σ_k w_k [M_k(x)(f(x) − v_k) + v_k] (:mod:`sdsef.runtime.avoidance`): the normal
        component relative to each boundary vanishes there, and :meth:`step` and :meth:`rollout`
        shorten any step that would end inside an obstacle. ConfigError for an obstacle that
        contains the goal (also when :meth:`with_goal` later moves the goal into one); an empty
        list gives the policy without obstacles.
        """
        new = object.__new__(RuntimePolicy)
        m = self._field.model
        empty = isinstance(obstacles, (list, tuple)) and not obstacles
        obstacle_set = None if empty else ObstacleSet(obstacles, m.n_dim, m.target)
        new._init(self._field, self._header, self._tables, obstacle_set)
        return new

    # -- properties -----------------------------------------------------------
    @property
    def n_dim(self) -> int:
        return self._field.model.n_dim

    @property
    def goal(self) -> np.ndarray:
        """The attractor, data units."""
        return self._field.model.target.copy()

    @property
    def data_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: the bounding box of the demonstrations the model was fitted on (data units).

        It is where the normalisation maps [−0.5, 0.5]^n, so it moves with a
        rigid ``with_goal``; the tables cover (at least) this box three times over.
        """
        m = self._field.model
        return (m.anchor + (-0.5 - m.goal_normalized) / m.scale, m.anchor + (0.5 - m.goal_normalized) / m.scale)

    @property
    def compiled(self) -> CompiledModel:
        """The arrays and constants this policy evaluates (shared, read-only)."""
        return self._field.model

    @property
    def speed_factor(self) -> float:
        return self._field.model.speed_factor

    @property
    def max_speed(self) -> float | None:
        return self._field.model.max_speed

    @property
    def potential_name(self) -> str:
        return self._field.model.potential.name

    @property
    def epsilon(self) -> float:
        return math.sqrt(self._field.model.eps2)

    @property
    def header(self) -> dict:
        return dict(self._header)

    @property
    def tables(self) -> bool:
        """Whether feature sums of ≤ 2 inputs come from Chebyshev tables (see :mod:`sdsef.runtime`)."""
        return self._tables

    @property
    def n_layers(self) -> int:
        return len(self._field.model.layers)

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """The obstacles the field avoids (:meth:`with_obstacles`); empty for none."""
        return () if self._obstacles is None else self._obstacles.obstacles

    # -- evaluation -----------------------------------------------------------
    def velocity(self, x) -> np.ndarray:
        """ẋ = f(x) for a state ``[n]`` or a batch ``[B, n]`` (data units; result data units / s).

        ValueError for a state that is not real (complex, bool, text) or not finite, and where
        the field overflows. With obstacles (:meth:`with_obstacles`), the modulated field around
        them where they are now, also at a state inside (or on) one: there the field pushes the
        state out (:mod:`sdsef.runtime.avoidance`), the command a control loop needs when its
        sensed state lands inside, where refusing would leave it with none. Only :meth:`step`
        and :meth:`rollout` refuse to start inside an obstacle (their guarantee is a path outside).
        """
        field = self._field
        x = as_states(x, field.model.n_dim)
        if self._obstacles is not None:
            return self._avoiding(x[None] if x.ndim == 1 else x, None).reshape(x.shape)
        if x.ndim == 1:
            try:
                return field.velocity_one(x)
            except OverflowError:  # math.exp on the single-state path
                raise overflow(x.tolist()) from None
        return field.velocity_batch(x)

    def _avoiding(self, X: np.ndarray, times: np.ndarray | None) -> np.ndarray:
        """The modulated field at the states ``X`` ``[B, n]``, the obstacles where they are at ``times``."""
        assert self._obstacles is not None
        field = self._field
        if X.shape[0] == 1:
            try:
                F = field.velocity_one(X[0])[None]
            except OverflowError:
                raise overflow(X[0].tolist()) from None
        else:
            F = field.velocity_batch(X)
        return self._obstacles.modulate(X, F, times, field.model.max_speed)

    __call__ = velocity

    def potential(self, x) -> np.ndarray | float:
        """V(x) = Φ(ψ(x_n) − ψ(x*_n)) for ``[n]`` (a float) or ``[B, n]`` (``[B]``).

        V has its minimum at the goal and decreases along every path of the
        field (it lives in latent units, which are normalised data units).
        """
        field = self._field
        x = as_states(x, field.model.n_dim)
        if x.ndim == 1:
            return field.potential_one(x)
        return field.potential_batch(x)

    def velocity_and_potential(self, x) -> tuple[np.ndarray, np.ndarray | float]:
        """``(f(x), V(x))`` for ``[n]`` or ``[B, n]`` (as :meth:`velocity` and :meth:`potential`)."""
        return self.velocity(x), self.potential(x)

    # -- integration ----------------------------------------------------------
    def step(self, x, dt: float, method: str = "euler", *, monotone: bool = False) -> np.ndarray:
        """One step of explicit Euler (``x + dt·f(x)``) or classic RK4 from ``x`` ``[n]`` or ``[B, n]``.

        With ``monotone=True`` the step is halved, per state, until it decreases
        V (see :mod:`sdsef.runtime.stepping`): V(x_{k+1}) < V(x_k) at every
        step that moves. With obstacles, the step is halved until it ends outside
        every one (:func:`~sdsef.runtime.avoidance.avoiding_step`; a state inside one
        is refused, and ``monotone`` is not available).
        """
        x = as_states(x, self.n_dim)
        dt = positive_finite(dt, "dt")
        check_method(method)
        if self._obstacles is not None:
            _no_monotone(monotone)
            return avoiding_step(self._avoiding, self._obstacles, x, dt, method)
        if not monotone:
            return stepping.explicit_step(self.velocity, x, dt, method)
        return stepping.monotone_step(self.velocity, self.potential, x, dt, method, self.potential(x))[0]

    def rollout(
        self,
        x0,
        dt: float,
        steps: int | None = None,
        *,
        until_goal: float | None = None,
        max_steps: int = 100_000,
        method: str = "euler",
        monotone: bool = False,
    ) -> np.ndarray:
        """Integrate from ``x0`` and return the path.

        Args:
            x0: the start ``[n]`` (the path is ``[T + 1, n]``) or starts ``[B, n]``
                (the paths are ``[T + 1, B, n]``; a start that reached the goal
                radius stays where it entered it).
            dt: the time step, seconds.
            steps: the number of steps, an int in [0, 10**7]; None: as many as
                needed to reach the goal radius, at most ``max_steps``. The path,
                (steps + 1) × the starts' numbers, may hold at most 10**8 float64s
                (800 MB, :data:`~sdsef.runtime.checks.MAX_PATH_VALUES`): refused
                before anything is allocated.
            until_goal: stop (each start) once it is within this distance of the
                goal (data units); None: never stop early.
            method: ``"euler"`` or ``"rk4"``.
            monotone: halve steps that would not decrease V (see :meth:`step`),
                so that V decreases along the returned path; each start's step
                length then adapts (halved where needed, doubled back up to
                ``dt``), so the path's steps need not be ``dt`` apart in time.

        With obstacles, every state of the path is outside every obstacle (a step that
        would end inside one is halved until it does not, and covers less time); a start
        inside one is refused; moving obstacles move with each start's time.
        """
        x = as_states(x0, self.n_dim).copy()
        dt = positive_finite(dt, "dt")
        check_method(method)
        if steps is None and until_goal is None:
            raise ConfigError("rollout needs steps, until_goal, or both")
        n_steps = path_steps(steps, max_steps, x.size)
        radius = None if until_goal is None else positive_finite(until_goal, "until_goal")
        goal = self._field.model.target
        if self._obstacles is not None:
            _no_monotone(monotone)
            return avoiding_rollout(
                self._avoiding, self._obstacles, x, dt, n_steps, goal=goal, radius=radius, method=method
            )
        return stepping.rollout(
            self.velocity, self.potential, x, dt, n_steps, goal=goal, radius=radius, method=method, monotone=monotone
        )


def _no_monotone(monotone: bool) -> None:
    if monotone:
        raise ConfigError("monotone steps are not available with obstacles: the modulated field need not decrease V")
