"""Untrusted model files, outputs and runtime inputs: refused in one line, bounded, never destructive.

Each case asserts the error class and words, that both loaders (``sdsef.load``
and ``sdsef.runtime.load``) agree, and where it matters the memory a load may
take (traced numpy/Python allocations) and which files exist afterwards.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import stat
import struct
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import sdsef.runtime as rt
from helpers import random_policy
from sdsef.cli import main
from sdsef.core.errors import ConfigError, ModelFileError, SdsefError
from sdsef.core.modelfile import atomic_write_bytes, read_model_file, write_model_file
from sdsef.model.io import load, save

MB = 1 << 20


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A small valid 2-D model file and its (header, arrays)."""
    path = tmp_path_factory.mktemp("base") / "m.sdsef"
    save(random_policy(2, n_layers=2, n_features=8), path, source={"spec": "lasa:Angle", "dt": None, "columns": None})
    header, arrays = read_model_file(path)
    return path, header, arrays


def _raw_model(path, header_bytes: bytes, body: bytes = b"") -> str:
    """A model file from hand-made header bytes, with a valid checksum (so the content is what is judged)."""
    content = b"SDSEF\n" + struct.pack("<Q", len(header_bytes)) + header_bytes + body
    path.write_bytes(content + hashlib.sha256(content).digest())
    return str(path)


def _both_refuse(path, *words) -> str:
    """Both loaders raise the same one-line ModelFileError containing ``words``; the load stays small."""
    messages = []
    for loader in (load, rt.load):
        tracemalloc.start()
        try:
            with pytest.raises(ModelFileError) as error:
                loader(path)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        message = str(error.value)
        assert "\n" not in message
        for w in words:
            assert w in message, message
        assert peak < 100 * MB, (loader, peak)
        messages.append(message)
    assert messages[0] == messages[1]
    return messages[0]


def _with_model(header, **changes):
    return {**header, "model": {**header["model"], **changes}}


def _write(tmp_path, header, arrays, name="bad.sdsef"):
    path = tmp_path / name
    write_model_file(path, header, arrays)
    return path


# -- the container ----------------------------------------------------------------


@pytest.mark.parametrize(
    "shape, words",
    [
        ([-1, 2], "invalid shape"),
        ([2**32, 2**32], "invalid shape"),
        ([2**70], "invalid shape"),
        ([3, "2"], "invalid shape"),
        ([True], "invalid shape"),
        ([2**20, 2**10], "declares"),  # fits the caps, not the bytes present: refused before allocating 8 GiB
    ],
)
def test_declared_shapes_are_checked_before_any_allocation(tmp_path, shape, words):
    head = json.dumps({"format_version": 1, "model": {}, "arrays": [{"name": "goal", "shape": shape}]})
    _both_refuse(_raw_model(tmp_path / "m.sdsef", head.encode(), b"\0" * 16), words)


def test_deep_json_and_non_numbers_in_the_header_are_malformed(tmp_path):
    deep = '{"format_version": 1, "arrays": [], "extra": ' + "[" * 100_000 + "]" * 100_000 + "}"
    _both_refuse(_raw_model(tmp_path / "deep.sdsef", deep.encode()), "nests deeper than 32")
    for literal in ("NaN", "Infinity", "-Infinity", "1e400"):
        text = '{"format_version": 1, "arrays": [], "model": {"n_dim": %s}}' % literal
        _both_refuse(_raw_model(tmp_path / "nan.sdsef", text.encode()), "malformed model header")
    _both_refuse(_raw_model(tmp_path / "list.sdsef", b"[1, 2]"), "not a JSON object")
    _both_refuse(_raw_model(tmp_path / "v.sdsef", b'{"format_version": "1", "arrays": []}'), "format_version")


def test_a_header_length_past_the_end_is_refused(tmp_path):
    content = b"SDSEF\n" + struct.pack("<Q", 2**63) + b"{}"
    path = tmp_path / "long.sdsef"
    path.write_bytes(content + hashlib.sha256(content).digest())
    _both_refuse(path, "malformed model header (length")


def test_devices_and_fifos_are_not_read(tmp_path):
    fifo = tmp_path / "fifo.sdsef"
    os.mkfifo(fifo)
    _both_refuse(fifo, "not a regular file")  # would block forever if opened
    with pytest.raises(ModelFileError, match="not a regular file"):
        read_model_file("/dev/zero")


def test_duplicate_array_names_are_refused(tmp_path, base):
    _, header, arrays = base
    head = dict(header, arrays=header["arrays"] + [header["arrays"][0]])
    body = b"".join(np.ascontiguousarray(arrays[e["name"]], "<f8").tobytes() for e in head["arrays"])
    _both_refuse(_raw_model(tmp_path / "dup.sdsef", json.dumps(head).encode(), body), "listed twice")


# -- the structure: one standard for both loaders ----------------------------------


@pytest.mark.parametrize(
    "change, words",
    [
        (dict(n_dim=3), "array 'layer0.scale_weights' has shape (1, 8), expected (2, 8)"),
        (dict(n_dim=1), "n_dim must be in 2..64, got 1"),
        (dict(n_dim=400), "n_dim must be in 2..64, got 400"),
        (dict(n_dim=2.0), "n_dim must be an integer, got 2.0"),
        (dict(n_dim="2"), "n_dim must be an integer, got '2'"),
        (dict(n_dim=True), "n_dim must be an integer, got True"),
        (dict(potential="cubic"), "unknown potential 'cubic'"),
        (dict(potential="soft-l2", epsilon=0.0), "soft-l2 potential needs epsilon > 0"),
        (dict(epsilon=-1.0), "epsilon must be >= 0"),
        (dict(epsilon="0.1"), "epsilon must be a number"),
        (dict(layers=[]), "the number of layers must be in 1..256, got 0"),
        (dict(layers=[{"split": 1, "flip": False}] * 257), "the number of layers must be in 1..256, got 257"),
        (dict(speed="yes"), "'speed' must be true or false"),
    ],
)
def test_bad_structures_are_refused_by_both_loaders(tmp_path, base, change, words):
    _, header, arrays = base
    _both_refuse(_write(tmp_path, _with_model(header, **change), arrays), words)


@pytest.mark.parametrize(
    "layer, words",
    [
        ({"split": 1, "flip": "false"}, "layer 0: flip must be true or false, got 'false'"),
        ({"split": 0, "flip": False}, "layer 0: split must be in 1..1, got 0"),
        ({"split": 2, "flip": False}, "layer 0: split must be in 1..1, got 2"),
        ({"split": True, "flip": False}, "layer 0: split must be an integer, got True"),
        ({"flip": False}, "layer 0 lacks 'split'"),
        ("layer", "layer 0 must be a JSON object"),
    ],
)
def test_bad_layer_records_are_refused(tmp_path, base, layer, words):
    _, header, arrays = base
    layers = [layer] + header["model"]["layers"][1:]
    _both_refuse(_write(tmp_path, _with_model(header, layers=layers), arrays), words)


@pytest.mark.parametrize(
    "name, value, words",
    [
        ("layer1.scale_weights", np.nan, "array 'layer1.scale_weights' holds non-finite values"),
        ("goal", np.inf, "array 'goal' holds non-finite values"),
        ("speed.bias", -np.inf, "array 'speed.bias' holds non-finite values"),
        ("scale", 0.0, "array 'scale' must be > 0"),
        ("scale", -1.0, "array 'scale' must be > 0"),
    ],
)
def test_non_finite_and_degenerate_numbers_are_refused(tmp_path, base, name, value, words):
    _, header, arrays = base
    changed = {k: v.copy() for k, v in arrays.items()}
    changed[name].flat[0] = value
    _both_refuse(_write(tmp_path, header, changed), words)


def test_missing_extra_and_misshapen_arrays_are_refused(tmp_path, base):
    _, header, arrays = base
    _both_refuse(
        _write(tmp_path, header, {k: v for k, v in arrays.items() if k != "layer1.phases"}),
        "lacks array 'layer1.phases'",
    )
    _both_refuse(_write(tmp_path, header, {**arrays, "evil": np.zeros(3)}), "arrays its structure does not use: 'evil'")
    _both_refuse(
        _write(tmp_path, header, {**arrays, "layer0.phases": np.zeros((8, 1))}), "'layer0.phases' has shape (8, 1)"
    )
    _both_refuse(
        _write(tmp_path, header, {**arrays, "layer0.frequencies": np.zeros((8, 2))}),
        "'layer0.frequencies' has shape (8, 2), expected (8, 1)",
    )


def test_a_wide_model_within_the_caps_loads_quickly_and_small(tmp_path):
    # The 28 KB file that used to take 3.9 GB at n = 400 is now refused (n <= 64);
    # at the cap, the table build and its chunks stay small.
    n = 64
    rng = np.random.default_rng(0)
    arrays = {"goal": np.zeros(n), "goal_normalized": np.zeros(n), "scale": np.ones(n)}
    layers = []
    for k in range(2):
        layers.append({"split": n // 2, "flip": bool(k % 2)})
        arrays.update(
            {
                f"layer{k}.frequencies": rng.normal(size=(1, n // 2)),
                f"layer{k}.phases": np.zeros(1),
                f"layer{k}.scale_weights": 0.1 * rng.normal(size=(n // 2, 1)),
                f"layer{k}.shift_weights": 0.1 * rng.normal(size=(n // 2, 1)),
            }
        )
    header = {"model": {"n_dim": n, "potential": "l2", "epsilon": 0.02, "layers": layers, "speed": False}}
    path = _write(tmp_path, header, arrays, "wide.sdsef")
    tracemalloc.start()
    try:
        policy = rt.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100 * MB
    assert np.all(np.isfinite(policy.velocity(np.ones(n))))


def test_the_runtime_refuses_a_model_whose_evaluation_arrays_exceed_its_limit(tmp_path, monkeypatch, base):
    path, _, _ = base
    monkeypatch.setattr(rt.compiled, "MAX_RUNTIME_BYTES", 1000)
    with pytest.raises(ModelFileError, match=r"evaluating this model would take .* GiB"):
        rt.load(path)


def test_weights_that_overflow_are_refused_not_evaluated(tmp_path, base):
    _, header, arrays = base
    changed = {k: v.copy() for k, v in arrays.items()}
    changed["layer0.scale_weights"][:] = 1e300
    _both_refuse(_write(tmp_path, header, changed), "'layer0.scale_weights' holds values beyond ±1e+12")
    changed["layer0.scale_weights"][:] = 1e6
    path = _write(tmp_path, header, changed)
    with pytest.raises(ModelFileError, match="flow overflows within 3x its data box"):
        rt.load(path)
    with pytest.raises(ModelFileError, match="flow overflows at its own goal"):
        rt.load(path, tables=False)


# -- fuzzing: random manifests and random bytes --------------------------------------

_json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


@st.composite
def _manifests(draw, base_header, base_arrays):
    """The base header with a few fields replaced by random JSON, and arrays randomly reshaped or dropped."""
    header = json.loads(json.dumps(base_header))
    model = header["model"]
    for key in draw(st.lists(st.sampled_from(["n_dim", "potential", "epsilon", "layers", "speed"]), max_size=3)):
        model[key] = draw(_json_values)
    if draw(st.booleans()):
        k = (
            draw(st.integers(0, len(model["layers"]) - 1))
            if isinstance(model.get("layers"), list) and model["layers"]
            else None
        )
        if k is not None:
            model["layers"][k] = draw(_json_values)
    arrays = dict(base_arrays)
    for name in draw(st.lists(st.sampled_from(sorted(base_arrays)), max_size=3)):
        shape = tuple(draw(st.lists(st.integers(0, 9), max_size=3)))
        arrays[name] = np.full(shape, draw(st.floats(allow_nan=True, allow_infinity=True)))
    if draw(st.booleans()):
        arrays.pop(draw(st.sampled_from(sorted(arrays))))
    return header, arrays


def _max_rss() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # KiB on Linux


def _loads_or_refuses(path):
    """Either loader returns or raises a one-line SdsefError; traced memory and RSS growth stay < 500 MB."""
    rss = _max_rss()
    for loader in (load, rt.load):
        tracemalloc.start()
        try:
            loader(path)
        except SdsefError as e:
            assert "\n" not in str(e)
        finally:
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
        assert peak < 500 * MB
    # The high-water mark of the whole process: it moves only if a load went past every earlier peak.
    assert _max_rss() - rss < 500 * MB


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_random_manifests_never_crash_either_loader(tmp_path, base, data):
    _, header, arrays = base
    new_header, new_arrays = data.draw(_manifests(header, arrays))
    path = tmp_path / "fuzz.sdsef"
    try:
        write_model_file(path, new_header, new_arrays)
    except (TypeError, ValueError):  # not even writable as JSON: nothing to load
        return
    _loads_or_refuses(path)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(header=st.binary(max_size=200) | _json_values.map(lambda v: json.dumps(v).encode()), body=st.binary(max_size=64))
def test_random_bytes_with_a_valid_checksum_never_crash_either_loader(tmp_path, header, body):
    _loads_or_refuses(_raw_model(tmp_path / "bytes.sdsef", header, body))


# -- the command line: outputs never destroy inputs, errors are exit 2 ---------------


def _snapshot(folder):
    return {p.name: (p.read_bytes(), stat.S_IMODE(p.stat().st_mode)) for p in folder.iterdir() if p.is_file()}


@pytest.fixture
def cli_files(tmp_path, base):
    path, _header, _arrays = base
    model = tmp_path / "m.sdsef"
    model.write_bytes(path.read_bytes())
    t = np.linspace(0, 1, 40)[:, None]
    data = tmp_path / "a.npy"
    with open(data, "wb") as f:
        np.save(f, np.stack([(1 - t) ** 2 * (i + 1) * np.ones(2) for i in range(2)]))
    return model, data


@pytest.mark.parametrize(
    "argv, words",
    [
        (["fit", "{data}", "--dt", "0.02", "--out", "{data}"], "--out {data} is the input {data}"),
        (["evaluate", "{model}", "--json", "{model}"], "--json {model} is the input {model}"),
        (["check", "{model}", "--json", "{model}"], "--json {model} is the input {model}"),
        (["plot", "{model}", "--out", "{model}"], "--out {model} is the input {model}"),
        (["fit", "{data}", "--dt", "0.02", "--out", "{dir}"], "--out {dir} is a folder"),
        (
            ["fit", "{data}", "--dt", "0.02", "--out", "{dir}/no/such/m.sdsef"],
            "output folder {dir}/no/such does not exist",
        ),
        (["fit", "{data}", "--dt", "0.02", "--out", "/proc/m.sdsef"], "no file can be created in /proc"),
        (
            ["fit", "{data}", "--dt", "0.02", "--out", "{dir}/x.sdsef", "--checkpoint", "{dir}/x.sdsef"],
            "--checkpoint {dir}/x.sdsef is the input {dir}/x.sdsef",
        ),
        (["export", "{model}", "--c", "{model}"], "--c {model} is a file, not a folder"),
        (["export", "{model}", "--c", "{dir}", "--name", "a;b"], "a;b"),
    ],
)
def test_outputs_that_would_destroy_an_input_or_fail_late_are_refused_first(cli_files, tmp_path, capsys, argv, words):
    model, data = cli_files
    fill = {"model": model, "data": data, "dir": tmp_path}
    before = _snapshot(tmp_path)
    assert main([a.format(**fill) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdsef: error: ") and words.format(**fill) in err[0], err
    assert _snapshot(tmp_path) == before


def test_an_output_through_a_symlink_to_the_input_is_refused(cli_files, tmp_path, capsys):
    model, data = cli_files
    link = tmp_path / "link.json"
    link.symlink_to(model)
    before = _snapshot(tmp_path)
    assert main(["evaluate", str(model), str(data), "--dt", "0.02", "--json", str(link)]) == 2
    assert "is the input" in capsys.readouterr().err
    assert _snapshot(tmp_path) == before and link.is_symlink()


def test_a_hard_link_to_the_input_is_refused(cli_files, tmp_path, capsys):
    _model, data = cli_files
    os.link(data, tmp_path / "hard.npy")
    assert main(["fit", str(data), "--dt", "0.02", "--out", str(tmp_path / "hard.npy")]) == 2
    assert "is the input" in capsys.readouterr().err


def test_atomic_writes_keep_the_mode_and_write_through_symlinks(tmp_path):
    target = tmp_path / "secret.json"
    target.write_bytes(b"old")
    target.chmod(0o600)
    atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new" and stat.S_IMODE(target.stat().st_mode) == 0o600
    link = tmp_path / "link.json"
    link.symlink_to(target)
    atomic_write_bytes(link, b"newer")
    assert link.is_symlink() and target.read_bytes() == b"newer"
    assert stat.S_IMODE(target.stat().st_mode) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "secret.json"]


def test_a_bad_split_is_exit_2_for_check_not_a_failed_certificate(cli_files, tmp_path, capsys, base):
    _, header, arrays = base
    layers = [{"split": 5, "flip": False}] + header["model"]["layers"][1:]
    path = _write(tmp_path, _with_model(header, layers=layers), arrays)
    for argv in (
        ["check", str(path)],
        ["evaluate", str(path)],
        ["plot", str(path), "--out", str(tmp_path / "f.png")],
        ["export", str(path), "--c", str(tmp_path / "c")],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err == f"sdsef: error: {path}: layer 0: split must be in 1..1, got 5", (argv, err)
    assert not (tmp_path / "f.png").exists() and not (tmp_path / "c").exists()


def test_an_unexpected_error_is_one_line_and_exit_2(cli_files, monkeypatch, capsys):
    model, _ = cli_files
    import sdsef.model.io

    def broken(path):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(sdsef.model.io, "load", broken)
    monkeypatch.delenv("SDSEF_DEBUG", raising=False)
    assert main(["check", str(model)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error (RuntimeError: boom second line)" in err[0]


def test_ctrl_c_during_the_post_fit_check_says_the_model_was_written(cli_files, tmp_path, monkeypatch, capsys):
    _, data = cli_files
    from sdsef.analysis import skills

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setitem(skills.CERTIFIERS, "position", interrupted)
    out = tmp_path / "new.sdsef"
    code = main(
        ["fit", str(data), "--dt", "0.02", "--out", str(out), "--steps", "10", "--layers", "2", "--features", "8", "-q"]
    )
    assert code == 130
    assert capsys.readouterr().err.strip() == f"sdsef: interrupted; written before the interruption: {out}"
    assert out.exists()


def test_the_recorded_data_source_is_validated(tmp_path, base, capsys):
    _, header, arrays = base
    path = _write(tmp_path, {**header, "source": {"spec": ["x"], "dt": None}}, arrays)
    assert main(["evaluate", str(path)]) == 2
    assert "'source.spec' must be a data path" in capsys.readouterr().err
    path = _write(tmp_path, {**header, "data": {"lo": [0, 0], "hi": [1, 1], "dt": 0.01, "max_length": 10**12}}, arrays)
    for argv in (["check", str(path)], ["evaluate", str(path)], ["export", str(path), "--c", str(tmp_path / "c")]):
        assert main(argv) == 2
        assert "data.max_length must be in 2..1000000" in capsys.readouterr().err
    _both_refuse(
        _write(tmp_path, {**header, "data": {"lo": [0, 2], "hi": [1, 1], "dt": 0.01, "max_length": 9}}, arrays),
        "'data' box has lo > hi",
    )


# -- the runtime: non-finite states are an error, factors stay finite -----------------


def test_the_runtime_refuses_non_finite_states_and_factors(base):
    path, _, _ = base
    policy = rt.load(path)
    for bad in ([np.nan, 0.0], [0.0, np.inf]):
        with pytest.raises(ValueError, match="not finite"):
            policy.velocity(bad)
        with pytest.raises(ValueError, match="not finite"):
            policy.with_max_speed(1.0).velocity(bad)
        with pytest.raises(ValueError, match="not finite"):
            policy.rollout(bad, dt=0.01, steps=5)
        with pytest.raises(ValueError, match="not finite"):
            policy.potential(bad)
    with pytest.raises(ValueError, match="state 1 of the batch"):
        policy.velocity([[0.0, 0.0], [np.nan, 1.0]])
    with pytest.raises(ConfigError, match="combined speed factor"):
        policy.with_speed(1e308).with_speed(1e308)
    assert np.all(np.isfinite(policy.with_speed(1e3).velocity([0.3, 0.1])))


def test_fit_refuses_data_no_model_could_hold(tmp_path, capsys):
    wide = tmp_path / "wide.npy"
    t = np.linspace(0, 1, 30)[:, None, None]
    with open(wide, "wb") as f:
        np.save(f, np.transpose((1 - t) * np.arange(1, 71)[None, None, :], (1, 0, 2)))  # one demo, 70 dimensions
    out = tmp_path / "m.sdsef"
    assert main(["fit", str(wide), "--dt", "0.02", "--out", str(out)]) == 2
    # The data reader now refuses the columns itself (issue 24), before fit's own check; either way one line.
    err = capsys.readouterr().err.strip()
    assert err.startswith("sdsef: error: wide.npy") and "\n" not in err and "70" in err and "64" in err, err
    assert not out.exists()
    assert main(["fit", "lasa:Angle", "--out", str(out), "--features", "5000"]) == 2
    err = capsys.readouterr().err.strip()  # refused by the option parser now (issue 24), in one line
    assert "features" in err and "5000" in err and err.count("\n") == 0, err


def test_a_figure_of_data_whose_file_name_is_not_utf8(cli_files, tmp_path, capsys):
    model, data = cli_files
    odd = tmp_path / os.fsdecode(b"d\xff.npy")
    odd.write_bytes(data.read_bytes())
    figure = tmp_path / "f.png"
    assert main(["plot", str(model), str(odd), "--dt", "0.02", "--out", str(figure)]) == 0, capsys.readouterr().err
    assert figure.stat().st_size > 0
