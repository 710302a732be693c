"""The LASA experiment (``sdsef bench lasa``): every shape one job, then the overview and the results files."""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from sdsef.bench.jobs import METRICS, out_folder, run_jobs
from sdsef.bench.machine import default_workers, environment_info
from sdsef.bench.reference import read_reference
from sdsef.bench.report import render_csv, render_markdown
from sdsef.core.errors import ConfigError
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.core.outputs import check_output
from sdsef.data.lasa import LASA_SHAPES, load_lasa
from sdsef.plot.policy import plot_grid, plot_metric_boxplot
from sdsef.training import FitConfig

__all__ = ["run_lasa_bench"]


def _check_arguments(
    shapes: Sequence[str] | None, workers: int | None, n_starts: int, reference: str | os.PathLike | None
) -> tuple[list[str], int, dict]:
    """The shapes, the number of processes and the reference table; a ConfigError before any work where one is wrong."""
    shapes = list(LASA_SHAPES if shapes is None else shapes)
    if not shapes:
        raise ConfigError("no LASA shapes to benchmark")
    seen = set()
    for name in shapes:
        if name in seen:
            raise ConfigError(f"LASA shape {name!r} is given twice")
        seen.add(name)
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if n_starts < 1:
        raise ConfigError(f"the stability check needs at least one start, got {n_starts}")
    # Read and parsed now, not after 30 fits: a table that is missing, a FIFO, too large, not
    # UTF-8 or without a table is a mistake, to be found before any fitting.
    table = read_reference(reference)
    return shapes, min(workers, len(shapes)), table


def _reference(reference: str | os.PathLike | None, table: dict, rows: list[dict]) -> dict:
    """The reference table's rows of the benchmarked shapes, and where they came from."""
    return {
        "path": str(reference) if table else None,
        "shapes": {r["shape"]: table[r["shape"]] for r in rows if r["shape"] in table},
    }


def _output_folder(out_dir, shapes: list[str], reference: str | os.PathLike | None, resolve: bool) -> Path:
    """The output folder (absolute with ``resolve``: workers elsewhere write there), created if need be.

    Every file the run will write in it is checked now (:func:`~sdsef.core.outputs.check_output`), not after the fits.
    """
    out = out_folder(out_dir).resolve() if resolve else out_folder(out_dir)
    names = ["results.json", "results.csv", "results.md", "boxplot.png", "fields.png"]
    names += [f"{kind}_{name}.{ext}" for name in shapes for kind, ext in (("shape", "png"), ("model", "sdsef"))]
    inputs = [] if reference is None else [reference]
    for name in names:
        check_output(out / name, inputs, what="bench output")
    return out


def _summary(values: dict[str, list[float]]) -> dict:
    return {m: {"median": float(np.median(v)), "mean": float(np.mean(v)), "n": len(v)} for m, v in values.items()}


def _warn_unstable(rows: list[dict], units: str) -> None:
    for r in rows:
        if r["stability_fraction_reached"] < 1.0:
            print(
                f"sdsef: warning: {r['shape']}: only {r['stability_fraction_reached']:.1%} of "
                f"{r['stability_n_starts']} random starts reached the goal "
                f"(max final distance {r['stability_max_final_distance']:.3g} {units})",
                file=sys.stderr,
            )


def run_lasa_bench(
    shapes: Sequence[str] | None = None,
    out_dir: str | os.PathLike = "runs/lasa",
    config=None,
    workers: int | None = None,
    n_starts: int = 1000,
    progress: bool = True,
    reference: str | os.PathLike | None = None,
    executor: Executor | None = None,
) -> dict:
    """Fit, evaluate, stability-check and draw LASA shapes; write the results to ``out_dir``.

    Each shape is one job (fit, metrics, stability check, its figure and
    model file), done in this process (``workers=1``) or spread over worker
    processes (:func:`sdsef.parallel.fits.map_in_workers`); the overview figures
    and tables are made here once all are done. Files of the same names in
    ``out_dir`` are replaced; other files there are left alone.

    Args:
        shapes: LASA shape names; None is all 30.
        config: the :class:`~sdsef.training.FitConfig` of every fit (None: the default;
            its ``progress`` is overridden by ``progress``).
        workers: processes to fit in; None is :func:`~sdsef.bench.default_workers`.
        n_starts: random starts of each stability check.
        progress: a progress bar over the shapes on stderr (and, with one
            process, each fit's own).
        reference: a markdown table of reference numbers to put side by side
            (:func:`~sdsef.bench.parse_reference_table`); None: no reference columns.
        executor: run the jobs on this :class:`concurrent.futures.Executor` (a cluster's):
            ``workers`` is then what the report says, and the workers must see ``out_dir`` too.

    Returns:
        The document written to ``results.json``.

    Raises:
        ConfigError: bad arguments, an unknown shape or a ``reference`` that cannot
            be read as a table (:func:`~sdsef.bench.read_reference`), all before anything
            is fitted or written.
    """
    start = time.perf_counter()
    shapes, workers, table = _check_arguments(shapes, workers, n_starts, reference)
    config = replace(config or FitConfig(), progress=progress and workers == 1 and executor is None)
    demos_list = [load_lasa(name) for name in shapes]  # unknown names fail before any output
    out = _output_folder(out_dir, shapes, reference, resolve=executor is not None)

    jobs = [(name, {"spec": f"lasa:{name}", "dt": None, "columns": None}, config, n_starts, out) for name in shapes]
    done = run_jobs(jobs, workers, progress, "LASA", executor=executor)
    shapes_wall = time.perf_counter() - start

    rows = [d["row"] for d in done]
    all_values = {m: [x for r in rows for x in r[f"{m}_per_demo"]] for m in METRICS}
    units = demos_list[0].units
    plot_metric_boxplot(all_values, out / "boxplot.png", units=units)
    items = [(n, d["policy"], demos, d["reproductions"]) for n, d, demos in zip(shapes, done, demos_list)]
    plot_grid(items, out / "fields.png", ncols=6)
    wall = time.perf_counter() - start

    doc = {
        "suite": "lasa",
        "units": units,
        "config": asdict(config),
        "n_starts": n_starts,
        "shapes": rows,
        "summary": _summary(all_values),
        "unstable": [r["shape"] for r in rows if r["stability_fraction_reached"] < 1.0],
        "timing": {
            "wall_seconds": wall,
            "shapes_wall_seconds": shapes_wall,
            "overview_figures_wall_seconds": wall - shapes_wall,
            "fit_seconds_sum": float(sum(r["fit_seconds"] for r in rows)),
            "stability_seconds_sum": float(sum(r["stability_seconds"] for r in rows)),
        },
        "environment": environment_info(workers),
        "reference": _reference(reference, table, rows),
    }
    atomic_write_bytes(out / "results.json", (json.dumps(doc, indent=2) + "\n").encode())
    atomic_write_bytes(out / "results.csv", render_csv(rows).encode())
    atomic_write_bytes(out / "results.md", render_markdown(doc).encode())
    _warn_unstable(rows, units)
    return doc
