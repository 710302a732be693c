"""The reference numbers a benchmark is put side by side with: a markdown table read at run time.

The table (the authors' code on the same protocol, for the LASA benchmark) is
a file of the user's, passed explicitly (``sdsef bench lasa --reference FILE``):
nothing of it ships with the package.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

__all__ = ["parse_reference_table", "read_reference"]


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
    match = re.fullmatch(r"\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*\**\s*", cell)
    return float(match.group(1)) if match else None


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def parse_reference_table(text: str) -> dict[str, dict[str, float | None]]:
    """The first markdown table of ``text`` with a ``shape`` column, as ``{shape: {key: value}}``.

    Column headers become keys: ``rmse``, ``dtwd``, ``frechet``, ``train_seconds``,
    else the header in snake case. Cells that are not numbers (a trailing ``*``
    footnote mark is allowed) become None.
    """
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if not line.lstrip().startswith("|"):
            continue
        header = [_column_key(c) for c in _cells(line)]
        if "shape" not in header or i + 1 >= len(lines):
            continue
        if not re.fullmatch(r"\s*\|?[\s:|-]+\|?\s*", lines[i + 1]):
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
    """The reference table at ``path``; empty when there is no such file (or ``path`` is None)."""
    if path is None:
        return {}
    try:
        return parse_reference_table(Path(path).read_text(encoding="utf-8"))
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        return {}
