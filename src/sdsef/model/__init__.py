"""Floor 1, JAX: the learned policy, ẋ = −α(x) · J_ψ(x)⁻¹ ∇Φ(ψ(x) − ψ(x*)), as immutable pytrees.

- :mod:`~sdsef.model.features`, :mod:`~sdsef.model.coupling`, :mod:`~sdsef.model.flow`: the
  diffeomorphism ψ, K affine coupling layers on random Fourier features;
- :mod:`~sdsef.model.speed`: the positive speed α(x);
- :mod:`~sdsef.model.policy`: :class:`ModelConfig` and :class:`Policy`, the field f(x);
- :mod:`~sdsef.model.pose`: :class:`PosePolicy`, the same field in a pose chart;
- :mod:`~sdsef.model.rollouts`: integrating the field (:func:`rollout`);
- :mod:`~sdsef.model.io`: :func:`save` and :func:`load` through the model-file format of
  :mod:`sdsef.core.modelfile`.
"""

from sdsef.model.io import load, load_pose, read_info, save
from sdsef.model.policy import ModelConfig, Policy
from sdsef.model.pose import PosePolicy
from sdsef.model.rollouts import Rollout, rollout

__all__ = ["ModelConfig", "Policy", "PosePolicy", "Rollout", "load", "load_pose", "read_info", "rollout", "save"]
