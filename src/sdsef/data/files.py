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
    ``positions``
        ``[demos, T, n]``, or an object array (a list) of ``[T_i, n]`` arrays
        when the lengths differ.
    ``time`` (optional)
        time stamps in seconds: ``[demos, T]``, a single ``[T]`` row shared by
        all demonstrations, or an object array of ``[T_i]`` arrays.
    ``dt`` (optional)
        a scalar time step, for files without ``time``.

    Object arrays can only be stored pickled, and unpickling runs code from the
    file: load only ``.npz`` files you trust.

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
blended away at fit time (:func:`sdsef.data.demos.blend_onto_goal`).

Columns
-------
``columns`` picks position coordinates, after a CSV's demo and time columns are
set aside: a ``slice``, a list of ints, or the same written as a string
(``"0:3"``, ``"0,1,2"``). For example ``slice(0, 3)`` takes the positions out of
an ``[x, y, z, qw, qx, qy, qz]`` pose array.
"""

from __future__ import annotations

import csv
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sdsef.data.demos import Demonstrations, check_common_goal
from sdsef.data.lasa import load_lasa
from sdsef.errors import DataError

__all__ = ["Columns", "load_csv", "load_demos", "load_npy", "load_npz"]

Columns = slice | Sequence[int] | str | None

_NPY_MAGIC = b"\x93NUMPY"
_DEMO_NAMES = ("demo", "demo_id")
_TIME_NAMES = ("t", "time")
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
    if not path.is_file():
        raise DataError(f"{path.name} is a folder, not a {kind} file")
    if path.stat().st_size == 0:
        raise DataError(f"{path.name} is empty")
    return path


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _check_numeric(arr: np.ndarray, where: str) -> None:
    if arr.dtype.kind not in "iuf":
        raise DataError(f"{where} holds {arr.dtype} values, not real numbers")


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
            raise DataError(
                f"columns must be a slice, a list of ints or a string; got {columns!r}"
            ) from None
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


def _check_positions(demo: _RawDemo, n_dim: int | None) -> None:
    """Checks that Demonstrations also makes, repeated so that the message names
    the file each demonstration came from (in a folder of CSVs, say)."""
    pos = demo.positions
    if pos.ndim != 2:
        raise DataError(f"{demo.label}: expected an array [T, n], got shape {pos.shape}")
    if pos.shape[0] < 3:
        raise DataError(f"{demo.label}: has {pos.shape[0]} point(s); at least 3 are needed")
    if n_dim is not None and pos.shape[1] != n_dim:
        raise DataError(f"{demo.label}: has dimension {pos.shape[1]} but demo 0 has {n_dim}")
    bad = ~np.isfinite(pos)
    if bad.any():
        row, col = (int(k) for k in np.argwhere(bad)[0])
        raise DataError(
            f"{demo.label}: non-finite value (NaN or inf) at sample {row}, column {col}"
        )


def _check_time(demo: _RawDemo) -> None:
    t = demo.time
    if t.ndim != 1 or t.shape[0] != demo.positions.shape[0]:
        raise DataError(
            f"{demo.label}: time stamps have shape {t.shape} "
            f"for {demo.positions.shape[0]} samples"
        )
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(f"{demo.label}: non-finite time stamp at sample {bad[0]}")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(
            f"{demo.label}: time stamps not strictly increasing at sample {k} "
            f"(t={t[k]:g} after t={t[k - 1]:g})"
        )


def _resample(positions: np.ndarray, time: np.ndarray, step: float) -> np.ndarray:
    """``positions`` on the uniform grid ``time[-1] - k * step`` within ``[time[0], time[-1]]``."""
    span = time[-1] - time[0]
    # The tiny slack keeps the grid from losing its first point to rounding
    # when the span is an exact multiple of the step.
    count = int(np.floor(span / step * (1 + 1e-9))) + 1
    grid = time[-1] - step * np.arange(count - 1, -1, -1)
    grid[0] = max(grid[0], time[0])
    return np.column_stack([np.interp(grid, time, column) for column in positions.T])


def _uniform_step(
    demos: list[_RawDemo], name: str, dt: float | None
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
    for d in demos:
        steps = np.diff(d.time)
        if np.allclose(steps, step, rtol=_UNIFORM_RTOL, atol=0.0):
            out.append(d.positions)
        else:
            out.append(_resample(d.positions, d.time, step))
    return out, step


def _assemble(
    name: str,
    demos: list[_RawDemo],
    dt: float | None,
    columns: Columns,
    file_dt: float | None = None,
) -> Demonstrations:
    """Columns, checks, time step -> Demonstrations. ``dt`` wins over ``file_dt``."""
    if not demos:
        raise DataError(f"{name} holds no demonstrations")
    step = _check_dt(dt, name) if dt is not None else file_dt
    n_dim = None
    for d in demos:
        if d.positions.ndim == 2 and columns is not None:
            d.positions = d.positions[:, _column_indices(columns, d.positions.shape[1], d.label)]
        _check_positions(d, n_dim)
        n_dim = d.positions.shape[1] if n_dim is None else n_dim
    trajectories, step = _uniform_step(demos, name, step)
    check_common_goal(trajectories, [d.label for d in demos])
    return Demonstrations(tuple(trajectories), dt=step, name=name)


# ----------------------------------------------------------------------------- npy


def _read_npy(path: Path) -> np.ndarray:
    invalid = f"{path.name} is not a valid .npy file"
    with path.open("rb") as f:
        if f.read(len(_NPY_MAGIC)) != _NPY_MAGIC:
            raise DataError(invalid)
    try:
        # No pickles: a .npy of demonstrations is plain numbers.
        arr = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DataError(f"{invalid} ({_one_line(exc)})") from None
    _check_numeric(arr, path.name)
    return arr


def load_npy(
    path: str | os.PathLike, dt: float | None = None, columns: Columns = None
) -> Demonstrations:
    """Demonstrations from a ``.npy`` array ``[demos, T, n]``; ``dt`` is required."""
    path = _existing_file(path, ".npy")
    arr = _read_npy(path)
    if arr.ndim != 3:
        raise DataError(
            f"{path.name}: expected an array [demos, T, n], got shape {arr.shape} "
            "(save one demonstration as [1, T, n])"
        )
    demos = [_RawDemo(f"{path.name}: demo {i}", d.astype(np.float64)) for i, d in enumerate(arr)]
    return _assemble(path.name, demos, dt, columns)


# ----------------------------------------------------------------------------- npz


def _per_demo(arr: np.ndarray, what: str, where: str, item_ndim: int) -> list[np.ndarray]:
    """Split ``arr`` into one float array per demonstration.

    ``arr`` is either numeric with one more axis than an item, or a 1-D object
    array of items (the only way to store ragged demonstrations).
    """
    if arr.dtype == object and arr.ndim == 1:
        items = []
        for i, item in enumerate(arr):
            try:
                items.append(np.asarray(item, dtype=np.float64))
            except (TypeError, ValueError):
                raise DataError(f"{where}: demo {i}: {what} are not numbers") from None
        return items
    if arr.dtype == object:
        # np.array([a, b], dtype=object) of equal-shaped a, b is an object
        # array of numbers with the full shape, not a list of arrays.
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError):
            raise DataError(f"{where}: {what} are not numbers") from None
    _check_numeric(arr, f"{where}: {what}")
    if arr.ndim != item_ndim + 1:
        shape = "[demos, T, n]" if item_ndim == 2 else "[demos, T]"
        raise DataError(
            f"{where}: expected {what} {shape} or a list of demonstrations, got shape {arr.shape}"
        )
    return list(arr.astype(np.float64))


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    invalid = f"{path.name} is not a valid .npz file"
    # Checked first so that a stray file is never handed to the unpickler.
    if not zipfile.is_zipfile(path):
        raise DataError(invalid)
    try:
        with np.load(path, allow_pickle=True) as z:
            return {key: z[key] for key in z.files}
    except Exception as exc:  # zip, format and unpickling errors alike mean a bad file
        raise DataError(f"{invalid} ({_one_line(exc)})") from None


def _npz_times(raw: np.ndarray, n_demos: int, where: str) -> list[np.ndarray]:
    if raw.dtype != object and raw.ndim == 1:
        # One row of stamps shared by all demonstrations.
        return [raw.astype(np.float64)] * n_demos
    times = _per_demo(raw, "time stamps", where, item_ndim=1)
    if len(times) != n_demos:
        raise DataError(f"{where}: 'time' has {len(times)} rows for {n_demos} demonstrations")
    return times


def load_npz(
    path: str | os.PathLike, dt: float | None = None, columns: Columns = None
) -> Demonstrations:
    """Demonstrations from a ``.npz`` with ``positions`` and optional ``time``, ``dt``."""
    path = _existing_file(path, ".npz")
    arrays = _read_npz(path)
    if "positions" not in arrays:
        keys = ", ".join(sorted(arrays)) or "none"
        raise DataError(f"{path.name} has no 'positions' array (its arrays: {keys})")
    positions = _per_demo(arrays["positions"], "positions", path.name, item_ndim=2)
    times = (
        _npz_times(arrays["time"], len(positions), path.name)
        if "time" in arrays
        else [None] * len(positions)
    )
    file_dt = _check_dt(arrays["dt"], f"{path.name}: 'dt'") if "dt" in arrays else None
    demos = [
        _RawDemo(f"{path.name}: demo {i}", p, t) for i, (p, t) in enumerate(zip(positions, times))
    ]
    return _assemble(path.name, demos, dt, columns, file_dt=file_dt)


# ----------------------------------------------------------------------------- csv


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_csv_rows(path: Path, label: str) -> list[tuple[int, list[str]]]:
    """Non-blank, non-comment rows as ``(line number, stripped cells)``."""
    kept = []
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f)
            for row in reader:
                cells = [c.strip() for c in row]
                if not any(cells) or cells[0].startswith("#"):
                    continue
                # The line the row ended on: the one a user looks for.
                kept.append((reader.line_num, cells))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{label} is not a valid .csv file ({_one_line(exc)})") from None
    if not kept:
        raise DataError(f"{label} is empty")
    return kept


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


def _parse_csv(path: Path, label: str) -> list[tuple[np.ndarray, np.ndarray | None]]:
    """One CSV file -> ``(positions, time or None)`` per demonstration in it."""
    rows = _read_csv_rows(path, label)
    header = None
    if not all(_is_number(c) for c in rows[0][1]):
        header = rows[0][1]
        rows = rows[1:]
        if not rows:
            raise DataError(f"{label} has a header but no data rows")
    width = len(header) if header is not None else len(rows[0][1])
    demo_col, time_col = _column_roles(header, label)
    value_cols = [j for j in range(width) if j != demo_col]

    keys, values = [], []
    for line, cells in rows:
        if len(cells) != width:
            raise DataError(f"{label}: line {line} has {len(cells)} values, expected {width}")
        row = []
        for j in value_cols:
            try:
                row.append(float(cells[j]))
            except ValueError:
                raise DataError(
                    f"{label}: line {line}, column {j + 1}: {cells[j]!r} is not a number"
                ) from None
        values.append(row)
        if demo_col is not None:
            # Ids compare as numbers where they are numbers, so "1" and "1.0" agree.
            cell = cells[demo_col]
            keys.append(float(cell) if _is_number(cell) else cell)

    table = np.asarray(values, dtype=np.float64).reshape(len(values), len(value_cols))
    t_at = value_cols.index(time_col) if time_col is not None else None
    pos_at = [k for k in range(len(value_cols)) if k != t_at]

    groups = [np.arange(len(values))]
    if demo_col is not None:
        order = list(dict.fromkeys(keys))  # ids in order of first appearance
        keys_arr = np.asarray([order.index(k) for k in keys])
        groups = [np.flatnonzero(keys_arr == g) for g in range(len(order))]
    return [
        (table[g][:, pos_at], table[g, t_at] if t_at is not None else None) for g in groups
    ]


def load_csv(
    path: str | os.PathLike, dt: float | None = None, columns: Columns = None
) -> Demonstrations:
    """Demonstrations from one CSV file, or from a folder of CSV files (see module doc)."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() == ".csv")
        if not files:
            raise DataError(f"{path.name} has no .csv files")
        prefix = f"{path.name}/"
    else:
        files = [_existing_file(path, ".csv")]
        prefix = ""

    demos: list[_RawDemo] = []
    for file in files:
        for pos, t in _parse_csv(file, f"{prefix}{file.name}"):
            demos.append(_RawDemo(f"{prefix}{file.name}: demo {len(demos)}", pos, t))
    return _assemble(path.name, demos, dt, columns)


# ------------------------------------------------------------------------ dispatch

_LOADERS = {".npy": load_npy, ".npz": load_npz, ".csv": load_csv}


def load_demos(
    spec: str | os.PathLike, dt: float | None = None, columns: Columns = None
) -> Demonstrations:
    """Load demonstrations from ``spec``.

    ``spec`` is ``"lasa:NAME"`` (a LASA handwriting shape, preprocessed as in
    the paper), a ``.npy``, ``.npz`` or ``.csv`` file, or a folder of ``.csv``
    files (formats in this module's docstring). ``dt`` is the time step for
    files without time stamps; ``columns`` selects position coordinates.
    """
    text = os.fspath(spec)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if text.startswith("lasa:"):
        if dt is not None:
            raise DataError(f"{text}: dt does not apply to LASA data, which has its own time step")
        demos = load_lasa(text[len("lasa:"):])
        return demos if columns is None else _select(demos, columns)

    path = Path(text)
    if path.is_dir():
        return load_csv(path, dt=dt, columns=columns)
    loader = _LOADERS.get(path.suffix.lower())
    if loader is None:
        expected = "expected lasa:NAME, a .npy, .npz or .csv file, or a folder of .csv files"
        if not path.exists():
            raise DataError(f"{text}: not found ({expected})")
        raise DataError(f"cannot read {path.name}: {expected}")
    return loader(path, dt=dt, columns=columns)


def _select(demos: Demonstrations, columns: Columns) -> Demonstrations:
    """``demos`` restricted to the position ``columns``."""
    idx = _column_indices(columns, demos.n_dim, demos.name)
    return Demonstrations(
        tuple(t[:, idx] for t in demos.trajectories),
        dt=demos.dt,
        name=demos.name,
        units=demos.units,
    )
