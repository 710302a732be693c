"""From what a data file held to :class:`~sdsef.data.demos.Demonstrations`: columns, checks, one time step.

Each format's reader (:mod:`sdsef.data.numpy_files`, :mod:`sdsef.data.csv_files`)
turns a file into :class:`RawDemo` records; :func:`assemble` applies what every
format shares, as the user reference in :mod:`sdsef.data.files` states it
(sections "Time step", "Goal" and "Columns"): the position columns picked,
each demonstration checked as it comes (so that a message names the file and
the demo), the demonstrations brought to one uniform time step (resampled where
their time stamps are not uniform, the last sample kept exactly), and their
final points checked to share one goal.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdsef.core.errors import DataError
from sdsef.core.modelspec import MAX_DIM
from sdsef.data.demos import Demonstrations, check_common_goal, check_dt
from sdsef.data.safe_npy import MAX_ARRAY_BYTES

__all__ = [
    "MAX_DEMOS",
    "MAX_DIM",
    "MAX_SAMPLES",
    "Columns",
    "RawDemo",
    "ReadHook",
    "assemble",
    "check_demo_count",
    "check_max_samples",
    "existing_file",
    "select_columns",
]

Columns = slice | Sequence[int] | str | None

#: Default ``max_samples``: the most samples one demonstration may have, as
#: read or after resampling.
MAX_SAMPLES = 1_000_000

#: The most demonstrations one data set may hold: checked on the count a file
#: declares (an array's first side, its positions_<i> keys, a CSV's demo ids),
#: before any loop over them, since an array of no bytes may declare any count.
MAX_DEMOS = 10_000

# The model fits and evaluates in float32: a value beyond its range (about
# 3.4e38) would become inf there, far from the file that held it.
_FLOAT32_MAX = float(np.finfo(np.float32).max)

_MORE_SAMPLES = "pass max_samples=... / --max-samples to allow more"
# Time stamps whose steps agree to this relative tolerance count as uniform.
# Loose enough for stamps printed with a few decimals or large epoch offsets,
# tight enough that real jitter gets resampled.
_UNIFORM_RTOL = 1e-4


@dataclass
class RawDemo:
    """One demonstration as read, before columns, checks and resampling."""

    label: str  # message prefix naming file and demo index, e.g. "a.csv: demo 3"
    positions: np.ndarray
    time: np.ndarray | None = None


@dataclass(frozen=True)
class ReadHook:
    """What a loader of data that is not only positions adds to :func:`assemble` (the pose loader, :mod:`sdsef.data.pose`).

    ``prepare`` is called on each demonstration after its columns are picked and the shared
    checks passed, before any resampling: it may refuse it (a :class:`DataError` naming
    ``demo.label`` and a sample as read) or rewrite ``demo.positions`` in place (same shape).
    ``goal_columns``: only the first that many columns must share one goal (``None``: all).
    """

    prepare: Callable[[RawDemo], None] | None = None
    goal_columns: int | None = None


# --------------------------------------------------------------------------- files


def existing_file(path: str | os.PathLike, kind: str) -> Path:
    """``path`` as a Path, after checking it is a non-empty file."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: file not found")
    if path.is_dir():
        raise DataError(f"{path.name} is a folder, not a {kind} file")
    if not path.is_file():  # a FIFO or a device would block or never end
        raise DataError(f"{path.name} is not a regular file")
    if path.stat().st_size == 0:
        raise DataError(f"{path.name} is empty")
    return path


def check_demo_count(count: int, where: str) -> None:
    """DataError ``"<where> <count> demonstrations, more than ..."`` unless ``count <= MAX_DEMOS``.

    ``where`` names the file and what counts, ending in a verb: ``"x.npy: its array of shape (...) declares"``.
    """
    if count > MAX_DEMOS:
        raise DataError(f"{where} {count} demonstrations, more than the limit of {MAX_DEMOS} (MAX_DEMOS)")


def check_max_samples(max_samples: object) -> int:
    if isinstance(max_samples, bool) or not isinstance(max_samples, (int, np.integer)) or max_samples <= 0:
        raise DataError(f"max_samples must be a positive integer, got {max_samples!r}")
    return int(max_samples)


# ------------------------------------------------------------------------- columns


def _parse_columns(spec: str) -> slice | list[int]:
    """``"0:3"`` -> ``slice(0, 3)``; ``"0,2"`` -> ``[0, 2]``."""
    text = spec.strip()
    try:
        if ":" in text:
            parts = [int(p) if p.strip() else None for p in text.split(":")]
            if len(parts) > 3 or (len(parts) == 3 and parts[2] == 0):
                raise ValueError
            return slice(*parts)
        return [int(p) for p in text.split(",")]
    except ValueError:
        raise DataError(
            f"columns must look like 0:3, 0:6:2 (a step other than 0) or 0,1,2; got {spec!r}"[:200]
        ) from None


def _column_indices(columns: slice | Sequence[int] | str, n_cols: int, where: str) -> np.ndarray:
    """The position-column indices that ``columns`` selects out of ``n_cols``."""
    if isinstance(columns, str):
        columns = _parse_columns(columns)
    if isinstance(columns, slice):
        try:
            picked = np.arange(n_cols)[columns]
        except (TypeError, ValueError, IndexError):  # a zero step, or bounds that are not integers
            raise DataError(
                f"{where}: columns {columns!r} is not a slice of integers with a step other than 0"
            ) from None
    else:
        try:
            items = [columns] if isinstance(columns, (int, np.integer)) else list(columns)
        except TypeError:
            raise DataError(f"columns must be a slice, a list of ints or a string; got {columns!r}") from None
        if len(items) > MAX_DIM:
            raise DataError(f"{where}: columns list {len(items)} columns, more than the {MAX_DIM} sdsef fits (MAX_DIM)")
        indices: list[int] = []
        for c in items:
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)):
                raise DataError(f"{where}: column index {c!r} is not an integer")
            if not -n_cols <= int(c) < n_cols:
                raise DataError(f"{where}: column {c} out of range for {n_cols} position columns")
            indices.append(int(c))
        picked = np.asarray(indices, dtype=int) % max(n_cols, 1)
    if picked.size == 0:
        raise DataError(f"{where}: columns {columns!r} select none of {n_cols} position columns")
    return picked


# ------------------------------------------------------------------ checks and time


def _check_positions(demo: RawDemo, n_dim: int | None, max_samples: int) -> None:
    """Checks that Demonstrations also makes, repeated so that the message names
    the file each demonstration came from (in a folder of CSVs, say)."""
    pos = demo.positions
    if pos.ndim != 2:
        raise DataError(f"{demo.label}: expected an array [T, n], got shape {pos.shape}")
    if pos.shape[0] < 3:
        raise DataError(f"{demo.label}: has {pos.shape[0]} point(s); at least 3 are needed")
    if pos.shape[0] > max_samples:
        raise DataError(f"{demo.label}: has {pos.shape[0]} samples (limit {max_samples}; {_MORE_SAMPLES})")
    if pos.shape[1] == 0:
        raise DataError(f"{demo.label}: has no position columns (shape {pos.shape})")
    if pos.shape[1] > MAX_DIM:
        raise DataError(
            f"{demo.label}: has {pos.shape[1]} position columns, more than the {MAX_DIM} sdsef fits (MAX_DIM); "
            "pick some with columns=... (--columns)"
        )
    if n_dim is not None and pos.shape[1] != n_dim:
        raise DataError(f"{demo.label}: has dimension {pos.shape[1]} but demo 0 has {n_dim}")
    bad = ~np.isfinite(pos)
    if bad.any():
        row, col = (int(k) for k in np.argwhere(bad)[0])
        raise DataError(f"{demo.label}: non-finite value (NaN or inf) at sample {row}, column {col}")
    big = np.abs(pos) > _FLOAT32_MAX
    if big.any():
        row, col = (int(k) for k in np.argwhere(big)[0])
        raise DataError(
            f"{demo.label}: value {pos[row, col]:g} at sample {row}, column {col} is beyond the float32 range "
            f"(±{_FLOAT32_MAX:.4g}) the model computes in"
        )
    if np.all(pos == pos[0]):
        raise DataError(f"{demo.label} does not move (all {pos.shape[0]} samples equal)")


def _check_time(demo: RawDemo, t: np.ndarray) -> None:
    """``t``, the time stamps of ``demo``: one per sample, finite, within float32, strictly increasing."""
    if t.ndim != 1 or t.shape[0] != demo.positions.shape[0]:
        raise DataError(f"{demo.label}: time stamps have shape {t.shape} for {demo.positions.shape[0]} samples")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{demo.label}: non-finite time stamp at sample {bad[0]}")
    bad = np.flatnonzero(np.abs(t) > _FLOAT32_MAX)
    if bad.size:
        k = int(bad[0])
        raise DataError(
            f"{demo.label}: time stamp {t[k]:g} at sample {k} is beyond the float32 range (±{_FLOAT32_MAX:.4g})"
        )
    # Within that range no difference overflows float64.
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(
            f"{demo.label}: time stamps not strictly increasing at sample {k} (t={t[k]:g} after t={t[k - 1]:g})"
        )


def _resample_count(span: float, step: float) -> int | None:
    """Samples on the grid of ``step`` over ``span``; None where too many to count."""
    # The tiny slack keeps the grid from losing its first point to rounding
    # when the span is an exact multiple of the step.
    ratio = span / step * (1 + 1e-9)
    return math.floor(ratio) + 1 if math.isfinite(ratio) else None


def _resample(positions: np.ndarray, time: np.ndarray, step: float, count: int) -> np.ndarray:
    """``positions`` on the uniform grid ``time[-1] - k * step``, ``k < count``, within ``[time[0], time[-1]]``."""
    grid = time[-1] - step * np.arange(count - 1, -1, -1)
    grid[0] = max(grid[0], time[0])
    out = np.empty((count, positions.shape[1]))
    for k, column in enumerate(positions.T):
        out[:, k] = np.interp(grid, time, column)
    return out


def _uniform_step(
    demos: list[RawDemo], name: str, dt: float | None, max_samples: int
) -> tuple[list[np.ndarray], float]:
    """The demonstrations' positions at one uniform time step, and that step."""
    times = [d.time for d in demos if d.time is not None]
    if not times:
        if dt is None:
            raise DataError(f"{name} has no time stamps; pass dt (--dt)")
        return [d.positions for d in demos], dt
    if len(times) < len(demos):
        first = next(d for d in demos if d.time is None)
        raise DataError(f"{first.label}: has no time stamps but other demonstrations do")

    for d, t in zip(demos, times):
        _check_time(d, t)
    if dt is not None:
        step = dt
    else:
        step = float(np.median(np.concatenate([np.diff(t) for t in times])))
    out = []
    resampled_bytes = 0
    for d, t in zip(demos, times):
        steps = np.diff(t)
        if np.allclose(steps, step, rtol=_UNIFORM_RTOL, atol=0.0):
            out.append(d.positions)
            continue
        # Counted before anything is allocated: a gap in the time stamps of a
        # tiny file could otherwise ask for any number of samples.
        span = float(t[-1] - t[0])
        count = _resample_count(span, step)
        over = f"resampling at step {step:g} s over {span:g} s would make"
        if count is None or count > max_samples:
            shown = "over 1e308" if count is None else str(count)
            k = int(np.argmax(steps))  # the gap a user looks for in the file
            raise DataError(
                f"{d.label}: {over} {shown} samples (limit {max_samples}; {_MORE_SAMPLES}); "
                f"its time stamps jump by {steps[k]:g} s from sample {k} to {k + 1}"
            )
        resampled_bytes += count * d.positions.shape[1] * 8
        if resampled_bytes > MAX_ARRAY_BYTES:
            raise DataError(
                f"{d.label}: {over} {count} samples, bringing the resampled demos to "
                f"{resampled_bytes} bytes, more than the limit of {MAX_ARRAY_BYTES} bytes (MAX_ARRAY_BYTES)"
            )
        out.append(_resample(d.positions, t, step, count))
    return out, step


def assemble(
    name: str,
    demos: Iterable[RawDemo],
    dt: float | None,
    columns: Columns,
    file_dt: float | None = None,
    max_samples: int = MAX_SAMPLES,
    hook: ReadHook | None = None,
) -> Demonstrations:
    """Columns, checks, time step -> Demonstrations. ``dt`` wins over ``file_dt``.

    ``demos`` may be an iterator: each demonstration is checked as it comes, so
    a bad one stops the reading of those after it. ``hook``: see :class:`ReadHook`.
    """
    hook = hook or ReadHook()
    if isinstance(demos, list) and not demos:
        raise DataError(f"{name} holds no demonstrations")
    step = check_dt(dt, f"{name}: ") if dt is not None else file_dt
    checked: list[RawDemo] = []
    n_dim = None
    for d in demos:
        check_demo_count(len(checked) + 1, f"{name} holds at least")
        if d.positions.ndim == 2 and columns is not None:
            d.positions = d.positions[:, _column_indices(columns, d.positions.shape[1], d.label)]
        _check_positions(d, n_dim, max_samples)
        if hook.prepare is not None:
            hook.prepare(d)
        n_dim = d.positions.shape[1] if n_dim is None else n_dim
        checked.append(d)
    if not checked:
        raise DataError(f"{name} holds no demonstrations")
    trajectories, step = _uniform_step(checked, name, step, max_samples)
    goal_part = trajectories if hook.goal_columns is None else [t[:, : hook.goal_columns] for t in trajectories]
    check_common_goal(goal_part, [d.label for d in checked])
    return Demonstrations(tuple(trajectories), dt=step, name=name)


def select_columns(demos: Demonstrations, columns: Columns) -> Demonstrations:
    """``demos`` restricted to the position ``columns`` (None: all of them)."""
    if columns is None:
        return demos
    idx = _column_indices(columns, demos.n_dim, demos.name)
    return Demonstrations(
        tuple(t[:, idx] for t in demos.trajectories),
        dt=demos.dt,
        name=demos.name,
        units=demos.units,
    )
