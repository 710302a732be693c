"""The LASA benchmark: fit every shape, score it, check its stability, draw it.

:func:`run_lasa_bench` (``sdsef bench lasa``) fits one policy per LASA shape,
evaluates it with the paper's protocol (:func:`sdsef.analysis.evaluation.evaluate`:
RMSE, average DTW distance and Fréchet distance of the Euler rollouts from each
demonstration's start, in LASA units), checks that random starts in a box three
times the data's range reach the goal (:func:`sdsef.analysis.stability.check_convergence`),
and writes to one folder:

* ``results.json`` and ``results.csv``: one row per shape (metric means and
  per-demonstration values, fit time, steps, stop reason, stability);
* ``results.md``: the table for people, with medians and means over all
  demonstrations, the reference numbers side by side where a reference table
  is given, the total wall time and the environment it ran in;
* ``boxplot.png`` (the three metrics over all demonstrations), ``fields.png``
  (every shape in one grid) and ``shape_<name>.png`` per shape;
* ``model_<name>.sdsef`` per shape (``sdsef evaluate`` / ``sdsef plot`` read it).

The pieces: :mod:`~sdsef.bench.jobs` (one task fitted, scored, checked and
drawn; many of them, in this process or in workers), :mod:`~sdsef.bench.lasa`
(the experiment), :mod:`~sdsef.bench.reference` (the reference table, a
markdown file such as ``shared/reference/lasa_reference.md``),
:mod:`~sdsef.bench.report` (CSV and markdown) and :mod:`~sdsef.bench.machine`
(where it ran).
"""

from sdsef.bench.jobs import METRICS, bench_task, out_folder, run_jobs
from sdsef.bench.lasa import run_lasa_bench
from sdsef.bench.machine import default_workers, environment_info
from sdsef.bench.reference import parse_reference_table, read_reference
from sdsef.bench.report import CSV_COLUMNS, potential_text, render_csv, render_markdown, steps_text

__all__ = [
    "CSV_COLUMNS",
    "METRICS",
    "bench_task",
    "default_workers",
    "environment_info",
    "out_folder",
    "parse_reference_table",
    "potential_text",
    "read_reference",
    "render_csv",
    "render_markdown",
    "run_jobs",
    "run_lasa_bench",
    "steps_text",
]
