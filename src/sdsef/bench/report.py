"""A benchmark's results for people and spreadsheets: ``results.csv`` and ``results.md``.

Both are rendered from the ``results.json`` document that
:func:`~sdsef.bench.run_lasa_bench` writes and returns.
"""

from __future__ import annotations

import csv
import io

import numpy as np

from sdsef.bench.jobs import METRICS
from sdsef.core.potentials import POTENTIALS, get_potential

__all__ = ["CSV_COLUMNS", "potential_text", "render_csv", "render_markdown", "steps_text"]

_METRIC_TITLES = {"rmse": "RMSE", "dtwd": "avg DTWD", "frechet": "Fréchet"}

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


def steps_text(steps) -> str:
    """How a recorded ``FitConfig.steps`` reads in a results table."""
    return "steps by data size (sdsef.training.resolve)" if steps is None else f"up to {steps} steps"


def potential_text(model: dict) -> str:
    """How a recorded ``ModelConfig``'s potential reads in a results table (with ε where it has one)."""
    name = model["potential"]
    if name in POTENTIALS and get_potential(name).uses_epsilon:
        return f"{name} (ε {model['epsilon']:g})"
    return name


def render_csv(rows: list[dict]) -> str:
    """``results.csv``: :data:`CSV_COLUMNS` of each row, per-demo lists ``;``-separated."""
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


def _setting(doc: dict) -> list[str]:
    """The title, the protocol, the model and the fit."""
    rows, cfg, model = doc["shapes"], doc["config"], doc["config"]["model"]
    n_demos = sum(r["n_demos"] for r in rows)
    return [
        f"# LASA benchmark: {len(rows)} shapes, {n_demos} demonstrations",
        "",
        f"Metrics in {doc['units']}: RMSE, average DTW distance and Fréchet distance between each "
        "demonstration and the Euler rollout of the policy from its first point. "
        f"Stability: {doc['n_starts']} random starts in a box 3× the data's range; "
        "converged = fraction within 1 % of the data range of the goal.",
        "",
        f"Model: {model['n_layers']} coupling layers, {model['n_features']} features, "
        f"length scale {model['length_scale']}, potential {potential_text(model)}. "
        f"Fit: {steps_text(cfg['steps'])}, lr {cfg['learning_rate']} ({cfg['schedule']}), "
        f"{cfg['loss']} loss, L2 penalty {cfg['l2_penalty']:g}, gradient clip {cfg['clip_norm']}, "
        f"batch {cfg['batch_size']}, patience {cfg['patience']}, select by {cfg['select']}, seed {cfg['seed']}.",
        "",
    ]


def _overall(doc: dict) -> list[str]:
    """Medians and means over all demonstrations, the reference's beside them."""
    rows, ref = doc["shapes"], doc["reference"]["shapes"]
    header = "| metric | median | mean |"
    if ref:
        header += f" ours, mean over the {len(ref)} reference shapes | reference, same shapes |"
    lines = ["## Over all demonstrations", "", header, _separator(header)]
    for m in METRICS:
        s = doc["summary"][m]
        line = f"| {_METRIC_TITLES[m]} | {s['median']:.2f} | {s['mean']:.2f} |"
        if ref:
            ours = [r[m] for r in rows if r["shape"] in ref]
            theirs = [ref[r["shape"]].get(m) for r in rows if r["shape"] in ref]
            theirs_mean = None if None in theirs else float(np.mean(theirs))
            line += f" {np.mean(ours):.2f} | {_fmt(theirs_mean)} |"
        lines.append(line)
    n_demos = sum(r["n_demos"] for r in rows)
    return [*lines, "", f"({n_demos} demonstrations; medians and means are over demonstrations.)", ""]


def _per_shape(doc: dict) -> list[str]:
    """One row per shape, the reference's beside it, and which shapes did not converge."""
    rows, ref = doc["shapes"], doc["reference"]["shapes"]
    header = "| shape | fit s | steps | stop | RMSE | avg DTWD | Fréchet | converged | max final dist |"
    if ref:
        header += " ref RMSE | ref avg DTWD | ref Fréchet | ref train s |"
    lines = ["## Per shape", "", header, _separator(header)]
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
        return [
            *lines,
            "",
            f"**Warning: below 100 % converged: {', '.join(doc['unstable'])}.** "
            "Their models are the model_<shape>.sdsef files next to this one.",
        ]
    return [*lines, "", "Every shape converged from 100 % of the random starts."]


def _run(doc: dict) -> list[str]:
    """The wall time and the machine."""
    env, timing = doc["environment"], doc["timing"]
    return [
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


def render_markdown(doc: dict) -> str:
    """``results.md`` from the ``results.json`` document :func:`~sdsef.bench.run_lasa_bench` returns."""
    return "\n".join(_setting(doc) + _overall(doc) + _per_shape(doc) + _run(doc))
