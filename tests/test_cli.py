"""The command line: bad input is one clear line, a non-zero exit and no model file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sdsef.cli import main


def _write_npy(path, array):
    np.save(path, np.asarray(array, dtype=np.float64))
    return str(path)


def _good_array(n_demos=2, length=40, n_dim=2):
    t = np.linspace(0, 1, length)[:, None]
    return np.stack([(1 - t) ** 2 * (i + 1) * np.ones(n_dim) for i in range(n_demos)])


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: _write_npy(d / "nan.npy", np.where(np.arange(80).reshape(2, 40, 1) == 7, np.nan, _good_array())), "NaN"),
        (lambda d: _write_npy(d / "one.npy", _good_array(length=1)), "point"),
        (lambda d: "lasa:NoSuchShape", "unknown LASA shape"),
    ],
)
def test_bad_data_fails_with_one_line_and_no_model(tmp_path, capsys, make, message):
    data = make(tmp_path)
    out = tmp_path / "model.sdsef"
    dt = [] if data.startswith("lasa:") else ["--dt", "0.01"]
    code = main(["fit", data, "--out", str(out), *dt, "--steps", "5", "-q"])
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_mismatched_dimensions_fail_clearly(tmp_path, capsys):
    folder = tmp_path / "demos"
    folder.mkdir()
    np.savetxt(folder / "a.csv", _good_array(1, 40, 2)[0], delimiter=",")
    np.savetxt(folder / "b.csv", _good_array(1, 40, 3)[0], delimiter=",")
    out = tmp_path / "model.sdsef"
    code = main(["fit", str(folder), "--out", str(out), "--dt", "0.01", "-q"])
    err = capsys.readouterr().err.strip()
    assert code != 0 and len(err.splitlines()) == 1 and "dimension" in err, err
    assert not out.exists()


def test_fit_evaluate_plot_round_trip(tmp_path, capsys):
    data = _write_npy(tmp_path / "demos.npy", _good_array(3, 50, 2) + np.array([0.0, 0.3]) * np.sin(np.linspace(0, 3, 50))[None, :, None])
    model = tmp_path / "m.sdsef"
    assert main(["fit", data, "--out", str(model), "--dt", "0.02", "--steps", "60", "--layers", "2", "--features", "16", "-q"]) == 0
    report = tmp_path / "r.json"
    assert main(["evaluate", str(model), "--json", str(report)]) == 0  # data found from the model file
    doc = json.loads(report.read_text())
    assert set(doc) >= {"rmse", "dtwd", "frechet", "per_demo", "units"}
    assert len(doc["per_demo"]) == 3 and all(np.isfinite(doc[k]) for k in ("rmse", "dtwd", "frechet"))
    figure = tmp_path / "f.png"
    assert main(["plot", str(model), "--out", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_evaluate_refuses_data_of_another_dimension(tmp_path, capsys):
    model = tmp_path / "m.sdsef"
    data2 = _write_npy(tmp_path / "d2.npy", _good_array(2, 40, 2))
    data3 = _write_npy(tmp_path / "d3.npy", _good_array(2, 40, 3))
    assert main(["fit", data2, "--out", str(model), "--dt", "0.02", "--steps", "5", "--layers", "2", "--features", "8", "-q"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(model), data3, "--dt", "0.02"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "dimension" in err


def test_help_and_shapes(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "sdsef demo" in capsys.readouterr().out
    assert main(["shapes"]) == 0
    shapes = capsys.readouterr().out.split()
    assert len(shapes) == 30 and "lasa:Angle" in shapes


def test_export_writes_c_sources_and_refuses_a_missing_model(tmp_path, capsys):
    from conftest import random_policy
    from sdsef.io import save

    model = tmp_path / "m.sdsef"
    save(random_policy(2), model)
    assert main(["export", str(model), "--c", str(tmp_path / "c")]) == 0
    header = (tmp_path / "c" / "sdsef_model.h").read_text()
    assert "sdsef_velocity" in header and (tmp_path / "c" / "sdsef_model.c").exists()
    capsys.readouterr()
    assert main(["export", str(tmp_path / "none.sdsef"), "--c", str(tmp_path / "d")]) == 2
    assert "no such model file" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
