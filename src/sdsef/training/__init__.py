"""Fitting a policy to demonstrations: minimise mean ‖ẋ − f(x)‖² over the samples.

- :mod:`~sdsef.training.config`: :class:`FitConfig`, how to fit, and :func:`resolve`;
- :mod:`~sdsef.training.objective`: the training data, the trained leaves and the loss;
- :mod:`~sdsef.training.step`: one pure, jitted optimiser step built from optax pieces;
- :mod:`~sdsef.training.selection`: judging checkpoints by how well they reproduce the demos;
- :mod:`~sdsef.training.loop`: :func:`train` and :func:`fit`, of plain or pose demonstrations alike
  (the field is fitted to ``demos.field_demos()`` and wrapped by the demos' chart kind).
"""

from sdsef.training.config import CHECKPOINTS, MAX_AUTO_STEPS, MIN_PASSES, MIN_STEPS, FitConfig, resolve
from sdsef.training.loop import TrainingResult, fit, train
from sdsef.training.objective import TrainingData, initial_policy, trainable_mask, training_data
from sdsef.training.selection import reproduce_normalized, reproduction_score

__all__ = [
    "CHECKPOINTS",
    "MAX_AUTO_STEPS",
    "MIN_PASSES",
    "MIN_STEPS",
    "FitConfig",
    "TrainingData",
    "TrainingResult",
    "fit",
    "initial_policy",
    "reproduce_normalized",
    "reproduction_score",
    "resolve",
    "train",
    "trainable_mask",
    "training_data",
]
