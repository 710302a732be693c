"""Loaders for demonstrations stored in NumPy and CSV files.

Every loader returns a :class:`~sdsef.data.demos.Demonstrations` whose ``name``
is the file's (or folder's) name, with positions in the file's own units.
Every problem with the input raises a one-line :class:`~sdsef.errors.DataError`
naming the file and, where it applies, the demonstration index.

Formats
-------
``.npy``
    One numeric array ``[demos, T, n]`` (every demonstration has ``T`` samples;
    save a single demonstration as ``[1, T, n]``). A ``.npy`` file carries no
    time stamps, so ``dt`` must be passed.

``.npz``
    Either all demonstrations of one length:

    ``positions``
        ``[demos, T, n]``;
    ``time`` (optional)
        time stamps in seconds: ``[demos, T]``, or a single ``[T]`` row shared
        by all demonstrations;

    or one array per demonstration, when the lengths differ (demo ``i`` is
    key index ``i``; the indices run 0, 1, ..., N-1 without gaps):

    ``positions_0``, ``positions_1``, ...
        ``[T_i, n]`` each;
    ``time_0``, ``time_1``, ... (optional)
        ``[T_i]`` each;

    and in either layout

    ``dt`` (optional)
        a scalar time step, for files without time stamps.

    The two layouts cannot be mixed. Other arrays in the file are never read.
    For example ``np.savez("demos.npz", positions_0=a, positions_1=b, dt=0.01)``.

CSV (comma-separated; header row optional; blank lines and lines starting with ``#`` skipped)
    a. one demonstration per file: pass the file itself, or a folder whose
       ``*.csv`` files are taken in name order (demo ``i`` is the ``i``-th file);
    b. several demonstrations in one file, told apart by a ``demo`` (or
       ``demo_id``) column; demonstrations are numbered in the order in which
       their id first appears.

    With a header, a column named ``t`` or ``time`` holds time stamps, a column
    named ``demo`` or ``demo_id`` the demonstration id (names are matched
    case-insensitively), and every other column is a position coordinate, in
    file order. A first row with any non-numeric cell is taken as the header;
    without a header every column is a position coordinate. Example::

        demo,t,x,y
        0,0.00,1.0,2.0
        0,0.01,0.9,1.8
        ...

Untrusted files
---------------
Data files are read as data only: nothing in them is ever unpickled (an
unpickled object can run code). A ``.npy`` array or ``.npz`` member holding
Python objects, such as a ragged list of demonstrations saved as an object
array, is refused without being read; save such demonstrations as
``positions_0, positions_1, ...`` instead. Each array's ``.npy`` header is
checked before any of its data is read: only integer and real dtypes are
accepted, and the arrays read from one file may take at most
:data:`MAX_ARRAY_BYTES` as float64; only stored and deflated ``.npz`` members are
read, and a member's size must agree with its header. A ``.csv`` file (or a
folder's ``.csv`` files together) may hold at most :data:`MAX_CSV_BYTES`, with
lines of at most 1 MiB. A demonstration may have at most ``max_samples``
samples (:data:`MAX_SAMPLES` unless passed), as read or after resampling; the
count is checked before any resampled array is made, and the resampled
demonstrations together may take at most :data:`MAX_ARRAY_BYTES`.

Time step
---------
Demonstrations must share one uniform time step. Without time stamps it is
``dt`` (the argument, else the ``.npz`` ``dt``), which is then required. With
time stamps, each demonstration's must strictly increase; the step is ``dt`` if
given, else the median of all time differences, and any demonstration not
sampled uniformly at that step is resampled onto it by linear interpolation.
The resampling grid is anchored at each demonstration's *last* time stamp, so
the final sample, the goal a stable policy must reach, is kept exactly.

Goal
----
The policy's goal is the mean of the demonstrations' end points. Files whose
demonstrations end farther apart than 5 % of the data's largest range from that
mean are refused (naming the demonstration, :func:`sdsef.data.demos.check_common_goal`),
rather than bent towards a goal nobody demonstrated; a smaller spread is
blended away at fit time (:func:`sdsef.data.demos.blend_onto_goal`). A
demonstration that never moves (all its samples equal) is refused.

Columns
-------
``columns`` picks position coordinates, after a CSV's demo and time columns are
set aside: a ``slice``, a list of ints, or the same written as a string
(``"0:3"``, ``"0,1,2"``). For example ``slice(0, 3)`` takes the positions out of
an ``[x, y, z, qw, qx, qy, qz]`` pose array.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import re
from array import array
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdsef.data.demos import Demonstrations, check_common_goal
from sdsef.data.lasa import load_lasa
from sdsef.data.safe_npy import MAX_ARRAY_BYTES, NpzArchive, one_line, read_npy
from sdsef.errors import DataError

__all__ = [
    "MAX_ARRAY_BYTES",
    "MAX_CSV_BYTES",
    "MAX_SAMPLES",
    "Columns",
    "load_csv",
    "load_demos",
    "load_npy",
    "load_npz",
]

Columns = slice | Sequence[int] | str | None

#: Largest ``.csv`` file (or folder of ``.csv`` files, all together) read.
MAX_CSV_BYTES = 512 << 20
#: Default ``max_samples``: the most samples one demonstration may have, as
#: read or after resampling.
MAX_SAMPLES = 1_000_000

_MAX_CSV_LINE = 1 << 20  # characters
_DEMO_NAMES = ("demo", "demo_id")
_TIME_NAMES = ("t", "time")
_RAGGED_KEY = re.compile(r"(positions|time)_([0-9]+)")
_RAGGED_HINT = "Save ragged demos as positions_0, positions_1, ... (and time_0, ...): see README 'Security'"
_MORE_SAMPLES = "pass max_samples=... / --max-samples to allow more"
# Time stamps whose steps agree to this relative tolerance count as uniform.
# Loose enough for stamps printed with a few decimals or large epoch offsets,
# tight enough that real jitter gets resampled.
_UNIFORM_RTOL = 1e-4


@dataclass
class _RawDemo:
    """One demonstration as read, before columns, checks and resampling."""

    label: str  # message prefix naming file and demo index, e.g. "a.csv: demo 3"
    positions: np.ndarray
    time: np.ndarray | None = None


# --------------------------------------------------------------------------- files


def _existing_file(path: str | os.PathLike, kind: str) -> Path:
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


def _check_max_samples(max_samples: object) -> int:
    if isinstance(max_samples, bool) or not isinstance(max_samples, (int, np.integer)) or max_samples <= 0:
        raise DataError(f"max_samples must be a positive integer, got {max_samples!r}")
    return int(max_samples)


def _as_float(arr: np.ndarray) -> np.ndarray:
    return np.asarray(arr, dtype=np.float64)


# ------------------------------------------------------------------------- columns


def _parse_columns(spec: str) -> slice | list[int]:
    """``"0:3"`` -> ``slice(0, 3)``; ``"0,2"`` -> ``[0, 2]``."""
    text = spec.strip()
    try:
        if ":" in text:
            parts = [int(p) if p.strip() else None for p in text.split(":")]
            if len(parts) > 3:
                raise ValueError
            return slice(*parts)
        return [int(p) for p in text.split(",")]
    except ValueError:
        raise DataError(f"columns must look like 0:3 or 0,1,2; got {spec!r}") from None


def _column_indices(columns: Columns, n_cols: int, where: str) -> np.ndarray:
    """The position-column indices that ``columns`` selects out of ``n_cols``."""
    if isinstance(columns, str):
        columns = _parse_columns(columns)
    if isinstance(columns, slice):
        picked = np.arange(n_cols)[columns]
    else:
        try:
            items = [columns] if isinstance(columns, (int, np.integer)) else list(columns)
        except TypeError:
            raise DataError(f"columns must be a slice, a list of ints or a string; got {columns!r}") from None
        for c in items:
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)):
                raise DataError(f"{where}: column index {c!r} is not an integer")
            if not -n_cols <= c < n_cols:
                raise DataError(f"{where}: column {c} out of range for {n_cols} position columns")
        picked = np.asarray(items, dtype=int) % max(n_cols, 1)
    if picked.size == 0:
        raise DataError(f"{where}: columns {columns!r} select none of {n_cols} position columns")
    return picked


# ------------------------------------------------------------------ checks and time


def _check_dt(dt: object, where: str) -> float:
    try:
        value = float(np.asarray(dt, dtype=np.float64).reshape(()))
    except (TypeError, ValueError):
        raise DataError(f"{where}: time step dt must be a positive number, got {dt!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise DataError(f"{where}: time step dt must be a positive number, got {value}")
    return value


def _check_positions(demo: _RawDemo, n_dim: int | None, max_samples: int) -> None:
    """Checks that Demonstrations also makes, repeated so that the message names
    the file each demonstration came from (in a folder of CSVs, say)."""
    pos = demo.positions
    if pos.ndim != 2:
        raise DataError(f"{demo.label}: expected an array [T, n], got shape {pos.shape}")
    if pos.shape[0] < 3:
        raise DataError(f"{demo.label}: has {pos.shape[0]} point(s); at least 3 are needed")
    if pos.shape[0] > max_samples:
        raise DataError(f"{demo.label}: has {pos.shape[0]} samples (limit {max_samples}; {_MORE_SAMPLES})")
    if n_dim is not None and pos.shape[1] != n_dim:
        raise DataError(f"{demo.label}: has dimension {pos.shape[1]} but demo 0 has {n_dim}")
    bad = ~np.isfinite(pos)
    if bad.any():
        row, col = (int(k) for k in np.argwhere(bad)[0])
        raise DataError(f"{demo.label}: non-finite value (NaN or inf) at sample {row}, column {col}")
    if np.all(pos == pos[0]):
        raise DataError(f"{demo.label} does not move (all {pos.shape[0]} samples equal)")


def _check_time(demo: _RawDemo) -> None:
    t = demo.time
    if t.ndim != 1 or t.shape[0] != demo.positions.shape[0]:
        raise DataError(f"{demo.label}: time stamps have shape {t.shape} for {demo.positions.shape[0]} samples")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{demo.label}: non-finite time stamp at sample {bad[0]}")
    with np.errstate(over="ignore"):
        steps = np.diff(t)
        span = t[-1] - t[0]
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(
            f"{demo.label}: time stamps not strictly increasing at sample {k} (t={t[k]:g} after t={t[k - 1]:g})"
        )
    bad = np.flatnonzero(~np.isfinite(steps))
    if bad.size or not np.isfinite(span):
        k = int(bad[0]) + 1 if bad.size else len(t) - 1
        raise DataError(f"{demo.label}: time stamps too far apart at sample {k} (t={t[k]:g}, first t={t[0]:g})")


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
    demos: list[_RawDemo], name: str, dt: float | None, max_samples: int
) -> tuple[list[np.ndarray], float]:
    """The demonstrations' positions at one uniform time step, and that step."""
    timed = [d.time is not None for d in demos]
    if not any(timed):
        if dt is None:
            raise DataError(f"{name} has no time stamps; pass dt (--dt)")
        return [d.positions for d in demos], dt
    if not all(timed):
        first = demos[timed.index(False)]
        raise DataError(f"{first.label}: has no time stamps but other demonstrations do")

    for d in demos:
        _check_time(d)
    if dt is not None:
        step = dt
    else:
        step = float(np.median(np.concatenate([np.diff(d.time) for d in demos])))
    out = []
    resampled_bytes = 0
    for d in demos:
        steps = np.diff(d.time)
        if np.allclose(steps, step, rtol=_UNIFORM_RTOL, atol=0.0):
            out.append(d.positions)
            continue
        # Counted before anything is allocated: a gap in the time stamps of a
        # tiny file could otherwise ask for any number of samples.
        span = float(d.time[-1] - d.time[0])
        count = _resample_count(span, step)
        over = f"resampling at step {step:g} s over {span:g} s would make"
        if count is None or count > max_samples:
            shown = "over 1e308" if count is None else str(count)
            raise DataError(f"{d.label}: {over} {shown} samples (limit {max_samples}; {_MORE_SAMPLES})")
        resampled_bytes += count * d.positions.shape[1] * 8
        if resampled_bytes > MAX_ARRAY_BYTES:
            raise DataError(
                f"{d.label}: {over} {count} samples, bringing the resampled demos to "
                f"{resampled_bytes} bytes, more than the limit of {MAX_ARRAY_BYTES} bytes (MAX_ARRAY_BYTES)"
            )
        out.append(_resample(d.positions, d.time, step, count))
    return out, step


def _assemble(
    name: str,
    demos: Iterable[_RawDemo],
    dt: float | None,
    columns: Columns,
    file_dt: float | None = None,
    max_samples: int = MAX_SAMPLES,
) -> Demonstrations:
    """Columns, checks, time step -> Demonstrations. ``dt`` wins over ``file_dt``.

    ``demos`` may be an iterator: each demonstration is checked as it comes, so
    a bad one stops the reading of those after it.
    """
    if isinstance(demos, list) and not demos:
        raise DataError(f"{name} holds no demonstrations")
    step = _check_dt(dt, name) if dt is not None else file_dt
    checked: list[_RawDemo] = []
    n_dim = None
    for d in demos:
        if d.positions.ndim == 2 and columns is not None:
            d.positions = d.positions[:, _column_indices(columns, d.positions.shape[1], d.label)]
        _check_positions(d, n_dim, max_samples)
        n_dim = d.positions.shape[1] if n_dim is None else n_dim
        checked.append(d)
    if not checked:
        raise DataError(f"{name} holds no demonstrations")
    trajectories, step = _uniform_step(checked, name, step, max_samples)
    check_common_goal(trajectories, [d.label for d in checked])
    return Demonstrations(tuple(trajectories), dt=step, name=name)


# ----------------------------------------------------------------------------- npy


def load_npy(
    path: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
) -> Demonstrations:
    """Demonstrations from a ``.npy`` array ``[demos, T, n]``; ``dt`` is required."""
    max_samples = _check_max_samples(max_samples)
    path = _existing_file(path, ".npy")
    arr = read_npy(
        path,
        pickle_hint="Save demos as a numeric array [demos, T, n], or ragged ones in a .npz "
        "as positions_0, positions_1, ...: see README 'Security'",
    )
    if arr.ndim != 3:
        raise DataError(
            f"{path.name}: expected an array [demos, T, n], got shape {arr.shape} (save one demonstration as [1, T, n])"
        )
    demos = [_RawDemo(f"{path.name}: demo {i}", _as_float(d)) for i, d in enumerate(arr)]
    return _assemble(path.name, demos, dt, columns, max_samples=max_samples)


# ----------------------------------------------------------------------------- npz


def _first(keys: dict[int, str]) -> str:
    """The key of the lowest index (long indices, stored negative, last)."""
    return keys[min(keys, key=lambda i: (i < 0, abs(i)))]


def _ragged_keys(npz: NpzArchive) -> tuple[dict[int, str], dict[int, str]]:
    """``positions_<i>`` and ``time_<i>`` keys by demo index ``i``."""
    found: dict[str, dict[int, str]] = {"positions": {}, "time": {}}
    for key in npz.members:
        m = _RAGGED_KEY.fullmatch(key)
        if m is None:
            continue
        kind, digits = m.groups()
        if digits != "0" and digits.startswith("0"):
            raise DataError(f"{npz.name}: '{key}': number the demos {kind}_0, {kind}_1, ... without leading zeros")
        # A long index is past any contiguous run; -1 - k keeps such keys distinct.
        index = int(digits) if len(digits) <= 12 else -1 - len(found[kind])
        found[kind][index] = key
    return found["positions"], found["time"]


def _npz_regular(npz: NpzArchive, time_keys: dict[int, str]) -> list[_RawDemo]:
    name = npz.name
    if time_keys:
        first = time_keys[min(time_keys)]
        raise DataError(
            f"{name} holds '{first}' with 'positions': time stamps for positions [demos, T, n] "
            "are 'time' [demos, T] or [T]"
        )
    positions = npz.read("positions")
    if positions.ndim != 3:
        raise DataError(
            f"{name}: expected positions [demos, T, n] (or positions_0, positions_1, ... "
            f"for demos of different lengths), got shape {positions.shape}"
        )
    n_demos = positions.shape[0]
    times: list[np.ndarray | None] = [None] * n_demos
    if "time" in npz.members:
        raw = npz.read("time")
        if raw.ndim == 1:
            # One row of stamps shared by all demonstrations.
            times = [_as_float(raw)] * n_demos
        elif raw.ndim == 2:
            if raw.shape[0] != n_demos:
                raise DataError(f"{name}: 'time' has {raw.shape[0]} rows for {n_demos} demonstrations")
            times = list(_as_float(raw))
        else:
            raise DataError(f"{name}: expected time [demos, T] or [T], got shape {raw.shape}")
    return [_RawDemo(f"{name}: demo {i}", _as_float(p), t) for i, (p, t) in enumerate(zip(positions, times))]


def _npz_ragged(npz: NpzArchive, pos_keys: dict[int, str], time_keys: dict[int, str]) -> list[_RawDemo]:
    name = npz.name
    if "time" in npz.members:
        raise DataError(
            f"{name} holds 'time' with '{_first(pos_keys)}': give ragged demos their time stamps as time_0, time_1, ..."
        )
    n_demos = len(pos_keys)
    missing = next((i for i in range(n_demos) if i not in pos_keys), None)
    if missing is not None:
        raise DataError(
            f"{name} has no 'positions_{missing}' (its {n_demos} positions_<i> arrays must be "
            f"numbered 0 to {n_demos - 1})"
        )
    stray = {i: key for i, key in time_keys.items() if i not in pos_keys}
    if stray:
        raise DataError(f"{name}: '{_first(stray)}' has no matching positions array")
    demos = []
    for i in range(n_demos):
        positions = _as_float(npz.read(pos_keys[i]))
        time = _as_float(npz.read(time_keys[i])) if i in time_keys else None
        demos.append(_RawDemo(f"{name}: demo {i}", positions, time))
    return demos


def load_npz(
    path: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
) -> Demonstrations:
    """Demonstrations from a ``.npz``: ``positions`` [demos, T, n] and optional
    ``time``, or ``positions_0, positions_1, ...`` and optional ``time_0, ...``;
    optional ``dt`` (see module doc). Other arrays are never read."""
    max_samples = _check_max_samples(max_samples)
    path = _existing_file(path, ".npz")
    with NpzArchive(path, pickle_hint=_RAGGED_HINT) as npz:
        pos_keys, time_keys = _ragged_keys(npz)
        if "positions" in npz.members:
            if pos_keys:
                raise DataError(
                    f"{path.name} holds both 'positions' and '{_first(pos_keys)}': "
                    "use positions [demos, T, n] or positions_0, positions_1, ..., not both"
                )
            demos = _npz_regular(npz, time_keys)
        elif pos_keys:
            demos = _npz_ragged(npz, pos_keys, time_keys)
        else:
            raise DataError(f"{path.name} has no 'positions' array (its arrays: {npz.listing()})")
        file_dt = None
        if "dt" in npz.members:
            raw_dt = npz.read("dt")
            if raw_dt.size != 1:
                raise DataError(f"{path.name}: 'dt' must be one number, got shape {raw_dt.shape}")
            file_dt = _check_dt(raw_dt, f"{path.name}: 'dt'")
    return _assemble(path.name, demos, dt, columns, file_dt=file_dt, max_samples=max_samples)


# ----------------------------------------------------------------------------- csv


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _csv_lines(f, label: str) -> Iterator[str]:
    """The lines of ``f``, refusing any longer than :data:`_MAX_CSV_LINE` characters
    before it is split into cells."""
    number = 0
    while True:
        line = f.readline(_MAX_CSV_LINE + 1)
        if not line:
            return
        number += 1
        if len(line) > _MAX_CSV_LINE:
            raise DataError(f"{label}: line {number} is longer than {_MAX_CSV_LINE} characters")
        yield line


def _column_roles(header: list[str] | None, where: str) -> tuple[int | None, int | None]:
    """Indices of the demo-id and time columns (None where absent)."""
    if header is None:
        return None, None
    names = [h.lower() for h in header]

    def find(candidates: tuple[str, ...], role: str) -> int | None:
        hits = [i for i, n in enumerate(names) if n in candidates]
        if len(hits) > 1:
            listed = " and ".join(repr(header[i]) for i in hits)
            raise DataError(f"{where}: more than one {role} column ({listed})")
        return hits[0] if hits else None

    return find(_DEMO_NAMES, "demo id"), find(_TIME_NAMES, "time")


def _parse_csv(path: Path, label: str) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """One CSV file -> ``(positions, time or None)`` per demonstration in it.

    The whole file is parsed on the first ``next``; values are kept as packed
    doubles (8 bytes each) and demo ids as one integer per row.
    """
    header: list[str] | None = None
    width = demo_col = time_col = None
    value_cols: list[int] | None = None
    values = array("d")
    ids = array("q")
    id_index: dict[object, int] = {}
    n_rows = 0
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(_csv_lines(f, label))
            for row in reader:
                cells = [c.strip() for c in row]
                if not any(cells) or cells[0].startswith("#"):
                    continue
                # The line the row ended on: the one a user looks for.
                line = reader.line_num
                if width is None:
                    width = len(cells)
                    if not all(_is_number(c) for c in cells):
                        header = cells
                        continue
                if value_cols is None:  # the first data row
                    demo_col, time_col = _column_roles(header, label)
                    value_cols = [j for j in range(width) if j != demo_col]
                if len(cells) != width:
                    raise DataError(f"{label}: line {line} has {len(cells)} values, expected {width}")
                for j in value_cols:
                    try:
                        values.append(float(cells[j]))
                    except ValueError:
                        raise DataError(f"{label}: line {line}, column {j + 1}: {cells[j]!r} is not a number") from None
                if demo_col is not None:
                    # Ids compare as numbers where they are numbers, so "1" and "1.0" agree.
                    cell = cells[demo_col]
                    key: object = float(cell) if _is_number(cell) else cell
                    if key != key:  # NaN: one id, not one per row
                        key = "nan"
                    ids.append(id_index.setdefault(key, len(id_index)))
                n_rows += 1
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{label} is not a valid .csv file ({one_line(exc)})") from None
    if width is None:
        raise DataError(f"{label} is empty")
    if n_rows == 0:
        raise DataError(f"{label} has a header but no data rows")
    t_at = value_cols.index(time_col) if time_col is not None else None
    pos_at = [k for k in range(len(value_cols)) if k != t_at]
    if not pos_at:
        only = ", ".join(repr(h) for h in header)
        raise DataError(f"{label} has no position columns (only {only})")

    table = np.frombuffer(values, dtype=np.float64).reshape(n_rows, len(value_cols))
    del values  # the table holds the buffer
    bounds = np.array([0, n_rows])
    if demo_col is not None:
        keys = np.frombuffer(ids, dtype=np.int64)
        if np.any(keys[1:] < keys[:-1]):
            # Rows of a demo apart: gather them, keeping their order.
            order = np.argsort(keys, kind="stable")
            table, keys = table[order], keys[order]
        bounds = np.concatenate([[0], np.flatnonzero(np.diff(keys)) + 1, [n_rows]])
    for start, stop in itertools.pairwise(bounds):
        rows = table[start:stop]
        if t_at is None:
            yield rows, None
        else:
            yield rows[:, pos_at], rows[:, t_at].copy()


def _csv_files(path: Path) -> tuple[list[Path], str]:
    """The CSV files that ``path`` names, and the label prefix of their demos."""
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".csv")
        if not files:
            raise DataError(f"{path.name} has no .csv files")
        for p in files:  # refused, not skipped: a skipped file would renumber the demos silently
            if not p.is_file():
                raise DataError(f"{path.name}/{p.name} is not a regular file")
        total = sum(p.stat().st_size for p in files)
        if total > MAX_CSV_BYTES:
            raise DataError(
                f"{path.name}: its .csv files hold {total} bytes, more than the limit of "
                f"{MAX_CSV_BYTES} bytes (MAX_CSV_BYTES)"
            )
        return files, f"{path.name}/"
    path = _existing_file(path, ".csv")
    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise DataError(
            f"{path.name} holds {size} bytes, more than the limit of {MAX_CSV_BYTES} bytes "
            "for a .csv file (MAX_CSV_BYTES)"
        )
    return [path], ""


def load_csv(
    path: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
) -> Demonstrations:
    """Demonstrations from one CSV file, or from a folder of CSV files (see module doc)."""
    max_samples = _check_max_samples(max_samples)
    path = Path(path)
    files, prefix = _csv_files(path)

    def demos() -> Iterator[_RawDemo]:
        index = 0
        for file in files:
            for pos, t in _parse_csv(file, f"{prefix}{file.name}"):
                yield _RawDemo(f"{prefix}{file.name}: demo {index}", pos, t)
                index += 1

    return _assemble(path.name, demos(), dt, columns, max_samples=max_samples)


# ------------------------------------------------------------------------ dispatch

_LOADERS = {".npy": load_npy, ".npz": load_npz, ".csv": load_csv}


def load_demos(
    spec: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
) -> Demonstrations:
    """Load demonstrations from ``spec``.

    ``spec`` is ``"lasa:NAME"`` (a LASA handwriting shape, preprocessed as in
    the paper), a ``.npy``, ``.npz`` or ``.csv`` file, or a folder of ``.csv``
    files (formats in this module's docstring). ``dt`` is the time step for
    files without time stamps; ``columns`` selects position coordinates;
    ``max_samples`` is the most samples a demonstration may have, as read or
    after resampling. Files are read as data only, never unpickled.
    """
    max_samples = _check_max_samples(max_samples)
    text = os.fspath(spec)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if text.startswith("lasa:"):
        if dt is not None:
            raise DataError(f"{text}: dt does not apply to LASA data, which has its own time step")
        demos = load_lasa(text[len("lasa:") :])
        return demos if columns is None else _select(demos, columns)

    path = Path(text)
    if path.is_dir():
        return load_csv(path, dt=dt, columns=columns, max_samples=max_samples)
    loader = _LOADERS.get(path.suffix.lower())
    if loader is None:
        expected = "expected lasa:NAME, a .npy, .npz or .csv file, or a folder of .csv files"
        if not path.exists():
            raise DataError(f"{text}: not found ({expected})")
        raise DataError(f"cannot read {path.name}: {expected}")
    return loader(path, dt=dt, columns=columns, max_samples=max_samples)


def _select(demos: Demonstrations, columns: Columns) -> Demonstrations:
    """``demos`` restricted to the position ``columns``."""
    idx = _column_indices(columns, demos.n_dim, demos.name)
    return Demonstrations(
        tuple(t[:, idx] for t in demos.trajectories),
        dt=demos.dt,
        name=demos.name,
        units=demos.units,
    )
