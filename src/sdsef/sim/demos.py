"""Synthetic reaching demonstrations inside the Panda's workspace, for the examples and the tests.

A stand-in for a recording when none is at hand (RoboTasks lives beside the checkout, not in
it): ``n`` curved reaches in metres in the base frame, from starts scattered ±``spread`` about
``start`` to one ``goal``, bowed upwards (a lift over an obstacle) and sideways by a few
centimetres, with a smooth (minimum-jerk) speed profile. Every point is well inside the
reach of a Panda standing at the origin.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reach_demos"]


def reach_demos(
    n: int = 3,
    *,
    samples: int = 300,
    start=(0.40, -0.25, 0.25),
    goal=(0.45, 0.15, 0.40),
    spread: float = 0.03,
    lift: float = 0.08,
    seed: int = 0,
) -> np.ndarray:
    """``n`` demonstrations ``[n, samples, 3]`` (m), equally spaced in time (fit them with any dt, e.g. 0.01 s).

    Path of demo i: x(τ) = g + (s_i − g)(1 − σ(τ)) + b_i sin(π σ(τ)), σ(τ) = 10τ³ − 15τ⁴ + 6τ⁵
    (minimum jerk), τ ∈ [0, 1]; b_i = (0, ±2 cm, ``lift``) with a little noise.
    """
    rng = np.random.default_rng(seed)
    tau = np.linspace(0.0, 1.0, samples)[:, None]
    sigma = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    g = np.asarray(goal, float)
    out = []
    for _ in range(n):
        s = np.asarray(start, float) + rng.uniform(-spread, spread, 3)
        bend = np.array([0.0, rng.uniform(-0.02, 0.02), lift * rng.uniform(0.8, 1.2)])
        out.append(g + (s - g) * (1.0 - sigma) + bend * np.sin(np.pi * sigma))
    return np.array(out)
