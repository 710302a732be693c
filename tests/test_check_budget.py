"""`sdsef check` / `evaluate`: the work is bounded by what was asked for, not by what a model file claims.

Hostile ``data`` / ``source`` records are load errors (exit 2, one line) before any rollout; the
certificate's rollouts have a budget fixed before anything runs, reported in the text and in
``--json``; reports are strict JSON (no NaN / Infinity); evaluation batches demos by length.
"""

from __future__ import annotations

import hashlib
import json
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sdsef.analysis.certificate
import sdsef.analysis.evaluation
import sdsef.analysis.stability
import sdsef.model.rollouts
from helpers import random_policy
from sdsef.analysis.certificate import HORIZON_FACTOR, MAX_HORIZON_STEPS, Certificate, Check, rollout_budget
from sdsef.analysis.evaluation import MAX_BATCH_STATES, json_report, length_groups, reproduce
from sdsef.cli import main
from sdsef.core.errors import ConfigError
from sdsef.core.modelfile import read_model_file, write_model_file
from sdsef.core.modelspec import MAX_COMPILED_LAYERS, MAX_COMPILED_NUMBERS, MAX_DT, MIN_DT
from sdsef.core.region import MAX_STARTS, DataRegion
from sdsef.data.demos import Demonstrations
from sdsef.model.io import policy_arrays, save
from sdsef.model.rollouts import MAX_ROLLOUT_STATES, rollout

REGION = {"lo": [-1.0, -1.0], "hi": [1.0, 1.0], "dt": 0.01, "max_length": 50}


def _no_constants(name):
    raise AssertionError(f"JSON holds {name}")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A small valid 2-D model file with a data region and a data file beside it: (folder, header, arrays)."""
    folder = tmp_path_factory.mktemp("budget")
    save(random_policy(2, n_layers=2, n_features=8), folder / "m.sdsef")
    header, arrays = read_model_file(folder / "m.sdsef")
    header = {**header, "data": dict(REGION), "source": None}
    write_model_file(folder / "m.sdsef", header, arrays)
    t = np.linspace(0, 1, 50)[:, None]
    np.save(folder / "d.npy", np.stack([(1 - t) * np.array([0.5 + 0.1 * i, -0.5]) for i in range(3)]))
    return folder, header, arrays


@pytest.fixture
def no_rollouts(monkeypatch):
    """Any rollout or compilation of the certificate or the evaluation fails the test."""

    def forbidden(*args, **kwargs):
        raise AssertionError("a rollout ran")

    for module, name in (
        (sdsef.analysis.stability, "monitored_rollouts"),
        (sdsef.analysis.certificate, "monitored_rollouts"),
    ):
        monkeypatch.setattr(module, name, forbidden)
    monkeypatch.setattr(sdsef.analysis.certificate, "_equilibrium", forbidden)
    monkeypatch.setattr(sdsef.analysis.evaluation, "rollout", forbidden)


def _one_line_error(capsys, *words) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdsef: error: ") and "\n" not in err, err
    for w in words:
        assert w in err, err
    return err


def _raw_model(path, header: dict, arrays: dict, replace: tuple[str, str]) -> str:
    """A model file whose header JSON text has ``replace[0]`` replaced by ``replace[1]`` (checksum valid)."""
    write_model_file(path, header, arrays)
    raw = path.read_bytes()[:-32]
    n = struct.unpack("<Q", raw[6:14])[0]
    text = raw[14 : 14 + n].replace(replace[0].encode(), replace[1].encode())
    content = b"SDSEF\n" + struct.pack("<Q", len(text)) + text + raw[14 + n :]
    path.write_bytes(content + hashlib.sha256(content).digest())
    return str(path)


# -- hostile header records: load errors, before any rollout ---------------------------


@pytest.mark.parametrize(
    ("record", "words"),
    [
        ({"data": {**REGION, "dt": 1e-300}}, f"data.dt must be in {MIN_DT:g}..{MAX_DT:g} seconds, got 1e-300"),
        ({"data": {**REGION, "dt": 1e300}}, "data.dt must be in"),
        ({"data": {**REGION, "dt": 0}}, "data.dt must be in"),
        ({"data": {**REGION, "max_length": 10**6, "dt": 1e-9}}, "data.dt must be in"),
        ({"data": {**REGION, "max_length": 10**6 + 1}}, "data.max_length must be in 2..1000000"),
        ({"data": {**REGION, "lo": [-1e300, -1.0]}}, "data.lo holds values beyond ±1e+12"),
        ({"data": {**REGION, "hi": [1.0, 1e13]}}, "data.hi holds values beyond ±1e+12"),
        ({"data": {**REGION, "lo": [1.0, 1.0], "hi": [1.0, 1.0]}}, "'data' box is a single point"),
        ({"data": {**REGION, "lo": [0.0, 2.0]}}, "'data' box has lo > hi"),
        ({"source": {"spec": "lasa:Angle", "dt": 1e-300}}, "source.dt must be in"),
        ({"source": {"spec": "lasa:Angle", "dt": 1e300}}, "source.dt must be in"),
    ],
)
def test_hostile_data_records_are_load_errors_before_any_rollout(base, tmp_path, capsys, no_rollouts, record, words):
    folder, header, arrays = base
    path = tmp_path / "bad.sdsef"
    write_model_file(path, {**header, **record}, arrays)
    for argv in (
        ["check", str(path)],
        ["evaluate", str(path), str(folder / "d.npy"), "--dt", "0.02"],
        ["plot", str(path), str(folder / "d.npy"), "--dt", "0.02", "--out", str(tmp_path / "deep.png")],
    ):
        assert main(argv) == 2, argv
        _one_line_error(capsys, str(path), words)


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400"])
def test_a_non_number_in_the_box_is_a_load_error(base, tmp_path, capsys, no_rollouts, literal):
    _, header, arrays = base
    path = _raw_model(tmp_path / "nan.sdsef", {**header, "data": {**REGION, "lo": [-1.0, -12345.0]}}, arrays,
                      ("-12345.0", literal))  # fmt: skip
    assert main(["check", path]) == 2
    _one_line_error(capsys, path)


def test_a_long_horizon_with_a_tiny_step_is_refused_by_the_budget(base, tmp_path, capsys, no_rollouts):
    # 10^6 samples at 1 MHz is a valid record; checking it with the default starts would visit
    # 11,000 x 600,000 states: over the budget, so exit 2 before anything runs.
    _, header, arrays = base
    path = tmp_path / "long.sdsef"
    write_model_file(path, {**header, "data": {**REGION, "dt": MIN_DT, "max_length": 10**6}}, arrays)
    assert main(["check", str(path)]) == 2
    fit = MAX_ROLLOUT_STATES // MAX_HORIZON_STEPS
    _one_line_error(capsys, str(path), "checking 10000 + 1000 starts", "over the budget", f"at most {fit:,} in all")


def test_a_model_too_deep_to_compile_is_refused_by_check_and_evaluate(base, tmp_path, capsys, no_rollouts):
    folder, header, _ = base
    # A fit cannot make one (ModelConfig stops at the same cap): the file repeats its last layer.
    structure, arrays = policy_arrays(random_policy(2, n_layers=MAX_COMPILED_LAYERS, n_features=2))
    last = MAX_COMPILED_LAYERS - 1
    structure["layers"].append(structure["layers"][last])
    for part in ("frequencies", "phases", "scale_weights", "shift_weights"):
        arrays[f"layer{last + 1}.{part}"] = arrays[f"layer{last}.{part}"]
    path = tmp_path / "deep.sdsef"
    write_model_file(path, {**header, "model": structure}, arrays)
    for argv in (
        ["check", str(path)],
        ["evaluate", str(path), str(folder / "d.npy"), "--dt", "0.02"],
        ["plot", str(path), str(folder / "d.npy"), "--dt", "0.02", "--out", str(tmp_path / "deep.png")],
    ):
        assert main(argv) == 2, argv
        _one_line_error(capsys, str(path), f"{MAX_COMPILED_LAYERS + 1} layers", f"at most {MAX_COMPILED_LAYERS}")


@pytest.mark.parametrize(
    ("option", "value"), [("--starts", MAX_STARTS + 1), ("--starts", 0), ("--far", MAX_STARTS + 1)]
)
def test_starts_beyond_the_cap_are_one_line(base, capsys, no_rollouts, option, value):
    folder, _, _ = base
    assert main(["check", str(folder / "m.sdsef"), option, str(value)]) == 2
    _one_line_error(capsys, f"argument {option}: must be in")


# -- the budget ----------------------------------------------------------------------


def test_the_horizon_is_twenty_demo_lengths_up_to_the_cap():
    policy = random_policy(2, n_layers=2, n_features=8)
    lasa = DataRegion(np.zeros(2), np.ones(2), 0.005, 1000)  # the default LASA model's record
    assert rollout_budget(policy, lasa, 10_000, 1000).max_steps_per_start == 20_000
    for length in (2, 29_999, 30_000, 30_001, 10**6):
        budget = rollout_budget(policy, DataRegion(np.zeros(2), np.ones(2), 0.01, length), 1, 0)
        assert budget.max_steps_per_start == min(HORIZON_FACTOR * length, MAX_HORIZON_STEPS)
        assert budget.max_steps == budget.max_steps_per_start and budget.dt == 0.01
    with pytest.raises(ConfigError, match=r"starts must be a whole number in 1\.\.100000"):
        rollout_budget(policy, lasa, MAX_STARTS + 1, 0)


def test_the_rollout_work_is_capped_by_the_model_size(monkeypatch):
    policy = random_policy(2, n_layers=2, n_features=8)
    region = DataRegion(np.zeros(2), np.ones(2), 0.01, 100)
    budget = rollout_budget(policy, region, 100, 10)
    assert budget.work == budget.max_steps * policy.n_numbers == 110 * 2000 * budget.step_cost
    monkeypatch.setattr(sdsef.model.rollouts, "MAX_ROLLOUT_WORK", budget.work - 1)
    with pytest.raises(ConfigError, match=r"model numbers each = .* over the budget of") as error:
        rollout_budget(policy, region, 100, 10, where="m.sdsef")
    assert str(error.value).startswith("m.sdsef: checking 100 + 10 starts")


@pytest.mark.slow
def test_check_reports_its_budget_in_text_and_strict_json(base, tmp_path, capsys):
    folder, _, _ = base
    report = tmp_path / "r.json"
    code = main(["check", str(folder / "m.sdsef"), "--starts", "20", "--far", "5", "--json", str(report)])
    assert code in (0, 1)
    out = capsys.readouterr().out
    assert "budget: 20 + 5 starts x at most 1000 steps of dt 0.01 s" in out, out
    doc = json.loads(report.read_text(), parse_constant=_no_constants)
    budget = doc["budget"]
    assert {k: budget[k] for k in ("starts", "far", "max_steps_per_start", "dt", "max_steps")} == {
        "starts": 20,
        "far": 5,
        "max_steps_per_start": HORIZON_FACTOR * REGION["max_length"],
        "dt": REGION["dt"],
        "max_steps": 25 * HORIZON_FACTOR * REGION["max_length"],
    }
    steps = {c["name"]: c["values"].get("max_steps_taken") for c in doc["checks"]}
    assert steps["convergence"] <= budget["max_steps_per_start"] and steps["far_field"] <= budget["max_steps_per_start"]


def test_non_finite_report_values_are_written_as_null():
    inf, nan = float("inf"), float("nan")
    checks = (Check("lyapunov", False, "max dV/dt = nan", values={"max_vdot": nan, "worst": [1.0, inf, -inf]}),)
    doc = {"model": "m", **Certificate(checks=checks, seconds=0.5).to_json(), "per_demo": [{"rmse": np.float32(nan)}]}
    back = json.loads(json_report(doc), parse_constant=_no_constants)
    assert back["checks"][0]["values"] == {"max_vdot": None, "worst": [1.0, None, None]}
    assert back["per_demo"] == [{"rmse": None}] and back["seconds"] == 0.5 and back["budget"] is None
    with pytest.raises(ValueError):  # what json_report avoids: the writer refuses non-finite numbers outright
        json.dumps({"x": nan}, allow_nan=False)


# -- evaluate: rollouts batched by length ------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 5000), min_size=1, max_size=60), st.integers(1, 20_000))
def test_length_groups_partition_the_demos_within_twice_their_samples(lengths, max_states):
    groups = length_groups(lengths, max_states)
    assert sorted(int(i) for g in groups for i in g) == list(range(len(lengths)))
    for g in groups:
        longest = lengths[g[0]]
        assert all(lengths[i] <= longest and 2 * lengths[i] > longest for i in g)
        assert len(g) == 1 or len(g) * longest <= max_states
    assert sum(len(g) * lengths[g[0]] for g in groups) < 2 * sum(lengths)
    assert length_groups([1000] * 7)[0].tolist() == list(range(7))  # LASA: one batch, one compilation
    assert MAX_BATCH_STATES >= 7 * 1000


def test_reproductions_batched_by_length_are_each_demos_own_rollout():
    policy = random_policy(2, n_layers=2, n_features=8)
    rng = np.random.default_rng(0)
    demos = Demonstrations(tuple(rng.normal(size=(n, 2)) for n in (40, 3, 25, 38)), dt=0.02)
    paths = reproduce(policy, demos)
    for path, demo in zip(paths, demos.trajectories):
        assert path.shape == demo.shape
        alone = rollout(policy, demo[0], 0.02, max(len(demo) - 1, 1)).positions[0, : len(demo)]
        np.testing.assert_allclose(path, alone, rtol=1e-6, atol=1e-6)


def test_evaluation_beyond_the_budget_is_refused_before_any_rollout(monkeypatch, no_rollouts):
    policy = random_policy(2, n_layers=2, n_features=8)
    rng = np.random.default_rng(1)
    demos = Demonstrations((rng.normal(size=(30, 2)), rng.normal(size=(10, 2))), dt=0.02)
    monkeypatch.setattr(sdsef.model.rollouts, "MAX_ROLLOUT_STATES", 39)  # two batches: 30 + 10 states
    with pytest.raises(ConfigError, match=r"^m.sdsef: reproducing 2 demos: up to 40 rollout states"):
        reproduce(policy, demos, "m.sdsef")


def test_dense_jacobians_in_chunks_are_the_jacobians_at_once(monkeypatch):
    policy = random_policy(3, n_layers=2, n_features=8)
    x = np.random.default_rng(2).normal(size=(37, 3)).astype(np.float32)
    whole = np.asarray(sdsef.analysis.certificate._jacobians(policy, x), np.float64)
    monkeypatch.setattr(sdsef.analysis.certificate, "MAX_CHUNK_FEATURES", 5 * 3 * 8)  # chunks of 5, the last padded
    np.testing.assert_allclose(sdsef.analysis.certificate._dense_jacobians(policy, x), whole, rtol=1e-6, atol=1e-7)
    points = np.random.default_rng(3).normal(size=(37, 3))
    monkeypatch.undo()
    at_once = sdsef.analysis.certificate.float32_error(policy, points)
    monkeypatch.setattr(sdsef.analysis.certificate, "MAX_CHUNK_FEATURES", 5 * 16)  # 5 points of 2 layers x 8 at a time
    assert sdsef.analysis.certificate.float32_error(policy, points) == pytest.approx(at_once, rel=1e-6)


def test_a_model_with_too_many_numbers_to_compile_is_refused_before_compiling(tmp_path, capsys, no_rollouts):
    # 10-D, 20 layers x 4096 features, its layers written twice: 40 layers, 2.6e6 numbers.
    structure, arrays = policy_arrays(random_policy(10, n_layers=20, n_features=4096))
    for k in range(20):
        structure["layers"].append(structure["layers"][k])
        for part in ("frequencies", "phases", "scale_weights", "shift_weights"):
            arrays[f"layer{20 + k}.{part}"] = arrays[f"layer{k}.{part}"]
    total = sum(a.size for a in arrays.values())
    assert total > MAX_COMPILED_NUMBERS
    path = tmp_path / "wide.sdsef"
    data = {"lo": [-1.0] * 10, "hi": [1.0] * 10, "dt": 0.02, "max_length": 50}
    write_model_file(path, {"model": structure, "data": data}, arrays)
    assert main(["check", str(path), "--starts", "1", "--far", "0"]) == 2
    _one_line_error(capsys, str(path), f"{total:,} numbers", f"{MAX_COMPILED_NUMBERS:,} numbers")


def test_a_fit_cannot_make_a_model_too_large_to_compile():
    with pytest.raises(ConfigError, match=f"at most {MAX_COMPILED_LAYERS} layers and {MAX_COMPILED_NUMBERS:,} numbers"):
        random_policy(16, n_layers=64, n_features=4096)
