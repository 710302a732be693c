"""The coupling layers and the speed of a model, arranged for evaluation, and their feature sums.

Per layer, the conditioner u ↦ [s(u), t(u), −∂s/∂u, −∂t/∂u] is a sum of m
random Fourier features, evaluated three ways: at one state on Python floats
around m-sized numpy products (the m angles θ, then ``[W_s; W_t] cos θ`` and the
Jacobian term ``([W_s; W_t] ⊗ A) sin θ``, each a matrix with contiguous rows
times a vector: the layer's arrays are read once, which matters because ten
layers' arrays do not stay in a core's cache between queries); for a
batch with sin θ and cos θ together from :func:`~sdsef.runtime.numerics.sincos`;
and, where the conditioner has one or two inputs, from a piecewise Chebyshev
table (:mod:`sdsef.runtime.chebyshev`) over the region a 3× box around the
demonstrations visits, falling back to the exact sums outside it. The speed
α(x_n) = exp(w·φ(x_n) + c) is evaluated the same three ways.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sdsef.core.errors import ModelFileError
from sdsef.core.modelspec import LayerSpec, SpeedSpec
from sdsef.runtime.chebyshev import FeatureTable, evaluate, evaluate_one, tabulate
from sdsef.runtime.numerics import sincos

__all__ = [
    "TABLE_BOX",
    "TABLE_MARGIN",
    "TAME",
    "CompiledLayer",
    "CompiledSpeed",
    "alpha_batch",
    "alpha_one",
    "compile_layer",
    "compile_speed",
    "conditioner_one",
    "conditioner_tape_one",
    "frozen",
    "layer_forward",
    "with_tables",
]

# Tables cover what the normalised box [−TABLE_BOX, TABLE_BOX]^n (the data span
# [−0.5, 0.5]^n three times over) maps to, widened by TABLE_MARGIN of each range.
TABLE_BOX = 1.5
TABLE_MARGIN = 0.25
_TABLE_SAMPLES = 2048
_TABLE_CHUNK = 256
# Σ|z| of a numpy call's inputs below this keeps A·z, the feature sums and M·v finite (the
# model's values are at most MAX_MAGNITUDE = 1e12), so numpy cannot warn; above it (or for
# inf and NaN, which an overflowing flow hands on) the single-state path silences numpy, whose
# result the caller checks. The test costs a few hundred ns, an np.errstate a few µs.
TAME = 1e250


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
    angle_matrix: np.ndarray  # [m] (d = 1) or [m, d + 1] (bias column last)
    angle_bias: np.ndarray | None  # [m] (d = 1), else None
    weights: np.ndarray  # [W_s; W_t] [2 n_b, m]
    contracted: np.ndarray  # [W_s; W_t] ⊗ A [2 n_b d, m]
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


class CompiledSpeed(NamedTuple):
    """α(x_n) = exp(w·φ(x_n) + c), with √(2/m) folded into ``weights``."""

    frequencies: np.ndarray  # [m, n]
    phases: np.ndarray  # [m]
    weights: np.ndarray  # [m]
    bias: float
    angle_matrix: np.ndarray  # [m, n + 1] (bias column last)
    frequencies_t: np.ndarray  # [n, m]
    table: FeatureTable | None = None  # w·φ(x_n) tabulated (n = 2), or None


def frozen(a) -> np.ndarray:
    """``a`` as a C-contiguous float64 array that cannot be written to."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def compile_layer(n_dim: int, spec: LayerSpec) -> CompiledLayer:
    """A layer of the file arranged for both code paths, its weights times the feature amplitude √(2/m)."""
    split, A, b = spec.split, spec.frequencies, spec.phases
    a0, a1, b0, b1 = (split, n_dim, 0, split) if spec.flip else (0, split, split, n_dim)
    d, nb = a1 - a0, b1 - b0
    m = b.shape[0]
    amp = math.sqrt(2.0 / m)
    Ws, Wt = amp * spec.scale_weights, amp * spec.shift_weights
    W = np.concatenate([Ws, Wt])  # [2nb, m]
    # contracted[k, i, j] = W[k, j]·A[j, i]: the backward pass's [W_s; W_t] diag(sin θ) A.
    contracted = (W[:, None, :] * A.T[None, :, :]).reshape(2 * nb * d, m)
    if d == 1:
        angle_matrix, angle_bias = A[:, 0], b
    else:
        angle_matrix, angle_bias = np.concatenate([A, b[:, None]], axis=1), None
    return CompiledLayer(
        a0,
        a1,
        b0,
        b1,
        frequencies=frozen(A),
        phases=frozen(b),
        scale_weights=frozen(Ws),
        shift_weights=frozen(Wt),
        angle_matrix=frozen(angle_matrix),
        angle_bias=None if angle_bias is None else frozen(angle_bias),
        weights=frozen(W),
        contracted=frozen(contracted),
        frequencies_t=frozen(A.T),
        weights_t=frozen(W.T),
        contracted_t=frozen(contracted.T),
        angle_bound=float(np.abs(A).sum(axis=1).max()),
        phase_bound=float(np.abs(b).max()),
    )


def compile_speed(spec: SpeedSpec) -> CompiledSpeed:
    """The speed of the file, its weights times the feature amplitude √(2/m)."""
    A, b = spec.frequencies, spec.phases
    w = spec.weights * math.sqrt(2.0 / b.shape[0])
    return CompiledSpeed(
        frozen(A), frozen(b), frozen(w), spec.bias, frozen(np.concatenate([A, b[:, None]], axis=1)), frozen(A.T)
    )


# -- batches --------------------------------------------------------------------


def _exact_conditioner(L: CompiledLayer, Za: np.ndarray) -> np.ndarray:
    """[s, t, −∂s/∂z_a, −∂t/∂z_a] of a batch from the m features."""
    th = Za * L.frequencies_t[0] if L.n_cond == 1 else Za @ L.frequencies_t
    th += L.phases
    sn, cs = sincos(th, bound=L.angle_bound * float(np.abs(Za).max(initial=0.0)) + L.phase_bound)
    return np.concatenate([cs @ L.weights_t, sn @ L.contracted_t], axis=1)


def _conditioner(L: CompiledLayer, Za: np.ndarray) -> np.ndarray:
    if L.table is None:
        return _exact_conditioner(L, Za)
    out, inside = evaluate(L.table, Za)
    if not inside.all():
        outside = ~inside
        out[outside] = _exact_conditioner(L, Za[outside])
    return out


def layer_forward(L: CompiledLayer, Z: np.ndarray) -> tuple[np.ndarray, tuple]:
    """One layer on a batch: the new states and what the backward sweep needs, (z_b, e^s, M)."""
    r = _conditioner(L, Z[:, L.a0 : L.a1])
    nb = L.n_upd
    e = np.exp(r[:, :nb])
    zb = Z[:, L.b0 : L.b1]
    out = Z.copy()
    out[:, L.b0 : L.b1] = zb * e + r[:, nb : 2 * nb]
    return out, (zb, e, r[:, 2 * nb :])


def alpha_batch(sp: CompiledSpeed | None, Z: np.ndarray) -> np.ndarray:
    """α at the normalised states ``Z`` ``[B, n]`` (ones without a learned speed)."""
    if sp is None:
        return np.ones(Z.shape[0])

    def exact(Z):
        th = Z @ sp.frequencies_t
        th += sp.phases
        return sincos(th, want_sin=False)[1] @ sp.weights

    if sp.table is None:
        arg = exact(Z)
    else:
        values, inside = evaluate(sp.table, Z)
        arg = values[:, 0]
        if not inside.all():
            arg[~inside] = exact(Z[~inside])
    return np.exp(arg + sp.bias)


# -- one state ------------------------------------------------------------------


def conditioner_one(L: CompiledLayer, za: list) -> list:
    """[s, t, −∂s/∂z_a, −∂t/∂z_a] at one state, from the table if it covers z_a."""
    if L.table is not None:
        r = evaluate_one(L.table, za)
        if r is not None:
            return r
    st, M = _exact_one(L, za)
    return st.tolist() + M.tolist()


def conditioner_tape_one(L: CompiledLayer, za: list) -> tuple[list, list | np.ndarray]:
    """``([s, t], M)`` at one state, M = [−∂s/∂z_a; −∂t/∂z_a]: a list from a table, else ``[2 n_b, d]``.

    Without a table (three or more inputs) M stays a numpy array, so that the backward
    sweep's M v_a is one ``np.dot`` rather than 2 n_b sums of d products on floats.
    """
    if L.table is not None:
        r = evaluate_one(L.table, za)
        if r is not None:
            k = 2 * L.n_upd
            return r[:k], r[k:]
    st, M = _exact_one(L, za)
    return st.tolist(), M.reshape(-1, L.n_cond)


def _exact_one(L: CompiledLayer, za: list) -> tuple[np.ndarray, np.ndarray]:
    """``([s, t], [−∂s/∂z_a; −∂t/∂z_a])`` at one state from the m features, as flat arrays."""
    if not sum(map(abs, za)) < TAME:
        with np.errstate(all="ignore"):
            return _features_one(L, za)
    return _features_one(L, za)


def _features_one(L: CompiledLayer, za: list) -> tuple[np.ndarray, np.ndarray]:
    if L.angle_bias is not None:
        th = L.angle_matrix * za[0]
        th += L.angle_bias
    else:
        th = np.dot(L.angle_matrix, za + [1.0])
    return np.dot(L.weights, np.cos(th)), np.dot(L.contracted, np.sin(th))


def alpha_one(sp: CompiledSpeed | None, xn: list) -> float:
    """α at one normalised state (a list)."""
    if sp is None:
        return 1.0
    if sp.table is not None:
        r = evaluate_one(sp.table, xn)
        if r is not None:
            return math.exp(r[0] + sp.bias)
    if not sum(map(abs, xn)) < TAME:
        with np.errstate(all="ignore"):
            return math.exp(_speed_sum(sp, xn) + sp.bias)
    return math.exp(_speed_sum(sp, xn) + sp.bias)


def _speed_sum(sp: CompiledSpeed, xn: list) -> float:
    th = np.dot(sp.angle_matrix, np.array(xn + [1.0]))
    np.cos(th, out=th)
    return float(np.dot(sp.weights, th))


# -- tables ---------------------------------------------------------------------


def _widened(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pad = TABLE_MARGIN * (hi - lo) + 1e-9
    return lo - pad, hi + pad


def with_tables(
    layers: list[CompiledLayer], speed: CompiledSpeed | None, n: int, where: str
) -> tuple[list[CompiledLayer], CompiledSpeed | None]:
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
            Z = np.concatenate([layer_forward(L, Z[i : i + _TABLE_CHUNK])[0] for i in range(0, len(Z), _TABLE_CHUNK)])
        if not np.all(np.isfinite(Z)):
            raise ModelFileError(
                f"{where}: the model's flow overflows within 3x its data box (layer {len(out) - 1}; "
                "its weights are too large)"
            )
    return out, speed
