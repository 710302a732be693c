"""The flow ψ through the layers and the backward sweep J_ψ⁻¹v, at one state and for batches.

ψ = ψ_K ∘ ⋯ ∘ ψ_1, so J_ψ = J_K ⋯ J_1 and J_ψ⁻¹ v = J_1⁻¹ ⋯ J_K⁻¹ v: the forward sweep
runs the layers in order and keeps what each one's solve reads (the "tape": per layer z_b,
e^s and M = −∂(s, t)/∂z_a), the backward sweep applies the layers' J⁻¹ last layer first,
a few operations per layer. The math of one layer, and how it is evaluated, is
:class:`~sdsef.runtime.coupling.RuntimeCoupling`'s; these are the loops over them.

A single state ``[n]`` is a list of Python floats (updated in place layer by layer),
because it is dominated by interpreter and ufunc-call overhead; a batch ``[B, n]`` is
whole arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sdsef.runtime.coupling import RuntimeCoupling

__all__ = ["backward_batch", "backward_one", "forward_batch", "forward_one"]


def forward_one(layers: Sequence[RuntimeCoupling], z: list) -> tuple[list, list]:
    """ψ(z) for one normalised state (a list), and the tape the backward sweep reads."""
    z = list(z)
    return z, [L.forward_one(z) for L in layers]


def backward_one(layers: Sequence[RuntimeCoupling], v: list, tape: list) -> list:
    """J_ψ⁻¹ v at the state ``tape`` was recorded at, layer by layer backwards."""
    v = list(v)
    for L, kept in zip(reversed(layers), reversed(tape)):
        L.solve_one(v, kept)
    return v


def forward_batch(layers: Sequence[RuntimeCoupling], Z: np.ndarray) -> tuple[np.ndarray, list]:
    """ψ of the normalised states ``Z`` ``[B, n]``, and the tape the backward sweep reads."""
    tape = []
    for L in layers:
        Z, kept = L.forward_batch(Z)
        tape.append(kept)
    return Z, tape


def backward_batch(layers: Sequence[RuntimeCoupling], V: np.ndarray, tape: list) -> np.ndarray:
    """J_ψ⁻¹ v for each row of ``V`` ``[B, n]``, at the states ``tape`` was recorded at."""
    for L, kept in zip(reversed(layers), reversed(tape)):
        V = L.solve_batch(V, kept)
    return V
