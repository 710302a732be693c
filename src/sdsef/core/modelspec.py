"""What a model file may hold: one validator for every reader of ``.sdsef`` files.

:func:`model_spec` turns the ``(header, arrays)`` of
:func:`sdsef.core.modelfile.read_model_file` into a :class:`ModelSpec` whose every
field has been checked: JSON types (a bool is a JSON bool, a count a JSON
integer), the structure's sizes within the caps below, each array present with
exactly the shape the structure implies, every number finite, the
normalisation's scale positive. :func:`sdsef.model.io.load` (JAX), the numpy runtime,
``sdsef check`` and the C export all build from a ``ModelSpec``, so a file one
of them refuses is refused by all, with the same one-line
:class:`~sdsef.core.errors.ModelFileError`.

A **pose model** (position and orientation, docs/design/pose.md) is a 6-D model whose
header also holds a ``pose`` record (:func:`pose_record`)::

    "pose": {"chart": "asinh_gibbs", "goal_quaternion": [w, x, y, z], "quaternion_order": "wxyz"}

the field living on the chart the record names (:data:`POSE_CHARTS`, from
:data:`sdsef.core.charts.CHARTS`), z = (p, r), r the stretched Gibbs vector of q*⁻¹ ⊗ q with q* the goal
quaternion (always stored w, x, y, z: ``quaternion_order`` records the order of
the data it was fitted on, for reference). A file without the record is a plain
policy, as every file written before pose skills existed.

Caps (a file that declares more is refused before anything is allocated for it):
dimension ``n ≤ MAX_DIM``, layers ``K ≤ MAX_LAYERS``, features per layer
``m ≤ MAX_FEATURES``, ``MAX_PARAMETERS`` numbers in all, each within
``±MAX_MAGNITUDE``; in the ``data`` record the box within ``±MAX_MAGNITUDE``, the
time step (``data.dt``, ``source.dt``) in ``MIN_DT``..``MAX_DT`` seconds, the longest
demo at most ``MAX_RECORDED_SAMPLES`` samples. Real models are far
inside them (LASA: n = 2, K = 10, m = 200, 8,807 numbers, dt 0.01–0.03 s, 1,000 samples). What a
command may *spend* on a model is capped where it is spent (``sdsef.model.rollouts``,
``sdsef.analysis.certificate``), not here. This module needs numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sdsef.core.charts import ASINH_GIBBS, CHARTS, IDENTITY, POSE_NAMES, Chart
from sdsef.core.errors import ModelFileError
from sdsef.core.potentials import POTENTIALS, get_potential
from sdsef.core.rotations import QUAT_ORDERS

__all__ = [
    "GOAL_ORIENTATION_TOLERANCE",
    "MAX_COMPILED_LAYERS",
    "MAX_COMPILED_NUMBERS",
    "MAX_DIM",
    "MAX_DT",
    "MAX_FEATURES",
    "MAX_LAYERS",
    "MAX_MAGNITUDE",
    "MAX_PARAMETERS",
    "MAX_RECORDED_SAMPLES",
    "MIN_DT",
    "POSE_CHARTS",
    "POSE_KEYS",
    "POTENTIALS",
    "UNIT_QUATERNION_TOLERANCE",
    "LayerSpec",
    "ModelSpec",
    "SpeedSpec",
    "compile_limit_problem",
    "data_record",
    "model_spec",
    "pose_record",
    "source_record",
]

MAX_DIM = 64
MAX_LAYERS = 256
MAX_FEATURES = 4096
#: The most coupling layers sdsef compiles (JAX unrolls the flow: a fit, a check, an evaluation);
#: a file may hold up to MAX_LAYERS, which the numpy runtime and the C export evaluate as they are.
#: Measured (2-core CPU, n = 2, m = 8, ``sdsef check --starts 10 --far 0`` under ``ulimit -v 3000000``): K = 32 peaked at 0.85 GB RSS,
#: K = 64 at 1.36 GB and passed; K = 128 (1.8 GB RSS, after 4 min) and K = 256 (after 1 min)
#: aborted in XLA's compiler (std::bad_alloc, exit 134). Fitted models use K = 10 (the default).
MAX_COMPILED_LAYERS = 64
#: The most numbers (weights, frequencies, phases) a model sdsef compiles may hold: XLA's program
#: grows with them. Measured (2-core CPU, ``ulimit -v 3000000``): n = 4, K = 64, m = 4096 (1.86e6
#: numbers) evaluated at 0.55 GB and checked at 1.1 GB RSS; n = 64, K = 64, m = 4096 (2.5e7) ran out
#: of the 3 GB in XLA after 3.5 minutes. Default fits hold 8,807 (LASA) to 21,619 (pose) numbers.
MAX_COMPILED_NUMBERS = 2_000_000
MAX_PARAMETERS = 10**8
#: Largest magnitude of any number in the arrays: a fitted model's are O(1)–O(10³) (data far
#: from the origin, tiny units); beyond this, sums of features overflow before they mean anything.
MAX_MAGNITUDE = 1e12
#: Longest demonstration a model's ``data`` record may declare: the data readers' own cap on samples
#: per demo (``sdsef.data.assemble.MAX_SAMPLES``, 1,000,000), so that every file ``fit`` writes loads.
#: Real recordings are far inside it (30 s at 1 kHz is 30,000); how much of it ``sdsef check``
#: integrates is capped separately (``sdsef.analysis.certificate.MAX_HORIZON_STEPS``): what a file may
#: record is not what a check may spend.
MAX_RECORDED_SAMPLES = 10**6
#: The time step a ``data`` or ``source`` record may declare, seconds: 1 µs (a 1 MHz stream, beyond
#: any robot's sensing or control rate: 1–10 kHz) to 10 s (a sample every 10 s does not resolve a
#: motion). Outside it the number is a unit mistake or a hostile file: dt = 1e-300 made every
#: certificate step a no-op, so each start ran its whole horizon; dt = 1e300 overflows h·f.
MIN_DT = 1e-6
MAX_DT = 10.0
#: The charts a pose model's field may live in (its ``pose.chart``): the pose charts of the registry.
POSE_CHARTS = POSE_NAMES
#: The keys of a ``pose`` record, all required; any other is refused.
POSE_KEYS = ("chart", "goal_quaternion", "quaternion_order")
#: How far from 1 the norm of a stored goal quaternion may be (sdsef writes it normalised in float64).
UNIT_QUATERNION_TOLERANCE = 1e-9
#: The largest ‖g‖ of a chart policy's goal that a pose policy moves onto g = 0 (larger ones are refused).
GOAL_ORIENTATION_TOLERANCE = 1e-6


@dataclass(frozen=True)
class LayerSpec:
    """One coupling layer: z_b ← z_b ⊙ exp(W_s φ(z_a)) + W_t φ(z_a), φ(u) = √(2/m) cos(A u + b)."""

    split: int
    flip: bool
    frequencies: np.ndarray  # A [m, d]
    phases: np.ndarray  # b [m]
    scale_weights: np.ndarray  # W_s [n_b, m]
    shift_weights: np.ndarray  # W_t [n_b, m]


@dataclass(frozen=True)
class SpeedSpec:
    """The speed factor α(x_n) = exp(w·φ(x_n) + c)."""

    frequencies: np.ndarray  # [m, n]
    phases: np.ndarray  # [m]
    weights: np.ndarray  # [m]
    bias: float


@dataclass(frozen=True)
class ModelSpec:
    """A validated model: structure and float64 arrays, in the file's own terms."""

    n_dim: int
    potential: str
    epsilon: float
    layers: tuple[LayerSpec, ...]
    speed: SpeedSpec | None
    goal: np.ndarray
    goal_normalized: np.ndarray
    scale: np.ndarray
    data: dict | None = None  # the training data's box, step and longest demo (:func:`data_record`)
    source: dict | None = None  # where the training data came from (:func:`source_record`)
    pose: dict | None = None  # a pose model's chart and goal orientation (:func:`pose_record`); None: a plain policy

    @property
    def chart(self) -> Chart:
        """The chart the field lives on (:mod:`sdsef.core.charts`): the ``pose`` record's, else the identity."""
        return IDENTITY if self.pose is None else CHARTS[self.pose["chart"]]

    @property
    def n_parameters(self) -> int:
        sizes = [a.size for L in self.layers for a in (L.frequencies, L.phases, L.scale_weights, L.shift_weights)]
        if self.speed is not None:
            sizes += [self.speed.frequencies.size, self.speed.phases.size, self.speed.weights.size, 1]
        return sum(sizes) + 3 * self.n_dim


# -- JSON fields ----------------------------------------------------------------


def _int(value, what: str, lo: int, hi: int, where: str) -> int:
    # bool is an int in Python; in a model file it is not a count.
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelFileError(f"{where}: {what} must be an integer, got {_show(value)}")
    if not lo <= value <= hi:
        raise ModelFileError(f"{where}: {what} must be in {lo}..{hi}, got {_show(value)}")
    return value


def _bool(value, what: str, where: str) -> bool:
    if not isinstance(value, bool):
        raise ModelFileError(f"{where}: {what} must be true or false, got {_show(value)}")
    return value


def _number(value, what: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelFileError(f"{where}: {what} must be a number, got {_show(value)}")
    try:
        v = float(value)
    except OverflowError:  # an integer beyond the float range
        raise ModelFileError(f"{where}: {what} must be a finite number, got {_show(value)}") from None
    if not math.isfinite(v):
        raise ModelFileError(f"{where}: {what} must be a finite number, got {_show(value)}")
    return v


def _dict(value, what: str, where: str) -> dict:
    if not isinstance(value, dict):
        raise ModelFileError(f"{where}: {what} must be a JSON object, got {type(value).__name__}")
    return value


def _field(record: dict, key: str, what: str, where: str):
    if key not in record:
        raise ModelFileError(f"{where}: {what} lacks {key!r}")
    return record[key]


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# -- arrays ---------------------------------------------------------------------


def _array(arrays: dict, name: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    if name not in arrays:
        raise ModelFileError(f"{where}: model lacks array {name!r}")
    a = arrays[name]
    if not isinstance(a, np.ndarray) or a.dtype.kind not in "iuf":
        raise ModelFileError(f"{where}: array {name!r} does not hold real numbers")
    if a.shape != shape:
        raise ModelFileError(f"{where}: array {name!r} has shape {a.shape}, expected {shape}")
    a = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ModelFileError(f"{where}: array {name!r} holds non-finite values")
    if np.abs(a).max(initial=0.0) > MAX_MAGNITUDE:
        raise ModelFileError(f"{where}: array {name!r} holds values beyond ±{MAX_MAGNITUDE:g}")
    return a


def _features(arrays: dict, prefix: str, n_in: int, where: str) -> tuple[np.ndarray, np.ndarray, int]:
    """A feature basis' ``(frequencies [m, n_in], phases [m], m)``, m read off the phases."""
    name = f"{prefix}.phases"
    if name not in arrays:
        raise ModelFileError(f"{where}: model lacks array {name!r}")
    shape = np.shape(arrays[name])
    if len(shape) != 1:
        raise ModelFileError(f"{where}: array {name!r} has shape {tuple(shape)}, expected (m,)")
    m = _int(int(shape[0]), f"{prefix}: the number of features", 1, MAX_FEATURES, where)
    return _array(arrays, f"{prefix}.frequencies", (m, n_in), where), _array(arrays, name, (m,), where), m


# -- the model ------------------------------------------------------------------


def model_spec(header: dict, arrays: dict, where: str = "model") -> ModelSpec:
    """Check a model file's content and return it as a :class:`ModelSpec`.

    ``where`` (the file's path) starts every message. Raises
    :class:`~sdsef.core.errors.ModelFileError` naming the first problem found.
    """
    where = str(where)
    model = _dict(_field(_dict(header, "the header", where), "model", "the header", where), "'model'", where)
    n = _int(_field(model, "n_dim", "'model'", where), "n_dim", 2, MAX_DIM, where)
    potential = _field(model, "potential", "'model'", where)
    if not isinstance(potential, str) or potential not in POTENTIALS:
        raise ModelFileError(f"{where}: unknown potential {_show(potential)}; this sdsef knows {', '.join(POTENTIALS)}")
    epsilon = _number(_field(model, "epsilon", "'model'", where), "epsilon", where)
    if abs(epsilon) > MAX_MAGNITUDE:
        raise ModelFileError(f"{where}: epsilon must be at most {MAX_MAGNITUDE:g}, got {epsilon:g}")
    if get_potential(potential).uses_epsilon and not epsilon > 0:
        raise ModelFileError(f"{where}: the {potential} potential needs epsilon > 0, got {epsilon}")
    if epsilon < 0:
        raise ModelFileError(f"{where}: epsilon must be >= 0, got {epsilon}")
    layer_records = _field(model, "layers", "'model'", where)
    if not isinstance(layer_records, list):
        raise ModelFileError(f"{where}: 'layers' must be a list")
    _int(len(layer_records), "the number of layers", 1, MAX_LAYERS, where)
    has_speed = _bool(_field(model, "speed", "'model'", where), "'speed'", where)

    _check_parameter_count(arrays, where)
    expected = {"goal", "goal_normalized", "scale"}
    layers = []
    for k, record in enumerate(layer_records):
        record = _dict(record, f"layer {k}", where)
        split = _int(_field(record, "split", f"layer {k}", where), f"layer {k}: split", 1, n - 1, where)
        flip = _bool(_field(record, "flip", f"layer {k}", where), f"layer {k}: flip", where)
        d = n - split if flip else split
        prefix = f"layer{k}"
        A, b, m = _features(arrays, prefix, d, where)
        layers.append(LayerSpec(
            split, flip, A, b,
            _array(arrays, f"{prefix}.scale_weights", (n - d, m), where),
            _array(arrays, f"{prefix}.shift_weights", (n - d, m), where),
        ))  # fmt: skip
        expected |= {f"{prefix}.{part}" for part in ("frequencies", "phases", "scale_weights", "shift_weights")}
    speed = None
    if has_speed:
        A, b, m = _features(arrays, "speed", n, where)
        weights = _array(arrays, "speed.weights", (m,), where)
        bias = float(_array(arrays, "speed.bias", (), where))
        speed = SpeedSpec(A, b, weights, bias)
        expected |= {"speed.frequencies", "speed.phases", "speed.weights", "speed.bias"}
    unexpected = sorted(set(arrays) - expected)
    if unexpected:
        raise ModelFileError(
            f"{where}: model file holds arrays its structure does not use: {', '.join(map(repr, unexpected[:3]))}"
        )
    scale = _array(arrays, "scale", (n,), where)
    if not np.all(scale > 0):
        raise ModelFileError(f"{where}: array 'scale' must be > 0 in every entry")
    goal = _array(arrays, "goal", (n,), where)
    return ModelSpec(
        n_dim=n,
        potential=potential,
        epsilon=epsilon,
        layers=tuple(layers),
        speed=speed,
        goal=goal,
        goal_normalized=_array(arrays, "goal_normalized", (n,), where),
        scale=scale,
        # The other records are checked here too, so that every reader refuses the same files.
        data=data_record(header, n, where),
        source=source_record(header, where),
        pose=pose_record(header, n, goal, where),
    )


def compile_limit_problem(n_layers: int, n_numbers: int) -> str | None:
    """Why sdsef cannot compile a model of ``n_layers`` layers holding ``n_numbers`` numbers, or None.

    The JAX model (fits, ``sdsef.load``, check, evaluate, plot) unrolls the flow: its
    program grows with both (:data:`MAX_COMPILED_LAYERS`, :data:`MAX_COMPILED_NUMBERS`).
    The numpy runtime and the C export evaluate any file within the caps above.
    """
    if n_layers <= MAX_COMPILED_LAYERS and n_numbers <= MAX_COMPILED_NUMBERS:
        return None
    return (
        f"the model has {n_layers} layers and {n_numbers:,} numbers; sdsef compiles models of at most "
        f"{MAX_COMPILED_LAYERS} layers and {MAX_COMPILED_NUMBERS:,} numbers"
    )


def _check_parameter_count(arrays: dict, where: str) -> None:
    total = sum(math.prod(np.shape(a)) for a in arrays.values())
    if total > MAX_PARAMETERS:
        raise ModelFileError(f"{where}: model holds {total} numbers, more than this sdsef loads ({MAX_PARAMETERS})")


# -- the other header records -----------------------------------------------------


def data_record(header: dict, n_dim: int, where: str) -> dict | None:
    """The header's ``data`` record (box, time step, longest demo), checked; None if absent.

    The box ``lo``/``hi`` holds ``n_dim`` finite numbers each within ±:data:`MAX_MAGNITUDE`, lo ≤ hi
    in every axis and lo < hi in at least one (the certificate's goal radius and step cap are
    fractions of the largest range: a point box gives none); ``dt`` in
    [:data:`MIN_DT`, :data:`MAX_DT`]; ``max_length`` an integer in 2..:data:`MAX_RECORDED_SAMPLES`.
    A bad record is a load error (exit 2 from the CLI), never a failed certificate.
    """
    data = header.get("data")
    if data is None:
        return None
    data = _dict(data, "'data'", where)
    lo, hi = (_vector(_field(data, key, "'data'", where), f"data.{key}", n_dim, where) for key in ("lo", "hi"))
    if not all(a <= b for a, b in zip(lo, hi)):
        raise ModelFileError(f"{where}: 'data' box has lo > hi")
    if not any(a < b for a, b in zip(lo, hi)):
        raise ModelFileError(f"{where}: 'data' box is a single point (lo = hi in every axis)")
    dt = _time_step(_field(data, "dt", "'data'", where), "data.dt", where)
    length = _int(_field(data, "max_length", "'data'", where), "data.max_length", 2, MAX_RECORDED_SAMPLES, where)
    return {"lo": lo, "hi": hi, "dt": dt, "max_length": length}


def _vector(value, what: str, n: int, where: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise ModelFileError(f"{where}: {what} must be a list of {n} numbers")
    values = [_number(v, what, where) for v in value]
    if any(abs(v) > MAX_MAGNITUDE for v in values):
        raise ModelFileError(f"{where}: {what} holds values beyond ±{MAX_MAGNITUDE:g}")
    return values


def _time_step(value, what: str, where: str) -> float:
    dt = _number(value, what, where)
    if not MIN_DT <= dt <= MAX_DT:
        raise ModelFileError(f"{where}: {what} must be in {MIN_DT:g}..{MAX_DT:g} seconds, got {dt:g}")
    return dt


def source_record(header: dict, where: str) -> dict | None:
    """The header's ``source`` record (data spec, dt, columns), checked; None if absent or empty."""
    source = header.get("source")
    if source is None:
        return None
    source = _dict(source, "'source'", where)
    spec = source.get("spec")
    if spec is None:
        return None
    if not isinstance(spec, str) or not spec or len(spec) > 4096 or "\0" in spec:
        raise ModelFileError(f"{where}: 'source.spec' must be a data path or lasa:NAME, got {_show(spec)}")
    dt = source.get("dt")
    if dt is not None:
        dt = _time_step(dt, "source.dt", where)
    columns = source.get("columns")
    if columns is not None and (not isinstance(columns, str) or len(columns) > 256):
        raise ModelFileError(f"{where}: 'source.columns' must be a string like 0:3, got {_show(columns)}")
    return {"spec": spec, "dt": dt, "columns": columns}


def pose_record(header: dict, n_dim: int, goal: np.ndarray, where: str) -> dict | None:
    """The header's ``pose`` record, checked; None if absent (a plain policy).

    Every key of :data:`POSE_KEYS` is required and no other is allowed; ``chart`` is one of
    :data:`POSE_CHARTS`, ``goal_quaternion`` a list of four numbers (w, x, y, z) whose norm is
    within :data:`UNIT_QUATERNION_TOLERANCE` of 1, ``quaternion_order`` ``"wxyz"`` or ``"xyzw"``.
    The model must be 6-D (z = (p, g)) and its goal's orientation part exactly zero: g = 0 *is*
    the goal orientation, so a goal elsewhere would make the attractor a different rotation
    than the one recorded. Every reader uses the quaternion as stored (sdsef writes it
    normalised in float64, within ~1e-16 of unit norm; a norm 1e-9 off would scale ω by 2e-9),
    so that a save/load round trip gives the file back byte for byte.
    """
    pose = header.get("pose")
    if pose is None:
        return None
    pose = _dict(pose, "'pose'", where)
    unknown = sorted(set(pose) - set(POSE_KEYS), key=str)
    if unknown:
        raise ModelFileError(
            f"{where}: 'pose' holds unknown key {_show(unknown[0])}; a pose record has {', '.join(POSE_KEYS)}"
        )
    chart = _field(pose, "chart", "'pose'", where)
    if chart == "gibbs":  # the development chart before the stretch (docs/design/pose.md): another field
        raise ModelFileError(
            f"{where}: the pose chart 'gibbs' of an earlier development version of sdsef is no longer read "
            f"(the field now lives on {ASINH_GIBBS.name}); refit the skill"
        )
    if not isinstance(chart, str) or chart not in POSE_CHARTS:
        raise ModelFileError(f"{where}: unknown pose chart {_show(chart)}; this sdsef knows {', '.join(POSE_CHARTS)}")
    if n_dim != CHARTS[chart].field_dim:
        raise ModelFileError(
            f"{where}: a pose model has n_dim {CHARTS[chart].field_dim} (position and stretched Gibbs vector), "
            f"got {n_dim}"
        )
    q = _vector(_field(pose, "goal_quaternion", "'pose'", where), "pose.goal_quaternion", 4, where)
    norm = math.sqrt(math.fsum(v * v for v in q))
    if not abs(norm - 1.0) <= UNIT_QUATERNION_TOLERANCE:
        raise ModelFileError(
            f"{where}: pose.goal_quaternion must be a unit quaternion (norm within "
            f"{UNIT_QUATERNION_TOLERANCE:g} of 1), got norm {norm:.12g}"
        )
    order = _field(pose, "quaternion_order", "'pose'", where)
    if not isinstance(order, str) or order not in QUAT_ORDERS:
        raise ModelFileError(
            f"{where}: pose.quaternion_order must be one of {', '.join(QUAT_ORDERS)}, got {_show(order)}"
        )
    if np.any(goal[3:6] != 0.0):
        raise ModelFileError(
            f"{where}: a pose model's goal must have orientation part g = 0 (the goal orientation is "
            f"pose.goal_quaternion), got {goal[3:6].tolist()}"
        )
    return {"chart": chart, "goal_quaternion": q, "quaternion_order": order}
