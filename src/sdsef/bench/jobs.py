"""A benchmark's unit of work: one task fitted, scored, checked and drawn; many of them, here or in workers."""

from __future__ import annotations

import time
from concurrent.futures import Executor
from pathlib import Path

import numpy as np

from sdsef.analysis.evaluation import Evaluation, evaluate
from sdsef.analysis.stability import check_convergence
from sdsef.core.errors import SdsefError
from sdsef.core.progress import Progress
from sdsef.data import load_demos
from sdsef.data.consistency import disagreement
from sdsef.model.io import save
from sdsef.parallel.executors import map_on_executor
from sdsef.parallel.fits import map_in_workers, to_host
from sdsef.plot.policy import plot_policy
from sdsef.training import train

__all__ = ["METRICS", "bench_task", "out_folder", "run_jobs", "score_fit"]

METRICS = ("rmse", "dtwd", "frechet")


def out_folder(out_dir) -> Path:
    """``out_dir``, created if need be; an SdsefError where it cannot be a folder."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SdsefError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SdsefError(f"{out}: cannot create the output folder ({e.strerror})") from None
    return out


def score_fit(result, demos, n_starts: int) -> tuple[dict, Evaluation]:
    """The result row of one fit, and its :class:`~sdsef.analysis.evaluation.Evaluation`.

    The row: the data's size and range, how much its demos disagree, the
    metrics (means in data units, per demo, and the average DTWD as a
    percentage of the data's largest axis range), the fit's record and, with
    ``n_starts`` > 0, the stability check from that many random starts
    (``n_starts`` 0: its fields are None).
    """
    evaluation = evaluate(result.policy, demos)
    stability, check_seconds = None, None
    if n_starts > 0:
        t = time.perf_counter()
        stability = check_convergence(result.policy, demos, n_starts=n_starts)
        check_seconds = time.perf_counter() - t
    lo, hi = demos.bounds()
    largest_range = float(np.max(hi - lo))
    row: dict = {"n_demos": demos.n_demos, "n_dim": demos.n_dim, "largest_range": largest_range}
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
        stability_fraction_reached=None if stability is None else stability.fraction_reached,
        stability_max_final_distance=None if stability is None else stability.max_final_distance,
        stability_n_starts=None if stability is None else stability.n_starts,
        stability_seconds=check_seconds,
    )
    return row, evaluation


def bench_task(name: str, source: dict, config, n_starts: int, out: Path) -> dict:
    """Fit, score, check and draw one task: one job, in this process or a worker.

    ``source`` is how to load its data, ``{"spec", "dt", "columns"}`` as for
    :func:`sdsef.data.load_demos` (and as recorded in the model file). Writes
    ``shape_<name>.png`` and ``model_<name>.sdsef`` to ``out``; returns the
    result row (:func:`score_fit`, the shape's name first), the policy on the
    host and the reproductions.
    """
    demos = load_demos(source["spec"], dt=source["dt"], columns=source["columns"])
    result = train(demos, config)
    scores, evaluation = score_fit(result, demos, n_starts)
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
    row = {"shape": name, **scores}
    # The policy travels back as numpy arrays, for the overview figure.
    return {"row": row, "policy": to_host(result).policy, "reproductions": evaluation.reproductions}


def run_jobs(
    jobs: list[tuple], workers: int, progress: bool, desc: str, executor: Executor | None = None
) -> list[dict]:
    """:func:`bench_task` on each of ``jobs`` (its arguments): in this process, ``workers`` processes or ``executor``.

    On an ``executor`` (a cluster) the workers write the figures and model files
    themselves: the output folder must be one they all see (a shared file system).
    """
    bar = Progress(progress, len(jobs), desc, unit="shape", leave=True)

    def arrived(i: int, _) -> None:
        bar.update(status=jobs[i][0])

    try:
        if executor is not None:
            return map_on_executor(executor, bench_task, jobs, on_result=arrived)
        if workers == 1:
            done = []
            for job in jobs:
                done.append(bench_task(*job))
                bar.update(status=job[0])
            return done
        return map_in_workers(bench_task, jobs, workers, on_result=arrived)
    finally:
        bar.close()
