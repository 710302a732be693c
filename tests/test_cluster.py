"""On a local Dask cluster of two worker processes (loopback only): a sweep that loses a worker, fit_many, the bench.

The acceptance test of issue 17: a sweep of six small cells, one worker
killed (SIGKILL) while it holds a cell, every cell finished anyway, each model
file equal bit for bit to the same fit in this process, and a second run of
the same spec fitting nothing.
"""

from __future__ import annotations

import os
import signal
import time

import jax
import numpy as np
import pytest

from helpers import synthetic_demos
from sdsef.cli.app import use_compilation_cache
from sdsef.data import load_demos
from sdsef.model import io
from sdsef.model.policy import ModelConfig
from sdsef.sweep import cells_of, load_spec, run_sweep
from sdsef.training import FitConfig, train

pytest.importorskip("distributed")

pytestmark = pytest.mark.slow

TINY = ModelConfig(n_layers=2, n_features=16)
SPEC = """
data = [{spec = "a.npz", dt = 0.02}, {spec = "b.npz", dt = 0.02}]
seeds = [0, 1, 2]
[fit]
steps = 600
[model]
n_layers = 2
n_features = 16
"""


@pytest.fixture(scope="module")
def cluster():
    from sdsef.parallel.cluster import open_cluster

    use_compilation_cache()  # the workers take it over: what this process compiled, they load
    with open_cluster("local:2") as c:
        yield c


def _same(a, b) -> bool:
    leaves_a, leaves_b = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(leaves_a) == len(leaves_b)
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(leaves_a, leaves_b))


def _busy_worker(cluster, not_pid: int | None) -> int:
    """The pid of a worker holding a cell now (another than ``not_pid`` if there is one)."""
    pids = cluster.worker_pids()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        busy = [pids[a] for a, keys in cluster.client.processing().items() if keys and a in pids]
        if busy:
            return next((p for p in busy if p != not_pid), busy[0])
        time.sleep(0.01)
    raise AssertionError("no worker was busy")


def test_a_sweep_survives_a_killed_worker_and_equals_fits_in_this_process(cluster, tmp_path):
    for i, name in enumerate("ab"):
        demos = synthetic_demos(2, seed=i)
        np.savez(tmp_path / f"{name}.npz", positions=np.stack(demos.trajectories))
    spec_path = tmp_path / "grid.toml"
    spec_path.write_text(SPEC)
    cells = cells_of(load_spec(spec_path))
    assert len(cells) == 6
    # The same fits here first (this also fills the compilation cache the workers read).
    alone = {c.stem: train(load_demos(c.data.spec, dt=c.data.dt), c.config).policy for c in cells}

    killed: list[int] = []
    finished_by: dict[str, int] = {}

    def on_cell(row, outcome):
        finished_by[f"{row['data']}_{row['setting']}_seed{row['seed']}"] = outcome.pid
        if not killed and row["status"] == "ok":  # after the first cell: kill a worker in the middle of one
            pid = _busy_worker(cluster, outcome.pid)
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    out = tmp_path / "out"
    summary = run_sweep(spec_path, out, executor=cluster.executor, retries=2, progress=False, on_cell=on_cell)
    assert killed
    assert (summary.fitted, summary.failed) == (6, 0), summary.rows
    assert summary.lost >= 1  # the killed worker's cell came back as lost and was fitted again
    retried = [r for r in summary.rows if r["tries"] > 1]
    assert retried and all(finished_by[f"{r['data']}_{r['setting']}_seed{r['seed']}"] != killed[0] for r in retried)
    for cell in cells:
        assert _same(io.load(out / "cells" / cell.model_name), alone[cell.stem]), cell.stem

    again = run_sweep(spec_path, out, executor=cluster.executor, progress=False)
    assert (again.fitted, again.skipped, again.failed) == (0, 6, 0)


def test_fit_many_on_the_cluster_equals_fits_in_this_process(cluster):
    from sdsef.parallel.fits import fit_many

    demos = [synthetic_demos(2, seed=0), synthetic_demos(2, seed=1)]
    config = FitConfig(model=TINY, steps=600, progress=False)
    arrived = []
    remote = fit_many(demos, config, executor=cluster.executor, on_result=lambda i, r: arrived.append(i))
    assert sorted(arrived) == [0, 1]
    for d, r in zip(demos, remote):
        here = train(d, config)
        assert _same(r.policy, here.policy)
        assert (r.n_steps, r.best_step, r.best_loss) == (here.n_steps, here.best_step, here.best_loss)
        assert isinstance(jax.tree.leaves(r.policy)[0], jax.Array)


def test_bench_runs_its_shapes_on_the_cluster(cluster, tmp_path):
    from sdsef.bench import run_lasa_bench

    config = FitConfig(model=TINY, steps=20, chunk=10)
    doc = run_lasa_bench(
        ["Angle"], tmp_path, config=config, workers=2, n_starts=10, progress=False, executor=cluster.executor
    )
    assert [r["shape"] for r in doc["shapes"]] == ["Angle"]
    assert io.load(tmp_path / "model_Angle.sdsef").n_dim == 2
    assert (tmp_path / "shape_Angle.png").stat().st_size > 0 and (tmp_path / "results.md").is_file()
