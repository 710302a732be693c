"""Sweeps: data sets × seeds × grids of ``FitConfig`` / ``ModelConfig`` fields, resumable, on any executor.

``sdsef sweep SPEC.toml --out DIR [--cluster ADDRESS|local[:N]]`` (:func:`run_sweep`)
fits one policy per cell and writes, into ``DIR``:

* ``cells/<data>_<setting>_seed<k>.sdsef`` and ``.json``: each finished cell's
  model and its done-record (identity, the model's SHA-256, the metrics row);
  a failed cell leaves ``.failed.json`` with its error instead;
* ``cells.csv``: one metrics row per cell;
* ``results.csv`` and ``results.md``: mean ± std over seeds per data set and setting.

Run again with the same spec, it skips every finished cell and fits the rest.
The pieces: :mod:`~sdsef.sweep.spec` (the TOML file), :mod:`~sdsef.sweep.cells`
(the cells on disk, resume), :mod:`~sdsef.sweep.worker` (one cell on a worker),
:mod:`~sdsef.sweep.run` (the driver), :mod:`~sdsef.sweep.report` (the tables).
"""

from sdsef.sweep.cells import Cell, cells_of
from sdsef.sweep.run import RESULT_FILES, SweepSummary, run_sweep
from sdsef.sweep.spec import DataSet, Setting, SweepSpec, load_spec, parse_spec

__all__ = [
    "RESULT_FILES",
    "Cell",
    "DataSet",
    "Setting",
    "SweepSpec",
    "SweepSummary",
    "cells_of",
    "load_spec",
    "parse_spec",
    "run_sweep",
]
