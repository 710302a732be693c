"""Hostile command lines: every bad number, count and reference file is one line and exit 2, before any work."""

from __future__ import annotations

import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from sdsef.cli import main


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("sdsef: error: "), err
    return err


FIT = ["fit", "lasa:Angle", "--out"]

# (argv after "fit lasa:Angle --out MODEL", what the line must name)
BAD_FIT_OPTIONS = [
    (["--lr", "inf"], "--lr"),
    (["--lr", "nan"], "--lr"),
    (["--lr", "-1"], "--lr"),
    (["--lr", "0"], "--lr"),
    (["--lr", "1e999"], "--lr"),
    (["--steps", "0"], "--steps"),
    (["--steps", "1000001"], "--steps"),
    (["--steps", "1.5"], "--steps"),
    (["--batch-size", "-1"], "--batch-size"),
    (["--funnel", "inf"], "--funnel"),
    (["--funnel", "nan"], "--funnel"),
    (["--funnel", "-0.1"], "--funnel"),
    (["--funnel", "5"], "--funnel"),
    (["--length-scale", "inf"], "--length-scale"),
    (["--length-scale", "0"], "--length-scale"),
    (["--epsilon", "nan"], "--epsilon"),
    (["--restarts", "0"], "--restarts"),
    (["--restarts", "1000"], "--restarts"),
    (["--seed", "-1"], "--seed"),
    (["--seed", "99999999999999999999"], "--seed"),
    (["--dt", "inf"], "--dt"),
    (["--dt", "0"], "--dt"),
    (["--max-samples", "0"], "--max-samples"),
    (["--max-samples", "10000000000000"], "--max-samples"),
    (["--layers", "100000"], "--layers"),
    (["--features", "0"], "--features"),
    (["--no-such-option"], "--no-such-option"),
]


@pytest.mark.parametrize("extra, option", BAD_FIT_OPTIONS, ids=[" ".join(a) for a, _ in BAD_FIT_OPTIONS])
def test_fit_refuses_bad_numbers_in_one_line_before_reading_anything(tmp_path, capsys, extra, option):
    out = tmp_path / "m.sdsef"
    assert main([*FIT, str(out), *extra]) == 2
    err = _one_error_line(capsys)
    assert option in err, err
    assert not out.exists()


SIM_MODEL = "no-such-model.sdsef"  # the options are checked before the model is opened

BAD_SIM_OPTIONS = [
    (["--push-force", "inf"], "--push-force"),
    (["--push-force", "nan"], "--push-force"),
    (["--push-force", "-5"], "--push-force"),
    (["--push-force", "0"], "--push-force"),
    (["--push-force", "1e9"], "push_force"),
    (["--obstacle-size", "nan"], "--obstacle-size"),
    (["--obstacle-size", "0"], "--obstacle-size"),
    (["--obstacle-size", "50"], "obstacle_size"),
    (["--frames", "-1"], "--frames"),
    (["--frames", "1000000"], "frames"),
    (["--base", "0,0,inf"], "--base"),
    (["--base", "0,nan,0"], "--base"),
    (["--base", "1e9,0,0"], "base_position"),
    (["--base", "1,2"], "--base"),
    (["--starts", "0"], "--starts"),
    (["--starts", "1000000"], "--starts"),
    (["--dt", "-1"], "--dt"),
]


@pytest.mark.parametrize("extra, option", BAD_SIM_OPTIONS, ids=[" ".join(a) for a, _ in BAD_SIM_OPTIONS])
def test_sim_refuses_bad_numbers_in_one_line(tmp_path, capsys, extra, option):
    pytest.importorskip("pybullet")
    out = tmp_path / "sim"
    assert main(["sim", SIM_MODEL, "--scenario", "push", "--out", str(out), *extra]) == 2
    err = _one_error_line(capsys)
    assert option in err and SIM_MODEL not in err, err  # refused for the option, not the missing model
    assert not out.exists()


def test_sim_help_states_the_caps_the_library_checks(capsys):
    pytest.importorskip("pybullet")
    from sdsef.sim.scenarios import MAX_FRAMES, MAX_OBSTACLE_SIZE, MAX_PUSH_FORCE

    with pytest.raises(SystemExit):
        main(["sim", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for cap in (MAX_FRAMES, MAX_OBSTACLE_SIZE, MAX_PUSH_FORCE):
        assert f"at most {cap:g}" in text


BAD_BENCH_OPTIONS = [
    (["--starts", "0"], "--starts"),
    (["--starts", "100000000"], "--starts"),
    (["--workers", "0"], "--workers"),
    (["--steps", "inf"], "--steps"),
    (["--steps", "10000000"], "--steps"),
    (["--funnel", "nan"], "--funnel"),
    (["--seed", "-3"], "--seed"),
    (["--layers", "0"], "--layers"),
]


@pytest.mark.parametrize("extra, option", BAD_BENCH_OPTIONS, ids=[" ".join(a) for a, _ in BAD_BENCH_OPTIONS])
def test_bench_refuses_bad_numbers_in_one_line(tmp_path, capsys, extra, option):
    out = tmp_path / "bench"
    assert main(["bench", "lasa", "--shapes", "Angle", "--out", str(out), *extra]) == 2
    err = _one_error_line(capsys)
    assert option in err, err
    assert not out.exists()


def _fifo(d):
    path = d / "ref.fifo"
    os.mkfifo(path)
    return path


def _huge(d):
    path = d / "huge.md"
    with open(path, "wb") as f:
        f.truncate(64 << 20)  # sparse: 64 MiB claimed, nothing written
    return path


def _write(name: str, data: bytes):
    def make(d):
        (d / name).write_bytes(data)
        return d / name

    return make


TABLE = b"| shape | RMSE |\n|---|---|\n| Angle | 1.0 |\n"
BAD_REFERENCES = {
    "not UTF-8": (_write("latin1.md", TABLE.replace(b"Angle", b"Angl\xe9")), "not UTF-8"),
    "no table": (_write("prose.md", b"# Reference\n\nnumbers to follow\n"), "no markdown table"),
    "no header rule": (_write("norule.md", b"| shape | RMSE |\n| Angle | 1.0 |\n"), "no markdown table"),
    "binary": (_write("bin.md", bytes(range(256)) * 64), "not UTF-8"),
    "FIFO": (_fifo, "FIFO"),
    "huge": (_huge, "bytes"),
    "folder": (lambda d: d, "folder"),
    "missing": (lambda d: d / "absent.md", "no such"),
}


@pytest.mark.parametrize("case", list(BAD_REFERENCES))
def test_bench_reference_is_read_and_refused_before_any_fit(tmp_path, capsys, monkeypatch, case):
    import sdsef.bench.lasa

    def no_fits(*args, **kwargs):
        raise AssertionError("a fit started before the reference table was checked")

    monkeypatch.setattr(sdsef.bench.lasa, "run_jobs", no_fits)
    make, words = BAD_REFERENCES[case]
    reference = make(tmp_path)
    out = tmp_path / "out"
    began = time.perf_counter()
    code = main(
        ["bench", "lasa", "--shapes", "Angle", "--steps", "5", "--reference", str(reference), "--out", str(out)]
    )
    assert code == 2
    err = _one_error_line(capsys)
    assert words in err and str(reference) in err, err
    assert time.perf_counter() - began < 30  # a FIFO with no writer must not block the read


def test_bench_outputs_are_checked_before_any_fit(tmp_path, capsys, monkeypatch):
    import sdsef.bench.lasa

    monkeypatch.setattr(sdsef.bench.lasa, "run_jobs", lambda *a, **k: pytest.fail("fitted before checking outputs"))
    out = tmp_path / "out"
    (out / "results.md").mkdir(parents=True)  # a folder where the table goes
    assert main(["bench", "lasa", "--shapes", "Angle", "--steps", "5", "--out", str(out)]) == 2
    assert "results.md" in _one_error_line(capsys)


def test_reference_parsing_is_linear_on_long_blank_cells_and_rules():
    from sdsef.bench import parse_reference_table

    n = 200_000
    text = (
        "| shape | RMSE |\n|" + " " * n + "x\n"  # almost a header rule
        "| shape | RMSE | DTW |\n|---|---|---|\n| Angle | 1" + " " * n + "x | 2 " + " " * n + "* |\n"
    )
    began = time.process_time()  # CPU time: a loaded machine cannot fail it
    table = parse_reference_table(text)
    assert time.process_time() - began < 2.0  # backtracking regular expressions took hours here
    assert table == {"Angle": {"rmse": None, "dtwd": 2.0}}


def _show_warnings_on_stderr(monkeypatch):
    """Warnings shown as Python shows them outside pytest (which records them itself).

    ``file:line: Category: message`` and the source line, on stderr: a warning the command
    does not hold reaches the captured stderr and fails the test.
    """

    def show(message, category, filename, lineno, file=None, line=None):
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))

    monkeypatch.setattr(warnings, "showwarning", show)
    monkeypatch.setattr(warnings, "filters", [])  # every warning shown once per location, as by default


def _run_fake(monkeypatch, body):
    """``sdsef shapes`` replaced by ``body`` (the cheapest command to stand in for any other)."""
    from sdsef.cli import shapes

    monkeypatch.setattr(shapes, "run", lambda args: body())
    _show_warnings_on_stderr(monkeypatch)


def test_a_numpy_warning_is_one_line_after_a_command_that_succeeds(monkeypatch, capsys):
    def body():
        with np.errstate(over="warn"):
            np.float32(3e38) * np.float32(10)  # RuntimeWarning: overflow
        warnings.warn("second", RuntimeWarning, stacklevel=1)
        warnings.warn("second", RuntimeWarning, stacklevel=1)  # the same again: one line
        return 0

    _run_fake(monkeypatch, body)
    assert main(["shapes"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2, lines
    assert all(line.startswith("sdsef: warning: ") and "RuntimeWarning" in line for line in lines), lines
    assert "overflow" in lines[0] and "second" in lines[1]


def test_no_warning_beside_the_one_line_error(monkeypatch, capsys):
    from sdsef.core.errors import DataError

    def body():
        with np.errstate(divide="warn", invalid="warn"):
            np.array([1.0, 0.0]) / np.array([0.0, 0.0])  # divide by zero, invalid value
        raise DataError("x.npy: demo 0: broken")

    _run_fake(monkeypatch, body)
    assert main(["shapes"]) == 2
    assert _one_error_line(capsys) == "sdsef: error: x.npy: demo 0: broken"


def test_fit_on_values_beyond_float32_is_one_line(tmp_path, capsys, monkeypatch):
    _show_warnings_on_stderr(monkeypatch)  # the funnel's KDTree divides by zero on such data
    t = np.linspace(0, 1, 40)[:, None]
    demos = np.stack([(1 - t) ** 2 * (i + 1) * np.ones(2) for i in range(2)]) * 1e200
    data = tmp_path / "huge.npy"
    with open(data, "wb") as f:
        np.save(f, demos)
    out = tmp_path / "m.sdsef"
    code = main(["fit", str(data), "--dt", "0.02", "--out", str(out), "--steps", "5", "--layers", "2", "-q"])
    err = capsys.readouterr().err.strip()
    if code == 0:  # should the library ever fit such data, a warning may say so, one line each
        assert all(line.startswith("sdsef: ") for line in err.splitlines()), err
        return
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("sdsef: error: "), err
    assert not out.exists()


def test_the_installed_command_refuses_an_infinite_learning_rate_in_one_line(tmp_path):
    out = tmp_path / "m.sdsef"
    res = subprocess.run(
        [sys.executable, "-m", "sdsef", "fit", "lasa:Angle", "--out", str(out), "--lr", "inf"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdsef: error: ") and "--lr" in lines[0], res.stderr
    assert not out.exists()


def test_worker_processes_print_each_warning_as_one_line():
    # A bench or sweep worker shares the command's stderr: Python's two-line format must not reach it.
    code = (
        "import warnings\n"
        "from sdsef.parallel.executors import apply_worker_settings\n"
        "apply_worker_settings(None, {})\n"
        "warnings.warn('overflow\\nencountered', RuntimeWarning)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "SDSEF_DEBUG"}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert res.returncode == 0
    assert res.stderr.splitlines() == ["sdsef: warning: overflow encountered (RuntimeWarning, <string>:4)"]
