"""Saving and loading a :class:`~sdsef.model.policy.Policy` as a ``.sdsef`` file.

The file (see :mod:`sdsef.modelfile`) names every array of the policy and
records its structure, the fitting configuration and where the training data
came from, so that ``sdsef evaluate MODEL`` can find it again.
"""

from __future__ import annotations

import dataclasses
import os

import jax.numpy as jnp
import numpy as np

from sdsef import __version__
from sdsef.errors import ModelFileError
from sdsef.model.coupling import AffineCoupling
from sdsef.model.features import FourierFeatures
from sdsef.model.flow import Flow
from sdsef.model.policy import Policy
from sdsef.model.speed import SpeedScaling
from sdsef.modelfile import read_model_file, write_model_file

__all__ = ["save", "load", "read_info", "policy_arrays"]


def policy_arrays(policy: Policy) -> tuple[dict, dict[str, np.ndarray]]:
    """``(structure, arrays)``: the policy as a JSON-able dict and named float64 arrays.

    This is the one description of the file's content that the numpy runtime
    and the C export read too.
    """
    arrays: dict[str, np.ndarray] = {
        "goal": policy.goal,
        "goal_normalized": policy.goal_normalized,
        "scale": policy.scale,
    }
    layers = []
    for k, layer in enumerate(policy.flow.layers):
        layers.append({"split": layer.split, "flip": layer.flip})
        arrays[f"layer{k}.frequencies"] = layer.features.frequencies
        arrays[f"layer{k}.phases"] = layer.features.phases
        arrays[f"layer{k}.scale_weights"] = layer.scale_weights
        arrays[f"layer{k}.shift_weights"] = layer.shift_weights
    if policy.speed is not None:
        arrays["speed.frequencies"] = policy.speed.features.frequencies
        arrays["speed.phases"] = policy.speed.features.phases
        arrays["speed.weights"] = policy.speed.weights
        arrays["speed.bias"] = policy.speed.bias
    structure = {
        "n_dim": policy.n_dim,
        "potential": policy.potential,
        "epsilon": policy.epsilon,
        "layers": layers,
        "speed": policy.speed is not None,
    }
    return structure, {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}


def save(
    policy: Policy,
    path: str | os.PathLike,
    *,
    config=None,
    source: dict | None = None,
    extra: dict | None = None,
    demos=None,
) -> None:
    """Write ``policy`` to ``path`` atomically.

    Args:
        config: the :class:`~sdsef.training.FitConfig` it was fitted with (recorded).
        source: where the data came from, e.g. ``{"spec": "lasa:Angle", "dt": None}``.
        extra: any further JSON-able metadata (fit time, loss, ...).
        demos: the training :class:`~sdsef.data.Demonstrations`; their bounding
            box, time step and longest length are recorded as ``data``, so that
            ``sdsef check`` needs nothing but the file.
    """
    from sdsef.certificate import DataRegion

    structure, arrays = policy_arrays(policy)
    header = {
        "data": DataRegion.from_demos(demos).to_json() if demos is not None else None,
        "format": "sdsef-model",
        "sdsef_version": __version__,
        "model": structure,
        "config": dataclasses.asdict(config) if config is not None else None,
        "source": source,
        "extra": extra or {},
    }
    write_model_file(path, header, arrays)


def _policy_from_arrays(structure: dict, arrays: dict[str, np.ndarray], path) -> Policy:
    def get(name):
        if name not in arrays:
            raise ModelFileError(f"{path}: model file lacks array {name!r}")
        return jnp.asarray(arrays[name], dtype=jnp.float32)

    layers = tuple(
        AffineCoupling(
            FourierFeatures(get(f"layer{k}.frequencies"), get(f"layer{k}.phases")),
            get(f"layer{k}.scale_weights"),
            get(f"layer{k}.shift_weights"),
            split=int(meta["split"]),
            flip=bool(meta["flip"]),
        )
        for k, meta in enumerate(structure["layers"])
    )
    speed = None
    if structure["speed"]:
        speed = SpeedScaling(
            FourierFeatures(get("speed.frequencies"), get("speed.phases")),
            get("speed.weights"),
            get("speed.bias"),
        )
    return Policy(
        flow=Flow(layers),
        speed=speed,
        goal=get("goal"),
        goal_normalized=get("goal_normalized"),
        scale=get("scale"),
        potential=str(structure["potential"]),
        epsilon=float(structure["epsilon"]),
    )


def read_info(path: str | os.PathLike) -> dict:
    """The header of a model file: structure, config, data source, extra metadata."""
    header, _ = read_model_file(path)
    return header


def load(path: str | os.PathLike) -> Policy:
    """Restore a policy saved with :func:`save`; its outputs are identical."""
    header, arrays = read_model_file(path)
    try:
        structure = header["model"]
        policy = _policy_from_arrays(structure, arrays, path)
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, ModelFileError):
            raise
        raise ModelFileError(f"{path}: model file has an unexpected structure ({e})") from None
    if policy.n_dim != int(structure["n_dim"]):
        raise ModelFileError(f"{path}: model file is inconsistent (dimension)")
    return policy
