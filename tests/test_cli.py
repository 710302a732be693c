"""The command line: bad input is one clear line, a non-zero exit and no model file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sdsef.cli import main


def _write_npy(path, array):
    with open(path, "wb") as f:  # a file handle: np.save would append .npy to another extension
        np.save(f, np.asarray(array, dtype=np.float64))
    return str(path)


def _good_array(n_demos=2, length=40, n_dim=2):
    t = np.linspace(0, 1, length)[:, None]
    return np.stack([(1 - t) ** 2 * (i + 1) * np.ones(n_dim) for i in range(n_demos)])


def _write_npz(path, **arrays):
    np.savez(path, **arrays)
    return str(path)


def _write_bytes(path, data: bytes):
    path.write_bytes(data)
    return str(path)


def _with(array, index, value):
    array = array.copy()
    array[index] = value
    return array


def _quick_fit(data: str, model) -> None:
    """A 5-step fit of a tiny model (what the commands downstream of fit need), checked to succeed."""
    argv = ["fit", data, "--out", str(model), "--dt", "0.02", "--steps", "5", "--layers", "2", "--features", "8"]
    assert main([*argv, "-q", "--no-check"]) == 0


def _ragged(*demos):
    out = np.empty(len(demos), dtype=object)
    out[:] = list(demos)
    return out


# (make data in a folder, the words the one-line message must contain)
BAD_DATA = {
    "nan": (
        lambda d: _write_npy(d / "nan.npy", _with(_good_array(), (1, 7, 0), np.nan)),
        "nan.npy: demo 1: non-finite",
    ),
    "inf": (
        lambda d: _write_npy(d / "inf.npy", _with(_good_array(), (0, 3, 1), np.inf)),
        "inf.npy: demo 0: non-finite",
    ),
    "one point": (lambda d: _write_npy(d / "one.npy", _good_array(length=1)), "at least 3"),
    "two points": (
        lambda d: _write_npz(d / "two.npz", positions_0=_good_array(1)[0], positions_1=_good_array(1)[0][-2:], dt=0.01),
        "two.npz: demo 1: has 2 point(s)",
    ),
    "dimensions": (
        lambda d: _write_npz(
            d / "dims.npz", positions_0=_good_array(1, 40, 2)[0], positions_1=_good_array(1, 40, 3)[0], dt=0.01
        ),
        "dims.npz: demo 1: has dimension 3",
    ),
    "pickled ragged": (
        lambda d: _write_npz(d / "old.npz", positions=_ragged(_good_array(1)[0], _good_array(1)[0][:-5]), dt=0.01),
        "old.npz: 'positions' is a pickled object array; sdsef never unpickles",
    ),
    "time not increasing": (
        lambda d: _write_npz(
            d / "t.npz", positions=_good_array(2, 40), time=_with(np.tile(np.linspace(0, 1, 40), (2, 1)), (1, 5), 0.0)
        ),
        "t.npz: demo 1: time stamps not strictly increasing at sample",
    ),
    "text in .npy": (lambda d: _write_bytes(d / "text.npy", b"1,2\n3,4\n"), "text.npy is not a valid .npy file"),
    "binary in .csv": (
        lambda d: _write_bytes(d / "bin.csv", bytes(range(256)) * 4),
        "bin.csv is not a valid .csv file",
    ),
    "npy in .npz": (lambda d: _write_npy(d / "fake.npz", _good_array()), "fake.npz is not a valid .npz file"),
    "empty": (lambda d: _write_bytes(d / "empty.csv", b""), "empty.csv is empty"),
    "end points disagree": (
        lambda d: _write_npy(d / "ends.npy", _good_array(3) + np.array([0.0, 0.0, 1.0])[:, None, None]),
        "ends.npy: demo 2: ends",
    ),
    "unknown shape": (lambda d: "lasa:NoSuchShape", "unknown LASA shape"),
}


@pytest.mark.parametrize("case", list(BAD_DATA))
def test_bad_data_fails_with_one_line_and_no_model(tmp_path, capsys, case):
    make, message = BAD_DATA[case]
    data = make(tmp_path)
    out = tmp_path / "model.sdsef"
    dt = [] if data.startswith("lasa:") or data.endswith(".npz") else ["--dt", "0.01"]
    code = main(["fit", data, "--out", str(out), *dt, "--steps", "5", "-q", "--checkpoint", str(tmp_path / "ck.sdsef")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("sdsef: error: ") and message in err, err
    assert not out.exists() and not (tmp_path / "ck.sdsef").exists()
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("model")
    data = _write_npy(folder / "d2.npy", _good_array(2, 40, 2))
    model = folder / "m.sdsef"
    _quick_fit(data, model)
    return model


def _truncated(model, d):
    return _write_bytes(d / "short.sdsef", model.read_bytes()[:-200])


def _flipped(model, d):
    raw = bytearray(model.read_bytes())
    raw[len(raw) // 3] ^= 0x04
    return _write_bytes(d / "flip.sdsef", bytes(raw))


def _newer(model, d):
    from sdsef.core import modelfile

    header, arrays = modelfile.read_model_file(model)
    original = modelfile.FORMAT_VERSION
    modelfile.FORMAT_VERSION = original + 1  # as written by a later sdsef
    try:
        modelfile.write_model_file(d / "new.sdsef", header, arrays)
    finally:
        modelfile.FORMAT_VERSION = original
    return str(d / "new.sdsef")


@pytest.mark.parametrize(
    "make, message",
    [
        (_truncated, "checksum"),
        (_flipped, "checksum"),
        (_newer, "newer than this sdsef"),
        (lambda m, d: _write_bytes(d / "empty.sdsef", b""), "not an sdsef model file"),
    ],
    ids=["truncated", "corrupted", "newer format", "empty"],
)
@pytest.mark.parametrize("command", ["evaluate", "check"])
def test_bad_model_files_fail_with_one_line_and_no_report(small_model, tmp_path, capsys, make, message, command):
    path = make(small_model, tmp_path)
    report = tmp_path / "r.json"
    assert main([command, path, "--json", str(report)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and path in err and message in err, err
    assert not report.exists()


def test_mismatched_dimensions_fail_clearly(tmp_path, capsys):
    folder = tmp_path / "demos"
    folder.mkdir()
    np.savetxt(folder / "a.csv", _good_array(1, 40, 2)[0], delimiter=",")
    np.savetxt(folder / "b.csv", _good_array(1, 40, 3)[0], delimiter=",")
    out = tmp_path / "model.sdsef"
    code = main(["fit", str(folder), "--out", str(out), "--dt", "0.01", "-q", "--no-check"])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "dimension" in err, err
    assert not out.exists()


def test_fit_evaluate_plot_round_trip(tmp_path, capsys):
    data = _write_npy(
        tmp_path / "demos.npy",
        _good_array(3, 50, 2) + np.array([0.0, 0.3]) * np.sin(np.linspace(0, 3, 50))[None, :, None],
    )
    model = tmp_path / "m.sdsef"
    assert (
        main(
            [
                "fit",
                data,
                "--out",
                str(model),
                "--dt",
                "0.02",
                "--steps",
                "60",
                "--layers",
                "2",
                "--features",
                "16",
                "-q",
                "--no-check",
            ]
        )
        == 0
    )
    report = tmp_path / "r.json"
    assert main(["evaluate", str(model), "--json", str(report)]) == 0  # data found from the model file
    doc = json.loads(report.read_text())
    assert set(doc) >= {"rmse", "dtwd", "frechet", "per_demo", "units"}
    assert len(doc["per_demo"]) == 3 and all(np.isfinite(doc[k]) for k in ("rmse", "dtwd", "frechet"))
    figure = tmp_path / "f.png"
    assert main(["plot", str(model), "--out", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_potential_and_its_smoothing_radius_reach_the_model_file(tmp_path, capsys):
    from sdsef.model.io import load

    data = _write_npy(tmp_path / "demos.npy", _good_array(2, 40, 2))
    model = tmp_path / "m.sdsef"
    fit = ["fit", data, "--dt", "0.02", "--steps", "5", "--layers", "2", "--features", "8", "-q", "--no-check"]
    assert main([*fit, "--out", str(model), "--potential", "soft-l2", "--epsilon", "0.3"]) == 0
    policy = load(model)
    assert (policy.potential_name, policy.epsilon) == ("soft-l2", 0.3)
    capsys.readouterr()
    bad = tmp_path / "bad.sdsef"
    assert main([*fit, "--out", str(bad), "--potential", "soft-l2", "--epsilon", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--epsilon: must be a finite number > 0" in err, err  # the parser's line
    assert not bad.exists()


def test_evaluate_refuses_data_of_another_dimension(tmp_path, capsys):
    model = tmp_path / "m.sdsef"
    data2 = _write_npy(tmp_path / "d2.npy", _good_array(2, 40, 2))
    data3 = _write_npy(tmp_path / "d3.npy", _good_array(2, 40, 3))
    _quick_fit(data2, model)
    capsys.readouterr()
    report = tmp_path / "r.json"
    assert main(["evaluate", str(model), data3, "--dt", "0.02", "--json", str(report)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "dimension" in err and "d3.npy" in err, err
    assert not report.exists()


def test_help_and_shapes(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "sdsef demo" in capsys.readouterr().out
    assert main(["shapes"]) == 0
    shapes = capsys.readouterr().out.split()
    assert len(shapes) == 30 and "lasa:Angle" in shapes


def test_python_dash_m_runs_the_same_command_line():
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    res = subprocess.run([sys.executable, "-m", "sdsef", "shapes"], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stderr
    assert len(res.stdout.split()) == 30 and "lasa:Angle" in res.stdout
    res = subprocess.run(
        [sys.executable, "-m", "sdsef", "evaluate", "none.sdsef"], capture_output=True, text=True, env=env
    )
    assert res.returncode == 2 and "no such model file" in res.stderr


def test_export_writes_c_sources_and_refuses_a_missing_model(tmp_path, capsys):
    from helpers import random_policy
    from sdsef.model.io import save

    model = tmp_path / "m.sdsef"
    save(random_policy(2), model)
    assert main(["export", str(model), "--c", str(tmp_path / "c")]) == 0
    header = (tmp_path / "c" / "sdsef_model.h").read_text()
    assert "sdsef_velocity" in header and (tmp_path / "c" / "sdsef_model.c").exists()
    capsys.readouterr()
    assert main(["export", str(tmp_path / "none.sdsef"), "--c", str(tmp_path / "d")]) == 2
    assert "no such model file" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def _fit_and_interrupt(tmp_path, *extra, signum=None):
    """Run `sdsef fit` in a subprocess, send SIGINT (or ``signum``) once training has taken steps; (rc, stderr)."""
    import os
    import re
    import signal
    import subprocess
    import sys
    import threading

    data = _write_npy(tmp_path / "d.npy", _good_array(3, 60, 2))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            # As from a terminal: a test run started in the background (`pytest &`) hands its children
            # SIGINT ignored, and Python then installs no KeyboardInterrupt handler.
            "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
            "from sdsef.cli import main; sys.exit(main(sys.argv[1:]))",
            "fit",
            data,
            "--dt",
            "0.02",
            "--out",
            str(tmp_path / "m.sdsef"),
            "--steps",
            "100000",
            "--layers",
            "2",
            "--features",
            "16",
            *extra,
        ],
        stderr=subprocess.PIPE,
        env=env,
    )
    seen = []
    started = threading.Event()

    def read():
        # tqdm redraws with \r; a count of at least one chunk means the loop is running.
        for chunk in iter(lambda: proc.stderr.read1(4096), b""):
            seen.append(chunk.decode(errors="replace"))
            if re.search(r"\b[1-9]\d*/100000\b", "".join(seen)):
                started.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        assert started.wait(120), "".join(seen)
        proc.send_signal(signal.SIGINT if signum is None else signum)
        rc = proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    reader.join(10)
    return rc, "".join(seen).replace("\r", "\n").strip().splitlines()[-1]


@pytest.mark.slow
def test_ctrl_c_during_fit_leaves_no_file(tmp_path):
    rc, last = _fit_and_interrupt(tmp_path)
    assert rc == 130 and last == "sdsef: interrupted; no file was written", last
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npy"]


@pytest.mark.slow
@pytest.mark.parametrize("signame, code, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_ctrl_c_or_sigterm_with_checkpoint_keeps_the_best_parameters(tmp_path, signame, code, word):
    import signal

    from sdsef.model.io import load, read_info

    checkpoint = tmp_path / "best.sdsef"
    rc, last = _fit_and_interrupt(tmp_path, "--checkpoint", str(checkpoint), signum=getattr(signal, signame))
    assert rc == code, last
    assert last == f"sdsef: {word}; written before the interruption: {checkpoint} (the best parameters so far)"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.sdsef", "d.npy"]  # no model, no temporary file
    policy = load(checkpoint)
    assert read_info(checkpoint)["extra"]["checkpoint"] is True
    v = np.asarray(policy(np.asarray(_good_array(3, 60, 2)[0], np.float32)))
    assert np.all(np.isfinite(v)) and np.any(v != 0)
