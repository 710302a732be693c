"""The pose half of ``benchmarks/robottasks.py --pose``: the four skills with orientation (issue 15).

For each task and seed (in this process, one after the other, so fit times are what a user sees;
the first fit pays compilation): :func:`sdsef.data.load_demos` (``quat="wxyz"``, docs/design/pose.md
says how the order was determined) and a default :func:`sdsef.training.train` of the pose demos (the
6-D chart field on their chart demos, wrapped into a :class:`~sdsef.model.pose.PosePolicy`: the
recipe of ``sdsef fit --quat``), then

* :func:`sdsef.analysis.pose_evaluation.evaluate_pose`: rollouts on the manifold from every demo's start,
  position RMSE / average DTWD / Fréchet (data units and % of the largest position range) and the
  same three for orientation with the geodesic angle (degrees), against the recorded demos;
* :func:`sdsef.analysis.pose_certificate.certify_pose` with ``--starts`` starts (orientations uniform on
  SO(3) up to π − 10⁻³, positions in the 3× box; ``sdsef check`` runs it with 10⁴);
* with ``--position``, a position-only fit of the same seed (columns 0:3) for the comparison the
  issue asks for (position DTWD of the pose fit within 10 % of it).

Writes ``pose_results.json`` / ``pose_results.md``, and per task ``pose_<task>.png`` and
``pose_model_<task>.sdsef``, to ``--out`` (``seed<k>/`` for several seeds).

Acceptance (issue 15, means over seeds 0–3): orientation avg-DTWD ≤ 3° per task and ≤ 2.5° over
the tasks; position DTWD no worse than the position-only fit's by more than 10 %; fit ≤ 90 s.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from sdsef import bench
from sdsef.analysis.evaluation import evaluate
from sdsef.analysis.pose_certificate import certify_pose
from sdsef.analysis.pose_evaluation import evaluate_pose
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.core.region import DataRegion
from sdsef.data import load_demos
from sdsef.model.io import save
from sdsef.plot.pose import plot_pose_policy
from sdsef.training import FitConfig, train

MAX_FIT_SECONDS = 90.0
MAX_ANGLE_DTWD_TASK = 3.0
MAX_ANGLE_DTWD_MEAN = 2.5
MAX_POSITION_RATIO = 1.10


def pose_task(task: str, path: Path, dt: float, config: FitConfig, n_starts: int, out: Path, position: bool) -> dict:
    """Fit, score, certify and draw one pose task; the result row."""
    poses = load_demos(str(path), dt=dt, quat="wxyz")
    demos = poses.field_demos()  # the chart demos: the certificate's region
    start = time.perf_counter()
    result = train(poses, config)
    fit_seconds = time.perf_counter() - start
    pose = result.policy
    evaluation = evaluate_pose(pose, poses)
    certificate = certify_pose(pose, DataRegion.from_demos(demos), n_starts=n_starts, n_far=0)
    save(
        pose,
        out / f"pose_model_{task}.sdsef",
        config=config,
        demos=demos,
        extra=result.record(),
        source={"spec": str(path), "dt": dt, "columns": None},
    )
    plot_pose_policy(pose, poses, out / f"pose_{task}.png")
    largest = float(np.ptp(np.concatenate(poses.positions), axis=0).max())
    row = {
        "task": task,
        "seed": config.seed,
        "fit_seconds": fit_seconds,
        "best_step": result.best_step,
        **{k: v for k, v in evaluation.to_json().items() if isinstance(v, float)},
        "dtwd_percent_of_range": 100.0 * evaluation.position.dtwd / largest,
        "certificate": certificate.verdict(),
        "certificate_passed": certificate.passed,
    }
    if position:
        positions = load_demos(str(path), dt=dt, columns="0:3")
        alone = evaluate(train(positions, config).policy, positions)
        row["position_only_dtwd_percent"] = 100.0 * alone.dtwd / largest
    return row


def misses(row: dict) -> list[str]:
    """What of the per-task acceptance one fit misses (the means over seeds are judged in :func:`render`)."""
    out = []
    if row["fit_seconds"] > MAX_FIT_SECONDS:
        out.append(f"fit {row['fit_seconds']:.1f} s > {MAX_FIT_SECONDS:.0f} s")
    if not row["certificate_passed"]:
        out.append(f"certificate {row['certificate']}")
    return out


def render(rows: list[dict], seeds: list[int], n_starts: int, wall: float) -> str:
    """The markdown report: one row per fit, then per task the means over the seeds against the acceptance."""
    lines = [
        "# RoboTasks benchmark: position and orientation (pose skills)",
        "",
        "Rollouts on the manifold from every demo's start, against the recorded demos; position metrics in "
        "the data's units (≈ cm), orientation metrics with the geodesic angle in degrees. Certificate: "
        f"sdsef.analysis.pose_certificate.certify_pose with {n_starts} starts (orientations uniform on SO(3)).",
        "",
        "| task | seed | fit s | kept | angle RMSE ° | angle avg DTWD ° | angle Fréchet ° | position avg DTWD "
        "| % of range | position-only % | certificate |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        alone = r.get("position_only_dtwd_percent")
        lines.append(
            f"| {r['task']} | {r['seed']} | {r['fit_seconds']:.1f} | {r['best_step']} | {r['angle_rmse']:.2f} | "
            f"{r['angle_dtwd']:.2f} | {r['angle_frechet']:.2f} | {r['dtwd']:.3f} | {r['dtwd_percent_of_range']:.2f} | "
            f"{'—' if alone is None else f'{alone:.2f}'} | {r['certificate']} |"
        )
    by_task: dict[str, list[dict]] = {}
    for r in rows:
        by_task.setdefault(r["task"], []).append(r)
    lines += [
        "",
        "| task | seeds | angle avg DTWD °: mean ± std | position % of range: mean | position-only % | worst fit s |",
        "|---|---|---|---|---|---|",
    ]
    task_means = []
    for task, runs in by_task.items():
        angle = np.array([r["angle_dtwd"] for r in runs])
        task_means.append(float(angle.mean()))
        alone = [r["position_only_dtwd_percent"] for r in runs if "position_only_dtwd_percent" in r]
        lines.append(
            f"| {task} | {len(runs)} | {angle.mean():.2f} ± {angle.std():.2f} | "
            f"{np.mean([r['dtwd_percent_of_range'] for r in runs]):.2f} | "
            f"{f'{np.mean(alone):.2f}' if alone else '—'} | {max(r['fit_seconds'] for r in runs):.1f} |"
        )
    lines += [
        "",
        f"Mean over tasks of the per-task mean angle avg-DTWD: **{np.mean(task_means):.2f}°** "
        f"(asked: ≤ {MAX_ANGLE_DTWD_TASK:g}° per task, ≤ {MAX_ANGLE_DTWD_MEAN:g}° on average; fit ≤ "
        f"{MAX_FIT_SECONDS:.0f} s; position within {100 * (MAX_POSITION_RATIO - 1):.0f} % of the position-only fit).",
        f"Seeds {', '.join(map(str, seeds))}; total wall time {wall:.1f} s.",
        "",
    ]
    return "\n".join(lines)


def run_pose(
    files: dict[str, Path], dt: float, config: FitConfig, seeds: list[int], n_starts: int, out: Path, position: bool
) -> int:
    """Every task × seed; writes the report; exit status 1 where a fit misses a per-fit acceptance item."""
    start = time.perf_counter()
    rows = []
    for k in seeds:
        folder = out if len(seeds) == 1 else bench.out_folder(out / f"seed{k}")
        for task, path in files.items():
            row = pose_task(task, path, dt, replace(config, seed=k), n_starts, folder, position)
            print(
                f"{task} seed {k}: angle avg DTWD {row['angle_dtwd']:.2f}°, position {row['dtwd_percent_of_range']:.2f} % "
                f"of range, fit {row['fit_seconds']:.1f} s, certificate {row['certificate']}",
                flush=True,
            )
            rows.append(row)
    table = render(rows, seeds, n_starts, time.perf_counter() - start)
    doc = {"suite": "robottasks-pose", "seeds": seeds, "n_starts": n_starts, "tasks": rows}
    atomic_write_bytes(out / "pose_results.json", (json.dumps(doc, indent=2) + "\n").encode())
    atomic_write_bytes(out / "pose_results.md", table.encode())
    print(table)
    return 1 if any(misses(r) for r in rows) else 0
