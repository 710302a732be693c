"""sdsef — globally stable motion policies from demonstrations (Euclideanizing Flows).

    import sdsef
    demos = sdsef.load_demos("lasa:Angle")
    policy = sdsef.fit(demos)
    print(sdsef.evaluate(policy, demos).rmse)
    sdsef.save(policy, "angle.sdsef")

The names below are imported on first use, so that ``import sdsef.runtime``
(numpy-only inference) never pulls in JAX.
"""

from importlib import import_module

__version__ = "0.1.0"

_EXPORTS = {
    "Demonstrations": "sdsef.data",
    "Normalizer": "sdsef.normalization",
    "LASA_SHAPES": "sdsef.data",
    "load_demos": "sdsef.data",
    "load_lasa": "sdsef.data",
    "ModelConfig": "sdsef.model.policy",
    "Policy": "sdsef.model.policy",
    "FitConfig": "sdsef.training",
    "TrainingResult": "sdsef.training",
    "fit": "sdsef.training",
    "train": "sdsef.training",
    "rollout": "sdsef.rollouts",
    "Evaluation": "sdsef.evaluation",
    "evaluate": "sdsef.evaluation",
    "check_convergence": "sdsef.stability",
    "PosePolicy": "sdsef.pose",
    "save": "sdsef.io",
    "load": "sdsef.io",
    "load_pose": "sdsef.io",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'sdsef' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
