"""Sweeps without a cluster: the spec and its errors, resuming, lost workers and failed cells (fake fits)."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from concurrent.futures import Executor, Future

import numpy as np
import pytest

from helpers import synthetic_demos
from sdsef.cli import main
from sdsef.errors import ClusterError, ConfigError, TrainingError
from sdsef.executors import InlineExecutor, iter_outcomes, map_on_executor
from sdsef.sweep import cells_of, load_spec, parse_spec, run_sweep, worker
from sdsef.training import FitConfig, TrainingResult, initial_policy

SPEC = """
data = [{spec = "a.npz", dt = 0.02}, {spec = "b.npz", dt = 0.02, name = "bee"}]
seeds = [0, 1, 2]
[fit]
steps = 40
l2_penalty = [1e-3, 1e-2]
batch_size = ["none", 64]
[model]
n_layers = 2
n_features = 16
"""


def _write_data(folder, names=("a", "b")):
    for i, name in enumerate(names):
        demos = synthetic_demos(2, seed=i)
        np.savez(folder / f"{name}.npz", positions=np.stack(demos.trajectories))


@pytest.fixture
def spec_file(tmp_path):
    _write_data(tmp_path)
    path = tmp_path / "grid.toml"
    path.write_text(SPEC)
    return path


# -- the spec ------------------------------------------------------------------------


def test_spec_is_the_product_of_data_settings_and_seeds(spec_file, tmp_path):
    spec = load_spec(spec_file)
    assert [d.name for d in spec.data] == ["a", "bee"]
    assert spec.data[0].spec == str(tmp_path / "a.npz")  # relative to the spec's folder
    assert spec.varied == ("l2_penalty", "batch_size")
    assert spec.fixed == {"steps": 40, "n_layers": 2, "n_features": 16}
    assert [s.values for s in spec.settings] == [
        {"l2_penalty": 1e-3, "batch_size": None},
        {"l2_penalty": 1e-3, "batch_size": 64},
        {"l2_penalty": 1e-2, "batch_size": None},
        {"l2_penalty": 1e-2, "batch_size": 64},
    ]
    assert spec.settings[1].config == FitConfig(
        steps=40, l2_penalty=1e-3, batch_size=64, progress=False, model=spec.settings[1].config.model
    )
    assert spec.settings[1].config.model.n_layers == 2
    cells = cells_of(spec)
    assert spec.n_cells == len(cells) == 2 * 4 * 3
    assert len({c.stem for c in cells}) == len(cells)
    assert {c.config.seed for c in cells} == {0, 1, 2}


def test_a_setting_keeps_its_id_when_the_grid_grows(spec_file):
    spec = load_spec(spec_file)
    grown = parse_spec(SPEC.replace("l2_penalty = [1e-3, 1e-2]", "l2_penalty = [1e-4, 1e-3, 1e-2]"), spec_file)
    assert {s.id for s in spec.settings} < {s.id for s in grown.settings}
    assert len(grown.settings) == 6


@pytest.mark.parametrize(
    "text, message",
    [
        ("seeds = [0]", "no data"),
        ("data = []", "non-empty list"),
        ('data = ["lasa:Angle"]\nseeds = []', "seeds: empty grid"),
        ('data = ["lasa:Angle"]\nseeds = [1, 1]', "seed is given twice"),
        ('data = ["lasa:Angle"]\nseeds = 3', "seeds must be a list"),
        ('data = ["lasa:Angle"]\n[fit]\nlerning_rate = 0.1', "no field 'lerning_rate'"),
        ('data = ["lasa:Angle"]\n[fit]\nseed = 1', "no field 'seed'"),
        ('data = ["lasa:Angle"]\n[model]\nn_layers = []', "n_layers: empty grid"),
        ('data = ["lasa:Angle"]\n[model]\nn_layers = 2.5', "n_layers: 2.5 is not of type int"),
        ('data = ["lasa:Angle"]\n[model]\nlearn_speed = 1', "learn_speed: 1 is not of type bool"),
        ('data = ["lasa:Angle"]\n[fit]\nschedule = "none"', "the setting schedule = 'none': unknown schedule 'none'"),
        ('data = ["lasa:Angle"]\n[fit]\nsteps = [10, 0]', "the setting steps = 0: steps must be >= 1"),
        ('data = ["lasa:Angle"]\nworkers = 2', "unknown key 'workers'"),
        ('data = ["lasa:Angle", "lasa:Angle"]', "share the name 'Angle'"),
        ('data = [{spec = "x.npz", step = 1}]', "data[0]: unknown key 'step'"),
        ('data = [{spec = "x.npz", dt = -1}]', "dt must be a number > 0"),
        ('data = [{spec = "x.npz", name = "a/b"}]', "name must be"),
        ('data = ["lasa:Angle"]\nstarts = -1', "starts must be"),
        ('data = ["lasa:Angle"\n', "not valid TOML"),
        (
            'data = ["lasa:Angle"]\n[fit]\nsteps = '
            + str(list(range(1, 1002)))
            + "\nchunk = "
            + str(list(range(1, 1002))),
            "at most",
        ),
    ],
)
def test_spec_errors_name_the_problem(tmp_path, text, message):
    with pytest.raises(ConfigError, match=r"grid\.toml: ") as e:
        parse_spec(text, tmp_path / "grid.toml")
    assert message in str(e.value)
    assert "\n" not in str(e.value)


# -- resuming, lost workers and failed cells, with fake fits --------------------------


def _fake_fit(demos, config, starts):
    """What fit_cell returns, instantly: an untrained policy and metrics made from the seed."""
    if config.l2_penalty == 0.5:
        raise TrainingError("the fit diverged (fake)")
    policy = initial_policy(demos, config)
    result = TrainingResult(policy, (1.0,), 1.0, 1.0, 1, 0, 0.0, "steps", config.seed)
    row = {"rmse": float(config.seed), "dtwd": 2.0 * config.seed, "frechet": 1.0, "dtwd_percent_of_range": 0.5}
    row.update(fit_seconds=0.1, n_steps=1, best_step=0, best_loss=1.0, stop_reason="steps", rewinds=0)
    return {"result": result, "row": row}


class FlakyExecutor(Executor):
    """Runs tasks in this process; loses the worker of the first ``lose[seed]`` tries of a cell of that seed."""

    def __init__(self, lose: dict[int, int] | None = None):
        self.lose = dict(lose or {})
        self.submitted: list[int] = []

    def submit(self, fn, /, *args, **kwargs):
        seed = args[1][1].seed  # run_task(fit_cell, (demos, config, starts), options)
        self.submitted.append(seed)
        if self.lose.get(seed, 0) > 0:
            self.lose[seed] -= 1
            future = Future()
            future.set_exception(OSError("worker tcp://10.0.0.7:4242 died (fake)"))
            return future
        return InlineExecutor().submit(fn, *args, **kwargs)


class RefusingExecutor(Executor):
    def submit(self, fn, /, *args, **kwargs):
        raise AssertionError("nothing should be fitted")


@pytest.fixture
def fake_fits(monkeypatch):
    monkeypatch.setattr(worker, "fit_cell", _fake_fit)


SMALL = 'data = [{spec = "a.npz", dt = 0.02}, {spec = "b.npz", dt = 0.02}]\nseeds = [0, 1, 2]\n'


def _small(tmp_path, extra=""):
    _write_data(tmp_path)
    path = tmp_path / "small.toml"
    path.write_text(SMALL + extra)
    return path


def test_a_second_run_fits_nothing_and_a_damaged_cell_is_fitted_again(tmp_path, fake_fits):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    first = run_sweep(spec, out, executor=FlakyExecutor(), progress=False)
    assert (first.fitted, first.skipped, first.failed) == (6, 0, 0)
    assert sorted(p.name for p in (out / "cells").glob("*.sdsef")) == sorted(
        c.model_name for c in cells_of(load_spec(spec))
    )
    again = run_sweep(spec, out, executor=RefusingExecutor(), progress=False)
    assert (again.fitted, again.skipped) == (0, 6)
    assert [(r["status"], r["rmse"], r["model"]) for r in again.rows] == [
        (r["status"], r["rmse"], r["model"]) for r in first.rows
    ]

    cells = cells_of(load_spec(spec))
    model = out / "cells" / cells[1].model_name
    damaged = bytearray(model.read_bytes())
    damaged[-1] ^= 1
    model.write_bytes(bytes(damaged))
    (out / "cells" / f"{cells[4].stem}.json").unlink()
    executor = FlakyExecutor()
    third = run_sweep(spec, out, executor=executor, progress=False)
    assert (third.fitted, third.skipped) == (2, 4)
    assert sorted(executor.submitted) == sorted([cells[1].seed, cells[4].seed])


def test_another_seed_or_changed_data_fits_only_what_is_new(tmp_path, fake_fits):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, progress=False)  # in this process
    spec.write_text(SMALL.replace("[0, 1, 2]", "[0, 1, 2, 3]"))
    executor = FlakyExecutor()
    summary = run_sweep(spec, out, executor=executor, progress=False)
    assert (summary.fitted, summary.skipped) == (2, 6)
    assert executor.submitted == [3, 3]
    demos = synthetic_demos(2, seed=5)  # a.npz changes: its four cells are redone
    np.savez(tmp_path / "a.npz", positions=np.stack(demos.trajectories))
    assert run_sweep(spec, out, executor=FlakyExecutor(), progress=False).fitted == 4


def test_lost_workers_are_retried_then_the_cell_fails_and_the_sweep_goes_on(tmp_path, fake_fits):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    seen = []
    executor = FlakyExecutor(lose={1: 2, 2: 6})  # seed 1: each cell's first try lost; seed 2: every try
    summary = run_sweep(spec, out, executor=executor, retries=2, progress=False, on_cell=lambda r, o: seen.append(r))
    by_seed = {}
    for row in summary.rows:
        by_seed.setdefault(row["seed"], []).append(row)
    assert all(r["status"] == "ok" and r["tries"] == 1 for r in by_seed[0])
    assert all(r["status"] == "ok" for r in by_seed[1]) and [r["tries"] for r in by_seed[1]] == [2, 2]
    assert all(r["status"] == "failed" and r["tries"] == 3 for r in by_seed[2])
    assert "worker was lost 3 time(s)" in by_seed[2][0]["error"] and "died (fake)" in by_seed[2][0]["error"]
    assert (summary.fitted, summary.failed, summary.lost) == (4, 2, 2 + 6)
    assert len(seen) == 6
    failed = json.loads((out / "cells" / f"{cells_of(load_spec(spec))[2].stem}.failed.json").read_text())
    assert failed["tries"] == 3
    md = (out / "results.md").read_text()
    assert "## Failed cells" in md and "worker was lost" in md
    rerun = run_sweep(spec, out, executor=FlakyExecutor(), progress=False)  # the failed cells only
    assert (rerun.fitted, rerun.skipped, rerun.failed) == (2, 4, 0)
    assert not list((out / "cells").glob("*.failed.json"))


def test_a_failing_fit_or_data_set_fails_only_its_cells_and_is_not_retried(tmp_path, fake_fits):
    spec = _small(tmp_path, "[fit]\nl2_penalty = [1e-3, 0.5]\n")
    text = spec.read_text().replace('{spec = "b.npz", dt = 0.02}', '{spec = "b.npz", dt = 0.02}, "gone.npz"')
    spec.write_text(text)
    executor = FlakyExecutor()
    summary = run_sweep(spec, tmp_path / "out", executor=executor, progress=False)
    failed = [r for r in summary.rows if r["status"] == "failed"]
    assert len(summary.rows) == 3 * 2 * 3 and summary.fitted == 6
    assert {r["error"] for r in failed if r["data"] != "gone"} == {"the fit diverged (fake)"}
    assert all("gone.npz" in r["error"] and r["tries"] == 0 for r in failed if r["data"] == "gone")
    assert len(executor.submitted) == 2 * 2 * 3  # each fit once: a fit's own error is not retried


def test_results_are_mean_and_std_over_seeds(tmp_path, fake_fits):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, progress=False)
    rows = list(csv_rows(out / "results.csv"))
    assert [r["data"] for r in rows] == ["a", "b", "all"]
    for r in rows:  # rmse is the seed: 0, 1, 2
        assert float(r["rmse_mean"]) == 1.0 and float(r["rmse_std"]) == 1.0 and r["seeds_ok"] == "3"
        assert float(r["dtwd_mean"]) == 2.0 and float(r["frechet_std"]) == 0.0
    assert len(list(csv_rows(out / "cells.csv"))) == 6
    assert "| a | s" in (out / "results.md").read_text() and "1 ± 1" in (out / "results.md").read_text()


def csv_rows(path):
    import csv

    with open(path, newline="") as f:
        yield from csv.DictReader(f)


def test_sweep_never_writes_over_its_inputs(tmp_path, fake_fits):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.md").symlink_to(spec)
    with pytest.raises(Exception, match="never overwrites its inputs"):
        run_sweep(spec, out, progress=False)
    assert spec.read_text().startswith("data")


# -- the executor layer ----------------------------------------------------------------


def _boom(x):
    if x == 2:
        raise ValueError("two is bad")
    return x * 10


def test_outcomes_separate_task_errors_from_lost_workers():
    outcomes = {o.index: o for o in iter_outcomes(InlineExecutor(), _boom, [(1,), (2,)], retries=0)}
    assert outcomes[0].ok and outcomes[0].value == 10
    assert not outcomes[1].ok and outcomes[1].message == "ValueError: two is bad" and outcomes[1].lost == []
    with pytest.raises(RuntimeError, match="two is bad"):
        map_on_executor(InlineExecutor(), _boom, [(1,), (2,)])

    class Broken(Executor):
        def submit(self, fn, /, *args, **kwargs):
            raise RuntimeError("cannot schedule new futures after shutdown")

    (lost,) = iter_outcomes(Broken(), _boom, [(1,)], retries=1)
    assert not lost.ok and len(lost.lost) == 2 and "shutdown" in lost.message
    with pytest.raises(ClusterError, match="task 0"):
        map_on_executor(Broken(), _boom, [(1,)], retries=0)
    with pytest.raises(ConfigError, match="retries"):
        list(iter_outcomes(InlineExecutor(), _boom, [(1,)], retries=-1))


# -- the command line and the engine's absence -------------------------------------------


def test_sweep_command_line_errors_are_one_line(spec_file, tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read the sweep spec" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('data = ["lasa:Angle"]\n[model]\nn_layer = 3\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no field 'n_layer'" in err
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o"), "--cluster", "local:0"]) == 2
    assert "local:N needs" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_an_unreachable_cluster_is_a_one_line_error_within_the_timeout():
    pytest.importorskip("distributed")
    from sdsef.cluster import open_cluster

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ClusterError, match=f"tcp://127.0.0.1:{port}: no Dask scheduler answered within 1 s"):
        open_cluster(f"tcp://127.0.0.1:{port}", timeout=1.0)


def test_the_core_does_not_import_the_cluster_engine():
    code = (
        "import sys, sdsef, sdsef.fit_many, sdsef.sweep, sdsef.cluster, sdsef.cli.app, sdsef.bench\n"
        "from sdsef.cli.app import build_parser; build_parser()\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed', 'ray'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_fit_many_batched_goes_to_train_batched(monkeypatch):
    from sdsef.fit_many import fit_many

    demos = [synthetic_demos(2)]
    with pytest.raises(ConfigError, match="workers=2"):
        fit_many(demos, workers=2, batched=True)
    with pytest.raises(ConfigError, match="workers=2"):
        fit_many(demos, workers=2, executor=InlineExecutor())
    with pytest.raises(ConfigError, match="no executor"):
        fit_many(demos, executor=InlineExecutor(), batched=True)
    from sdsef.training import batched

    calls = []

    def fake(demos_list, config):
        calls.append((demos_list, config))
        return ["first", "second"]

    monkeypatch.setattr(batched, "train_batched", fake)
    arrived = []
    config = FitConfig(steps=3)
    two = [demos[0], synthetic_demos(2, seed=1)]
    assert fit_many(two, config, batched=True, on_result=lambda i, r: arrived.append((i, r))) == ["first", "second"]
    assert calls == [(two, config)] and arrived == [(0, "first"), (1, "second")]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--workers", "2", "--cluster", "local:2"], "--workers and --cluster: give one"),
        (["--cluster", "local:x"], "local:N needs a whole number"),
        (["--cluster", "no where"], "expected local, local:N"),
    ],
)
def test_bench_cluster_errors_are_one_line_and_write_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main(["bench", "lasa", "--shapes", "Angle", *argv, "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()
