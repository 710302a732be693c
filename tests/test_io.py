"""Model files: a save → load round trip gives the identical policy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import random_policy
from sdsef.core.errors import ModelFileError
from sdsef.model.io import load, read_info, save

_velocity = jax.jit(lambda policy, x: policy(x))


@pytest.mark.parametrize("n_dim,learn_speed", [(2, True), (3, False), (7, True)])
def test_round_trip_gives_identical_velocities(tmp_path, n_dim, learn_speed):
    policy = random_policy(n_dim, learn_speed=learn_speed, potential="soft-l2")
    path = tmp_path / "m.sdsef"
    save(policy, path, source={"spec": "lasa:Angle"}, extra={"note": 1})
    restored = load(path)
    x = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (100, n_dim)), jnp.float32)
    np.testing.assert_array_equal(_velocity(restored, x), _velocity(policy, x))
    assert restored.potential_name == "soft-l2"
    assert (restored.speed is None) == (not learn_speed)
    info = read_info(path)
    assert info["source"]["spec"] == "lasa:Angle" and info["extra"]["note"] == 1


def test_save_leaves_no_temporary_files(tmp_path):
    save(random_policy(2), tmp_path / "m.sdsef")
    assert [p.name for p in tmp_path.iterdir()] == ["m.sdsef"]


def test_corrupted_and_truncated_files_are_refused(tmp_path):
    path = tmp_path / "m.sdsef"
    save(random_policy(2), path)
    raw = path.read_bytes()
    flipped = bytearray(raw)
    flipped[len(raw) // 2] ^= 0x01
    (tmp_path / "flip.sdsef").write_bytes(bytes(flipped))
    (tmp_path / "short.sdsef").write_bytes(raw[: len(raw) - 100])
    (tmp_path / "other.sdsef").write_bytes(b"hello world, not a model")
    for name, message in [("flip", "checksum"), ("short", "checksum"), ("other", "not an sdsef model")]:
        with pytest.raises(ModelFileError, match=message):
            load(tmp_path / f"{name}.sdsef")
    with pytest.raises(ModelFileError, match="no such model file"):
        load(tmp_path / "missing.sdsef")
