"""End to end on real LASA data with the default settings (slow: a real fit)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sdsef import runtime
from sdsef.analysis.stability import check_convergence
from sdsef.cli import main
from sdsef.data import load_lasa
from sdsef.model.io import load

# The authors' implementation, ../shared/reference/lasa_reference.md (LASA units).
REFERENCE = {"Angle": {"rmse": 6.45, "dtwd": 2.00, "frechet": 4.72}}


@pytest.fixture(scope="module")
def angle(tmp_path_factory):
    """Angle fitted with the defaults through the CLI, and its evaluation report."""
    tmp = tmp_path_factory.mktemp("angle")
    model, report = tmp / "angle.sdsef", tmp / "angle.json"
    assert main(["fit", "lasa:Angle", "--out", str(model), "-q"]) == 0
    assert main(["evaluate", str(model), "--json", str(report)]) == 0
    return model, json.loads(report.read_text())


@pytest.mark.slow
def test_default_fit_beats_the_reference_and_converges_from_everywhere(angle):
    model, metrics = angle
    for key, limit in REFERENCE["Angle"].items():
        assert metrics[key] <= limit, f"{key} {metrics[key]:.3f} > reference {limit}"

    # The guarantee, numerically: 1000 random starts in a box 3x the data range.
    stability = check_convergence(load(model), load_lasa("Angle"), n_starts=1000, box_factor=3.0)
    assert stability.fraction_reached == 1.0, stability


@pytest.mark.slow
def test_trained_runtime_policy_survives_far_starts_and_pushes(angle):
    model, _ = angle
    policy = runtime.load(model)
    demos = load_lasa("Angle")
    lo, hi = demos.bounds()
    span, centre = hi - lo, 0.5 * (lo + hi)
    radius = 0.01 * span.max()
    rng = np.random.default_rng(0)

    # Starts anywhere in a box 10x the data range, and states pushed 10 data
    # ranges away in random directions after 100 steps of a demonstration.
    starts = centre + rng.uniform(-5.0, 5.0, (40, 2)) * span
    first = policy.rollout(demos.trajectories[0][0], dt=demos.dt, steps=100)
    angles = rng.uniform(0.0, 2.0 * np.pi, 20)
    pushed = first[-1] + 10.0 * np.linalg.norm(span) * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    x0 = np.concatenate([starts, pushed])

    # Explicit Euler at the data's time step brings every one of them in.
    path = policy.rollout(x0, dt=demos.dt, until_goal=radius, max_steps=20_000)
    assert np.all(np.linalg.norm(path[-1] - policy.goal, axis=1) <= radius)
    V = policy.potential(path.reshape(-1, 2)).reshape(path.shape[:2])
    assert np.all(V[-1] < V[0])
    # V decreases along the flow at every visited state (the theorem, checked
    # as a one-sided difference along f); single Euler steps may still raise it
    # where the far field turns quickly, which is why only the flow is checked.
    # The difference moves every state by the same 1e-7 of the data range. Far
    # out the flow runs almost along V's level sets (880 units away, V̇/‖f‖ is
    # ~3e-4 per unit), so there a displacement of 1e-6 of the range already
    # lets V's curvature outweigh its first-order decrease; a fixed fraction of
    # a time step moved the fastest states (1e4 units/s) by 1e-2 units.
    states = path[::25].reshape(-1, 2)
    states = states[np.linalg.norm(states - policy.goal, axis=1) > radius]
    f = policy.velocity(states)
    step = 1e-7 * span.max() / np.linalg.norm(f, axis=1, keepdims=True)
    assert np.all(policy.potential(states + step * f) < policy.potential(states))
