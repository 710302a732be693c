"""Synthetic tasks with a known answer: demonstrations rolled out from a random stable field.

A real data set never tells how close a fitted field is to the *true* one, only
how well it reproduces the demonstrations. Here the truth is known: the field is
a policy of the model class itself,

    f(x) = −α(x) · J_ψ(x)⁻¹ ∇Φ(ψ(x) − ψ(x*)),

with random (non-zero) coupling and speed weights, so ψ bends the paths and α
varies the speed along them, and it is globally stable for the same reason a
fitted policy is. The demonstrations are its RK4 rollouts from starts scattered
about a common start region, as a person would demonstrate a skill a few times
from roughly the same place; tests roll it out from other starts of the same
region and compare the fitted field with it there (held-out starts).

Units are made up but not trivial: every axis has its own span and offset, so
the fit's normalisation has real work to do.

The module sits above :mod:`sdsef.model` and :mod:`sdsef.model.rollouts`, which it is
built from (it lived in ``sdsef.data`` before 0.x, see CHANGELOG.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import numpy as np

from sdsef.core.errors import ConfigError
from sdsef.core.normalization import Normalizer
from sdsef.data.demos import Demonstrations
from sdsef.model.policy import ModelConfig, Policy
from sdsef.model.rollouts import rollout

__all__ = ["SyntheticTask", "random_policy", "synthetic_task"]

_RANDOMISED = ("scale_weights", "shift_weights", "weights")


def random_policy(
    n_dim: int,
    config: ModelConfig | None = None,
    *,
    normalizer: Normalizer | None = None,
    goal=None,
    weight_scale: float = 0.3,
    seed: int = 0,
) -> Policy:
    """A policy whose trainable weights are N(0, ``weight_scale``²) instead of zero.

    Every s(z_a) = W_s φ(z_a) is then N(0, weight_scale²) at each point (the
    features have ‖φ‖ ≈ 1), so each layer stretches its half by a factor
    e^{±weight_scale} and shifts it by about as much, in normalised units.

    Args:
        config: the architecture (default :class:`ModelConfig`'s).
        normalizer: data units ↔ normalised units; default the identity.
        goal: x* in data units; default a random point of [−0.3, 0.3]^n.
    """
    config = config or ModelConfig()
    normalizer = normalizer or Normalizer.identity(n_dim)
    rng = np.random.default_rng(seed)
    if goal is None:
        goal = rng.uniform(-0.3, 0.3, n_dim)
    policy = Policy.init(jax.random.PRNGKey(seed), config, normalizer, np.asarray(goal, float))

    def randomise(part):
        return dataclasses.replace(
            part,
            **{
                f.name: (weight_scale * rng.standard_normal(getattr(part, f.name).shape)).astype(np.float32)
                for f in dataclasses.fields(part)
                if f.name in _RANDOMISED
            },
        )

    flow = dataclasses.replace(policy.flow, layers=tuple(randomise(layer) for layer in policy.flow.layers))
    speed = randomise(policy.speed) if policy.speed is not None else None
    return dataclasses.replace(policy, flow=flow, speed=speed)


@dataclass(frozen=True)
class SyntheticTask:
    """Demonstrations of a known field, and what is needed to test a fit against it.

    Attributes:
        demos: the demonstrations, in data units.
        policy: the true field (data units in and out, like any policy).
        start_centre, start_spread: demo starts are ``start_centre +
            start_spread * N(0, I)`` (data units, per axis).
        goal_radius: a rollout stops once this close to the goal (data units);
            the demos' final points lie within it.
    """

    demos: Demonstrations
    policy: Policy
    start_centre: np.ndarray
    start_spread: np.ndarray
    goal_radius: float

    def starts(self, count: int, seed: int) -> np.ndarray:
        """``count`` starts ``[count, n]`` drawn like the demos' (use another seed for held-out ones)."""
        return _scatter(self.start_centre, self.start_spread, count, seed)

    def trajectories(self, starts, steps: int) -> list[np.ndarray]:
        """The true field's paths from ``starts`` (as the demos were made), at most ``steps`` steps."""
        return _true_paths(self.policy, starts, self.demos.dt, steps, self.goal_radius)


def _too_stiff(weight_scale: float, dt: float) -> ConfigError:
    return ConfigError(
        f"synthetic_task: weight_scale {weight_scale} gives a field too stiff to integrate at dt {dt}; use a smaller one"
    )


def _scatter(centre: np.ndarray, spread: np.ndarray, count: int, seed: int) -> np.ndarray:
    return centre + spread * np.random.default_rng(seed).standard_normal((count, len(centre)))


def _true_paths(policy: Policy, starts, dt: float, steps: int, radius: float) -> list[np.ndarray]:
    """RK4 paths of ``policy`` from ``starts``, each up to its first sample within ``radius`` of the goal."""
    goal = np.asarray(policy.goal, np.float64)
    paths = []
    for path in rollout(policy, starts, dt, steps, method="rk4", goal_radius=radius).positions:
        inside = np.flatnonzero(np.linalg.norm(path - goal, axis=-1) <= radius)
        paths.append(path if inside.size == 0 else path[: inside[0] + 1])
    return paths


def synthetic_task(
    n_dim: int,
    *,
    n_demos: int = 7,
    duration: float = 2.0,
    dt: float = 0.01,
    weight_scale: float = 0.3,
    start_spread: float = 0.05,
    seed: int = 0,
    config: ModelConfig | None = None,
) -> SyntheticTask:
    """Demonstrations of a random stable field of our model class, in dimension ``n_dim``.

    The field lives in a normalised box [−0.5, 0.5]^n mapped to data units
    with per-axis spans in [20, 60] and offsets in [−50, 50] ("cm"). The goal
    is drawn in one corner region of the box, the start region in the opposite
    one; demo starts scatter about it by ``start_spread`` (normalised units,
    i.e. a fraction of each axis's span).

    With the ‖·‖ potential V decreases at the rate α exactly
    (V̇ = −α ‖∇Φ‖² = −α), so a path from V₀ arrives after ∫ dV / α; the speed's
    bias is set so that a path from the start centre takes about ``duration``
    seconds where the random part of log α is zero.

    Args:
        weight_scale: standard deviation of the random weights in 2-D, scaled by
            2/n in n dimensions (see :func:`random_policy`); larger bends
            the paths more.
        config: the architecture of the true field (default :class:`ModelConfig`'s).

    Returns:
        A :class:`SyntheticTask`; its demos have different lengths (each ends
        where it first comes within the goal radius of the goal, at most
        ``5 * duration``).
    """
    config = config or ModelConfig()
    rng = np.random.default_rng([seed, n_dim])
    span = rng.uniform(20.0, 60.0, n_dim)
    offset = rng.uniform(-50.0, 50.0, n_dim)
    normalizer = Normalizer(scale=1.0 / span, offset=-offset / span)
    corner = rng.choice([-1.0, 1.0], n_dim)
    goal_n = corner * rng.uniform(0.2, 0.35, n_dim)
    start_n = -corner * rng.uniform(0.2, 0.35, n_dim)
    # The derivatives of a layer's s and t grow with the dimension it is
    # conditioned on (about n/2), and J_ψ⁻¹ multiplies ten of them: with the
    # weights of a bent 3-D field a 7-D one is wild (speeds over orders of
    # magnitude, too stiff for RK4 at dt = 0.01). Scaling them by 2/n keeps
    # every dimension integrable with one default (seed 0, default model:
    # path length / chord 3.5–10 in 2-D, 1.4–1.7 in 3-D, 1.1 in 7-D).
    policy = random_policy(
        n_dim, config, normalizer=normalizer, goal=normalizer.denormalize(goal_n),
        weight_scale=weight_scale * 2.0 / n_dim, seed=seed,
    )  # fmt: skip

    start = normalizer.denormalize(start_n)
    v0 = float(policy.potential(start))
    if not (np.isfinite(v0) and v0 > 0):  # ψ so contracted that start and goal merge
        raise _too_stiff(weight_scale, dt)
    if policy.speed is not None:
        policy = dataclasses.replace(
            policy, speed=dataclasses.replace(policy.speed, bias=policy.speed.bias + np.float32(np.log(v0 / duration)))
        )
    # 1 % of the smallest span: well inside the data, and larger than the
    # chatter of a fixed-step integrator about a ‖·‖ potential's goal.
    radius = 0.01 * float(span.min())
    spread = start_spread * span
    paths = _true_paths(policy, _scatter(start, spread, n_demos, seed), dt, round(5 * duration / dt), radius)
    if not all(np.all(np.isfinite(p)) for p in paths):
        raise _too_stiff(weight_scale, dt)
    demos = Demonstrations(tuple(paths), dt=dt, name=f"synthetic-{n_dim}d-seed{seed}", units="cm")
    return SyntheticTask(demos=demos, policy=policy, start_centre=start, start_spread=spread, goal_radius=radius)
