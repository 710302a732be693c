"""The reference numbers a benchmark is put side by side with: a markdown table read at run time.

The table (the authors' code on the same protocol, for the LASA benchmark) is
a file of the user's, passed explicitly (``sdsef bench lasa --reference FILE``):
nothing of it ships with the package.
"""

from __future__ import annotations

import os
import re

from sdsef.core.errors import ConfigError
from sdsef.core.inputs import read_regular

__all__ = ["MAX_REFERENCE_BYTES", "parse_reference_table", "read_reference"]

#: The largest reference table read: LASA's is 3 kB; a table a hundred times as long is still a table.
MAX_REFERENCE_BYTES = 1 << 20

# A cell's number: anchored, with no two quantifiers over the same characters, so that
# matching is linear in the cell's length (a long cell of spaces cannot backtrack).
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


def _column_key(header: str) -> str:
    h = header.strip().lower()
    if h == "shape":
        return "shape"
    if "rmse" in h:
        return "rmse"
    if "dtw" in h:
        return "dtwd"
    if h.startswith("fr"):  # Fréchet / Frechet
        return "frechet"
    if h in ("train s", "train seconds", "fit s"):
        return "train_seconds"
    return re.sub(r"[^a-z0-9]+", "_", h).strip("_")


def _number(cell: str) -> float | None:
    text = cell.strip().rstrip("*").rstrip()  # a trailing footnote mark is allowed
    return float(text) if _NUMBER.fullmatch(text) else None


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _is_rule(line: str) -> bool:
    """Whether ``line`` is a table's header rule (``|---|:--:|``): only bars, colons, dashes and blanks."""
    text = line.strip()
    return "-" in text and not text.strip("|:- \t")


def parse_reference_table(text: str) -> dict[str, dict[str, float | None]]:
    """The first markdown table of ``text`` with a ``shape`` column, as ``{shape: {key: value}}``.

    Column headers become keys: ``rmse``, ``dtwd``, ``frechet``, ``train_seconds``,
    else the header in snake case. Cells that are not numbers (a trailing ``*``
    footnote mark is allowed) become None. Linear in the length of ``text``.
    """
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if not line.lstrip().startswith("|"):
            continue
        header = [_column_key(c) for c in _cells(line)]
        if "shape" not in header or i + 1 >= len(lines) or not _is_rule(lines[i + 1]):
            continue
        table: dict[str, dict[str, float | None]] = {}
        for row in lines[i + 2 :]:
            if not row.lstrip().startswith("|"):
                break
            cells = _cells(row)
            if len(cells) != len(header):
                continue
            values = dict(zip(header, cells))
            name = values.pop("shape")
            table[name] = {k: _number(v) for k, v in values.items()}
        return table
    return {}


def read_reference(path: str | os.PathLike | None) -> dict[str, dict[str, float | None]]:
    """The reference table at ``path`` (None: no table, ``{}``).

    Given explicitly, a reference that cannot be used is a mistake, found before any
    work: a :class:`~sdsef.core.errors.ConfigError` in one line for a path that is not a
    regular file (a FIFO, a device, a folder, nothing), a file over
    :data:`MAX_REFERENCE_BYTES`, text that is not UTF-8, or text without a markdown
    table that has a ``shape`` column.
    """
    if path is None:
        return {}
    what = "reference table"
    raw = read_regular(path, MAX_REFERENCE_BYTES, error=ConfigError, what=what)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{os.fspath(path)}: {what} is not UTF-8 text (byte {e.start})") from None
    table = parse_reference_table(text)
    if not table:
        raise ConfigError(f"{os.fspath(path)}: no markdown table with a 'shape' column and a header rule (|---|)")
    return table
