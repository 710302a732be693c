"""A sweep's cells on disk: a finished cell is its model file and a done-record naming the file's SHA-256.

For cell ``STEM`` (``<data>_<setting>_seed<k>``) the folder ``cells/`` holds

* ``STEM.sdsef``: the model (:func:`sdsef.model.io.save`, written atomically);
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
The folder is untrusted like any file. sdsef writes only regular files
there (by renaming complete ones into place), so anything else under a cell's
names (a FIFO, a device, a socket, a folder, a symbolic link, to
``/dev/zero`` or anywhere) is a mistake or an attack: the sweep refuses it in
one line naming the file before it fits anything (:func:`check_cell_files`),
rather than block on it, read it without end or write through it. Records are
read as bounded JSON only (at most 4 MiB; a record names exactly the cell's own
model), and a model file is hashed in pieces, at most
:data:`~sdsef.core.modelfile.MAX_FILE_BYTES` of it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from sdsef.core.errors import SdsefError
from sdsef.core.inputs import open_regular, read_regular, regular_size
from sdsef.core.modelfile import MAX_FILE_BYTES, atomic_write_bytes
from sdsef.sweep.spec import DataSet, Setting, SweepSpec

__all__ = [
    "RECORD_FORMAT",
    "Cell",
    "cells_of",
    "check_cell_files",
    "demos_digest",
    "finished",
    "identity",
    "write_failed",
    "write_finished",
]

RECORD_FORMAT = "sdsef-sweep-cell"
_RECORD_VERSION = 1
_MAX_RECORD_BYTES = 4 << 20
_PIECE = 1 << 20  # bytes hashed at a time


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


def _files(folder: Path, cell: Cell) -> tuple[Path, Path, Path]:
    """The cell's record, model and failure record."""
    return folder / f"{cell.stem}.json", folder / cell.model_name, folder / f"{cell.stem}.failed.json"


def check_cell_files(folder: Path, cell: Cell) -> None:
    """SdsefError (one line naming the file) if a file of ``cell`` exists and is not a regular file.

    Checked without following links (``lstat``): a link is refused too, since
    the sweep would otherwise read a record through it, or write a model
    through it onto whatever it names.
    """
    for path in _files(folder, cell):
        if path.is_symlink():
            raise SdsefError(
                f"{path}: a symbolic link in a sweep's cells folder; sdsef writes only regular files there "
                "(remove it and run again)"
            )
        if os.path.lexists(path):
            regular_size(path, what="sweep cell file")  # refuses, naming what it is (a FIFO, a device, ...)


def _sha256(path: Path) -> str | None:
    """SHA-256 of the regular file ``path``, read in pieces; None if it is missing or over MAX_FILE_BYTES.

    Anything but a regular file is refused (SdsefError), never read.
    """
    if not path.exists():
        return None
    h = hashlib.sha256()
    with open_regular(path, what="sweep cell file") as f:
        if os.fstat(f.fileno()).st_size > MAX_FILE_BYTES:
            return None
        total = 0
        try:
            while piece := f.read(_PIECE):
                total += len(piece)
                if total > MAX_FILE_BYTES:  # it grew while read
                    return None
                h.update(piece)
        except OSError as e:
            raise SdsefError(f"{path}: cannot be read ({e.strerror})") from None
    return h.hexdigest()


def finished(folder: Path, cell: Cell, ident: dict) -> dict | None:
    """The metrics row of ``cell`` if it is finished in ``folder`` with identity ``ident``, else None.

    Raises SdsefError (one line naming it) for a file of the cell's that is not
    a regular file (:func:`check_cell_files`).
    """
    check_cell_files(folder, cell)
    path, model, _ = _files(folder, cell)
    if not path.exists() or regular_size(path, what="sweep cell record") > _MAX_RECORD_BYTES:
        return None  # not sdsef's record (it writes none that large): the cell is fitted again
    raw = read_regular(path, _MAX_RECORD_BYTES, what="sweep cell record")
    try:
        record = json.loads(raw)
    except (ValueError, RecursionError):
        return None
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        return None
    if record.get("version") != _RECORD_VERSION or record.get("identity") != ident:
        return None
    files, row = record.get("files"), record.get("row")
    # The record names the cell's own model and nothing else: a record naming other files
    # (any number of them, any size) would make the scan hash whatever it lists.
    if not isinstance(files, dict) or list(files) != [cell.model_name] or not isinstance(row, dict):
        return None
    if _sha256(model) != files[cell.model_name]:
        return None
    return row


def write_finished(folder: Path, cell: Cell, ident: dict, result, demos, row: dict) -> None:
    """Save the cell's model, check that it loads back, then write its done-record; drop a failure record it had.

    Both files are written atomically, the record last. Raises (SdsefError for
    what the result got wrong) if the model cannot be written or loaded back,
    or the record would not be finite JSON of at most 4 MiB; a model written
    by this call is then removed, so the cell is fitted again by the next run.
    """
    from sdsef.model.io import load, save

    record_path, model, failed = _files(folder, cell)
    saved = False
    try:
        save(result.policy, model, config=cell.config, source=cell.data.source(), demos=demos, extra=result.record())
        saved = True
        load(model)  # a model nothing can load is no finished cell
        record = {
            "format": RECORD_FORMAT,
            "version": _RECORD_VERSION,
            "cell": cell.stem,
            "identity": ident,
            "files": {cell.model_name: _sha256(model)},
            "row": row,
        }
        try:
            data = (json.dumps(record, indent=1, allow_nan=False) + "\n").encode()
        except (TypeError, ValueError) as e:
            raise SdsefError(f"{record_path}: the cell's row is not JSON of finite numbers ({e})") from None
        if len(data) > _MAX_RECORD_BYTES:
            raise SdsefError(f"{record_path}: the cell's record would be {len(data)} bytes, over {_MAX_RECORD_BYTES}")
    except BaseException:
        if saved and model.is_file() and not model.is_symlink():
            model.unlink(missing_ok=True)
        raise
    atomic_write_bytes(record_path, data)
    failed.unlink(missing_ok=True)


def write_failed(folder: Path, cell: Cell, ident: dict | None, error: str, tries: int) -> None:
    """Record why ``cell`` failed (``STEM.failed.json``; never read back: a failed cell is fitted again)."""
    record = {"format": f"{RECORD_FORMAT}-failure", "cell": cell.stem, "identity": ident, "error": error}
    record["tries"] = tries
    atomic_write_bytes(folder / f"{cell.stem}.failed.json", (json.dumps(record, indent=1) + "\n").encode())
