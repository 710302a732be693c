"""A sweep's cells on disk: a finished cell is its model file and a done-record naming the file's SHA-256.

For cell ``STEM`` (``<data>_<setting>_seed<k>``) the folder ``cells/`` holds

* ``STEM.sdsef``: the model (:func:`sdsef.io.save`, written atomically);
* ``STEM.json``: the done-record, written atomically *after* the model:
  the cell's identity (its data's source and SHA-256, the whole
  ``FitConfig``, the stability starts), the SHA-256 of the model file, and
  the cell's metrics row.

A cell is finished when its record parses, its identity is the one asked for
now and every file it names has the recorded checksum (:func:`finished`); a
run killed at any moment leaves either no record (the cell is fitted again)
or a complete one. Anything else in the folder (a record of other data or
another configuration, a truncated model, a stale failure record
``STEM.failed.json``) means the cell is fitted again and its files replaced.
The folder is untrusted like any file: records are read as bounded JSON only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sdsef.modelfile import atomic_write_bytes
from sdsef.sweep.spec import DataSet, Setting, SweepSpec

__all__ = [
    "RECORD_FORMAT",
    "Cell",
    "cells_of",
    "demos_digest",
    "finished",
    "identity",
    "write_failed",
    "write_finished",
]

RECORD_FORMAT = "sdsef-sweep-cell"
_RECORD_VERSION = 1
_MAX_RECORD_BYTES = 4 << 20


@dataclass(frozen=True)
class Cell:
    """One fit of a sweep: a data set, a setting and a seed."""

    data: DataSet
    setting: Setting
    seed: int

    @property
    def stem(self) -> str:
        return f"{self.data.name}_{self.setting.id}_seed{self.seed}"

    @property
    def config(self) -> Any:
        """The cell's :class:`~sdsef.training.FitConfig` (its setting with its seed)."""
        return replace(self.setting.config, seed=self.seed)

    @property
    def model_name(self) -> str:
        return f"{self.stem}.sdsef"


def cells_of(spec: SweepSpec) -> list[Cell]:
    """Every cell of ``spec``: data set by data set, setting by setting, seed by seed."""
    return [Cell(d, s, seed) for d in spec.data for s in spec.settings for seed in spec.seeds]


def demos_digest(demos) -> str:
    """SHA-256 of the demonstrations as fitted (each trajectory's shape and float64 bytes, and dt)."""
    h = hashlib.sha256(repr(float(demos.dt)).encode())
    for t in demos.trajectories:
        h.update(repr(t.shape).encode())
        h.update(t.astype("<f8").tobytes())
    return h.hexdigest()


def identity(cell: Cell, digest: str, starts: int) -> dict:
    """What a finished cell's record must match: data (source and SHA-256), configuration, stability starts."""
    ident = {
        "data": cell.data.source(),
        "data_sha256": digest,
        "config": dataclasses.asdict(cell.config),
        "starts": starts,
    }
    return json.loads(json.dumps(ident))  # as it reads back from a record (lists, not tuples)


def _sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def finished(folder: Path, cell: Cell, ident: dict) -> dict | None:
    """The metrics row of ``cell`` if it is finished in ``folder`` with identity ``ident``, else None."""
    path = folder / f"{cell.stem}.json"
    try:
        if path.stat().st_size > _MAX_RECORD_BYTES:
            return None
        record = json.loads(path.read_bytes())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        return None
    if record.get("version") != _RECORD_VERSION or record.get("identity") != ident:
        return None
    files, row = record.get("files"), record.get("row")
    if not isinstance(files, dict) or not files or not isinstance(row, dict):
        return None
    for name, digest in files.items():
        if not isinstance(name, str) or "/" in name or "\\" in name or name.startswith("."):
            return None
        if _sha256(folder / name) != digest:
            return None
    return row


def write_finished(folder: Path, cell: Cell, ident: dict, result, demos, row: dict) -> None:
    """Save the cell's model, then its done-record (both atomically), and drop a failure record it had."""
    from sdsef.io import save

    model = folder / cell.model_name
    save(result.policy, model, config=cell.config, source=cell.data.source(), demos=demos, extra=result.record())
    digest = _sha256(model)
    record = {
        "format": RECORD_FORMAT,
        "version": _RECORD_VERSION,
        "cell": cell.stem,
        "identity": ident,
        "files": {cell.model_name: digest},
        "row": row,
    }
    atomic_write_bytes(folder / f"{cell.stem}.json", (json.dumps(record, indent=1) + "\n").encode())
    (folder / f"{cell.stem}.failed.json").unlink(missing_ok=True)


def write_failed(folder: Path, cell: Cell, ident: dict | None, error: str, tries: int) -> None:
    """Record why ``cell`` failed (``STEM.failed.json``; never read back: a failed cell is fitted again)."""
    record = {"format": f"{RECORD_FORMAT}-failure", "cell": cell.stem, "identity": ident, "error": error}
    record["tries"] = tries
    atomic_write_bytes(folder / f"{cell.stem}.failed.json", (json.dumps(record, indent=1) + "\n").encode())
