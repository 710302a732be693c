"""Fit the four RoboTasks skills (real 3-D end-effector demonstrations) with the default settings.

    python benchmarks/robottasks.py [--out runs/robottasks] [--tasks openbox ...] [--starts 1000] [--workers 1]
                                    [--seeds 0 ...] [--potential l2] [--epsilon 0.02] [--pose [--position]]

``--pose`` fits position and orientation instead (benchmarks/robottasks_pose.py: orientation
metrics in degrees, the pose certificate; ``--position`` adds the position-only fit of each seed).

Data: ``../shared/data/robottasks/{openbox,bottle2shelf,pouring,scoop}.npy`` beside the repository
(override with ``SDSEF_SHARED=/path/to/shared``), float64 ``[9 demos, 1000 steps, 7]``; columns 0–2
are the position (about centimetres), fitted at dt = 0.01 s. Where the data is absent the script
says so and exits with status 0 (a user's machine has no ``../shared``).

For each task (:func:`sdsef.bench.bench_task`, the same job as ``sdsef bench lasa``): the fit
(default :class:`~sdsef.training.FitConfig`, or another seed or latent potential where given, to
compare settings on the same footing; fit time includes compilation, which the first task pays),
RMSE / average DTWD / Fréchet distance of the Euler reproductions in the data's units, the
average DTWD as a percentage of the data's largest axis range, and 1000 random starts in a box 3×
the data range (:func:`sdsef.analysis.stability.check_convergence`). Writes ``results.md`` and
``results.json`` (plus each task's figure and model file) to ``--out`` and prints the table.

``--seeds 0 1 2 3`` fits every task once per seed (figures and models in ``--out``/seed<k>/) and
adds a summary per task: mean, best and worst DTWD over the seeds and how many seeds meet the
acceptance. One seed is one draw: with the defaults, seeds 0–3 gave pouring 2.22–2.93 % and
bottle2shelf 1.91–2.55 % (docs/design/robot-data.md), a spread as large as most changes of setting make, so compare
settings over several seeds.

Acceptance (issue 5): each fit ≤ 60 s, average DTWD ≤ 2 % of the largest axis range, 100 % of
the random starts reach the goal. The exit status is 1 where a task misses one of them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from sdsef import bench
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.core.potentials import POTENTIALS
from sdsef.model.policy import ModelConfig
from sdsef.training import FitConfig

TASKS = ("openbox", "bottle2shelf", "pouring", "scoop")
DT = 0.01
COLUMNS = "0:3"
MAX_FIT_SECONDS = 60.0
MAX_DTWD_PERCENT = 2.0


def shared_dir() -> Path:
    """``$SDSEF_SHARED``, else ``../shared`` beside the repository."""
    override = os.environ.get("SDSEF_SHARED")
    return Path(override) if override else Path(__file__).resolve().parents[1].parent / "shared"


def misses(row: dict) -> list[str]:
    """What of the acceptance a task's row misses (empty: it passes)."""
    out = []
    if row["fit_seconds"] > MAX_FIT_SECONDS:
        out.append(f"fit {row['fit_seconds']:.1f} s > {MAX_FIT_SECONDS:.0f} s")
    if row["dtwd_percent_of_range"] > MAX_DTWD_PERCENT:
        out.append(f"avg DTWD {row['dtwd_percent_of_range']:.2f} % of range > {MAX_DTWD_PERCENT:g} %")
    if row["stability_fraction_reached"] < 1.0:
        out.append(f"only {row['stability_fraction_reached']:.1%} of random starts converged")
    return out


def render(doc: dict) -> str:
    """The markdown table of ``results.json``."""
    env, cfg = doc["environment"], doc["config"]
    lines = [
        "# RoboTasks benchmark: 3-D end-effector position",
        "",
        f"Data: {doc['data']} (columns {COLUMNS}, dt {DT} s). Metrics in the data's units (≈ cm): "
        "RMSE, average DTW distance and Fréchet distance between each demonstration and the Euler "
        "rollout from its start, means over the 9 demos. Stability: "
        f"{doc['n_starts']} random starts in a box 3× the data's range, converged = within 1 % of the "
        "largest range of the goal. Demo disagreement: how far the demos' velocities differ where they pass "
        "close to each other, relative to their mean squared speed (sdsef.data.consistency; LASA shapes: "
        "median 0.049, 0.022–0.205), a floor under any single field's error. Kept: the step of the checkpoint returned.",
        "",
        "| task | seed | demo disagreement | fit s | steps | kept | RMSE | avg DTWD | DTWD % of range | Fréchet | largest range | converged | max final dist | acceptance |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["tasks"]:
        missed = misses(r)
        lines.append(
            f"| {r['shape']} | {r['seed']} | {r['demo_disagreement']:.3f} | {r['fit_seconds']:.1f} | {r['n_steps']} "
            f"({r['stop_reason']}{', %d rewinds' % r['rewinds'] if r['rewinds'] else ''}) | {r['best_step']} | {r['rmse']:.3f} | "
            f"{r['dtwd']:.3f} | {r['dtwd_percent_of_range']:.2f} | {r['frechet']:.3f} | {r['largest_range']:.2f} | "
            f"{r['stability_fraction_reached']:.1%} | {r['stability_max_final_distance']:.3g} | "
            f"{'pass' if not missed else '**' + '; '.join(missed) + '**'} |"
        )
    lines += summary_lines(doc["tasks"])
    lines += [
        "",
        f"Acceptance: fit ≤ {MAX_FIT_SECONDS:.0f} s (compilation included), avg DTWD ≤ {MAX_DTWD_PERCENT:g} % "
        "of the largest axis range, 100 % of the random starts converged.",
        "",
        f"Fit: {bench.steps_text(cfg['steps'])}, lr {cfg['learning_rate']}, batch {cfg['batch_size']}, "
        f"{cfg['model']['n_layers']} layers × {cfg['model']['n_features']} features, length scale "
        f"{cfg['model']['length_scale']}, potential {bench.potential_text(cfg['model'])}, seeds {', '.join(map(str, doc['seeds']))}.",
        f"Total wall time {doc['wall_seconds']:.1f} s; CPU {env['cpu']}, {env['cpu_count']} cores, "
        f"{env['workers']} process(es); JAX {env['jax']} ({env['backend']}); sdsef {env['sdsef']}.",
        "",
    ]
    return "\n".join(lines)


def summary_lines(rows: list[dict]) -> list[str]:
    """Per task over its seeds: mean / best / worst DTWD % of range, worst fit time, seeds passing.

    Nothing when every task was fitted with one seed only.
    """
    by_task: dict[str, list[dict]] = {}
    for r in rows:
        by_task.setdefault(r["shape"], []).append(r)
    if all(len(runs) == 1 for runs in by_task.values()):
        return []
    lines = [
        "",
        "| task | seeds | DTWD % of range: mean | best | worst | worst fit s | seeds meeting the acceptance |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, runs in by_task.items():
        pct = [r["dtwd_percent_of_range"] for r in runs]
        passing = sum(not misses(r) for r in runs)
        lines.append(
            f"| {task} | {len(runs)} | {sum(pct) / len(pct):.2f} | {min(pct):.2f} | {max(pct):.2f} | "
            f"{max(r['fit_seconds'] for r in runs):.1f} | {passing} of {len(runs)} |"
        )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/robottasks", help="output folder (default runs/robottasks)")
    parser.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    parser.add_argument("--starts", type=int, default=1000, help="random starts per stability check")
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes fitting side by side (default 1: fit times as a user sees them)",
    )
    defaults = ModelConfig()
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=[FitConfig.seed], help="fit each task once per seed (default: 0)"
    )
    parser.add_argument(
        "--potential",
        choices=POTENTIALS,
        default=defaults.potential,
        help=f"latent potential (default {defaults.potential})",
    )
    parser.add_argument(
        "--epsilon", type=float, default=defaults.epsilon, help="smoothing radius of soft-l2, normalised units"
    )
    parser.add_argument(
        "--pose",
        action="store_true",
        help="fit position and orientation (benchmarks/robottasks_pose.py, issue 15) instead of positions",
    )
    parser.add_argument(
        "--position",
        action="store_true",
        help="with --pose: also fit each task's positions alone with the same seed, for the comparison",
    )
    args = parser.parse_args()

    data = shared_dir() / "data" / "robottasks"
    files = {t: data / f"{t}.npy" for t in args.tasks}
    absent = [str(f) for f in files.values() if not f.is_file()]
    if absent:
        print(f"robottasks benchmark skipped: data not found ({', '.join(absent)}); set SDSEF_SHARED")
        return 0

    start = time.perf_counter()
    out = bench.out_folder(args.out)
    config = FitConfig(progress=False, model=ModelConfig(potential=args.potential, epsilon=args.epsilon))
    seeds = list(dict.fromkeys(args.seeds))
    if args.pose:
        from robottasks_pose import run_pose  # the sibling script

        return run_pose(files, DT, config, seeds, args.starts, out, args.position)
    # One seed writes its figures and models to --out itself; several, one folder per seed.
    folders = {k: out if len(seeds) == 1 else bench.out_folder(out / f"seed{k}") for k in seeds}
    runs = [(k, t) for k in seeds for t in args.tasks]
    jobs = [
        (t, {"spec": str(files[t]), "dt": DT, "columns": COLUMNS}, replace(config, seed=k), args.starts, folders[k])
        for k, t in runs
    ]
    done = bench.run_jobs(jobs, args.workers, progress=True, desc="robottasks")
    rows = [{**d["row"], "seed": k} for (k, _), d in zip(runs, done)]
    doc = {
        "suite": "robottasks",
        "data": str(data),
        "units": "data units (≈ cm)",
        "config": asdict(config),
        "seeds": seeds,
        "n_starts": args.starts,
        "tasks": rows,
        "wall_seconds": time.perf_counter() - start,
        "environment": bench.environment_info(args.workers),
        "failed": {f"{r['shape']} seed {r['seed']}": misses(r) for r in rows if misses(r)},
    }
    table = render(doc)
    atomic_write_bytes(out / "results.json", (json.dumps(doc, indent=2) + "\n").encode())
    atomic_write_bytes(out / "results.md", table.encode())
    print(table)
    figures = "" if len(seeds) == 1 else "seed<k>/"
    print(f"wrote {out}/results.md, results.json, {figures}shape_<task>.png, {figures}model_<task>.sdsef")
    return 1 if doc["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
