"""Sweeps without a cluster: the spec and its errors, resuming, lost workers and failed cells (fake fits)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import Executor, Future

import numpy as np
import pytest

from helpers import synthetic_demos
from sdsef.cli import main
from sdsef.core.errors import ClusterError, ConfigError, SdsefError, TrainingError
from sdsef.parallel.executors import InlineExecutor, iter_outcomes, map_on_executor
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
        ('data = ["lasa:Angle"]\n[fit]\nsteps = [10, 0]', "the setting steps = 0: steps must be"),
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
    assert "no such sweep spec" in capsys.readouterr().err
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
    from sdsef.parallel.cluster import open_cluster

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ClusterError, match=f"tcp://127.0.0.1:{port}: no Dask scheduler answered within 1 s"):
        open_cluster(f"tcp://127.0.0.1:{port}", timeout=1.0)


def test_the_core_does_not_import_the_cluster_engine():
    code = (
        "import sys, sdsef, sdsef.parallel.fits, sdsef.sweep, sdsef.parallel.cluster, sdsef.cli.app, sdsef.bench\n"
        "from sdsef.cli.app import build_parser; build_parser()\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed', 'ray'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_fit_many_batched_goes_to_train_batched(monkeypatch):
    from sdsef.parallel.fits import fit_many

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


# -- hostile specs, cells/ folders and workers (issue 24) --------------------------------


def _within(seconds, fn, *args, **kwargs):
    """``fn(*args, **kwargs)``, failing the test (not hanging it) if it has not returned within ``seconds``."""
    out: dict = {}

    def target():
        try:
            out["value"] = fn(*args, **kwargs)
        except BaseException as e:  # handed to the test below
            out["error"] = e

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"{getattr(fn, '__name__', fn)} blocked for {seconds} s"
    if "error" in out:
        raise out["error"]
    return out["value"]


def test_a_spec_that_is_not_a_regular_file_is_refused_without_blocking(tmp_path, capsys):
    fifo = tmp_path / "grid.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"grid\.toml: sweep spec is a FIFO, not a regular file"):
        _within(20, load_spec, fifo)
    assert _within(20, main, ["sweep", str(fifo), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sdsef: error: ") and "FIFO" in err
    with pytest.raises(ConfigError, match="character device"):
        _within(20, load_spec, "/dev/zero")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "text, message",
    [
        # counted from the lists' lengths before anything is built, however many lists there are
        ("seeds = " + str(list(range(1000))) + "\n[fit]\nsteps = " + str(list(range(1, 1001))), "2000000 cells"),
        ("[fit]\n" + "\n".join(f"f{i} = [1, 2, 3]" for i in range(3000)), "more than 1e+18 cells"),
    ],
)
def test_a_spec_of_too_many_cells_is_refused_before_it_is_expanded(tmp_path, text, message):
    from sdsef.sweep.spec import MAX_CELLS

    start = time.process_time()  # CPU time: a loaded machine cannot fail it
    with pytest.raises(ConfigError) as e:
        parse_spec('data = ["lasa:Angle", "lasa:CShape"]\n' + text, tmp_path / "grid.toml")
    assert time.process_time() - start < 2.0  # expanding 10^6 settings took ~2 minutes
    assert message in str(e.value) and f"at most {MAX_CELLS}" in str(e.value) and "\n" not in str(e.value)


def test_the_largest_spec_parses_in_time_linear_in_its_cells(tmp_path):
    from sdsef.sweep.spec import MAX_CELLS

    def grid(n):
        return f'data = ["lasa:Angle"]\nseeds = [0, 1]\n[fit]\nsteps = {list(range(1, n // 2 + 1))}'

    parse_spec(grid(100), tmp_path / "warm.toml")  # imports
    times = []
    for n in (MAX_CELLS // 10, MAX_CELLS):
        # CPU time, the best of three: wall time on a shared 2-core machine measures the neighbours.
        best = math.inf
        for _ in range(3):
            start = time.process_time()
            assert parse_spec(grid(n), tmp_path / "grid.toml").n_cells == n
            best = min(best, time.process_time() - start)
        times.append(best)
    assert times[1] < 30 * max(times[0], 0.01)  # ten times the cells: not a hundred times the time
    with pytest.raises(ConfigError, match=f"{MAX_CELLS + 2} cells"):
        parse_spec(grid(MAX_CELLS + 2), tmp_path / "grid.toml")


_BIG = "9" * 400


@pytest.mark.parametrize(
    "text, message",
    [
        ("[fit]\nlearning_rate = inf", "[fit] learning_rate: inf is not a finite number"),
        ("[fit]\nlearning_rate = [1e-3, nan]", "[fit] learning_rate: nan is not a finite number"),
        ("[fit]\nl2_penalty = 1e300", "[fit] l2_penalty: 1e+300 is not a finite number of size at most"),
        (f"[fit]\nl2_penalty = {_BIG}", "[fit] l2_penalty: 999"),
        ("[fit]\nsteps = 99999999999999999999", "[fit] steps: 99999999999999999999 is out of range"),
        ("[model]\nlength_scale = -inf", "[model] length_scale: -inf is not a finite number"),
        ("seeds = [0, 1099511627776]", "seeds: 1099511627776 is not a whole number in 0.."),
        ("seeds = [-1]", "seeds: -1 is not a whole number"),
        ("starts = 1000000", "starts must be a whole number in 0..10000, got 1000000"),
        ("starts = 1.5", "starts must be a whole number"),
        ('data = [{spec = "x.npz", dt = inf}]', "data[0]: dt: inf is not a finite number"),
        ('data = [{spec = "x\\u0000.npz"}]', "data[0]: spec must be a non-empty string (of no NUL"),
        (f'data = [{{spec = "x.npz", name = "{"n" * 200}"}}]', "name must be at most 100"),
        ("a = " + "9" * 5000, "not valid TOML (Exceeds the limit"),
        ("a = " + "[" * 100_000 + "]" * 100_000, "nested too deeply"),
        ("[fit]\nschedule = '" + "x" * 100_000 + "'", "the setting schedule = 'xxx"),
    ],
)
def test_every_value_of_every_cell_is_checked_at_load(tmp_path, text, message):
    if not text.startswith("data"):
        text = 'data = ["lasa:Angle"]\n' + text
    with pytest.raises(ConfigError, match=r"grid\.toml: ") as e:
        parse_spec(text, tmp_path / "grid.toml")
    assert message in str(e.value), str(e.value)[:300]
    assert "\n" not in str(e.value) and len(str(e.value)) < 600  # a value is quoted, never a megabyte of it


def test_a_seed_a_fit_cannot_take_is_refused_at_load_not_in_a_worker(tmp_path, monkeypatch):
    # The cell's own FitConfig is built at load: whatever FitConfig refuses for a seed is refused there.
    from sdsef.training import config as training_config

    original = training_config.FitConfig.__post_init__

    def strict(self, weight_decay):
        original(self, weight_decay)
        if self.seed > 7:
            raise ConfigError(f"seed must be at most 7, got {self.seed}")

    monkeypatch.setattr(training_config.FitConfig, "__post_init__", strict)
    with pytest.raises(ConfigError, match=r"grid\.toml: seeds: 8 with l2_penalty = 0\.001: seed must be at most 7"):
        parse_spec('data = ["lasa:Angle"]\nseeds = [0, 8]\n[fit]\nl2_penalty = [1e-3, 0.1]', tmp_path / "grid.toml")


def _odd_files(folder, cell, data):
    """``{kind: (path, how to make it)}``: files that are not sdsef's own under a cell's names."""
    record, model, failure = (
        folder / f"{cell.stem}.json",
        folder / cell.model_name,
        folder / f"{cell.stem}.failed.json",
    )
    return {
        "record FIFO": (record, os.mkfifo),
        "record link to /dev/zero": (record, lambda p: p.symlink_to("/dev/zero")),
        "model link to the data": (model, lambda p: p.symlink_to(data)),
        "failure record FIFO": (failure, os.mkfifo),
        "record folder": (record, os.mkdir),
    }


@pytest.mark.parametrize(
    "kind",
    ["record FIFO", "record link to /dev/zero", "model link to the data", "failure record FIFO", "record folder"],
)
def test_a_cell_file_that_is_not_a_regular_file_refuses_the_sweep_in_one_line(tmp_path, fake_fits, capsys, kind):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, progress=False)
    cell = cells_of(load_spec(spec))[3]
    path, make = _odd_files(out / "cells", cell, tmp_path / "a.npz")[kind]
    path.unlink(missing_ok=True)
    make(path)
    data = (tmp_path / "a.npz").read_bytes()
    with pytest.raises(SdsefError) as e:
        _within(30, run_sweep, spec, out, executor=RefusingExecutor(), progress=False)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    assert _within(30, main, ["sweep", str(spec), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err
    assert (tmp_path / "a.npz").read_bytes() == data  # nothing written through a link


def test_a_record_naming_other_files_or_a_bad_row_is_not_finished(tmp_path, fake_fits):
    spec = _small(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, progress=False)
    cells = cells_of(load_spec(spec))
    edits = {
        0: lambda r: r["files"].update({"a.npz": "0" * 64}),  # a record lists one file: the cell's own model
        1: lambda r: r["row"].update(rmse="fast"),  # the tables average it: a number or not finished
        2: lambda r: r["row"].update(dtwd=None),
    }
    for i, edit in edits.items():
        path = out / "cells" / f"{cells[i].stem}.json"
        record = json.loads(path.read_text())
        edit(record)
        path.write_text(json.dumps(record))
    executor = FlakyExecutor()
    again = run_sweep(spec, out, executor=executor, progress=False)
    assert (again.fitted, again.skipped, again.failed) == (3, 3, 0)
    assert sorted(executor.submitted) == sorted(cells[i].seed for i in edits)


def _good(demos, config, starts):
    return _fake_fit(demos, config, starts)


class _RecordFails(TrainingResult):
    def record(self):
        raise RuntimeError("the record exploded (fake)")


def _garbage(kind, demos, config):
    good = _fake_fit(demos, config, 0)
    row = good["row"]
    return {
        "None": None,
        "a string": "not a result",
        "no row": {"result": good["result"]},
        "result of the wrong type": {"result": "policy", "row": row},
        "row of the wrong type": {"result": good["result"], "row": [1, 2, 3]},
        "row without rmse": {"result": good["result"], "row": {k: v for k, v in row.items() if k != "rmse"}},
        "rmse nan": {"result": good["result"], "row": dict(row, rmse=float("nan"))},
        "rmse a string": {"result": good["result"], "row": dict(row, rmse="small")},
        "best_loss inf": {"result": good["result"], "row": dict(row, best_loss=float("inf"))},
        "nan per demo": {"result": good["result"], "row": dict(row, rmse_per_demo=[1.0, float("nan")])},
        "an unserialisable row": {"result": good["result"], "row": dict(row, extra=object())},
        "a row of 5 MB": {"result": good["result"], "row": dict(row, note="x" * (5 << 20))},
        "a policy of another dimension": {
            "result": dataclasses.replace(good["result"], policy=initial_policy(synthetic_demos(3), config)),
            "row": row,
        },
        "recording raises": {"result": _RecordFails(*dataclasses.astuple(good["result"])), "row": row},
        "a policy of NaNs": {"result": dataclasses.replace(good["result"], policy=_nan_policy(good)), "row": row},
    }[kind]


def _nan_policy(good):
    import jax

    return jax.tree.map(lambda a: a * float("nan"), good["result"].policy)  # saved, but no loader takes it


GARBAGE = [
    "None",
    "a string",
    "no row",
    "result of the wrong type",
    "row of the wrong type",
    "row without rmse",
    "rmse nan",
    "rmse a string",
    "best_loss inf",
    "nan per demo",
    "an unserialisable row",
    "a row of 5 MB",
    "a policy of another dimension",
    "recording raises",
    "a policy of NaNs",
]


@pytest.mark.parametrize("kind", GARBAGE)
def test_a_malformed_worker_result_fails_its_cell_never_the_sweep(tmp_path, monkeypatch, kind):
    def fit(demos, config, starts):
        return _garbage(kind, demos, config) if config.seed == 1 else _fake_fit(demos, config, starts)

    monkeypatch.setattr(worker, "fit_cell", fit)
    spec = _small(tmp_path)
    out = tmp_path / "out"
    executor = FlakyExecutor()
    summary = run_sweep(spec, out, executor=executor, progress=False)
    assert (summary.fitted, summary.failed, summary.lost) == (4, 2, 0)
    assert len(executor.submitted) == 6  # a malformed answer is the cell's failure: not retried
    cells = cells_of(load_spec(spec))
    for row, cell in zip(summary.rows, cells):
        assert (row["status"] == "failed") == (cell.seed == 1)
        assert (out / "cells" / cell.model_name).exists() == (cell.seed != 1)  # no model left for a failed cell
        if cell.seed == 1:
            assert row["error"] and "\n" not in row["error"] and len(row["error"]) <= 600
            failure = json.loads((out / "cells" / f"{cell.stem}.failed.json").read_text())
            assert failure["error"] == row["error"]
    assert len(list(csv_rows(out / "cells.csv"))) == 6 and "## Failed cells" in (out / "results.md").read_text()
    monkeypatch.setattr(worker, "fit_cell", _good)
    again = run_sweep(spec, out, executor=FlakyExecutor(), progress=False)
    assert (again.fitted, again.skipped, again.failed) == (2, 4, 0)


def test_a_worker_row_cannot_overwrite_the_cells_identity(tmp_path, monkeypatch):
    def fit(demos, config, starts):
        good = _fake_fit(demos, config, starts)
        return {"result": good["result"], "row": dict(good["row"], data="evil", seed=99, status="failed", model="/x")}

    monkeypatch.setattr(worker, "fit_cell", fit)
    summary = run_sweep(_small(tmp_path), tmp_path / "out", progress=False)
    assert summary.fitted == 6
    assert {(r["data"], r["status"]) for r in summary.rows} == {("a", "ok"), ("b", "ok")}
    assert sorted(r["seed"] for r in summary.rows) == [0, 0, 1, 1, 2, 2]


class _AnswersGarbage(Executor):
    """An executor whose futures come back with something other than run_task's (pid, value, error)."""

    def __init__(self, answer):
        self.answer = answer

    def submit(self, fn, /, *args, **kwargs):
        future = Future()
        future.set_result(self.answer)
        return future


@pytest.mark.parametrize(
    "answer", [None, "text", (1, 2), (None, 1, None), (7, 1, "not an exception"), (7, 1, SystemExit())]
)
def test_an_answer_that_is_not_run_tasks_fails_its_task_and_is_not_retried(answer):
    (outcome,) = iter_outcomes(_AnswersGarbage(answer), _boom, [(1,)], retries=2)
    assert not outcome.ok and outcome.lost == [] and "malformed" in outcome.message
    with pytest.raises(ClusterError, match="malformed"):
        map_on_executor(_AnswersGarbage(answer), _boom, [(1,)])


def test_fit_many_refuses_a_result_that_is_not_a_training_result_in_one_line(monkeypatch):
    import sdsef.parallel.fits as fm

    monkeypatch.setattr(fm, "_train_in_worker", lambda demos, config: {"policy": "nope"})
    with pytest.raises(TrainingError, match=r"^skill 0: the worker's result is dict, not a TrainingResult$"):
        fm.fit_many([synthetic_demos(2)], FitConfig(steps=3), executor=InlineExecutor())


# -- trusting a cluster ------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, warned",
    [
        ("local", False),
        ("local:2", False),
        ("tcp://127.0.0.1:8786", False),
        ("tcp://127.8.9.10:8786", False),
        ("127.0.0.1:8786", False),
        ("tcp://localhost:8786", False),
        ("LOCALHOST:8786", False),
        ("tcp://[::1]:8786", False),
        ("[::1]:8786", False),
        ("tls://[::ffff:127.0.0.1]:8786", False),
        ("inproc://10.0.0.7/1234/1", False),
        ("tcp://10.0.0.7:8786", True),
        ("10.0.0.7:8786", True),
        ("tcp://head:8786", True),
        ("tls://scheduler.example.org:8786", True),
        ("tcp://[2001:db8::1]:8786", True),
        ("tcp://0.0.0.0:8786", True),
        ("tcp://localhost.example.org:8786", True),
        ("ucx://192.168.1.2:13337", True),
    ],
)
def test_a_cluster_beyond_the_loopback_is_warned_about_from_its_text_alone(text, warned):
    from sdsef.parallel.cluster import parse_cluster, trust_warning

    warning = trust_warning(parse_cluster(text))  # parse-only: nothing is resolved or contacted
    assert (warning is not None) == warned
    if warning is not None:
        assert text in warning and "trusted like code" in warning and "pickles" in warning and "\n" not in warning


def test_a_scheduler_file_is_warned_about_and_must_be_a_small_regular_file(tmp_path):
    from sdsef.parallel.cluster import parse_cluster, trust_warning

    sched = tmp_path / "sched.json"
    sched.write_text('{"address": "tcp://127.0.0.1:8786"}')
    assert "scheduler file" in trust_warning(parse_cluster(str(sched)))  # what it names is the file's to say
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="scheduler file is a FIFO"):
        _within(20, parse_cluster, str(fifo))
    with pytest.raises(ConfigError, match="no such scheduler file"):
        parse_cluster(str(tmp_path / "gone.json"))
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (2 << 20))
    with pytest.raises(ConfigError, match="not a scheduler file"):
        parse_cluster(str(big))


def _no_network(monkeypatch, attempts):
    """Dask replaced by a fake whose Client records where it was pointed and refuses: nothing is contacted."""
    import types

    import sdsef.parallel.cluster as cluster

    def client(*args, **kwargs):
        attempts.append((args, kwargs))
        raise OSError("connection refused (fake)")

    fake = types.SimpleNamespace(Client=client)
    monkeypatch.setattr(cluster, "_import_engine", lambda: (types.SimpleNamespace(), fake))


@pytest.mark.parametrize("command", ["sweep", "bench"])
def test_commands_warn_on_stderr_before_using_a_remote_cluster_or_scheduler_file(
    tmp_path, capsys, monkeypatch, fake_fits, command
):
    attempts: list = []
    _no_network(monkeypatch, attempts)
    spec = _small(tmp_path)
    sched = tmp_path / "sched.json"
    sched.write_text('{"address": "tcp://10.0.0.7:8786"}')

    def run(where):
        if command == "sweep":
            argv = ["sweep", str(spec), "--out", str(tmp_path / "o"), "-q", "--cluster", where]
        else:
            argv = ["bench", "lasa", "--shapes", "Angle", "--out", str(tmp_path / "o"), "-q", "--cluster", where]
        assert main(argv) == 2  # the fake refuses every connection
        return capsys.readouterr().err.splitlines()

    for where in ("tcp://10.0.0.7:8786", str(sched)):
        err = run(where)
        assert (
            len(err) == 2 and err[0].startswith(f"sdsef: warning: --cluster {where}") and "trusted like code" in err[0]
        )
        assert err[1].startswith("sdsef: error: ") and "no Dask scheduler answered" in err[1]
    err = run("tcp://127.0.0.1:8786")
    assert len(err) == 1 and err[0].startswith("sdsef: error: ")  # loopback: no warning
    assert len(attempts) == 3
