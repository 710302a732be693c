"""Demonstrations from CSV: one file, several demonstrations in one file, or a folder of files.

The layout (header, ``t`` / ``time`` and ``demo`` / ``demo_id`` columns) is in
:mod:`sdsef.data.files` ("Formats"). A file is parsed row by row into packed
doubles (8 bytes a value, whatever the text), within :data:`MAX_CSV_BYTES` and
lines of at most 1 MiB; :func:`~sdsef.data.assemble.assemble` makes the
demonstrations.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
import os
from array import array
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdsef.core.errors import DataError
from sdsef.core.inputs import open_regular
from sdsef.data.assemble import (
    MAX_DEMOS,
    MAX_SAMPLES,
    Columns,
    RawDemo,
    ReadHook,
    assemble,
    check_demo_count,
    check_max_samples,
    existing_file,
)
from sdsef.data.demos import Demonstrations
from sdsef.data.safe_npy import one_line

__all__ = ["MAX_CSV_BYTES", "load_csv"]

#: Largest ``.csv`` file (or folder of ``.csv`` files, all together) read.
MAX_CSV_BYTES = 512 << 20

_MAX_CSV_LINE = 1 << 20  # characters
_DEMO_NAMES = ("demo", "demo_id")
_TIME_NAMES = ("t", "time")


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _csv_lines(f, label: str) -> Iterator[str]:
    """The lines of ``f``, refusing any longer than :data:`_MAX_CSV_LINE` characters
    before it is split into cells, and more than :data:`MAX_CSV_BYTES` characters in all
    (the size was checked before the file was read; this bounds one that grows meanwhile)."""
    number = total = 0
    while True:
        line = f.readline(_MAX_CSV_LINE + 1)
        if not line:
            return
        number += 1
        total += len(line)
        if len(line) > _MAX_CSV_LINE:
            raise DataError(f"{label}: line {number} is longer than {_MAX_CSV_LINE} characters")
        if total > MAX_CSV_BYTES:
            raise DataError(f"{label}: more than {MAX_CSV_BYTES} characters (MAX_CSV_BYTES; it grew while read)")
        yield line


def _demo_key(cell: str, label: str, line: int) -> object:
    """The demo id of a cell: a finite number (so that "1" and "1.0" agree) or a non-empty string.

    NaN is refused rather than made one id: every NaN differs from every other,
    so ``nan`` rows could be one demonstration or one per row, and neither is
    what a file that wrote them meant.
    """
    if _is_number(cell):
        value = float(cell)
        if math.isfinite(value):
            return value
    elif cell:
        return cell
    shown = repr(cell) if cell else "empty"
    raise DataError(f"{label}: line {line}: demo id {shown}; an id must be a finite number or a non-empty string")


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


@dataclass
class _Table:
    """A CSV file's rows as read: values as packed doubles (8 bytes each), demo ids as one integer per row."""

    label: str
    header: list[str] | None = None
    width: int | None = None  # cells per row, set by the first row
    demo_col: int | None = None
    time_col: int | None = None
    value_cols: list[int] = field(default_factory=list)  # every column but the demo id, set by the first data row
    values: array = field(default_factory=lambda: array("d"))
    ids: array = field(default_factory=lambda: array("q"))
    id_index: dict[object, int] = field(default_factory=dict)
    n_rows: int = 0

    def add(self, cells: list[str], line: int) -> None:
        """One data row, ``line`` the line it ended on (the one a user looks for)."""
        label = self.label
        if self.n_rows == 0:
            self.demo_col, self.time_col = _column_roles(self.header, label)
            self.value_cols = [j for j in range(len(cells)) if j != self.demo_col]
        if len(cells) != self.width:
            raise DataError(f"{label}: line {line} has {len(cells)} values, expected {self.width}")
        for j in self.value_cols:
            try:
                self.values.append(float(cells[j]))
            except ValueError:
                raise DataError(f"{label}: line {line}, column {j + 1}: {cells[j]!r} is not a number") from None
        if self.demo_col is not None:
            key = _demo_key(cells[self.demo_col], label, line)
            if key not in self.id_index:
                check_demo_count(len(self.id_index) + 1, f"{label}: line {line}: a new demo id makes")
                self.id_index[key] = len(self.id_index)
            self.ids.append(self.id_index[key])
        self.n_rows += 1


def _read_table(path: Path, label: str) -> _Table:
    """Every row of the CSV file ``path``: the header (a first row with a non-numeric cell) apart."""
    table = _Table(label)
    try:
        with io.TextIOWrapper(open_regular(path, error=DataError, what=".csv file"), "utf-8-sig", newline="") as f:
            reader = csv.reader(_csv_lines(f, label))
            for row in reader:
                cells = [c.strip() for c in row]
                if not any(cells) or cells[0].startswith("#"):
                    continue
                if table.width is None:
                    table.width = len(cells)
                    if not all(_is_number(c) for c in cells):
                        table.header = cells
                        continue
                table.add(cells, reader.line_num)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{label} is not a valid .csv file ({one_line(exc)})") from None
    return table


def _parse_csv(path: Path, label: str) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """One CSV file -> ``(positions, time or None)`` per demonstration in it.

    The whole file is parsed on the first ``next``.
    """
    table = _read_table(path, label)
    if table.width is None:
        raise DataError(f"{label} is empty")
    if table.n_rows == 0:
        raise DataError(f"{label} has a header but no data rows")
    n_rows, value_cols = table.n_rows, table.value_cols
    t_at = value_cols.index(table.time_col) if table.time_col is not None else None
    pos_at = [k for k in range(len(value_cols)) if k != t_at]
    if not pos_at:
        only = ", ".join(repr(h) for h in table.header or ())
        raise DataError(f"{label} has no position columns (only {only})")

    rows = np.frombuffer(table.values, dtype=np.float64).reshape(n_rows, len(value_cols))
    bounds = np.array([0, n_rows])
    if table.demo_col is not None:
        keys = np.frombuffer(table.ids, dtype=np.int64)
        if np.any(keys[1:] < keys[:-1]):
            # Rows of a demo apart: gather them, keeping their order.
            order = np.argsort(keys, kind="stable")
            rows, keys = rows[order], keys[order]
        bounds = np.concatenate([[0], np.flatnonzero(np.diff(keys)) + 1, [n_rows]])
    for start, stop in itertools.pairwise(bounds):
        demo = rows[start:stop]
        if t_at is None:
            yield demo, None
        else:
            yield demo[:, pos_at], demo[:, t_at].copy()


def _csv_files(path: Path) -> tuple[list[Path], str]:
    """The CSV files that ``path`` names, and the label prefix of their demos."""
    if path.is_dir():
        # Each file is at least one demonstration: at most MAX_DEMOS are listed.
        found = (p for p in path.iterdir() if p.suffix.lower() == ".csv")
        files = sorted(itertools.islice(found, MAX_DEMOS + 1))
        check_demo_count(len(files), f"{path.name}: its .csv files make at least")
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
    path = existing_file(path, ".csv")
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
    hook: ReadHook | None = None,
) -> Demonstrations:
    """Demonstrations from one CSV file, or from a folder of CSV files (see module doc)."""
    max_samples = check_max_samples(max_samples)
    path = Path(path)
    files, prefix = _csv_files(path)

    def demos() -> Iterator[RawDemo]:
        index = 0
        for file in files:
            for pos, t in _parse_csv(file, f"{prefix}{file.name}"):
                yield RawDemo(f"{prefix}{file.name}: demo {index}", pos, t)
                index += 1

    return assemble(path.name, demos(), dt, columns, max_samples=max_samples, hook=hook)
