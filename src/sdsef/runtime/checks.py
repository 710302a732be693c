"""What callers hand the runtime, checked: states, points, positive factors; one-line errors."""

from __future__ import annotations

import math

import numpy as np

from sdsef.errors import ConfigError
from sdsef.integrators import METHODS

__all__ = ["as_point", "as_states", "check_method", "overflow"]


def check_method(method: str) -> None:
    """ConfigError unless ``method`` is an integration method of :mod:`sdsef.integrators`."""
    if method not in METHODS:
        raise ConfigError(f"unknown integration method {method!r}; choose {' or '.join(METHODS)}")


def as_point(value, what: str, n: int) -> np.ndarray:
    """``value`` as a finite float64 vector ``[n]``; ValueError naming ``what`` otherwise."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a vector of {n} numbers, got {value!r}") from None
    if a.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {a.tolist()}")
    return a


def as_states(x, n: int) -> np.ndarray:
    """``x`` as a float64 state ``[n]`` or batch ``[B, n]``; ValueError unless finite."""
    try:
        x = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"expected a state of {n} numbers, got {type(x).__name__}") from None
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


def overflow(x: list) -> ValueError:
    """The error for a finite state at which the field is not finite."""
    return ValueError(f"the policy's velocity at {x} is not finite: the model overflows there")
