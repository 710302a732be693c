"""Saving and loading a :class:`~sdsef.model.policy.Policy` as a ``.sdsef`` file.

The file (see :mod:`sdsef.core.modelfile`) names every array of the policy and
records its structure, the fitting configuration and where the training data
came from, so that ``sdsef evaluate MODEL`` can find it again.

A :class:`~sdsef.model.pose.PosePolicy` is saved as its 6-D chart policy plus a
``pose`` record in the header (:func:`pose_header`, checked by
:func:`sdsef.core.modelspec.pose_record`); :func:`load` returns a PosePolicy for
such a file and a Policy for any other (:func:`load_pose` insists on a pose
file). A plain policy's file is byte for byte what it was before pose skills.

Which of the two a policy or a file is, is its chart's kind (:mod:`sdsef.core.charts`:
:func:`~sdsef.core.charts.chart_of` a policy, :attr:`ModelSpec.chart <sdsef.core.modelspec.ModelSpec.chart>`
of a file), looked up in :data:`_FIELD_PARTS` (saving) and :data:`_WRAPPERS` (loading).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from sdsef.core.charts import chart_of
from sdsef.core.errors import ConfigError, ModelFileError
from sdsef.core.modelfile import read_model_file, write_model_file
from sdsef.core.modelspec import ModelSpec, compile_limit_problem, model_spec
from sdsef.core.region import DataRegion
from sdsef.core.version import __version__
from sdsef.model.coupling import AffineCoupling
from sdsef.model.features import FourierFeatures
from sdsef.model.flow import Flow
from sdsef.model.policy import Policy
from sdsef.model.pose import PosePolicy
from sdsef.model.speed import SpeedScaling

__all__ = ["load", "load_pose", "policy_arrays", "pose_header", "read_info", "save"]


def policy_arrays(policy: Policy) -> tuple[dict, dict[str, np.ndarray]]:
    """``(structure, arrays)``: the policy as a JSON-able dict and named float64 arrays.

    This is the one description of the file's content that the numpy runtime
    and the C export read too. It holds the learned field only: a policy with a
    speed factor or a speed limit (:meth:`~sdsef.model.policy.Policy.with_speed`,
    :meth:`~sdsef.model.policy.Policy.with_max_speed`) is refused with a
    ConfigError rather than written without them (apply them after loading,
    here or in the runtime).
    """
    _check_storable(policy)
    arrays: dict[str, np.ndarray | jnp.ndarray] = {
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
        "potential": policy.potential_name,
        "epsilon": policy.epsilon,
        "layers": layers,
        "speed": policy.speed is not None,
    }
    return structure, {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}


def _check_storable(policy: Policy) -> None:
    settings = []
    if policy.speed_factor != 1.0:
        settings.append(f"speed factor {policy.speed_factor:g} (with_speed)")
    if policy.max_speed is not None:
        settings.append(f"max_speed {policy.max_speed:g} (with_max_speed)")
    if settings:
        raise ConfigError(
            f"a model file stores the learned field, not this policy's {' or '.join(settings)}: "
            "save the policy before that call and apply it again after loading (sdsef.load or sdsef.runtime.load)"
        )


def pose_header(pose: PosePolicy) -> dict:
    """The ``pose`` record of a pose policy's file: chart, goal quaternion (w, x, y, z) and the data's order.

    The goal quaternion is written as the policy holds it (float64, of unit norm within the
    file's 1e-9: :class:`~sdsef.model.pose.PosePolicy` checks it). A chart policy that is not 6-D or
    whose goal has an orientation part g ≠ 0 is refused with a ConfigError
    (:meth:`~sdsef.model.pose.PosePolicy.from_policy` makes it so).
    """
    if pose.max_linear_speed is not None or pose.max_angular_speed is not None:
        raise ConfigError(
            "a model file stores the learned field, not this pose policy's speed limits (with_max_speed): "
            "save the policy before that call and apply it again after loading (sdsef.load or sdsef.runtime.load_pose)"
        )
    if pose.policy.n_dim != 6 or np.any(np.asarray(pose.policy.goal[3:], np.float64) != 0.0):
        raise ConfigError(
            "a pose policy's chart policy must be 6-D with goal (p*, 0); build it with PosePolicy.from_policy"
        )
    return {
        "chart": pose.chart.name,
        "goal_quaternion": list(pose.goal_quaternion),
        "quaternion_order": pose.quaternion_order,
    }


def save(
    policy: Policy | PosePolicy,
    path: str | os.PathLike,
    *,
    config=None,
    source: dict | None = None,
    extra: dict | None = None,
    demos=None,
) -> None:
    """Write ``policy`` to ``path`` atomically; one with a speed factor or limit is refused (:func:`policy_arrays`).

    A :class:`~sdsef.model.pose.PosePolicy` is written as its chart policy with a ``pose`` record
    (:func:`pose_header`), without further arguments.

    Args:
        config: the :class:`~sdsef.training.FitConfig` it was fitted with (recorded).
        source: where the data came from, e.g. ``{"spec": "lasa:Angle", "dt": None}``.
        extra: any further JSON-able metadata (fit time, loss, ...).
        demos: the training demonstrations, either kind (:func:`sdsef.data.load_demos`); the
            bounding box, time step and longest length of their field demos (``demos.field_demos()``:
            a pose skill's 6-D chart demos) are recorded as ``data``, so that ``sdsef check``
            needs nothing but the file.
    """
    field, pose = _FIELD_PARTS[chart_of(policy).kind](policy)
    structure, arrays = policy_arrays(field)
    header = {
        "data": DataRegion.from_demos(demos.field_demos()).to_json() if demos is not None else None,
        "format": "sdsef-model",
        "sdsef_version": __version__,
        "model": structure,
        "config": dataclasses.asdict(config) if config is not None else None,
        "source": source,
        "extra": extra or {},
    }
    if pose is not None:  # only then: a plain policy's header is what it always was
        header["pose"] = pose
    write_model_file(path, header, arrays)


#: By chart kind: the field policy a file stores and its ``pose`` record (None: none).
_FIELD_PARTS: dict[str, Callable[..., tuple[Policy, dict | None]]] = {
    "position": lambda policy: (policy, None),
    "pose": lambda pose: (pose.policy, pose_header(pose)),
}


def _pose_policy(policy: Policy, spec: ModelSpec) -> PosePolicy:
    assert spec.pose is not None, "a pose chart's file has a pose record"
    return PosePolicy(
        policy=policy,
        goal_quaternion=tuple(spec.pose["goal_quaternion"]),
        quaternion_order=spec.pose["quaternion_order"],
        chart=spec.chart,
    )


#: By chart kind: the policy of a file's field policy and its spec.
_WRAPPERS: dict[str, Callable[[Policy, ModelSpec], Policy | PosePolicy]] = {
    "position": lambda policy, spec: policy,
    "pose": _pose_policy,
}


def _policy_from_spec(spec: ModelSpec, where) -> Policy:
    def f32(name: str, a: np.ndarray) -> jnp.ndarray:
        # Training precision: a finite float64 beyond float32's range would silently become inf.
        if np.any(np.abs(a) > np.finfo(np.float32).max):
            raise ModelFileError(f"{where}: array {name!r} holds values beyond float32's range")
        return jnp.asarray(a, dtype=jnp.float32)

    layers = tuple(
        AffineCoupling(
            FourierFeatures(f32(f"layer{k}.frequencies", L.frequencies), f32(f"layer{k}.phases", L.phases)),
            f32(f"layer{k}.scale_weights", L.scale_weights),
            f32(f"layer{k}.shift_weights", L.shift_weights),
            split=L.split,
            flip=L.flip,
        )
        for k, L in enumerate(spec.layers)
    )
    speed = None
    if spec.speed is not None:
        speed = SpeedScaling(
            FourierFeatures(f32("speed.frequencies", spec.speed.frequencies), f32("speed.phases", spec.speed.phases)),
            f32("speed.weights", spec.speed.weights),
            f32("speed.bias", np.asarray(spec.speed.bias)),
        )
    return Policy(
        flow=Flow(layers),
        speed=speed,
        goal=f32("goal", spec.goal),
        goal_normalized=f32("goal_normalized", spec.goal_normalized),
        scale=f32("scale", spec.scale),
        potential_name=spec.potential,
        epsilon=spec.epsilon,
    )


def read_info(path: str | os.PathLike) -> dict:
    """The header of a model file: structure, config, data source, extra metadata.

    The file is validated as :func:`load` does, so a header read here belongs
    to a loadable model.
    """
    header, arrays = read_model_file(path)
    model_spec(header, arrays, str(path))
    return header


def load(path: str | os.PathLike) -> Policy | PosePolicy:
    """Restore a policy saved with :func:`save`; its outputs are identical.

    A pose model (a file with a ``pose`` record) comes back as a
    :class:`~sdsef.model.pose.PosePolicy`, any other file as a :class:`Policy` (code that
    needs one kind says so with :func:`load_pose`, or ``isinstance``). Every file is
    checked by :func:`sdsef.core.modelspec.model_spec` first (the same checks as
    :func:`sdsef.runtime.load`); a bad one raises ModelFileError.
    """
    header, arrays = read_model_file(path)
    spec = model_spec(header, arrays, str(path))
    problem = compile_limit_problem(len(spec.layers), sum(a.size for a in arrays.values()))
    if problem is not None:  # XLA would spend minutes and gigabytes on it, then fail
        raise ModelFileError(f"{path}: {problem} (sdsef.runtime.load evaluates it, in numpy)")
    return _WRAPPERS[spec.chart.kind](_policy_from_spec(spec, path), spec)


def load_pose(path: str | os.PathLike) -> PosePolicy:
    """:func:`load` for a pose model; a file without a ``pose`` record is refused (ModelFileError)."""
    policy = load(path)
    if not isinstance(policy, PosePolicy):  # the strict variant: the one question of a type
        raise ModelFileError(f"{path}: not a pose model (no 'pose' record); load it with sdsef.load")
    return policy
