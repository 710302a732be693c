"""The flow ψ through the compiled layers and the backward sweep J_ψ⁻¹v, at one state and for batches.

The forward sweep keeps, per layer, z_b, e^s and the Jacobian term
M = −∂(s, t)/∂z_a (the "tape"); the backward sweep then solves J_ψ v' = v layer
by layer, v_b ← (v_b + M_t v_a) / e^s + z_b ⊙ (M_s v_a), a few operations per
layer.

A single state ``[n]`` is dominated by interpreter and ufunc-call overhead, so
it is a list of Python floats, and numpy is called only on table rows or
m-sized feature vectors (:func:`~sdsef.runtime.layers.conditioner_one`). With
n = 2 and every layer tabulated (the common case), the sweep runs on Python
floats alone, each layer a Horner loop over one row of its table's
``monomials`` (:func:`planar_rows`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import mul

import numpy as np

from sdsef.runtime.layers import TAME, CompiledLayer, conditioner_one, conditioner_tape_one, layer_forward

__all__ = ["Planar", "backward_batch", "backward_one", "forward_batch", "forward_one", "planar_rows"]

# Per layer: a0, b0, the table's lo, cells per unit length, number of cells, monomials, the layer.
Planar = tuple[tuple[int, int, float, float, int, tuple, CompiledLayer], ...]


def planar_rows(n_dim: int, layers: Sequence[CompiledLayer]) -> Planar | None:
    """What the all-Python-floats sweep reads per layer, if n = 2 and every layer is tabulated; else None."""
    if n_dim != 2:
        return None
    rows = tuple(
        (L.a0, L.b0, t.lo[0], t.inv_width, t.cells[0], t.monomials, L)
        for L in layers
        if (t := L.table) is not None and t.monomials is not None  # every 1-D table has them
    )
    return rows if len(rows) == len(layers) else None


def forward_one(layers: Sequence[CompiledLayer], planar: Planar | None, z: list) -> tuple[list, list]:
    """ψ(z) for one normalised state (a list), and what the backward sweep needs."""
    exp, conditioner = math.exp, conditioner_one
    tape = []
    z = list(z)
    if planar is not None:
        append = tape.append
        for a0, b0, lo, inv, cells, monomials, L in planar:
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
    for L in layers:
        b0, b1 = L.b0, L.b1
        st, M = conditioner_tape_one(L, z[L.a0 : L.a1])
        nb = b1 - b0
        zb = z[b0:b1]
        e = list(map(exp, st[:nb]))
        z[b0:b1] = [zj * ej + tj for zj, ej, tj in zip(zb, e, st[nb:])]
        tape.append((zb, e, M))
    return z, tape


def backward_one(layers: Sequence[CompiledLayer], planar: Planar | None, v: list, tape: list) -> list:
    """J_ψ⁻¹ v at the state ``tape`` was recorded at, layer by layer backwards."""
    v = list(v)
    if planar is not None:
        for (a0, b0, *_), (zb, e, ms, mt) in zip(reversed(planar), reversed(tape)):
            va = v[a0]
            v[b0] = (v[b0] + mt * va) / e + zb * (ms * va)
        return v
    for L, (zb, e, M) in zip(reversed(layers), reversed(tape)):
        nb, d, b0, b1 = L.n_upd, L.n_cond, L.b0, L.b1
        if type(M) is not list:  # [2 n_b, d] from the exact sums
            va = v[L.a0 : L.a1]
            if sum(map(abs, va)) < TAME:
                q = np.dot(M, va).tolist()
            else:  # inf or NaN from an overflow: the caller checks the result
                with np.errstate(all="ignore"):
                    q = np.dot(M, va).tolist()
        elif d == 1:
            va = v[L.a0]
            q = [mk * va for mk in M]
        else:
            va = v[L.a0 : L.a1]
            q = [sum(map(mul, M[k * d : (k + 1) * d], va)) for k in range(2 * nb)]
        v[b0:b1] = [(vj + qt) / ej + zj * qs for vj, qt, ej, zj, qs in zip(v[b0:b1], q[nb:], e, zb, q[:nb])]
    return v


def forward_batch(layers: Sequence[CompiledLayer], Z: np.ndarray) -> tuple[np.ndarray, list]:
    """ψ of the normalised states ``Z`` ``[B, n]``, and what the backward sweep needs."""
    tape = []
    for L in layers:
        Z, kept = layer_forward(L, Z)
        tape.append(kept)
    return Z, tape


def backward_batch(layers: Sequence[CompiledLayer], V: np.ndarray, tape: list) -> np.ndarray:
    """J_ψ⁻¹ v for each row of ``V`` ``[B, n]``, at the states ``tape`` was recorded at."""
    for L, (zb, e, M) in zip(reversed(layers), reversed(tape)):
        nb, d = L.n_upd, L.n_cond
        va = V[:, L.a0 : L.a1]
        if d == 1:
            q = M * va
        else:
            q = np.einsum("bki,bi->bk", M.reshape(-1, 2 * nb, d), va)
        V = V.copy()
        V[:, L.b0 : L.b1] = (V[:, L.b0 : L.b1] + q[:, nb:]) / e + zb * q[:, :nb]
    return V
