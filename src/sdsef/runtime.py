"""Numpy-only inference: run a saved policy on a robot without JAX.

    >>> import sdsef.runtime
    >>> policy = sdsef.runtime.load("angle.sdsef")
    >>> xdot = policy.velocity([x, y])               # data units per second
    >>> path = policy.rollout([x, y], dt=0.01, until_goal=0.5)
    >>> fast = policy.with_goal(new_goal).with_speed(2.0).with_max_speed(40.0)

The field is the one :class:`sdsef.model.policy.Policy` computes,

    ẋ = f(x) = −k · α(x_n) · J_ψ(x_n)⁻¹ ∇Φ(ψ(x_n) − ψ(x*_n)) / scale,

evaluated in float64 with everything that does not depend on x computed once at
load time: the latent goal ψ(x*_n), the feature amplitude √(2/m) folded into the
weights, and per layer the matrices arranged for the two code paths below.
Importing this module imports numpy, :mod:`sdsef.modelfile` and
:mod:`sdsef.errors` only.

Where a layer's conditioner u ↦ (s(u), t(u)) has one or two inputs (every
layer of a 2-D model, every layer of a 3-D one) and for the speed of a 2-D
model, the m-feature sums are evaluated from piecewise Chebyshev tables built
at load time (:mod:`sdsef.chebyshev`) over the region a 3× box around the
demonstrations visits: a cell lookup and a dot product instead of m sines and
cosines, within ~1e-14 of the exact values (relative; the Jacobian terms, the
tables' own derivatives, within ~1e-11). States outside the tabulated region
are computed exactly, and ``tables=False`` computes everything exactly. The
stability argument is untouched: the tables *are* a coupling flow ψ̃ whose
Jacobian the field inverts exactly, so the field is the natural gradient of
Φ∘ψ̃, and the goal, computed through the same ψ̃, is still an exact zero.

A single state ``[n]`` is dominated by interpreter and ufunc-call overhead, so
it does the n-sized arithmetic on Python floats and calls numpy only on the
table rows (or, exactly, on the m-sized feature vectors: one product for the
2m angles θ + π/2 and θ, so that one ``np.sin`` yields cosines and sines, and
one product by a block matrix that gives s, t and the Jacobian term
``[W_s; W_t] diag(sin θ) A`` at once); the backward sweep J⁻¹v is a few scalar
operations per layer. A batch ``[B, n]`` is processed in chunks of rows, with
sin θ and cos θ of the exact path computed together by :func:`_sincos` (one
shared range reduction, two polynomials, all as whole-array operations).

At a goal position exactly, the velocity is exactly zero (and V = 0) whatever
the potential: positions are normalised *relative to the current goal*,
x_n = (x − g)·scale + x*_n, so x = g maps onto x*_n bit for bit.

A :class:`RuntimePolicy` is immutable: :meth:`~RuntimePolicy.with_goal`,
:meth:`~RuntimePolicy.with_speed` and :meth:`~RuntimePolicy.with_max_speed`
return new objects, and the evaluation keeps no state between calls, so one
policy may be used from several threads at once.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from decimal import Decimal, localcontext
from operator import mul
from typing import NamedTuple

import numpy as np

from sdsef.chebyshev import FeatureTable, evaluate, evaluate_one, tabulate
from sdsef.errors import ConfigError, ModelFileError
from sdsef.integrators import METHODS, integrator_step
from sdsef.modelfile import read_model_file
from sdsef.modelspec import POTENTIALS, ModelSpec, model_spec

__all__ = ["METHODS", "POTENTIALS", "RuntimePolicy", "load"]
MAX_HALVINGS = 40  # of a monotone step: 2^-40 dt is ~1e-12 dt

# -- sin and cos together, for whole arrays -----------------------------------
#
# θ = q·π + r with q = rint(θ/π) and |r| ≤ π/2; then sin θ = (−1)^q sin r and
# cos θ = (−1)^q cos r, with sin r, cos r from their Taylor series to degree 23
# and 22 (remainder < 2e-18 on |r| ≤ π/2). π is split into PI_HI, which has 33
# significant bits so that q·PI_HI is exact for |q| < 2^20, and PI_LO, the
# double nearest π − PI_HI: r is then exact to rounding for |θ| ≤ SINCOS_LIMIT.
# Outside that range (or for non-finite θ) np.sin and np.cos are used instead.
# The C export (sdsef.export_c) uses the same scheme with a π/2 reduction.

_PI_DIGITS = "3.14159265358979323846264338327950288419716939937510582097494459230781640628620899"


def pi_split(divisor: int = 1) -> tuple[float, float]:
    """π/divisor as HI + LO: HI with 33 significant bits, LO the double nearest the rest."""
    with localcontext() as ctx:
        ctx.prec = 80
        x = Decimal(_PI_DIGITS) / divisor
        hi_bits = np.float64(float(x)).view(np.uint64) & np.uint64(~((1 << 20) - 1) & ((1 << 64) - 1))
        hi = float(hi_bits.view(np.float64))
        lo = float(x - Decimal(hi))
    return hi, lo


PI_HI, PI_LO = pi_split()
INV_PI = 1.0 / math.pi
SINCOS_LIMIT = 1e5
# Horner coefficients, innermost first: sin r = r·Σ_k S_k r^{2k}, cos r = Σ_k C_k r^{2k}.
SIN_COEFFS = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(11, -1, -1))
COS_COEFFS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(11, -1, -1))
_RINT_MAGIC = 6755399441055744.0  # 1.5·2^52: (x + M) − M rounds x to an integer, ties to even


def _sincos(theta: np.ndarray, want_sin: bool = True, bound: float | None = None):
    """``(sin θ, cos θ)`` of a float64 array, both from one range reduction.

    Accurate to ~4e-16 absolute (the same as ``np.sin``/``np.cos`` to within a
    couple of ulps). With ``want_sin=False`` the sine is skipped (None is
    returned for it). ``bound``, if given, is a known upper bound of |θ| that
    spares the scan for out-of-range values.
    """
    if bound is None or not bound <= SINCOS_LIMIT:
        lo, hi = theta.min(initial=0.0), theta.max(initial=0.0)
        if not (-SINCOS_LIMIT <= lo and hi <= SINCOS_LIMIT):  # also catches NaN
            return (np.sin(theta) if want_sin else None), np.cos(theta)
    # t = θ/π + 1.5·2^52 holds q = rint(θ/π) in its low mantissa bits, so that
    # q = t − 1.5·2^52 exactly and the lowest bit of t's integer view is q's parity.
    t = theta * INV_PI
    t += _RINT_MAGIC
    q = t - _RINT_MAGIC
    r = q * PI_HI
    np.subtract(theta, r, out=r)
    q *= PI_LO
    r -= q
    # (−1)^q as the sign bit: sin θ = sin((−1)^q r) and cos θ = (−1)^q cos r.
    sign = t.view(np.int64)
    np.left_shift(sign, 63, out=sign)
    r2 = np.multiply(r, r)
    c = r2 * COS_COEFFS[0]
    for coef in COS_COEFFS[1:-1]:
        c += coef
        c *= r2
    c += COS_COEFFS[-1]
    c.view(np.int64).__ixor__(sign)
    if not want_sin:
        return None, c
    r.view(np.int64).__ixor__(sign)
    s = np.multiply(r2, SIN_COEFFS[0], out=q)
    for coef in SIN_COEFFS[1:-1]:
        s += coef
        s *= r2
    s += SIN_COEFFS[-1]
    s *= r
    return s, c


# -- the model, arranged for evaluation ---------------------------------------


class CompiledLayer(NamedTuple):
    """One coupling layer: z_b ← z_b ⊙ exp(s(z_a)) + t(z_a), z_a = z[a0:a1], z_b = z[b0:b1]."""

    a0: int
    a1: int
    b0: int
    b1: int
    frequencies: np.ndarray  # A [m, d]
    phases: np.ndarray  # b [m]
    scale_weights: np.ndarray  # √(2/m)·W_s [n_b, m]
    shift_weights: np.ndarray  # √(2/m)·W_t [n_b, m]
    # single-state path
    angle_matrix: np.ndarray  # [2m] (d = 1) or [2m, d + 1] (bias column last)
    angle_bias: np.ndarray | None  # [2m] (d = 1), else None
    block: np.ndarray  # [2 n_b + 2 n_b d, 2m]
    # batch path
    frequencies_t: np.ndarray  # Aᵀ [d, m]
    weights_t: np.ndarray  # [W_s; W_t]ᵀ [m, 2 n_b]
    contracted_t: np.ndarray  # ([W_s; W_t] ⊗ A)ᵀ [m, 2 n_b d]
    angle_bound: float  # max_j Σ_i |A_ji|: |θ| <= angle_bound·max|z_a| + phase_bound
    phase_bound: float
    # [s, t, −∂s/∂z_a, −∂t/∂z_a] tabulated over the region z_a visits, or None
    table: FeatureTable | None = None

    @property
    def n_cond(self) -> int:
        return self.a1 - self.a0

    @property
    def n_upd(self) -> int:
        return self.b1 - self.b0

    @property
    def n_features(self) -> int:
        return self.phases.shape[0]


def _frozen(a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _make_layer(n_dim: int, split: int, flip: bool, A, b, Ws, Wt) -> CompiledLayer:
    if flip:
        a0, a1, b0, b1 = split, n_dim, 0, split
    else:
        a0, a1, b0, b1 = 0, split, split, n_dim
    d, nb = a1 - a0, b1 - b0
    m = b.shape[0]
    amp = math.sqrt(2.0 / m)
    Ws, Wt = amp * Ws, amp * Wt
    W = np.concatenate([Ws, Wt])  # [2nb, m]
    # contracted[k, i, j] = W[k, j]·A[j, i]: the backward pass's [W_s; W_t] diag(sin θ) A.
    contracted = (W[:, None, :] * A.T[None, :, :]).reshape(2 * nb * d, m)
    block = np.zeros((2 * nb + 2 * nb * d, 2 * m))
    block[: 2 * nb, :m] = W
    block[2 * nb :, m:] = contracted
    angle_phases = np.concatenate([b + 0.5 * math.pi, b])  # sin(θ + π/2) = cos θ
    if d == 1:
        angle_matrix, angle_bias = np.concatenate([A[:, 0], A[:, 0]]), angle_phases
    else:
        angle_matrix = np.concatenate([np.concatenate([A, A]), angle_phases[:, None]], axis=1)
        angle_bias = None
    return CompiledLayer(
        a0,
        a1,
        b0,
        b1,
        frequencies=_frozen(A),
        phases=_frozen(b),
        scale_weights=_frozen(Ws),
        shift_weights=_frozen(Wt),
        angle_matrix=_frozen(angle_matrix),
        angle_bias=None if angle_bias is None else _frozen(angle_bias),
        block=_frozen(block),
        frequencies_t=_frozen(A.T),
        weights_t=_frozen(W.T),
        contracted_t=_frozen(contracted.T),
        angle_bound=float(np.abs(A).sum(axis=1).max()),
        phase_bound=float(np.abs(b).max()),
    )


class CompiledSpeed(NamedTuple):
    """α(x_n) = exp(w·φ(x_n) + c), with √(2/m) folded into ``weights``."""

    frequencies: np.ndarray  # [m, n]
    phases: np.ndarray  # [m]
    weights: np.ndarray  # [m]
    bias: float
    angle_matrix: np.ndarray  # [m, n + 1] (bias column last)
    frequencies_t: np.ndarray  # [n, m]
    table: FeatureTable | None = None  # w·φ(x_n) tabulated (n = 2), or None


_CHUNK = 1024  # rows of a batch evaluated together
# Tables cover what the normalised box [−TABLE_BOX, TABLE_BOX]^n (the data span
# [−0.5, 0.5]^n three times over) maps to, widened by TABLE_MARGIN of each range.
TABLE_BOX = 1.5
TABLE_MARGIN = 0.25
_TABLE_SAMPLES = 2048
_TABLE_CHUNK = 256


def _exact_conditioner(L: CompiledLayer, Za: np.ndarray) -> np.ndarray:
    """[s, t, −∂s/∂z_a, −∂t/∂z_a] of a batch from the m features."""
    th = Za * L.frequencies_t[0] if L.n_cond == 1 else Za @ L.frequencies_t
    th += L.phases
    sn, cs = _sincos(th, bound=L.angle_bound * float(np.abs(Za).max(initial=0.0)) + L.phase_bound)
    return np.concatenate([cs @ L.weights_t, sn @ L.contracted_t], axis=1)


def _conditioner(L: CompiledLayer, Za: np.ndarray) -> np.ndarray:
    if L.table is None:
        return _exact_conditioner(L, Za)
    out, inside = evaluate(L.table, Za)
    if not inside.all():
        outside = ~inside
        out[outside] = _exact_conditioner(L, Za[outside])
    return out


def _layer_forward(L: CompiledLayer, Z: np.ndarray):
    """One layer on a batch: the new states and what the backward sweep needs."""
    r = _conditioner(L, Z[:, L.a0 : L.a1])
    nb = L.n_upd
    e = np.exp(r[:, :nb])
    zb = Z[:, L.b0 : L.b1]
    out = Z.copy()
    out[:, L.b0 : L.b1] = zb * e + r[:, nb : 2 * nb]
    return out, (zb, e, r[:, 2 * nb :])


def _widened(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pad = TABLE_MARGIN * (hi - lo) + 1e-9
    return lo - pad, hi + pad


def _with_tables(layers: list[CompiledLayer], speed: CompiledSpeed | None, n: int, where: str):
    """Tabulate every conditioner of ≤ 2 inputs (and a 2-D speed) over the region a sample visits.

    The sample, uniform in the normalised 3× box, is pushed through the layers
    one by one (through the tables just built, which is cheap), so that each
    table spans the inputs its layer actually receives. A model whose flow
    overflows on that sample is refused: no table (or field) could be finite there.
    """
    rng = np.random.default_rng(0)
    Z = rng.uniform(-TABLE_BOX, TABLE_BOX, (_TABLE_SAMPLES, n))
    if speed is not None and n == 2:
        speed = speed._replace(
            table=tabulate(
                speed.weights[None, :], speed.frequencies, speed.phases, *_widened(Z.min(axis=0), Z.max(axis=0))
            )
        )
    out = []
    for L in layers:
        if L.n_cond <= 2:
            Za = Z[:, L.a0 : L.a1]
            L = L._replace(
                table=tabulate(
                    L.weights_t.T, L.frequencies, L.phases, *_widened(Za.min(axis=0), Za.max(axis=0)), derivatives=True
                )
            )
        out.append(L)
        # In chunks, so that a wide layer's Jacobian terms stay a few MB whatever n is.
        with np.errstate(over="ignore", invalid="ignore"):
            Z = np.concatenate([_layer_forward(L, Z[i : i + _TABLE_CHUNK])[0] for i in range(0, len(Z), _TABLE_CHUNK)])
        if not np.all(np.isfinite(Z)):
            raise ModelFileError(
                f"{where}: the model's flow overflows within 3x its data box (layer {len(out) - 1}; "
                "its weights are too large)"
            )
    return out, speed


# What the arrays arranged for evaluation may take in all (a file's own arrays are
# capped by sdsef.modelspec; the single-state path keeps d-fold copies of them).
MAX_RUNTIME_BYTES = 1 << 30


def _check_runtime_size(spec: ModelSpec, where: str) -> None:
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


def _overflow(x: list) -> ValueError:
    return ValueError(f"the policy's velocity at {x} is not finite: the model overflows there")


def _positive_finite(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{what} must be a finite number > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class CompiledModel:
    """What a :class:`RuntimePolicy` evaluates, arranged for evaluation (read by :mod:`sdsef.export_c`).

    The field is f(x) = −k · α(x_n) · J_ψ(x_n)⁻¹ ∇Φ(ψ(x_n) − latent_goal) / scale
    with x_n = (x − anchor) · scale + goal_normalized and its zero at ``target``.
    """

    n_dim: int
    potential: str
    eps2: float  # ε² of the soft-l2 potential
    layers: tuple[CompiledLayer, ...]
    speed: CompiledSpeed | None
    scale: np.ndarray
    anchor: np.ndarray  # the goal the normalisation is written relative to
    goal_normalized: np.ndarray
    target: np.ndarray  # the attractor (differs from anchor only after with_goal(preserve="field"))
    latent_goal: np.ndarray
    speed_factor: float
    max_speed: float | None


class RuntimePolicy:
    """A saved SDS-EF policy evaluated with numpy in float64.

    Build it with :func:`load` or ``RuntimePolicy(header, arrays)`` (the output
    of :func:`sdsef.modelfile.read_model_file`). All positions and velocities
    are in data units; see the module docstring for the field.
    """

    __slots__ = (
        "_arrays",
        "_eps2",
        "_goal",
        "_goal_list",
        "_goal_n",
        "_goal_n_list",
        "_header",
        "_k",
        "_latent_goal",
        "_latent_list",
        "_layers",
        "_max_speed",
        "_n",
        "_planar",
        "_potential",
        "_scale",
        "_scale_list",
        "_speed",
        "_tables",
        "_target",
        "_target_list",
    )
    _arrays: dict
    _eps2: float
    _goal: np.ndarray  # anchors the normalisation: x_n = (x − _goal)·scale + x*_n
    _goal_list: list[float]
    _goal_n: np.ndarray
    _goal_n_list: list[float]
    _header: dict
    _k: float
    _latent_goal: np.ndarray
    _latent_list: list[float]
    _layers: tuple[CompiledLayer, ...]
    _max_speed: float | None
    _n: int
    _planar: tuple | None
    _potential: str
    _scale: np.ndarray
    _scale_list: list[float]
    _speed: CompiledSpeed | None
    _tables: bool
    _target: np.ndarray  # the attractor
    _target_list: list[float]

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
        n = spec.n_dim
        _check_runtime_size(spec, _where)
        set_ = object.__setattr__
        set_(self, "_header", header)
        set_(self, "_arrays", arrays)
        set_(self, "_n", n)
        set_(self, "_potential", spec.potential)
        set_(self, "_eps2", spec.epsilon * spec.epsilon)
        scale, file_goal, goal_n = spec.scale, spec.goal, spec.goal_normalized
        layers = [
            _make_layer(n, L.split, L.flip, L.frequencies, L.phases, L.scale_weights, L.shift_weights)
            for L in spec.layers
        ]
        speed = None
        if spec.speed is not None:
            A, b = spec.speed.frequencies, spec.speed.phases
            w = spec.speed.weights * math.sqrt(2.0 / b.shape[0])
            speed = CompiledSpeed(
                _frozen(A),
                _frozen(b),
                _frozen(w),
                spec.speed.bias,
                _frozen(np.concatenate([A, b[:, None]], axis=1)),
                _frozen(A.T),
            )
        if tables:
            layers, speed = _with_tables(layers, speed, n, _where)
        set_(self, "_layers", tuple(layers))
        set_(self, "_speed", speed)
        # n = 2 with every layer tabulated (the common case): one state's whole
        # sweep runs on Python floats, each layer a Horner loop over one table row.
        planar = n == 2 and all(L.table is not None for L in layers)
        set_(
            self,
            "_planar",
            tuple(
                (L.a0, L.b0, t.lo[0], t.inv_width, t.cells[0], t.monomials, L)
                for L in layers
                if (t := L.table) is not None  # all of them, when planar
            )
            if planar
            else None,
        )
        set_(self, "_tables", bool(tables))

        if goal is None:
            goal = file_goal
        else:
            goal = self._check_point(goal, "goal")
        set_(self, "_scale", _frozen(scale))
        set_(self, "_goal_n", _frozen(goal_n))
        set_(self, "_goal", _frozen(goal))
        set_(self, "_goal_list", goal.tolist())
        set_(self, "_goal_n_list", goal_n.tolist())
        set_(self, "_scale_list", scale.tolist())
        set_(self, "_k", _positive_finite(speed_factor, "speed factor"))
        set_(self, "_max_speed", None if max_speed is None else _positive_finite(max_speed, "max_speed"))
        # _goal anchors the normalisation (x_n = (x − _goal)·scale + x*_n); _target is
        # the attractor, ψ(_target_n) the latent goal. They differ only after
        # with_goal(g, preserve="field").
        set_(self, "_target", self._goal)
        set_(self, "_target_list", self._goal_list)
        try:
            latent = self._forward1(goal_n.tolist())[0]
        except OverflowError:  # math.exp of a huge scale term
            latent = [math.inf]
        if not all(map(math.isfinite, latent)):
            raise ModelFileError(f"{_where}: the model's flow overflows at its own goal (its weights are too large)")
        set_(self, "_latent_list", latent)
        set_(self, "_latent_goal", _frozen(latent))

    # -- construction -------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | os.PathLike, *, tables: bool = True) -> RuntimePolicy:
        header, arrays = read_model_file(path)
        return cls(header, arrays, tables=tables, _where=str(path))

    def _replace(self, **changes) -> RuntimePolicy:
        # Shares the (immutable) layers and tables: re-targeting costs nothing.
        new = object.__new__(RuntimePolicy)
        for name in self.__slots__:
            object.__setattr__(new, name, changes.get(name, getattr(self, name)))
        return new

    def with_goal(self, goal, preserve: str = "shape") -> RuntimePolicy:
        """A policy whose attractor is ``goal`` (data units); globally stable either way.

        ``preserve="shape"`` (default) translates the learned field rigidly,
        f_g(x) = f(x − g + x*): every path keeps its shape and speed profile,
        shifted by g − x*, so a motion started at its demonstration's start
        shifted by g − x* reproduces the demonstration, shifted.

        ``preserve="field"`` keeps the learned diffeomorphism where it is and
        moves only the potential's minimum: V_g(x) = Φ(ψ(x_n) − ψ(g_n)). The
        latent paths are straight lines to ψ(g_n) instead of ψ(x*_n), so from
        the demonstrations' starts the motion first moves much like the
        demonstrations and then bends to end at g; the farther g is from x*,
        the more the paths differ from the demonstrations.
        """
        goal = _frozen(self._check_point(goal, "goal"))
        if preserve == "shape":
            anchor = _frozen(self._goal + (goal - self._target))
            return self._replace(_goal=anchor, _goal_list=anchor.tolist(), _target=goal, _target_list=goal.tolist())
        if preserve == "field":
            latent = self._forward1(self._normalize1(goal))[0]
            return self._replace(
                _target=goal, _target_list=goal.tolist(), _latent_goal=_frozen(latent), _latent_list=latent
            )
        raise ConfigError(f"preserve must be 'shape' or 'field', got {preserve!r}")

    def with_speed(self, factor: float) -> RuntimePolicy:
        """The field times ``factor`` > 0 (on top of any factor already set).

        The paths are the same, traversed ``factor`` times faster.
        """
        return self._replace(
            _k=_positive_finite(self._k * _positive_finite(factor, "speed factor"), "the combined speed factor")
        )

    def with_max_speed(self, max_speed: float | None) -> RuntimePolicy:
        """Clamp ‖ẋ‖ (data units / s) to ``max_speed`` (None: no clamp).

        Velocities above the limit are scaled down by a positive factor, which
        keeps V decreasing along every path: the policy stays globally stable.
        """
        return self._replace(_max_speed=None if max_speed is None else _positive_finite(max_speed, "max_speed"))

    def __setattr__(self, name, value):
        raise AttributeError("RuntimePolicy is immutable; use with_goal / with_speed / with_max_speed")

    def __repr__(self) -> str:
        extra = f", speed_factor={self._k:g}" if self._k != 1.0 else ""
        if self._max_speed is not None:
            extra += f", max_speed={self._max_speed:g}"
        return (
            f"RuntimePolicy(n_dim={self._n}, layers={len(self._layers)}, "
            f"potential={self._potential!r}, goal={self._target.tolist()}{extra})"
        )

    # -- properties ---------------------------------------------------------
    @property
    def n_dim(self) -> int:
        return self._n

    @property
    def goal(self) -> np.ndarray:
        """The attractor, data units."""
        return self._target.copy()

    @property
    def data_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: the bounding box of the demonstrations the model was fitted on (data units).

        It is where the normalisation maps [−0.5, 0.5]^n, so it moves with a
        rigid ``with_goal``; the tables cover (at least) this box three times over.
        """
        return (self._goal + (-0.5 - self._goal_n) / self._scale, self._goal + (0.5 - self._goal_n) / self._scale)

    @property
    def compiled(self) -> CompiledModel:
        """The arrays and constants this policy evaluates (shared, read-only)."""
        return CompiledModel(
            n_dim=self._n,
            potential=self._potential,
            eps2=self._eps2,
            layers=self._layers,
            speed=self._speed,
            scale=self._scale,
            anchor=self._goal,
            goal_normalized=self._goal_n,
            target=self._target,
            latent_goal=self._latent_goal,
            speed_factor=self._k,
            max_speed=self._max_speed,
        )

    @property
    def speed_factor(self) -> float:
        return self._k

    @property
    def max_speed(self) -> float | None:
        return self._max_speed

    @property
    def potential_name(self) -> str:
        return self._potential

    @property
    def epsilon(self) -> float:
        return math.sqrt(self._eps2)

    @property
    def header(self) -> dict:
        return dict(self._header)

    @property
    def tables(self) -> bool:
        """Whether feature sums of ≤ 2 inputs come from Chebyshev tables (see the module docstring)."""
        return self._tables

    @property
    def n_layers(self) -> int:
        return len(self._layers)

    # -- input checking -----------------------------------------------------
    def _check_point(self, value, what: str) -> np.ndarray:
        try:
            a = np.array(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{what} must be a vector of {self._n} numbers, got {value!r}") from None
        if a.shape != (self._n,):
            raise ValueError(f"{what} must have shape ({self._n},), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what} must be finite, got {a.tolist()}")
        return a

    def _as_states(self, x) -> np.ndarray:
        """``x`` as a float64 state ``[n]`` or batch ``[B, n]``; ValueError unless finite."""
        try:
            x = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"expected a state of {self._n} numbers, got {type(x).__name__}") from None
        n = self._n
        if x.ndim == 1 and x.shape[0] == n:
            # A NaN from a sensor must stop the loop, not become a NaN command.
            if not all(map(math.isfinite, x.tolist())):
                raise ValueError(f"the state {x.tolist()} is not finite (NaN or inf)")
            return x
        if x.ndim == 2 and x.shape[1] == n:
            bad = ~np.isfinite(x)
            if bad.any():
                row = int(np.argwhere(bad)[0, 0])
                raise ValueError(f"state {row} of the batch, {x[row].tolist()}, is not finite (NaN or inf)")
            return x
        raise ValueError(
            f"expected a state of shape ({n},) or a batch of shape (B, {n}) for this {n}-D policy, got shape {x.shape}"
        )

    # -- single state, Python floats around the table rows or m-sized numpy work
    @staticmethod
    def _conditioner1(L: CompiledLayer, za: list) -> list:
        """[s, t, −∂s/∂z_a, −∂t/∂z_a] at one state, from the table if it covers z_a."""
        if L.table is not None:
            r = evaluate_one(L.table, za)
            if r is not None:
                return r
        if L.angle_bias is not None:
            th = L.angle_matrix * za[0]
            th += L.angle_bias
        else:
            th = np.dot(L.angle_matrix, np.array(za + [1.0]))
        np.sin(th, out=th)
        return np.dot(L.block, th).tolist()

    def _forward1(self, z: list) -> tuple[list, list]:
        """ψ(z) for one normalised state (a list), and what the backward sweep needs."""
        exp, conditioner = math.exp, self._conditioner1
        tape = []
        z = list(z)
        if self._planar is not None:
            append = tape.append
            for a0, b0, lo, inv, cells, monomials, L in self._planar:
                u = z[a0]
                q = (u - lo) * inv
                if 0.0 <= q < cells:
                    i = int(q)
                    t = 2.0 * (q - i) - 1.0
                    rows = iter(monomials[i])
                    s, sh, ms, mt = next(rows)
                    for c0, c1, c2, c3 in rows:
                        s = s * t + c0
                        sh = sh * t + c1
                        ms = ms * t + c2
                        mt = mt * t + c3
                else:
                    s, sh, ms, mt = conditioner(L, [u])
                zb = z[b0]
                e = exp(s)
                z[b0] = zb * e + sh
                append((zb, e, ms, mt))
            return z, tape
        for L in self._layers:
            r = conditioner(L, z[L.a0 : L.a1])
            nb = L.n_upd
            zb = z[L.b0 : L.b1]
            e = [exp(s) for s in r[:nb]]
            z[L.b0 : L.b1] = [zj * ej + tj for zj, ej, tj in zip(zb, e, r[nb : 2 * nb])]
            tape.append((zb, e, r[2 * nb :]))
        return z, tape

    def _backward1(self, v: list, tape: list) -> list:
        """J_ψ⁻¹ v, layer by layer backwards."""
        v = list(v)
        if self._planar is not None:
            for (a0, b0, *_), (zb, e, ms, mt) in zip(reversed(self._planar), reversed(tape)):
                va = v[a0]
                v[b0] = (v[b0] + mt * va) / e + zb * (ms * va)
            return v
        for L, (zb, e, M) in zip(reversed(self._layers), reversed(tape)):
            nb, d = L.n_upd, L.n_cond
            if d == 1:
                va = v[L.a0]
                q = [mk * va for mk in M]
            else:
                va = v[L.a0 : L.a1]
                q = [sum(map(mul, M[k * d : (k + 1) * d], va)) for k in range(2 * nb)]
            v[L.b0 : L.b1] = [
                (vj + qt) / ej + zj * qs for vj, qt, ej, zj, qs in zip(v[L.b0 : L.b1], q[nb:], e, zb, q[:nb])
            ]
        return v

    def _alpha1(self, xn: list) -> float:
        sp = self._speed
        if sp is None:
            return 1.0
        if sp.table is not None:
            r = evaluate_one(sp.table, xn)
            if r is not None:
                return math.exp(r[0] + sp.bias)
        th = np.dot(sp.angle_matrix, np.array(xn + [1.0]))
        np.cos(th, out=th)
        return math.exp(float(np.dot(sp.weights, th)) + sp.bias)

    def _normalize1(self, x: np.ndarray) -> list:
        return [
            (xi - gi) * si + ni
            for xi, gi, si, ni in zip(x.tolist(), self._goal_list, self._scale_list, self._goal_n_list)
        ]

    def _velocity1(self, x: np.ndarray) -> np.ndarray:
        if x.tolist() == self._target_list:
            return np.zeros(self._n)
        xn = self._normalize1(x)
        y, tape = self._forward1(xn)
        r = [yi - gi for yi, gi in zip(y, self._latent_list)]
        pot = self._potential
        if pot == "quadratic":
            g = r
        else:
            norm = math.sqrt(sum(ri * ri for ri in r) + (self._eps2 if pot == "soft-l2" else 0.0))
            if norm == 0.0:
                return np.zeros(self._n)
            g = [ri / norm for ri in r]
        u = self._backward1(g, tape)
        coef = -self._k * self._alpha1(xn)
        v = [coef * ui / si for ui, si in zip(u, self._scale_list)]
        if not all(map(math.isfinite, v)):
            raise _overflow(x.tolist())
        if self._max_speed is not None:
            norm = math.sqrt(sum(vi * vi for vi in v))
            if norm > self._max_speed:
                f = self._max_speed / norm
                v = [vi * f for vi in v]
        return np.array(v)

    # -- batches --------------------------------------------------------------
    def _forward_batch(self, Z: np.ndarray) -> tuple[np.ndarray, list]:
        tape = []
        for L in self._layers:
            Z, kept = _layer_forward(L, Z)
            tape.append(kept)
        return Z, tape

    def _backward_batch(self, V: np.ndarray, tape: list) -> np.ndarray:
        for L, (zb, e, M) in zip(reversed(self._layers), reversed(tape)):
            nb, d = L.n_upd, L.n_cond
            va = V[:, L.a0 : L.a1]
            if d == 1:
                q = M * va
            else:
                q = np.einsum("bki,bi->bk", M.reshape(-1, 2 * nb, d), va)
            V = V.copy()
            V[:, L.b0 : L.b1] = (V[:, L.b0 : L.b1] + q[:, nb:]) / e + zb * q[:, :nb]
        return V

    def _alpha_batch(self, Z: np.ndarray) -> np.ndarray:
        sp = self._speed
        if sp is None:
            return np.ones(Z.shape[0])

        def exact(Z):
            th = Z @ sp.frequencies_t
            th += sp.phases
            return _sincos(th, want_sin=False)[1] @ sp.weights

        if sp.table is None:
            arg = exact(Z)
        else:
            values, inside = evaluate(sp.table, Z)
            arg = values[:, 0]
            if not inside.all():
                arg[~inside] = exact(Z[~inside])
        return np.exp(arg + sp.bias)

    def _velocity_chunk(self, X: np.ndarray) -> np.ndarray:
        dX = X - self._goal
        Z = dX * self._scale + self._goal_n
        Y, tape = self._forward_batch(Z)
        R = Y - self._latent_goal
        if self._potential == "quadratic":
            G = R
        else:
            sq = np.einsum("bi,bi->b", R, R)
            if self._potential == "soft-l2":
                sq += self._eps2
            norm = np.sqrt(sq)[:, None]
            G = np.divide(R, norm, out=np.zeros_like(R), where=norm > 0.0)
        U = self._backward_batch(G, tape)
        coef = (-self._k) * self._alpha_batch(Z)
        V = coef[:, None] * U / self._scale
        V[~np.any(X != self._target, axis=1)] = 0.0
        bad = ~np.isfinite(V)
        if bad.any():
            raise _overflow(X[np.argwhere(bad)[0, 0]].tolist())
        if self._max_speed is not None:
            norm = np.sqrt(np.einsum("bi,bi->b", V, V))
            over = norm > self._max_speed
            if np.any(over):
                V[over] *= (self._max_speed / norm[over])[:, None]
        return V

    def _batched(self, fn, X: np.ndarray, out_shape) -> np.ndarray:
        out = np.empty(out_shape)
        for i in range(0, X.shape[0], _CHUNK):
            out[i : i + _CHUNK] = fn(X[i : i + _CHUNK])
        return out

    # -- the public evaluation ------------------------------------------------
    def velocity(self, x) -> np.ndarray:
        """ẋ = f(x) for a state ``[n]`` or a batch ``[B, n]`` (data units; result data units / s)."""
        x = self._as_states(x)
        if x.ndim == 1:
            try:
                return self._velocity1(x)
            except OverflowError:  # math.exp on the single-state path
                raise _overflow(x.tolist()) from None
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported as a ValueError
            return self._batched(self._velocity_chunk, x, x.shape)

    __call__ = velocity

    def _potential_chunk(self, X: np.ndarray) -> np.ndarray:
        dX = X - self._goal
        Y, _ = self._forward_batch(dX * self._scale + self._goal_n)
        R = Y - self._latent_goal
        sq = np.einsum("bi,bi->b", R, R)
        if self._potential == "l2":
            V = np.sqrt(sq)
        elif self._potential == "soft-l2":
            V = np.sqrt(sq + self._eps2)
        else:
            V = 0.5 * sq
        V[~np.any(X != self._target, axis=1)] = self._potential_at_goal()
        return V

    def _potential_at_goal(self) -> float:
        return math.sqrt(self._eps2) if self._potential == "soft-l2" else 0.0

    def potential(self, x) -> np.ndarray | float:
        """V(x) = Φ(ψ(x_n) − ψ(x*_n)) for ``[n]`` (a float) or ``[B, n]`` (``[B]``).

        V has its minimum at the goal and decreases along every path of the
        field (it lives in latent units, which are normalised data units).
        """
        x = self._as_states(x)
        if x.ndim == 1:
            if x.tolist() == self._target_list:
                return self._potential_at_goal()
            xn = self._normalize1(x)
            try:
                y, _ = self._forward1(xn)
            except OverflowError:  # the flow's scale term overflows: V is beyond any float
                return math.inf
            sq = sum((yi - gi) ** 2 for yi, gi in zip(y, self._latent_list))
            if self._potential == "l2":
                return math.sqrt(sq)
            if self._potential == "soft-l2":
                return math.sqrt(sq + self._eps2)
            return 0.5 * sq
        return self._batched(self._potential_chunk, x, x.shape[:1])

    # -- integration ----------------------------------------------------------
    def step(self, x, dt: float, method: str = "euler", *, monotone: bool = False) -> np.ndarray:
        """One step of explicit Euler (``x + dt·f(x)``) or classic RK4 from ``x`` ``[n]`` or ``[B, n]``.

        With ``monotone=True`` the step is halved, per state, until it decreases
        V (at most ``MAX_HALVINGS`` times; a state no step of which decreases V
        stays put). The flow decreases V, but a finite step need not where the
        field turns quickly — far from the data, say; this makes the guarantee
        hold for the discrete path itself: V(x_{k+1}) < V(x_k) at every step
        that moves.
        """
        x = self._as_states(x)
        dt = _positive_finite(dt, "dt")
        if method not in METHODS:
            raise ConfigError(f"unknown integration method {method!r}; choose {' or '.join(METHODS)}")
        if not monotone:
            return self._step(x, dt, method)
        return self._monotone_step(x, dt, method, self.potential(x))[0]

    def _monotone_step(self, x: np.ndarray, h: float | np.ndarray, method: str, V0):
        """Steps from ``x`` that decrease V (given V0 = V(x)), halving ``h`` (a float, or one per row) until they do.

        Returns the new states, their V and the step lengths used (a state no
        step of which decreases V within ``MAX_HALVINGS`` halvings stays put).
        """
        if x.ndim == 1:  # not a hot path: one state is a batch of one
            new, V1, used = self._monotone_batch(x[None], h, method, np.array([V0]))
            return new[0], float(V1[0]), float(used[0])
        return self._monotone_batch(x, h, method, V0)

    def _monotone_batch(
        self, x: np.ndarray, h: float | np.ndarray, method: str, V0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hs = np.broadcast_to(np.asarray(h, dtype=np.float64), x.shape[:1]).copy()
        out, V_out = x.copy(), np.array(V0, dtype=np.float64)
        todo = np.arange(x.shape[0])
        for _ in range(MAX_HALVINGS + 1):
            new = self._step(x[todo], hs[todo, None], method)
            V1 = np.asarray(self.potential(new))
            ok = (V1 < V0[todo]) | np.all(new == x[todo], axis=1)
            out[todo[ok]], V_out[todo[ok]] = new[ok], V1[ok]
            todo = todo[~ok]
            if todo.size == 0:
                break
            hs[todo] *= 0.5
        return out, V_out, hs

    def _step(self, x: np.ndarray, dt: float | np.ndarray, method: str) -> np.ndarray:
        return integrator_step(self.velocity, x, dt, method)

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
            steps: the number of steps; None: as many as needed to reach the
                goal radius, at most ``max_steps``.
            until_goal: stop (each start) once it is within this distance of the
                goal (data units); None: never stop early.
            method: ``"euler"`` or ``"rk4"``.
            monotone: halve steps that would not decrease V (see :meth:`step`),
                so that V decreases along the returned path; each start's step
                length then adapts (halved where needed, doubled back up to
                ``dt``), so the path's steps need not be ``dt`` apart in time.
        """
        x = self._as_states(x0).copy()
        dt = _positive_finite(dt, "dt")
        if method not in METHODS:
            raise ConfigError(f"unknown integration method {method!r}; choose {' or '.join(METHODS)}")
        if steps is None:
            if until_goal is None:
                raise ConfigError("rollout needs steps, until_goal, or both")
            n_steps = int(max_steps)
        else:
            n_steps = int(steps)
        if n_steps < 0:
            raise ConfigError(f"steps must be >= 0, got {n_steps}")
        radius = None if until_goal is None else _positive_finite(until_goal, "until_goal")
        goal = self._target
        path = [x.copy()]
        # With monotone steps, V of the accepted states is carried to the next step.
        # Monotone steps carry V of the accepted states and each start's step
        # length: halved where V would rise, doubled back (up to dt) after success,
        # so a stiff stretch costs a few evaluations per step, not a halving cascade.
        if x.ndim == 1:
            V1, h1 = (self.potential(x) if monotone else 0.0), dt
            for _ in range(n_steps):
                if radius is not None and math.dist(x.tolist(), self._target_list) <= radius:
                    break
                if monotone:
                    x, V1, used1 = self._monotone_step(x, h1, method, V1)
                    h1 = min(dt, 2.0 * used1)
                else:
                    x = self._step(x, dt, method)
                path.append(x)
            return np.array(path)
        V = np.asarray(self.potential(x)) if monotone else np.zeros(x.shape[0])
        h = np.full(x.shape[0], dt)
        active = np.ones(x.shape[0], bool)
        for _ in range(n_steps):
            if radius is not None:
                active &= np.linalg.norm(x - goal, axis=1) > radius
                if not active.any():
                    break
            x = x.copy()
            if monotone:
                x[active], V[active], used = self._monotone_step(x[active], h[active], method, V[active])
                h[active] = np.minimum(dt, 2.0 * used)
            else:
                x[active] = self._step(x[active], dt, method)
            path.append(x)
        return np.array(path)


def load(path: str | os.PathLike, *, tables: bool = True) -> RuntimePolicy:
    """Load a ``.sdsef`` model file for numpy inference (no JAX needed).

    ``tables=False`` evaluates every feature sum exactly instead of from the
    Chebyshev tables (slower; the two agree to ~1e-11 relative).
    """
    return RuntimePolicy.from_file(path, tables=tables)
