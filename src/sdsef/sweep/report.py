"""A sweep's tables: ``cells.csv`` (one row per cell), ``results.csv`` and ``results.md`` (mean ± std over seeds).

Aggregates are per data set and setting, over the seeds whose cell finished
(the sample standard deviation; none with one seed). With several data sets,
each setting also gets a row ``all``: for every seed whose cells of that
setting all finished, the metric averaged over the data sets, then mean ± std
of those averages over the seeds.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence

from sdsef.sweep.spec import SweepSpec

__all__ = ["AGGREGATED", "CELL_COLUMNS", "aggregate", "render_cells_csv", "render_markdown", "render_results_csv"]

#: The metrics of each cell in ``cells.csv``, after the cell's data, setting, seed and varied fields.
CELL_COLUMNS = (
    "status",
    "tries",
    "rmse",
    "dtwd",
    "frechet",
    "dtwd_percent_of_range",
    "demo_disagreement",
    "fit_seconds",
    "n_steps",
    "best_step",
    "best_loss",
    "stop_reason",
    "rewinds",
    "stability_fraction_reached",
    "stability_max_final_distance",
    "model",
    "error",
)
#: The metrics ``results.csv`` and ``results.md`` average over seeds.
AGGREGATED = ("rmse", "dtwd", "frechet", "dtwd_percent_of_range", "fit_seconds", "stability_fraction_reached")
_TITLES = {
    "rmse": "RMSE",
    "dtwd": "avg DTWD",
    "frechet": "Fréchet",
    "dtwd_percent_of_range": "DTWD % of range",
    "fit_seconds": "fit s",
    "stability_fraction_reached": "converged",
}


def _csv(header: Sequence[str], rows: list[list]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    return buf.getvalue()


def _cell(value) -> object:
    if value is None:
        return ""
    return f"{value:.6g}" if isinstance(value, float) else value


def render_cells_csv(spec: SweepSpec, rows: list[dict]) -> str:
    """``cells.csv``: every cell, finished or failed, in the spec's order."""
    header = ["data", "setting", "seed", *spec.varied, *CELL_COLUMNS]
    return _csv(header, [[_cell(r.get(c)) for c in header] for r in rows])


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    mean = math.fsum(values) / len(values)
    if len(values) < 2:
        return mean, None
    return mean, math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (len(values) - 1))


def _metrics(spec: SweepSpec) -> tuple[str, ...]:
    return AGGREGATED if spec.starts > 0 else tuple(m for m in AGGREGATED if not m.startswith("stability"))


def aggregate(spec: SweepSpec, rows: list[dict]) -> list[dict]:
    """One entry per data set and setting (then ``all`` per setting): counts, and mean and std of each metric."""
    metrics = _metrics(spec)
    out = []
    by_key: dict[tuple[str, str], dict[int, dict]] = {}
    for r in rows:
        if r["status"] == "ok":
            by_key.setdefault((r["data"], r["setting"]), {})[r["seed"]] = r
    names = [d.name for d in spec.data] + (["all"] if len(spec.data) > 1 else [])
    for setting in spec.settings:
        for name in names:
            if name == "all":
                per_data = [by_key.get((d.name, setting.id), {}) for d in spec.data]
                seeds = [s for s in spec.seeds if all(s in p for p in per_data)]
                samples = {m: [math.fsum(p[s][m] for p in per_data) / len(per_data) for s in seeds] for m in metrics}
                n_ok = len(seeds)
            else:
                done = by_key.get((name, setting.id), {})
                samples = {m: [done[s][m] for s in spec.seeds if s in done] for m in metrics}
                n_ok = len(done)
            entry = {"data": name, "setting": setting.id, **setting.values, "seeds_ok": n_ok}
            entry["seeds_missing"] = len(spec.seeds) - n_ok
            for m in metrics:
                entry[f"{m}_mean"], entry[f"{m}_std"] = _mean_std([v for v in samples[m] if v is not None])
            out.append(entry)
    return out


def render_results_csv(spec: SweepSpec, entries: list[dict]) -> str:
    """``results.csv``: :func:`aggregate`'s entries, ``METRIC_mean`` and ``METRIC_std`` columns."""
    header = ["data", "setting", *spec.varied, "seeds_ok", "seeds_missing"]
    header += [f"{m}_{k}" for m in _metrics(spec) for k in ("mean", "std")]
    return _csv(header, [[_cell(e.get(c)) for c in header] for e in entries])


def _pm(mean: float | None, std: float | None) -> str:
    if mean is None:
        return "—"
    return f"{mean:.3g}" if std is None else f"{mean:.3g} ± {std:.2g}"


def render_markdown(spec: SweepSpec, entries: list[dict], rows: list[dict], summary: str) -> str:
    """``results.md``: the grid, a table of mean ± std over seeds, and the failed cells with their errors."""
    metrics = _metrics(spec)
    fixed = ", ".join(f"{k} = {v!r}" for k, v in spec.fixed.items()) or "library defaults"
    lines = [
        f"# Sweep {spec.path.name}: {spec.n_cells} cells",
        "",
        f"{len(spec.data)} data set(s) × {len(spec.settings)} setting(s) × {len(spec.seeds)} seed(s) "
        f"({', '.join(map(str, spec.seeds))}). Fixed: {fixed}. Stability starts per cell: {spec.starts}.",
        "",
        summary,
        "",
        "Mean ± sample standard deviation over the seeds whose cell finished (metrics in data units; "
        "`all`: the metric averaged over the data sets, per seed).",
        "",
    ]
    header = ["data", "setting", *spec.varied, "seeds", *(_TITLES[m] for m in metrics)]
    lines += ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    for e in entries:
        cells = [e["data"], e["setting"], *(repr(e.get(k)) for k in spec.varied)]
        cells.append(f"{e['seeds_ok']}/{e['seeds_ok'] + e['seeds_missing']}")
        cells += [_pm(e[f"{m}_mean"], e[f"{m}_std"]) for m in metrics]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        lines += ["", "## Failed cells", "", "| cell | tries | error |", "|---|---|---|"]
        for r in failed:
            error = str(r.get("error", "")).replace("|", "\\|")
            lines.append(f"| {r['data']} {r['setting']} seed {r['seed']} | {r.get('tries', '')} | {error} |")
    return "\n".join(lines) + "\n"
