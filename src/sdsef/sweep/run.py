"""Running a sweep: load the data, skip the finished cells, fit the rest anywhere, write the tables.

Cells are fitted by :func:`~sdsef.sweep.worker.fit_cell` on any
:class:`concurrent.futures.Executor` (a Dask cluster's, :mod:`sdsef.parallel.cluster`;
None: in this process, one after the other), through
:func:`sdsef.parallel.executors.iter_outcomes`: a cell whose worker is lost is
submitted again, at most ``retries`` times; a cell that fails (its fit raised,
or its worker was lost once too often) is recorded as failed with its error
and the sweep goes on. The model and done-record of each finished cell are
written here as it arrives (:mod:`sdsef.sweep.cells`), so an interrupted sweep
keeps every cell finished so far, and running it again fits only the rest.

Whatever a worker sends back is checked before it is recorded
(:func:`~sdsef.sweep.worker.checked`): an answer of the wrong type, a row
missing a metric or holding a non-finite one, a model that does not load back,
or any exception while the cell is recorded fails that cell alone, with a
one-line reason in its row and ``.failed.json``; the other cells go on.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path

from sdsef.core.errors import SdsefError
from sdsef.core.modelfile import atomic_write_files
from sdsef.core.outputs import check_output, data_inputs
from sdsef.core.progress import Progress
from sdsef.parallel.executors import DEFAULT_RETRIES, MAX_IN_FLIGHT, InlineExecutor, Outcome, error_line, iter_outcomes
from sdsef.sweep import worker
from sdsef.sweep.cells import (
    Cell,
    cells_of,
    check_cell_files,
    demos_digest,
    finished,
    identity,
    write_failed,
    write_finished,
)
from sdsef.sweep.report import aggregate, render_cells_csv, render_markdown, render_results_csv
from sdsef.sweep.spec import SweepSpec, load_spec

__all__ = ["RESULT_FILES", "SweepSummary", "run_sweep"]

#: The tables a sweep writes into its output folder (beside ``cells/``).
RESULT_FILES = ("cells.csv", "results.csv", "results.md")


@dataclass
class SweepSummary:
    """What a run of a sweep did.

    Attributes:
        out: the output folder.
        rows: one row per cell, in the spec's order (``cells.csv``).
        fitted: cells fitted by this run; ``skipped``: found finished; ``failed``: recorded as failed.
        lost: tries lost with their worker (and submitted again, or counted in a failure).
    """

    out: Path
    rows: list[dict] = field(default_factory=list)
    fitted: int = 0
    skipped: int = 0
    failed: int = 0
    lost: int = 0

    def text(self) -> str:
        """One line: the counts."""
        return (
            f"{len(self.rows)} cells: {self.fitted} fitted, {self.skipped} already finished, {self.failed} failed"
            + (f"; {self.lost} tries lost with their worker and retried" if self.lost else "")
        )


def _row(cell: Cell, spec: SweepSpec, status: str, tries: int, metrics: dict | None = None, error: str = "") -> dict:
    # The metrics first: a row from a worker or a record cannot overwrite the cell's own identity.
    row = {k: v for k, v in (metrics or {}).items() if not k.endswith("_per_demo")}
    row.update(data=cell.data.name, setting=cell.setting.id, seed=cell.seed)
    row.update({k: cell.setting.values.get(k) for k in spec.varied})
    row.update(status=status, tries=tries, model=cell.model_name if status == "ok" else "", error=error)
    return row


def _load_data(spec: SweepSpec) -> tuple[dict, dict[str, str]]:
    """``({name: demos}, {name: error})``: a data set that fails to load fails only its own cells."""
    from sdsef.data import load_demos

    demos, errors = {}, {}
    for d in spec.data:
        try:
            demos[d.name] = load_demos(d.spec, dt=d.dt, columns=d.columns)
        except SdsefError as e:  # the message names the file and the problem
            errors[d.name] = error_line(e)
        except Exception as e:  # a bug in a loader is still only this data set's failure
            errors[d.name] = f"data {d.spec}: {error_line(e)}"
    return demos, errors


def _resumed(folder: Path, cell: Cell, ident: dict, spec: SweepSpec) -> dict | None:
    """The row of ``cell`` if an earlier run finished it; None (fit it again) if not, or its row is not one."""
    row = finished(folder, cell, ident)
    try:
        return None if row is None else worker.checked_row(row, spec.starts, "its record's row")
    except SdsefError:  # a record edited or damaged in a way its checksum of the model cannot see
        return None


def _check_outputs(spec: SweepSpec, out: Path) -> Path:
    """``out/cells``, after checking that no output is an input (the spec, a data file) and every cell file is regular."""
    inputs: list[str | os.PathLike] = [spec.path]
    for d in spec.data:
        inputs += data_inputs(d.spec)
    for name in RESULT_FILES:
        check_output(out / name, inputs, what="sweep output")
    cells = out / "cells"
    if cells.exists() and not cells.is_dir():
        raise SdsefError(f"{cells}: exists and is not a folder")
    cells.mkdir(exist_ok=True)
    for cell in cells_of(spec):  # before anything is read or written: one odd file refuses the sweep
        check_cell_files(cells, cell)
    return cells


def run_sweep(
    spec: SweepSpec | str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    executor: Executor | None = None,
    retries: int = DEFAULT_RETRIES,
    progress: bool = True,
    on_cell: Callable[[dict, Outcome | None], None] | None = None,
) -> SweepSummary:
    """Run the sweep ``spec`` (a :class:`~sdsef.sweep.spec.SweepSpec` or its TOML file) into ``out_dir``.

    Writes ``out_dir/cells/<cell>.sdsef`` and ``.json`` per finished cell, and
    ``cells.csv``, ``results.csv`` and ``results.md`` (:mod:`sdsef.sweep.report`);
    a cell finished by an earlier run with the same identity is skipped.

    Args:
        executor: where to fit (None: in this process).
        retries: how often a cell whose worker is lost is submitted again.
        progress: a progress bar over the cells on stderr.
        on_cell: called in this process as ``on_cell(row, outcome)`` after each
            cell this run fits or fails (``outcome`` None for a data set that
            did not load); ``outcome.pid`` is the worker's process id.

    Raises:
        ConfigError: a bad spec (before anything is written).
        SdsefError: an output that cannot be written or is an input, or a file
            under a cell's name in ``cells/`` that is not a regular file
            (:func:`~sdsef.sweep.cells.check_cell_files`; before anything is fitted).
    """
    from sdsef.bench.jobs import out_folder

    spec = spec if isinstance(spec, SweepSpec) else load_spec(spec)
    out = out_folder(out_dir)
    folder = _check_outputs(spec, out)
    demos, load_errors = _load_data(spec)
    summary = SweepSummary(out)
    rows: dict[str, dict] = {}
    todo: list[tuple[Cell, dict]] = []
    for cell in cells_of(spec):
        if cell.data.name in load_errors:
            error = _record_failure(folder, cell, None, load_errors[cell.data.name], 0)
            rows[cell.stem] = _row(cell, spec, "failed", 0, error=error)
            summary.failed += 1
            if on_cell is not None:
                on_cell(rows[cell.stem], None)
            continue
        ident = identity(cell, demos_digest(demos[cell.data.name]), spec.starts)
        metrics = _resumed(folder, cell, ident, spec)
        if metrics is None:
            todo.append((cell, ident))
        else:
            rows[cell.stem] = _row(cell, spec, "ok", 0, metrics)
            summary.skipped += 1

    bar = Progress(progress, spec.n_cells, f"sweep {spec.path.name}", unit="cell", leave=True)
    try:
        if spec.n_cells > len(todo):
            bar.update(spec.n_cells - len(todo), status="finished earlier or data failed")
        _fit_cells(todo, demos, spec, folder, executor, retries, summary, rows, bar, on_cell)
    finally:
        bar.close()
    summary.rows = [rows[c.stem] for c in cells_of(spec) if c.stem in rows]
    _write_tables(spec, out, summary)
    return summary


def _fit_cells(todo, demos, spec, folder, executor, retries, summary, rows, bar, on_cell) -> None:
    """Fit ``todo`` on ``executor`` and record each cell as it finishes or fails."""
    inline = executor is None
    args = [(demos[cell.data.name], cell.config, spec.starts) for cell, _ in todo]
    outcomes = iter_outcomes(
        InlineExecutor() if inline else executor,
        worker.fit_cell,
        args,
        retries=retries,
        max_in_flight=1 if inline else MAX_IN_FLIGHT,
    )
    try:
        for outcome in outcomes:
            cell, ident = todo[outcome.index]
            tries = len(outcome.lost) + (1 if outcome.pid is not None else 0)
            summary.lost += len(outcome.lost)
            row, error = _record(folder, cell, ident, outcome, demos, spec) if outcome.ok else (None, outcome.message)
            if row is not None:
                rows[cell.stem] = _row(cell, spec, "ok", tries, row)
                summary.fitted += 1
            else:
                rows[cell.stem] = _row(
                    cell, spec, "failed", tries, error=_record_failure(folder, cell, ident, error, tries)
                )
                summary.failed += 1
            bar.update(status=f"{cell.stem} {rows[cell.stem]['status']}")
            if on_cell is not None:
                on_cell(rows[cell.stem], outcome)
    finally:
        outcomes.close()


def _record(folder: Path, cell: Cell, ident: dict, outcome: Outcome, demos: dict, spec: SweepSpec):
    """Check a worker's answer and write the finished cell: ``(its row, "")``, or ``(None, why it failed)``."""
    try:
        result, row = worker.checked(outcome.value, demos[cell.data.name], spec.starts)
        write_finished(folder, cell, ident, result, demos[cell.data.name], row)
    except Exception as e:  # whatever the answer held, it fails this cell only
        return None, error_line(e)
    return row, ""


def _record_failure(folder: Path, cell: Cell, ident: dict | None, error: str, tries: int) -> str:
    """Write the cell's failure record; ``error``, and why the record could not be written if it could not."""
    try:
        write_failed(folder, cell, ident, error, tries)
    except Exception as e:  # the row still says why the cell failed
        return f"{error}; its failure record was not written ({error_line(e)})"
    return error


def _write_tables(spec: SweepSpec, out: Path, summary: SweepSummary) -> None:
    entries = aggregate(spec, summary.rows)
    atomic_write_files(
        [
            (out / "cells.csv", render_cells_csv(spec, summary.rows).encode()),
            (out / "results.csv", render_results_csv(spec, entries).encode()),
            (out / "results.md", render_markdown(spec, entries, summary.rows, summary.text()).encode()),
        ]
    )
