"""The LASA benchmark: fit every shape, score it, check its stability, draw it.

:func:`run_lasa_bench` (``sdsef bench lasa``) fits one policy per LASA shape
(:func:`sdsef.fit_many.fit_many`), evaluates it with the paper's protocol
(:func:`sdsef.evaluation.evaluate`: RMSE, average DTW distance and Fréchet
distance of the Euler rollouts from each demonstration's start, in LASA units),
checks that random starts in a box three times the data's range reach the goal
(:func:`sdsef.stability.check_convergence`), and writes to one folder:

* ``results.json`` and ``results.csv``: one row per shape (metric means and
  per-demonstration values, fit time, steps, stop reason, stability);
* ``results.md``: the table for people, with medians and means over all
  demonstrations, the reference numbers side by side where there are any,
  the total wall time and the environment it ran in;
* ``boxplot.png`` (the three metrics over all demonstrations), ``fields.png``
  (every shape in one grid) and ``shape_<name>.png`` per shape;
* ``model_<name>.sdsef`` per shape (``sdsef evaluate`` / ``sdsef plot`` read it).

The reference numbers (the authors' code on the same protocol) are read at run
time from ``../shared/reference/lasa_reference.md`` next to the repository, a
markdown table; where that file is absent the reference columns are left out.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from sdsef.errors import ConfigError, SdsefError
from sdsef.modelfile import atomic_write_bytes

__all__ = [
    "CSV_COLUMNS",
    "REFERENCE_PATH",
    "bench_task",
    "default_workers",
    "environment_info",
    "out_folder",
    "parse_reference_table",
    "read_reference",
    "render_markdown",
    "run_jobs",
    "run_lasa_bench",
]

METRICS = ("rmse", "dtwd", "frechet")
_METRIC_TITLES = {"rmse": "RMSE", "dtwd": "avg DTWD", "frechet": "Fréchet"}

#: Where the reference table is looked for: ``<repository>/../shared/reference/``.
REFERENCE_PATH = Path(__file__).resolve().parents[2].parent / "shared" / "reference" / "lasa_reference.md"

#: The columns of ``results.csv``, also the keys of each row of ``results.json``
#: (where the ``*_per_demo`` entries are lists; in the CSV they are ``;``-separated).
CSV_COLUMNS = (
    "shape",
    "n_demos",
    "demo_disagreement",
    "rmse",
    "dtwd",
    "frechet",
    "rmse_per_demo",
    "dtwd_per_demo",
    "frechet_per_demo",
    "fit_seconds",
    "n_steps",
    "best_step",
    "rewinds",
    "stop_reason",
    "best_loss",
    "stability_fraction_reached",
    "stability_max_final_distance",
    "stability_n_starts",
    "stability_seconds",
)


# -- the reference table ----------------------------------------------------------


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


def read_reference(path: str | os.PathLike | None = REFERENCE_PATH) -> dict[str, dict[str, float | None]]:
    """The reference table at ``path``; empty when there is no such file (or ``path`` is None)."""
    if path is None:
        return {}
    try:
        return parse_reference_table(Path(path).read_text(encoding="utf-8"))
    except (FileNotFoundError, IsADirectoryError, NotADirectoryError):
        return {}


# -- the environment ----------------------------------------------------------------


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def environment_info(workers: int) -> dict:
    """Where the benchmark ran: CPU, cores, accelerator, versions and thread settings."""
    import jax
    import jaxlib

    from sdsef import __version__

    devices = jax.devices()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count()
    return {
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "sdsef": __version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in devices],
        "gpu": any(d.platform == "gpu" for d in devices),
        "workers": workers,
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
    }


# -- the run ------------------------------------------------------------------------


class _Bar:
    def __init__(self, enabled: bool, total: int, desc: str):
        self._bar = None
        if enabled:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="shape", file=sys.stderr)

    def update(self, name: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(name)
            self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _check_shapes(shapes: Sequence[str] | None) -> list[str]:
    from sdsef.data.lasa import LASA_SHAPES

    shapes = list(LASA_SHAPES if shapes is None else shapes)
    if not shapes:
        raise ConfigError("no LASA shapes to benchmark")
    seen = set()
    for name in shapes:
        if name in seen:
            raise ConfigError(f"LASA shape {name!r} is given twice")
        seen.add(name)
    return shapes


def out_folder(out_dir) -> Path:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SdsefError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SdsefError(f"{out}: cannot create the output folder ({e.strerror})") from None
    return out


def default_workers() -> int:
    """Processes :func:`run_lasa_bench` uses unless told: 2 on a CPU with 2 cores or more, else 1.

    Measured on the 2-core development CPU: one fit alone keeps ~1.8 cores
    busy, two side by side ~1 each at ~1.5x the time each (see
    :mod:`sdsef.fit_many`); the whole benchmark did the same CPU work either
    way (~14.5 min) and 4 shapes took 60 s with one process against 48 s with
    two. On a GPU one process: each would claim the device's memory.
    """
    import jax

    if jax.default_backend() != "cpu":
        return 1
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        usable = os.cpu_count() or 1
    return min(2, usable)


def bench_task(name: str, source: dict, config, n_starts: int, out: Path) -> dict:
    """Fit, score, check and draw one task: one job, in this process or a worker.

    ``source`` is how to load its data, ``{"spec", "dt", "columns"}`` as for
    :func:`sdsef.data.load_demos` (and as recorded in the model file). Writes
    ``shape_<name>.png`` and ``model_<name>.sdsef`` to ``out``; returns the
    result row (metrics in data units, also the average DTWD as a percentage
    of the data's largest axis range), the policy on the host and the
    reproductions.
    """
    from sdsef.data import load_demos
    from sdsef.data.consistency import disagreement
    from sdsef.evaluation import evaluate
    from sdsef.fit_many import to_host
    from sdsef.io import save
    from sdsef.plot import plot_policy
    from sdsef.stability import check_convergence
    from sdsef.training import train

    demos = load_demos(source["spec"], dt=source["dt"], columns=source["columns"])
    result = train(demos, config)
    evaluation = evaluate(result.policy, demos)
    t = time.perf_counter()
    stability = check_convergence(result.policy, demos, n_starts=n_starts)
    check_seconds = time.perf_counter() - t
    plot_policy(result.policy, demos, out / f"shape_{name}.png", reproductions=evaluation.reproductions)
    # The model too, so that a task that fails a check can be looked into without refitting.
    save(
        result.policy,
        out / f"model_{name}.sdsef",
        config=config,
        source=source,
        demos=demos,
        extra=result.record(),
    )
    lo, hi = demos.bounds()
    largest_range = float(np.max(hi - lo))
    row = {"shape": name, "n_demos": demos.n_demos, "n_dim": demos.n_dim, "largest_range": largest_range}
    # How much the demos contradict each other: a floor under any field's error (sdsef.data.consistency).
    row["demo_disagreement"] = disagreement(demos).relative
    row.update({m: evaluation.mean(m) for m in METRICS})
    row["dtwd_percent_of_range"] = 100.0 * evaluation.dtwd / largest_range
    row.update({f"{m}_per_demo": [d[m] for d in evaluation.per_demo] for m in METRICS})
    row.update(
        fit_seconds=result.seconds,
        n_steps=result.n_steps,
        best_step=result.best_step,
        rewinds=result.rewinds,
        stop_reason=result.stop_reason,
        best_loss=result.best_loss,
        stability_fraction_reached=stability.fraction_reached,
        stability_max_final_distance=stability.max_final_distance,
        stability_n_starts=stability.n_starts,
        stability_seconds=check_seconds,
    )
    # The policy travels back as numpy arrays, for the overview figure.
    return {"row": row, "policy": to_host(result).policy, "reproductions": evaluation.reproductions}


def _steps_text(steps) -> str:
    """How a recorded ``FitConfig.steps`` reads in a results table."""
    return "steps by data size (sdsef.training.resolve)" if steps is None else f"up to {steps} steps"


def _potential_text(model: dict) -> str:
    """How a recorded ``ModelConfig``'s potential reads in a results table (with ε where it has one)."""
    if model["potential"] == "soft-l2":
        return f"soft-l2 (ε {model['epsilon']:g})"
    return model["potential"]


def run_jobs(jobs: list[tuple], workers: int, progress: bool, desc: str) -> list[dict]:
    """:func:`bench_task` on each of ``jobs`` (its arguments), in this process or ``workers`` processes."""
    from sdsef.fit_many import map_in_workers

    bar = _Bar(progress, len(jobs), desc)
    try:
        if workers == 1:
            done = []
            for job in jobs:
                done.append(bench_task(*job))
                bar.update(job[0])
            return done
        return map_in_workers(bench_task, jobs, workers, on_result=lambda i, _: bar.update(jobs[i][0]))
    finally:
        bar.close()


def run_lasa_bench(
    shapes: Sequence[str] | None = None,
    out_dir: str | os.PathLike = "runs/lasa",
    config=None,
    workers: int | None = None,
    n_starts: int = 1000,
    progress: bool = True,
    reference: str | os.PathLike | None = "default",
) -> dict:
    """Fit, evaluate, stability-check and draw LASA shapes; write the results to ``out_dir``.

    Each shape is one job (fit, metrics, stability check, its figure and
    model file), done in this process (``workers=1``) or spread over worker
    processes (:func:`sdsef.fit_many.map_in_workers`); the overview figures
    and tables are made here once all are done. Files of the same names in
    ``out_dir`` are replaced; other files there are left alone.

    Args:
        shapes: LASA shape names; None is all 30.
        config: the :class:`~sdsef.training.FitConfig` of every fit (None: the default;
            its ``progress`` is overridden by ``progress``).
        workers: processes to fit in; None is :func:`default_workers`.
        n_starts: random starts of each stability check.
        progress: a progress bar over the shapes on stderr (and, with one
            process, each fit's own).
        reference: the reference table (markdown) to put side by side;
            ``"default"`` is :data:`REFERENCE_PATH`; None or a missing file:
            no reference columns.

    Returns:
        The document written to ``results.json``.
    """
    from dataclasses import replace

    from sdsef.data.lasa import load_lasa
    from sdsef.plot import plot_grid, plot_metric_boxplot
    from sdsef.training import FitConfig

    start = time.perf_counter()
    shapes = _check_shapes(shapes)
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if n_starts < 1:
        raise ConfigError(f"the stability check needs at least one start, got {n_starts}")
    workers = min(workers, len(shapes))
    config = replace(config or FitConfig(), progress=progress and workers == 1)
    demos_list = [load_lasa(name) for name in shapes]  # unknown names fail before any output
    out = out_folder(out_dir)

    jobs = [(name, {"spec": f"lasa:{name}", "dt": None, "columns": None}, config, n_starts, out) for name in shapes]
    done = run_jobs(jobs, workers, progress, "LASA")
    shapes_wall = time.perf_counter() - start

    rows = [d["row"] for d in done]
    all_values = {m: [x for r in rows for x in r[f"{m}_per_demo"]] for m in METRICS}
    units = demos_list[0].units
    plot_metric_boxplot(all_values, out / "boxplot.png", units=units)
    items = [(n, d["policy"], demos, d["reproductions"]) for n, d, demos in zip(shapes, done, demos_list)]
    plot_grid(items, out / "fields.png", ncols=6)
    wall = time.perf_counter() - start

    if reference == "default":
        reference = REFERENCE_PATH
    ref_table = read_reference(reference)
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
        "reference": {
            "path": str(reference) if ref_table else None,
            "shapes": {r["shape"]: ref_table[r["shape"]] for r in rows if r["shape"] in ref_table},
        },
    }
    atomic_write_bytes(out / "results.json", (json.dumps(doc, indent=2) + "\n").encode())
    atomic_write_bytes(out / "results.csv", _csv(rows).encode())
    atomic_write_bytes(out / "results.md", render_markdown(doc).encode())

    for r in rows:
        if r["stability_fraction_reached"] < 1.0:
            print(
                f"sdsef: warning: {r['shape']}: only {r['stability_fraction_reached']:.1%} of "
                f"{r['stability_n_starts']} random starts reached the goal "
                f"(max final distance {r['stability_max_final_distance']:.3g} {units})",
                file=sys.stderr,
            )
    return doc


def _summary(values: dict[str, list[float]]) -> dict:
    return {m: {"median": float(np.median(v)), "mean": float(np.mean(v)), "n": len(v)} for m, v in values.items()}


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        writer.writerow(
            [";".join(f"{x:.6g}" for x in row[c]) if isinstance(row[c], list) else row[c] for c in CSV_COLUMNS]
        )
    return buf.getvalue()


def _fmt(value, spec: str = ".2f") -> str:
    return "—" if value is None else format(value, spec)


def _separator(header: str) -> str:
    return "|---" * (header.count("|") - 1) + "|"


def render_markdown(doc: dict) -> str:
    """``results.md`` from the ``results.json`` document :func:`run_lasa_bench` returns."""
    rows, ref, env, timing = doc["shapes"], doc["reference"]["shapes"], doc["environment"], doc["timing"]
    cfg, model = doc["config"], doc["config"]["model"]
    n_demos = sum(r["n_demos"] for r in rows)
    lines = [
        f"# LASA benchmark: {len(rows)} shapes, {n_demos} demonstrations",
        "",
        f"Metrics in {doc['units']}: RMSE, average DTW distance and Fréchet distance between each "
        "demonstration and the Euler rollout of the policy from its first point. "
        f"Stability: {doc['n_starts']} random starts in a box 3× the data's range; "
        "converged = fraction within 1 % of the data range of the goal.",
        "",
        f"Model: {model['n_layers']} coupling layers, {model['n_features']} features, "
        f"length scale {model['length_scale']}, potential {_potential_text(model)}. "
        f"Fit: {_steps_text(cfg['steps'])}, lr {cfg['learning_rate']} ({cfg['schedule']}), "
        f"{cfg['loss']} loss, weight decay {cfg['weight_decay']:g}, gradient clip {cfg['clip_norm']}, "
        f"batch {cfg['batch_size']}, patience {cfg['patience']}, select by {cfg['select']}, seed {cfg['seed']}.",
        "",
        "## Over all demonstrations",
        "",
    ]
    header = "| metric | median | mean |"
    if ref:
        header += f" ours, mean over the {len(ref)} reference shapes | reference, same shapes |"
    lines += [header, _separator(header)]
    for m in METRICS:
        s = doc["summary"][m]
        line = f"| {_METRIC_TITLES[m]} | {s['median']:.2f} | {s['mean']:.2f} |"
        if ref:
            ours = [r[m] for r in rows if r["shape"] in ref]
            theirs = [ref[r["shape"]].get(m) for r in rows if r["shape"] in ref]
            theirs_mean = None if None in theirs else float(np.mean(theirs))
            line += f" {np.mean(ours):.2f} | {_fmt(theirs_mean)} |"
        lines.append(line)
    lines += ["", f"({n_demos} demonstrations; medians and means are over demonstrations.)", ""]

    lines += ["## Per shape", ""]
    header = "| shape | fit s | steps | stop | RMSE | avg DTWD | Fréchet | converged | max final dist |"
    if ref:
        header += " ref RMSE | ref avg DTWD | ref Fréchet | ref train s |"
    lines += [header, _separator(header)]
    for r in rows:
        converged = f"{r['stability_fraction_reached']:.1%}"
        if r["stability_fraction_reached"] < 1.0:
            converged = f"**{converged}**"
        line = (
            f"| {r['shape']} | {r['fit_seconds']:.1f} | {r['n_steps']} | {r['stop_reason']} | "
            f"{r['rmse']:.2f} | {r['dtwd']:.2f} | {r['frechet']:.2f} | {converged} | "
            f"{r['stability_max_final_distance']:.3g} |"
        )
        if ref:
            x = ref.get(r["shape"], {})
            line += (
                f" {_fmt(x.get('rmse'))} | {_fmt(x.get('dtwd'))} | {_fmt(x.get('frechet'))} | "
                f"{_fmt(x.get('train_seconds'), '.0f')} |"
            )
        lines.append(line)
    lines.append("")
    lines.append("fit s: wall time of the fit, compilation included (the first fit of each process compiles).")
    if ref:
        lines.append(f"Reference: {doc['reference']['path']} (the authors' code).")
    if doc["unstable"]:
        lines += [
            "",
            f"**Warning: below 100 % converged: {', '.join(doc['unstable'])}.** "
            "Their models are the model_<shape>.sdsef files next to this one.",
        ]
    else:
        lines += ["", "Every shape converged from 100 % of the random starts."]

    lines += [
        "",
        "## Run",
        "",
        f"- total wall time: {timing['wall_seconds']:.1f} s: the shapes (fit, metrics, stability, "
        f"figure) {timing['shapes_wall_seconds']:.1f} s, then the overview figures "
        f"{timing['overview_figures_wall_seconds']:.1f} s. Summed over the shapes: fitting "
        f"{timing['fit_seconds_sum']:.1f} s, stability checks {timing['stability_seconds_sum']:.1f} s",
        f"- CPU: {env['cpu']}, {env['cpu_count']} cores ({env['cpus_usable']} usable)",
        f"- accelerator: {'GPU' if env['gpu'] else 'none'} (JAX backend {env['backend']}: {', '.join(env['devices'])})",
        f"- JAX {env['jax']} (jaxlib {env['jaxlib']}), Python {env['python']}, sdsef {env['sdsef']}, {env['platform']}",
        f"- threads: {env['workers']} process(es) fitting shapes side by side, each with XLA's default "
        f"threading; XLA_FLAGS `{env['XLA_FLAGS'] or '(unset)'}`, "
        f"OMP_NUM_THREADS {env['OMP_NUM_THREADS'] or '(unset)'}",
        "",
    ]
    return "\n".join(lines)
