"""One explicit integration step of ẋ = f(x), for numpy and JAX arrays alike.

Explicit Euler, x + dt·f(x), is what the paper reproduces demonstrations with
(they are sampled at dt); classic RK4 is there for accurate long rollouts. Kept
free of JAX so that the numpy-only runtime can share it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["METHODS", "integrator_step"]

State = Any  # a numpy or a JAX array: both support the arithmetic below

METHODS = ("euler", "rk4")


def integrator_step(field: Callable[[State], State], x: State, dt, method: str) -> State:
    """One step of ``method`` (``"euler"`` or ``"rk4"``) for ẋ = field(x)."""
    if method == "euler":
        return x + dt * field(x)
    k1 = field(x)
    k2 = field(x + 0.5 * dt * k1)
    k3 = field(x + 0.5 * dt * k2)
    k4 = field(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
