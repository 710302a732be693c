"""Fuzzing the model loader: damaged files are refused, never loaded as another policy."""

from __future__ import annotations

import hashlib
import json
import struct

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from helpers import random_policy
from sdsef.core import modelfile
from sdsef.core.errors import ModelFileError
from sdsef.core.modelfile import MAX_JSON_CONTAINERS, json_nesting, read_model_file
from sdsef.model.io import save


@pytest.fixture(scope="module")
def model_bytes(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "m.sdsef"
    save(random_policy(3, n_layers=2, n_features=8), path)
    return path.read_bytes()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_flipped_bytes_and_truncations_are_refused(tmp_path, model_bytes, data):
    raw = bytearray(model_bytes)
    if data.draw(st.booleans(), label="truncate"):
        raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="length")]
    else:
        for _ in range(data.draw(st.integers(1, 4), label="flips")):
            i = data.draw(st.integers(0, len(raw) - 1), label="position")
            raw[i] ^= data.draw(st.integers(1, 255), label="mask")
    # Flips at one position can cancel out; an undamaged file is no test case.
    assume(bytes(raw) != model_bytes)
    path = tmp_path / "damaged.sdsef"
    path.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError) as error:
        read_model_file(path)
    assert "\n" not in str(error.value)


def test_a_newer_format_version_is_refused_with_advice(tmp_path):
    from sdsef.core import modelfile

    path = tmp_path / "future.sdsef"
    original = modelfile.FORMAT_VERSION
    modelfile.FORMAT_VERSION = original + 1  # a file written by a later sdsef
    try:
        modelfile.write_model_file(path, {"model": {}}, {})
    finally:
        modelfile.FORMAT_VERSION = original
    with pytest.raises(ModelFileError, match="newer"):
        read_model_file(path)


def _model_file(path, header: bytes, body: bytes = b""):
    """A model file with the header bytes given as they are, and a valid checksum."""
    content = b"SDSEF\n" + struct.pack("<Q", len(header)) + header + body
    path.write_bytes(content + hashlib.sha256(content).digest())
    return path


def _nesting(value) -> tuple[int, int]:
    """``(depth, containers)`` of a decoded JSON value, the reference json_nesting must agree with."""
    if not isinstance(value, (dict, list)):
        return 0, 0
    inner = [_nesting(v) for v in (value.values() if isinstance(value, dict) else value)]
    return 1 + max((d for d, _ in inner), default=0), 1 + sum(c for _, c in inner)


_TRICKY = st.text(alphabet='[]{}"\\\\ax\n\u00e9', max_size=12)
_JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | _TRICKY,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_TRICKY, inner, max_size=4),
    max_leaves=30,
)


@settings(max_examples=300, deadline=None)
@given(value=_JSON, ascii_only=st.booleans())
def test_json_nesting_counts_the_nesting_of_valid_json_and_ignores_brackets_in_strings(value, ascii_only):
    text = json.dumps(value, ensure_ascii=ascii_only).encode("utf-8")
    assert json_nesting(text) == _nesting(value)


def _reference_nesting(text: bytes) -> int:
    """json_nesting's rule, one byte at a time: a backslash escapes a following backslash or quote."""
    depth = deepest = containers = i = 0
    inside, opened = False, -1
    while i < len(text):
        c = text[i : i + 1]
        if c == b"\\" and text[i + 1 : i + 2] in (b"\\", b'"'):
            i += 2
            continue
        if c == b'"':
            inside, opened = not inside, i if not inside else opened
        elif not inside and c in b"[{":
            depth, containers = depth + 1, containers + 1
            deepest = max(deepest, depth)
        elif not inside and c in b"]}":
            depth -= 1
        i += 1
    if inside:
        raise ValueError(f"unterminated string starting at byte {opened}")
    return deepest, containers


def _outcome(scan, text: bytes):
    try:
        return scan(text)
    except ValueError as e:
        return str(e)


@settings(max_examples=300, deadline=None)
@given(
    text=st.binary(max_size=80).map(lambda b: bytes(b'[]{}"\\a'[k % 7] for k in b)), chunk=st.sampled_from([1, 2, 3, 7])
)
def test_json_nesting_follows_its_rule_on_any_text_across_chunk_boundaries(text, chunk):
    # Chunks of a few bytes put every run, quote and bracket across a chunk boundary somewhere.
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(modelfile, "_SCAN_CHUNK", chunk)
        assert _outcome(json_nesting, text) == _outcome(_reference_nesting, text)


@pytest.mark.parametrize(
    "text, depth",
    [
        (b'{"a": "[[[[\\\\"}', 1),  # an escaped backslash ends the run: the quote after it closes the string
        (b'{"a": "\\"[[["}', 1),  # an escaped quote does not
        (b'["\\\\\\"", [[]]]', 3),
        (b'"[" [ "]" ]', 1),
    ],
)
def test_json_nesting_on_escapes(text, depth):
    assert json_nesting(text)[0] == depth


@pytest.mark.parametrize("header", [b'{"a": "\\"\\"\\"', b'{"a": "x\\\\\\"}', b'{"a": 1, "b": "'])
def test_an_unterminated_string_in_the_header_is_one_line(tmp_path, header):
    path = _model_file(tmp_path / "u.sdsef", header)
    with pytest.raises(ModelFileError, match=r"malformed model header \(unterminated string starting at byte \d+\)$"):
        read_model_file(path)


def test_nesting_deeper_than_the_cap_is_refused_but_brackets_in_strings_are_not_nesting(tmp_path):
    deep = b'{"a": ' + b"[" * 40 + b"]" * 40 + b"}"
    with pytest.raises(ModelFileError, match="nests deeper than 32 levels"):
        read_model_file(_model_file(tmp_path / "d.sdsef", deep))
    quoted = json.dumps({"a": "[" * 40, "format_version": 1, "arrays": []}).encode()
    header, arrays = read_model_file(_model_file(tmp_path / "q.sdsef", quoted))
    assert header["a"] == "[" * 40 and arrays == {}


def test_more_arrays_and_objects_than_the_cap_are_refused_before_json_builds_them(tmp_path):
    many = json.dumps({"format_version": 1, "arrays": [], "x": [[]] * MAX_JSON_CONTAINERS}).encode()
    with pytest.raises(ModelFileError, match=rf"holds {MAX_JSON_CONTAINERS + 3} JSON arrays and objects, more than"):
        read_model_file(_model_file(tmp_path / "c.sdsef", many))
    fewer = json.dumps({"format_version": 1, "arrays": [], "x": [[]] * (MAX_JSON_CONTAINERS - 3)}).encode()
    assert len(read_model_file(_model_file(tmp_path / "f.sdsef", fewer))[0]["x"]) == MAX_JSON_CONTAINERS - 3


@pytest.mark.parametrize(
    "shape, match",
    [
        ([0, 10**17], "has an invalid shape"),
        ([0, 10**8, 10**8], r"declares the shape \[0, 100000000, 100000000\], 10000000000000000 elements"),
        ([10**5, 0, 10**4], "elements with its empty sides counted as 1, more than a model file may hold"),
    ],
)
def test_zero_byte_arrays_may_not_declare_huge_counts(tmp_path, shape, match):
    header = json.dumps({"format_version": 1, "arrays": [{"name": "w", "shape": shape}]}).encode()
    with pytest.raises(ModelFileError, match=match) as error:
        read_model_file(_model_file(tmp_path / "z.sdsef", header))
    assert "\n" not in str(error.value)
    ok = json.dumps({"format_version": 1, "arrays": [{"name": "w", "shape": [0, 1000]}]}).encode()
    assert read_model_file(_model_file(tmp_path / "ok.sdsef", ok))[1]["w"].shape == (0, 1000)
