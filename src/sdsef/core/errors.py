"""Exceptions that carry a message meant for the user.

Everything that can go wrong because of *input* (a data file, a model file, a
configuration value) raises a subclass of :class:`SdsefError` whose message is a
single line naming the problem, so that the CLI can print it as it is.
"""

import math
import numbers
import os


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


def warning_line(message: object, category: type[Warning], filename: str, lineno: int) -> str:
    """A Python warning as the one line sdsef prints after ``sdsef: warning:`` (message, category, file:line).

    Python's own format is two lines (``file:line: Category: message`` and the
    source line); the CLI and the worker processes print this one instead.
    """
    text = " ".join(str(message).split())[:300]
    return f"{text} ({category.__name__}, {os.path.basename(filename)}:{lineno})"


def positive_finite(value: object, what: str) -> float:
    """``value`` as a float; ConfigError (naming ``what``) unless it is a real number, finite and > 0.

    The one rule for speed factors, limits, time steps and scales, shared by the
    JAX policy, the runtime and the configs. Bools and text are refused although
    ``float()`` takes them (``with_speed(True)`` is a mistake, not a factor of 1),
    and so is an int beyond any float.
    """
    if type(value) is not float:  # the common case skips the checks below
        # numpy's bool_ is no numbers.Real; Python's bool is one, so it is named.
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ConfigError(f"{what} must be a real number, got {_shown(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ConfigError(f"{what} must be a finite number > 0, got an integer of {value.bit_length()} bits") from None  # type: ignore[attr-defined]
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{what} must be a finite number > 0, got {value!r}")
    return v


def _shown(value: object) -> str:
    """``value`` for a one-line message: short reprs as they are, anything else by its type."""
    text = repr(value)
    return text if len(text) <= 60 and "\n" not in text else f"a {type(value).__name__}"
