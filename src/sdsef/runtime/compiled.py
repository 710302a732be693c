"""The compiled model: everything a runtime policy evaluates, built once from a :class:`~sdsef.core.modelspec.ModelSpec`.

Everything that does not depend on the state is computed here: the layers
(:class:`~sdsef.runtime.coupling.RuntimeCoupling`, each with the matrices of both code
paths) and the speed (:class:`~sdsef.runtime.speed.RuntimeSpeed`), their Chebyshev
tables (over the region a sample of the normalised 3× box visits), and the latent goal
ψ(x*_n). The result, a :class:`CompiledModel`, is immutable and public: the runtime
evaluates it, and :mod:`sdsef.export_c` writes it out as C.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from sdsef.core.errors import ModelFileError, positive_finite
from sdsef.core.modelspec import ModelSpec
from sdsef.core.potentials import Potential, get_potential
from sdsef.runtime.checks import as_point
from sdsef.runtime.coupling import RuntimeCoupling
from sdsef.runtime.numerics import frozen
from sdsef.runtime.speed import RuntimeSpeed
from sdsef.runtime.sweeps import forward_one

_log = logging.getLogger(__name__)

__all__ = [
    "MAX_RUNTIME_BYTES",
    "MAX_TABLE_FEATURES",
    "TABLE_BOX",
    "TABLE_MARGIN",
    "CompiledModel",
    "affordable_tables",
    "check_runtime_size",
    "compile_model",
]

# What the arrays arranged for evaluation may take in all (a file's own arrays are
# capped by sdsef.core.modelspec; the single-state path keeps d-fold copies of them).
MAX_RUNTIME_BYTES = 1 << 30
#: The most conditioner features the runtime tabulates (layers of <= 2 inputs, and a 2-D speed): 32x
#: a default fit's 2,000 (K = 10, m = 200). Beyond it a model is evaluated exactly (affordable_tables).
MAX_TABLE_FEATURES = 1 << 16
# Tables cover what the normalised box [−TABLE_BOX, TABLE_BOX]^n (the data span
# [−0.5, 0.5]^n three times over) maps to, widened by TABLE_MARGIN of each range.
TABLE_BOX = 1.5
TABLE_MARGIN = 0.25
_TABLE_SAMPLES = 2048
_TABLE_CHUNK = 256


@dataclass(frozen=True, slots=True)
class CompiledModel:
    """What a :class:`~sdsef.runtime.RuntimePolicy` evaluates, arranged for evaluation (read by :mod:`sdsef.export_c`).

    The field is f(x) = −k · α(x_n) · J_ψ(x_n)⁻¹ ∇Φ(ψ(x_n) − latent_goal) / scale
    with x_n = (x − anchor) · scale + goal_normalized and its zero at ``target``.
    """

    n_dim: int
    potential: Potential
    eps2: float  # ε² of the soft-l2 potential
    layers: tuple[RuntimeCoupling, ...]
    speed: RuntimeSpeed | None
    scale: np.ndarray
    anchor: np.ndarray  # the goal the normalisation is written relative to
    goal_normalized: np.ndarray
    target: np.ndarray  # the attractor (differs from anchor only after with_goal(preserve="field"))
    latent_goal: np.ndarray
    speed_factor: float
    max_speed: float | None


def check_runtime_size(spec: ModelSpec, where: str) -> None:
    """Refuse, before building anything, a model whose evaluation arrays would exceed MAX_RUNTIME_BYTES."""
    n, total = spec.n_dim, 0
    for L in spec.layers:
        m, d = L.phases.shape[0], L.frequencies.shape[1]
        nb = n - d
        # A, Aᵀ, angle matrix, weights ×2, contracted ×2, block
        total += m * (2 * d + 2 * (d + 1) + 2 * 2 * nb + 2 * 2 * nb * d + 2 * (2 * nb + 2 * nb * d))
    nbytes = 8 * total
    if nbytes > MAX_RUNTIME_BYTES:
        raise ModelFileError(
            f"{where}: evaluating this model would take {nbytes / 2**30:.1f} GiB "
            f"(the runtime's limit is {MAX_RUNTIME_BYTES / 2**30:.0f} GiB)"
        )


def affordable_tables(spec: ModelSpec, where: str) -> bool:
    """Whether the runtime tabulates ``spec``: at most MAX_TABLE_FEATURES features in conditioners of <= 2 inputs.

    Tables are an optimisation. Building them for a K = 256, m = 4096 file took
    83 s, for a model no fit makes; exact evaluation gives the same field (to
    ~1e-11) at once, only slower per query, so such a model is evaluated exactly,
    with a warning.
    """
    n = spec.n_dim
    tabulated = sum(L.phases.shape[0] for L in spec.layers if L.frequencies.shape[1] <= 2)
    if spec.speed is not None and n == 2:
        tabulated += spec.speed.phases.shape[0]
    if tabulated <= MAX_TABLE_FEATURES:
        return True
    _log.warning(
        "%s: %d features to tabulate, over the runtime's %d: the model is evaluated exactly (no tables)",
        where,
        tabulated,
        MAX_TABLE_FEATURES,
    )
    return False


def compile_model(
    spec: ModelSpec,
    *,
    goal=None,
    speed_factor: float = 1.0,
    max_speed: float | None = None,
    tables: bool = True,
    where: str = "model",
) -> CompiledModel:
    """The model of ``spec`` arranged for evaluation, with its goal, speed factor and limit.

    ``goal`` (data units; None: the file's) anchors the normalisation and is the
    attractor. Raises ModelFileError for a model too large to evaluate or whose
    flow overflows (on the tables' sample, or at its goal), ValueError for a bad
    goal and ConfigError for a bad factor or limit.
    """
    n = spec.n_dim
    check_runtime_size(spec, where)
    layers = [RuntimeCoupling.compile(n, L) for L in spec.layers]
    speed = None if spec.speed is None else RuntimeSpeed.compile(spec.speed)
    if tables:
        layers, speed = _with_tables(layers, speed, n, where)
    goal = spec.goal if goal is None else as_point(goal, "goal", n)
    k = positive_finite(speed_factor, "speed factor")
    limit = None if max_speed is None else positive_finite(max_speed, "max_speed")
    try:
        latent = forward_one(layers, spec.goal_normalized.tolist())[0]
    except OverflowError:  # math.exp of a huge scale term
        latent = [math.inf]
    if not all(map(math.isfinite, latent)):
        raise ModelFileError(f"{where}: the model's flow overflows at its own goal (its weights are too large)")
    goal = frozen(goal)
    return CompiledModel(
        n_dim=n,
        potential=get_potential(spec.potential),
        eps2=spec.epsilon * spec.epsilon,
        layers=tuple(layers),
        speed=speed,
        scale=frozen(spec.scale),
        anchor=goal,
        goal_normalized=frozen(spec.goal_normalized),
        target=goal,
        latent_goal=frozen(latent),
        speed_factor=k,
        max_speed=limit,
    )


def _widened(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pad = TABLE_MARGIN * (hi - lo) + 1e-9
    return lo - pad, hi + pad


def _with_tables(
    layers: list[RuntimeCoupling], speed: RuntimeSpeed | None, n: int, where: str
) -> tuple[list[RuntimeCoupling], RuntimeSpeed | None]:
    """The layers with a table for every conditioner of ≤ 2 inputs (and a 2-D speed), over the region a sample visits.

    The sample, uniform in the normalised 3× box, is pushed through the layers
    one by one (through the tables just built, which is cheap), so that each
    table spans the inputs its layer actually receives, widened by TABLE_MARGIN.
    A model whose flow overflows on that sample is refused: no table (or field)
    could be finite there.
    """
    rng = np.random.default_rng(0)
    Z = rng.uniform(-TABLE_BOX, TABLE_BOX, (_TABLE_SAMPLES, n))
    if speed is not None and n == 2:
        speed = speed.with_table(*_widened(Z.min(axis=0), Z.max(axis=0)))
    out = []
    for L in layers:
        if L.n_cond <= 2:
            Za = Z[:, L.a0 : L.a1]
            L = L.with_table(*_widened(Za.min(axis=0), Za.max(axis=0)))
        out.append(L)
        # In chunks, so that a wide layer's Jacobian terms stay a few MB whatever n is.
        with np.errstate(over="ignore", invalid="ignore"):
            Z = np.concatenate([L.forward_batch(Z[i : i + _TABLE_CHUNK])[0] for i in range(0, len(Z), _TABLE_CHUNK)])
        if not np.all(np.isfinite(Z)):
            raise ModelFileError(
                f"{where}: the model's flow overflows within 3x its data box (layer {len(out) - 1}; "
                "its weights are too large)"
            )
    return out, speed
