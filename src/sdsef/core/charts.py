"""Charts: where a skill's field lives, each defined once for JAX, numpy and C.

A skill's field ż = f(z) is an SDS-EF field on R^d, globally asymptotically stable there for
any weights (Rana et al. 2020, Thm. 1). A **chart** says what z is for the robot's state:

- ``identity``: plain position skills; z = x ∈ R^n, the state is the field's state, the
  velocity is ż itself. A model file without a ``pose`` record, a plain
  :class:`~sdsef.data.Demonstrations`, a :class:`~sdsef.model.policy.Policy`, a
  :class:`~sdsef.runtime.RuntimePolicy`.
- ``asinh_gibbs``: pose skills; a pose (p, q) ∈ R³ × SO(3), read from 7 data columns
  (x, y, z and a unit quaternion), is z = (p, r) ∈ R⁶, r = asinh(‖g‖) g/‖g‖ the stretched
  Gibbs vector g of q*⁻¹ ⊗ q (:mod:`sdsef.core.posechart` has the formulas, the proof that
  z ↦ (p, q) is a diffeomorphism onto R³ × (SO(3) minus the rotations by π from q*), and why the
  stretch). Stability on R⁶ then makes every pose with θ < π converge to (p*, q*). The model
  file records it as ``"pose": {"chart": "asinh_gibbs", ...}``.

A :class:`Chart` record holds everything that differs between charts: its name in a model file,
the data columns it reads and the field's dimension, the xp formulas (numpy or JAX arrays with
leading batch axes), and the *names* of its one-state numpy form (functions of
:mod:`sdsef.runtime.posemath`, on Python floats, term for term as the xp formulas) and of its C
emitter (:data:`sdsef.export_c.pose.EMITTERS`). Names, not functions: this module sits on floor 0
and imports neither the runtime nor the C export; each of those resolves the names in one place
and a test checks that every name resolves.

Two **kinds** of chart share the code above them: ``"position"`` (the state is z) and ``"pose"``
(the state is (p, q), the answer (v, ω)). Every place that treats the kinds differently (loading,
saving, training, evaluating, certifying, plotting, exporting) looks the kind up in a small table
keyed by :attr:`Chart.kind`, through :func:`chart_of`, instead of asking for a class.

**A new chart is one record here plus its tests** (and, for a pose chart, its one-state functions
and C emitter under the names the record gives): the model-file reader learns its name from
:data:`CHARTS` (:data:`sdsef.core.modelspec.POSE_CHARTS`), and the pose classes take their
formulas from their ``chart``. A new *kind* also needs an entry in each kind table (a test lists them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

from sdsef.core import posechart
from sdsef.core.errors import ConfigError

__all__ = [
    "ASINH_GIBBS",
    "CHARTS",
    "IDENTITY",
    "KINDS",
    "POSE_NAMES",
    "Chart",
    "OneState",
    "PoseFormulas",
    "chart_of",
    "get_chart",
    "pose_formulas",
]

#: The kinds of chart: the state is the field's (``position``), or a pose (p, q) (``pose``).
KINDS = ("position", "pose")


class PoseFormulas(NamedTuple):
    """A pose chart's xp formulas (numpy or JAX arrays, leading batch axes; :mod:`sdsef.core.posechart`)."""

    to_chart: Callable[..., Any]  # (p [..., 3], q [..., 4], q* [4], xp=) -> z [..., 6]
    from_chart: Callable[..., Any]  # (z, q*, xp=) -> (p, q), q on the goal's hemisphere
    pose_velocity: Callable[..., Any]  # (z, ż, q*, xp=) -> (v, ω), ω world-frame (q̇ = ½ ω ⊗ q)
    angle_of_chart: Callable[..., Any]  # (r [..., 3], xp=) -> θ [...], the angle from q*
    radius_of_angle: Callable[..., Any]  # (θ, xp=) -> ‖r‖ of a rotation by θ from q*


class OneState(NamedTuple):
    """Names of a pose chart's one-state functions in :mod:`sdsef.runtime.posemath` (Python floats)."""

    to_chart: str  # (p [3], q [4], goal Quat) -> z [6], as the record's to_chart
    pose_velocity: str  # (r [3], ṙ [3], goal Quat) -> ω [3], world frame, as the record's pose_velocity


@dataclass(frozen=True, slots=True, repr=False)
class Chart:
    """Where a skill's field lives: z = identity(x), or z = (p, r) of a pose (p, q).

    Attributes:
        name: the name a model file records (``pose.chart``); ``identity`` is never written:
            a file without a ``pose`` record is on the identity chart.
        kind: ``"position"`` or ``"pose"`` (:data:`KINDS`).
        columns: the data columns a sample has (7 for a pose: x, y, z, quaternion); None: any n.
        field_dim: the dimension of the field (6 for a pose chart); None: the data's n.
        formulas: a pose chart's xp formulas (:class:`PoseFormulas`; :func:`pose_formulas`),
            None for the identity (z is the state).
        one_state: the names of the numpy one-state form (:class:`OneState`), or None.
        c_emitter: the key of its C functions in :data:`sdsef.export_c.pose.EMITTERS`, or None.
    """

    name: str
    kind: str
    columns: int | None = None
    field_dim: int | None = None
    formulas: PoseFormulas | None = None
    one_state: OneState | None = None
    c_emitter: str | None = None

    def __repr__(self) -> str:
        return f"Chart({self.name!r})"


IDENTITY = Chart(name="identity", kind="position")
ASINH_GIBBS = Chart(
    name=posechart.CHART,
    kind="pose",
    columns=7,
    field_dim=6,
    formulas=PoseFormulas(
        to_chart=posechart.to_chart,
        from_chart=posechart.from_chart,
        pose_velocity=posechart.pose_velocity,
        angle_of_chart=posechart.angle_of_chart,
        radius_of_angle=posechart.chart_radius_of_angle,
    ),
    one_state=OneState(to_chart="chart_one", pose_velocity="omega_one"),
    c_emitter="pose_functions",
)
#: Every chart, by the name a model file records.
CHARTS: dict[str, Chart] = {c.name: c for c in (IDENTITY, ASINH_GIBBS)}
#: The names of the pose charts (those a ``pose`` record may name).
POSE_NAMES = tuple(name for name, chart in CHARTS.items() if chart.kind == "pose")


def get_chart(name: str) -> Chart:
    """The chart called ``name``; ValueError naming the choices for any other."""
    try:
        return CHARTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown chart {name!r}; choose one of {', '.join(CHARTS)}") from None


def chart_of(thing: object) -> Chart:
    """The chart of a policy or a demonstration set: its ``chart`` attribute, :data:`IDENTITY` if it has none.

    The one question every kind table asks (``TABLE[chart_of(policy).kind]``): the pose classes
    (:class:`~sdsef.model.pose.PosePolicy`, :class:`~sdsef.runtime.RuntimePosePolicy`,
    :class:`~sdsef.data.pose.PoseDemonstrations`) carry their chart, and the plain ones, which
    predate charts, are on the identity.
    """
    chart = getattr(thing, "chart", IDENTITY)
    if not isinstance(chart, Chart):
        raise TypeError(f"{type(thing).__name__}.chart is {type(chart).__name__}, not a Chart")
    return chart


def pose_formulas(chart: object) -> PoseFormulas:
    """The xp formulas of a pose chart; ConfigError for anything else (the identity has none)."""
    if not isinstance(chart, Chart) or chart.kind != "pose" or chart.formulas is None:
        raise ConfigError(f"expected a pose chart of sdsef.core.charts ({', '.join(POSE_NAMES)}), got {chart!r}")
    return chart.formulas
