"""`sdsef check`: the certificate passes on a fitted model and fails, clearly, on a broken one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sdsef.cli import main
from sdsef.core.modelfile import read_model_file, write_model_file


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """A small model fitted through the CLI, with the quick check at its end: (path, fit output)."""
    folder = tmp_path_factory.mktemp("cert")
    t = np.linspace(0, 1, 50)[:, None]
    demos = np.stack(
        [(1 - t) ** 2 * np.array([1.0 + i, 0.5 - i]) + 0.2 * np.sin(np.pi * t) * (1 - t) for i in range(3)]
    )
    np.save(folder / "d.npy", demos)
    model = folder / "m.sdsef"
    # A module-scoped fixture cannot use capsys: capture stdout directly.
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(
            [
                "fit",
                str(folder / "d.npy"),
                "--dt",
                "0.02",
                "--out",
                str(model),
                "--steps",
                "100",
                "--layers",
                "3",
                "--features",
                "16",
                "-q",
            ]
        )
    return model, code, out.getvalue()


def test_fit_ends_with_a_one_line_verdict(fitted):
    _, code, out = fitted
    assert code == 0, out
    verdicts = [line for line in out.splitlines() if line.startswith("check (1000 starts): ")]
    assert len(verdicts) == 1 and "PASSED" in verdicts[0], out


def test_check_passes_and_writes_its_report(fitted, tmp_path, capsys):
    model, _, _ = fitted
    report = tmp_path / "r.json"
    assert main(["check", str(model), "--starts", "500", "--far", "50", "--json", str(report)]) == 0
    out = capsys.readouterr().out
    assert "PASSED" in out.splitlines()[0]
    doc = json.loads(report.read_text())
    assert doc["passed"] is True and doc["failed"] == []
    names = {c["name"] for c in doc["checks"]}
    assert names == {"equilibrium", "convergence", "lyapunov", "far_field", "jacobian", "speed_near_goal", "precision"}
    by_name = {c["name"]: c for c in doc["checks"]}
    assert by_name["convergence"]["values"]["fraction_reached"] == 1.0
    assert by_name["lyapunov"]["values"]["max_vdot"] < 0
    assert by_name["jacobian"]["values"]["min_det"] > 0
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]  # no temporary file left


def _tampered(model, tmp_path, name, value):
    header, arrays = read_model_file(model)
    arrays[name] = arrays[name].copy()
    arrays[name].flat[0] = value
    path = tmp_path / "tampered.sdsef"
    write_model_file(path, header, arrays)  # a valid checksum: the loader accepts it
    return path


def test_a_nan_weight_is_refused_by_check_not_certified(fitted, tmp_path, capsys):
    model, _, _ = fitted
    path = _tampered(model, tmp_path, "layer1.scale_weights", np.nan)
    report = tmp_path / "r.json"
    # A broken file is an error (exit 2, one line), never a failed certificate (exit 1).
    assert main(["check", str(path), "--starts", "200", "--far", "0", "--json", str(report)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"sdsef: error: {path}: array 'layer1.scale_weights' holds non-finite values"
    assert not report.exists()


def test_a_nan_weight_fails_the_certificate_with_a_report(fitted):
    import dataclasses

    import jax.numpy as jnp

    from sdsef.analysis.certificate import DataRegion, certify
    from sdsef.model.io import load, read_info

    model, _, _ = fitted
    policy = load(model)
    layers = list(policy.flow.layers)
    layers[1] = dataclasses.replace(layers[1], scale_weights=layers[1].scale_weights.at[0, 0].set(jnp.nan))
    broken = dataclasses.replace(policy, flow=dataclasses.replace(policy.flow, layers=tuple(layers)))
    certificate = certify(broken, DataRegion.from_header(read_info(model), str(model)), n_starts=200, n_far=0)
    assert not certificate.passed
    assert {"convergence", "lyapunov", "jacobian"} <= {c.name for c in certificate.checks if not c.passed}
    lines = "\n".join(certificate.lines())
    assert "FAIL  convergence" in lines
    assert "rollouts met a non-finite f or V" in lines  # not a misleading finite dV/dt


def test_a_weight_that_breaks_float32_fails_the_precision_check(fitted, tmp_path, capsys):
    model, _, _ = fitted
    header, arrays = read_model_file(model)
    rng = np.random.default_rng(0)
    for k in range(3):  # weights of scale 3: far past the float32 limit (docs/guide/certificate.md)
        for kind in ("scale", "shift"):
            name = f"layer{k}.{kind}_weights"
            arrays[name] = 3.0 * rng.standard_normal(arrays[name].shape)
    path = tmp_path / "big.sdsef"
    write_model_file(path, header, arrays)
    report = tmp_path / "r.json"
    main(["check", str(path), "--starts", "100", "--far", "0", "--json", str(report)])
    checks = {c["name"]: c for c in json.loads(report.read_text())["checks"]}
    assert not checks["precision"]["passed"]
    assert checks["precision"]["values"]["max_relative_error"] > 1e-3


def test_a_damaged_file_is_refused_before_any_check(fitted, tmp_path, capsys):
    model, _, _ = fitted
    raw = bytearray(model.read_bytes())
    raw[len(raw) // 2] ^= 0x10
    path = tmp_path / "flipped.sdsef"
    path.write_bytes(bytes(raw))
    report = tmp_path / "r.json"
    assert main(["check", str(path), "--json", str(report)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "checksum" in err
    assert not report.exists()


def test_a_model_without_its_data_region_needs_data(tmp_path, capsys):
    from helpers import random_policy
    from sdsef.model.io import save

    path = tmp_path / "bare.sdsef"
    save(random_policy(2), path)
    assert main(["check", str(path), "--starts", "10"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pass DATA" in err
