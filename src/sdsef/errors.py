"""Exceptions that carry a message meant for the user.

Everything that can go wrong because of *input* (a data file, a model file, a
configuration value) raises a subclass of :class:`SdsefError` whose message is a
single line naming the problem, so that the CLI can print it as it is.
"""

import math


class SdsefError(Exception):
    """Base class of every error sdsef reports to the user."""


class DataError(SdsefError, ValueError):
    """Demonstration data is missing, malformed or inconsistent."""


class ModelFileError(SdsefError, ValueError):
    """A model file cannot be read: truncated, corrupted, or of an unknown format."""


class ConfigError(SdsefError, ValueError):
    """A configuration value is out of its valid range."""


class TrainingError(SdsefError, RuntimeError):
    """Training could not produce a usable model."""


class ClusterError(SdsefError, RuntimeError):
    """The cluster engine is missing, or its address cannot be reached (``--cluster``)."""


def positive_finite(value: object, what: str) -> float:
    """``value`` as a float; ConfigError (naming ``what``) unless it is a finite number > 0.

    The one rule for speed factors and limits, shared by the JAX policy and the runtime.
    """
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"{what} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{what} must be a finite number > 0, got {value!r}")
    return v
