"""What callers hand the runtime, checked: states, points, positive factors, step counts; one-line errors.

A state or point must be real numbers: an array (or nested lists) of floats or integers. Complex
numbers (numpy would drop the imaginary part with a warning), bools, strings (numpy would parse
them) and objects are refused, as NaN and inf are. A number argument (dt, a speed factor, a
limit, a radius) must be a real number, not a bool or a string, and finite and > 0; a step count
an integer (not a bool) in [0, MAX_STEPS], and a path (steps + 1) × starts × numbers per state at
most MAX_PATH_VALUES float64s (800 MB), refused before anything is allocated.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from sdsef.core.arrays import real_array
from sdsef.core.errors import ConfigError
from sdsef.core.integrators import METHODS

__all__ = [
    "MAX_PATH_VALUES",
    "MAX_STEPS",
    "as_point",
    "as_states",
    "check_method",
    "overflow",
    "path_steps",
    "real_array",
    "step_count",
    "step_overflow",
]

MAX_STEPS = 10**7  # steps of one rollout: ~10 s of a 1 MHz loop, hours at 1 kHz
MAX_PATH_VALUES = 10**8  # float64s of one rollout's path, (steps + 1) × starts × n: 800 MB


def check_method(method: str) -> None:
    """ConfigError unless ``method`` is an integration method of :mod:`sdsef.core.integrators`."""
    if method not in METHODS:
        raise ConfigError(f"unknown integration method {method!r}; choose {' or '.join(METHODS)}")


def as_point(value, what: str, n: int) -> np.ndarray:
    """``value`` as a finite float64 vector ``[n]``; ValueError naming ``what`` otherwise."""
    a = real_array(value, what)
    if a.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be finite, got {a.tolist()}")
    return a.copy() if a is value else a


def as_states(x, n: int) -> np.ndarray:
    """``x`` as a float64 state ``[n]`` or batch ``[B, n]``; ValueError unless real and finite."""
    x = real_array(x, "a state")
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


def step_count(value, what: str) -> int:
    """``value`` as an int; ConfigError naming ``what`` unless an integer (not a bool) in [0, MAX_STEPS]."""
    if isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{what} must be an integer, got {value!r}")
    try:
        n = operator.index(value)  # ints and numpy integers; refuses 1.5, "3" and 1e3
    except TypeError:
        raise ConfigError(f"{what} must be an integer, got {_shown(value)}") from None
    if not 0 <= n <= MAX_STEPS:
        raise ConfigError(f"{what} must be an integer in [0, {MAX_STEPS:,}], got {_shown(n)}")
    return n


def _shown(value) -> str:
    """``value`` for a one-line message: a number's repr (an int's only up to 64 bits), else its type."""
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}" if value.bit_length() <= 64 else f"an integer of {value.bit_length():,} bits"
    if isinstance(value, (bool, float, complex, np.number, np.bool_)):
        return repr(value)
    return f"an object of type {type(value).__name__}"


def path_steps(steps, max_steps, row: int) -> int:
    """The number of steps of a rollout: ``steps`` if given, else ``max_steps`` (both checked by :func:`step_count`).

    ``row`` is the number of float64s one entry of the path holds (starts × numbers per state);
    ConfigError where (steps + 1) × row exceeds :data:`MAX_PATH_VALUES`, before anything is allocated.
    """
    what = "steps" if steps is not None else "max_steps"
    n = step_count(steps if steps is not None else max_steps, what)
    if (n + 1) * row > MAX_PATH_VALUES:
        raise ConfigError(
            f"{what}={n:,} with {row:,} numbers per step would make a path of {(n + 1) * row:,} numbers "
            f"(at most {MAX_PATH_VALUES:,}, {MAX_PATH_VALUES * 8 // 10**6:,} MB); roll out fewer steps or starts"
        )
    return n


def overflow(x: list) -> ValueError:
    """The error for a finite state at which the field is not finite."""
    return ValueError(f"the policy's velocity at {x} is not finite: the model overflows there")


def step_overflow(x: list, dt: float) -> ValueError:
    """The error for a step (or a stage of one) from the finite state ``x`` (a pose: p then q) that overflows."""
    return ValueError(f"the step of dt = {dt!r} from {x} is not finite: the new state overflows")
