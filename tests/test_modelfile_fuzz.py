"""Fuzzing the model loader: damaged files are refused, never loaded as another policy."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from helpers import random_policy
from sdsef.errors import ModelFileError
from sdsef.io import save
from sdsef.modelfile import read_model_file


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
    from sdsef import modelfile

    path = tmp_path / "future.sdsef"
    original = modelfile.FORMAT_VERSION
    modelfile.FORMAT_VERSION = original + 1  # a file written by a later sdsef
    try:
        modelfile.write_model_file(path, {"model": {}}, {})
    finally:
        modelfile.FORMAT_VERSION = original
    with pytest.raises(ModelFileError, match="newer"):
        read_model_file(path)
