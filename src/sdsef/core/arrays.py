"""Numbers handed in by a caller, as float64 arrays: real numbers only, never a silent conversion."""

from __future__ import annotations

import numpy as np

__all__ = ["real_array"]

_REAL_KINDS = frozenset("fiu")  # float, signed and unsigned integer dtypes


def real_array(value, what: str, error: type[Exception] = ValueError) -> np.ndarray:
    """``value`` as a float64 array; ``error`` naming ``what`` unless it holds real numbers only.

    Complex, bool, string and object values are refused rather than converted: numpy would drop
    an imaginary part (with a warning), read True as 1 and parse "1e3".
    """
    if type(value) is np.ndarray and value.dtype == np.float64:  # the control loop's case: nothing to convert
        return value
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # ragged lists, say
        raise error(f"{what} must be real numbers, got a {type(value).__name__} numpy cannot read") from None
    if a.dtype.kind not in _REAL_KINDS:
        raise error(f"{what} must be real numbers (floats or integers), got {a.dtype.name} values")
    return a.astype(np.float64, copy=False)
