"""A numerical certificate of a learned policy: does it keep the promise of the theory?

For any parameters, ẋ = f(x) = −α(x) J_ψ(x)⁻¹ ∇Φ(ψ(x) − ψ(x*)) has x* as its
globally asymptotically stable equilibrium with Lyapunov function
V = Φ(ψ(x) − ψ(x*)) (Rana et al. 2020, Thm. 1). A stored model can still break
it: a damaged or tampered weight, a flow so extreme that float32 cannot follow
it, an integrator that jumps across a stiff field. :func:`certify` checks, on
one model and the box of its training data (stored in the model file):

``equilibrium``
    f(x*) = 0 exactly (the implementation sends x* to ψ(x*) to the bit) and finite.
``convergence``
    Euler rollouts from ``n_starts`` uniform starts in the data box grown 3×
    about its centre all come within the goal radius (1 % of the largest data
    range) in at most 20 × the longest demo's length of steps (capped, see the budget below), and each ends
    with V below its start's. A step is
    x + h f(x) with h = min(dt, 5 % of the range / ‖f(x)‖): plain Euler at the
    data's dt wherever the field moves less than 5 % of the data range per step
    (all of the data region: demonstrations move ~0.4 % per step), the speed
    clamped where it is faster. A positive rescaling of f keeps V a Lyapunov
    function, as the runtime's ``with_max_speed`` does.
``lyapunov``
    What the theorem guarantees, along every rollout of both samples (3× and
    10×): V̇ = ∇V·f < 0 (forward-mode autodiff of V, independent of the closed
    form −α‖∇Φ‖²) at every start and every 8th visited state, f and V finite.
    Single Euler steps *may* raise V where the field is stiff (a finite step
    is not the ODE); their share and worst relative rise are reported, not
    failed on.
``far_field`` (advisory)
    ``convergence`` for ``n_far`` starts in the box grown 10×. Trained models
    are stiff that far out (local speeds ~1e3 data units/s, see docs/design/far-field.md):
    explicit Euler at a practical step cannot always follow them, and a start
    may circle without arriving. That is reported as a warning; V̇ < 0 along
    its path is still required (part of ``lyapunov``).
``jacobian``
    At ``n_jacobian`` uniform points of the data box: det J_ψ > 0 (sign of the
    float64 determinant of the dense float32 Jacobian) and
    cond₂(J_ψ) ≤ ``COND_BOUND`` = 1e4. Above it the float32 inverse-JVP loses
    more than cond·ε₃₂ ≈ 1e-3 of relative accuracy.
``speed_near_goal``
    At radii ρ = 1e-2, 1e-3, 1e-4 (normalised units, data span 1) in 64 random
    directions d: f matches its linearisation at x*,
    f_lin = −α(x*) J⁻¹ ∇Φ(ρ J d) with J = J_ψ(x*), within 5 % at ρ = 1e-4
    (at 1e-3 the deviation still measures how much ψ bends — 8 % on a
    synthetic 3-D fit — rather than the potential's law), and the speed scales with ρ as f_lin's does (log-slope within 0.1 between
    1e-3 and 1e-4): constant for ``l2`` (unit latent speed: the speed at the
    goal does not vanish), ∝ ρ for ``quadratic``, ∝ ρ/√(ρ²‖Jd‖² + ε²) for
    ``soft-l2``.
``precision``
    float32 velocities (how sdsef computes) against float64 at 256 points of
    the data box and 256 of the 3× box: largest relative error ≤ 1e-3. Large
    weights break float32 (docs/guide/certificate.md, "Numerical limits (float32)").
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from sdsef.analysis.stability import VDOT_EVERY, MonitoredRollouts, goal_radius_for, monitored_rollouts, random_starts
from sdsef.core.errors import ConfigError
from sdsef.core.region import MAX_STARTS, DataRegion
from sdsef.model.policy import Policy
from sdsef.model.rollouts import MAX_ROLLOUT_STATES, MAX_ROLLOUT_WORK, check_rollout_cost

__all__ = [
    "COND_BOUND",
    "MAX_HORIZON_STEPS",
    "MAX_STARTS",
    "Budget",
    "Certificate",
    "Check",
    "DataRegion",
    "certify",
    "field_checks",
    "float32_error",
    "lyapunov_check",
    "rollout_budget",
]

COND_BOUND = 1e4
PRECISION_BOUND = 1e-3
LINEARISATION_TOL = 0.05
SLOPE_TOL = 0.1
RADII = (1e-2, 1e-3, 1e-4)
MAX_STEP_FRACTION = 0.05
HORIZON_FACTOR = 20
#: The most steps one start runs: 20 × 30,000, the horizon of a 30 s recording at 1 kHz (the longest
#: real demonstrations sdsef is used on), so that one keeps its 20× horizon. A file may record demos
#: up to :data:`sdsef.core.modelspec.MAX_RECORDED_SAMPLES` long; its check integrates no further than this.
MAX_HORIZON_STEPS = 20 * 30_000


@dataclass(frozen=True)
class Budget:
    """What a certificate's rollouts may spend, fixed before any of it is spent (:func:`rollout_budget`).

    ``max_steps`` = (starts + far) × max_steps_per_start, the states the rollouts may visit at
    most; ``work`` = max_steps × step_cost (numbers of the model read per state).
    """

    starts: int
    far: int
    max_steps_per_start: int
    dt: float
    max_steps: int
    step_cost: int
    work: int

    def line(self) -> str:
        return (
            f"  budget: {self.starts} + {self.far} starts x at most {self.max_steps_per_start} steps of dt "
            f"{self.dt:g} s ({self.max_steps:.3g} steps, {self.work:.2g} of the {MAX_ROLLOUT_WORK:.0e} work allowed)"
        )


def rollout_budget(policy: Policy, region: DataRegion, n_starts: int, n_far: int, where: str = "policy") -> Budget:
    """The :class:`Budget` of :func:`certify`'s rollouts; one-line ConfigError beyond the caps of the module docstring.

    ``where`` (the model file) starts the message. The horizon comes from ``region.max_length``,
    already within :data:`sdsef.core.modelspec.MAX_RECORDED_SAMPLES` for a region read from a file.
    """
    for name, n, lo in (("starts", n_starts, 1), ("far starts", n_far, 0)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not lo <= n <= MAX_STARTS:
            raise ConfigError(f"{where}: the number of {name} must be a whole number in {lo}..{MAX_STARTS}, got {n!r}")
    horizon = max(1, min(HORIZON_FACTOR * int(region.max_length), MAX_HORIZON_STEPS))
    states = (int(n_starts) + int(n_far)) * horizon
    cost = policy.n_numbers  # a walk over every leaf of the policy: once
    fit = min(MAX_ROLLOUT_STATES // horizon, MAX_ROLLOUT_WORK // (horizon * cost))
    advice = f"ask for fewer starts (at most {fit:,} in all fit)"
    work = check_rollout_cost(policy, states, f"{where}: checking {n_starts} + {n_far} starts", advice)
    return Budget(int(n_starts), int(n_far), horizon, float(region.dt), states, cost, work)


@dataclass(frozen=True)
class Check:
    """One line of the certificate: what was measured, against which bound."""

    name: str
    passed: bool
    summary: str
    advisory: bool = False  # reported as a warning, never fails the certificate
    values: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Certificate:
    checks: tuple[Check, ...]
    seconds: float
    budget: Budget | None = None  # what the rollouts were allowed to spend (:func:`rollout_budget`)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks if not c.advisory)

    @property
    def failed(self) -> list[str]:
        return [c.name for c in self.checks if not c.passed and not c.advisory]

    @property
    def warnings(self) -> list[str]:
        return [c.name for c in self.checks if not c.passed and c.advisory]

    def verdict(self) -> str:
        """One line: PASSED / FAILED and what failed or warned."""
        head = "PASSED" if self.passed else "FAILED: " + ", ".join(self.failed)
        if self.warnings:
            head += " (warning: " + ", ".join(self.warnings) + ")"
        return f"{head} [{self.seconds:.1f} s]"

    def lines(self) -> list[str]:
        tag = lambda c: "ok  " if c.passed else ("warn" if c.advisory else "FAIL")
        lines = [f"  {tag(c)}  {c.name:<16} {c.summary}" for c in self.checks]
        return lines + ([self.budget.line()] if self.budget is not None else [])

    def to_json(self) -> dict:
        return {
            "passed": self.passed,
            "failed": self.failed,
            "warnings": self.warnings,
            "seconds": self.seconds,
            "checks": [asdict(c) for c in self.checks],
            "budget": asdict(self.budget) if self.budget is not None else None,
        }


# -- the checks -------------------------------------------------------------


def _equilibrium(policy: Policy) -> Check:
    v = np.asarray(jax.jit(lambda p: p(p.goal))(policy), np.float64)
    norm = float(np.linalg.norm(v))
    ok = bool(np.all(np.isfinite(v)) and norm == 0.0)
    return Check("equilibrium", ok, f"|f(x*)| = {norm:.3g} (must be 0)", values={"norm": norm})


def _rollout_checks(policy: Policy, region: DataRegion, budget: Budget, seed: int) -> list[Check]:
    radius = goal_radius_for(region.lo, region.hi)
    max_step = MAX_STEP_FRACTION * float(np.max(region.hi - region.lo))
    max_steps, n_starts, n_far = budget.max_steps_per_start, budget.starts, budget.far
    runs = {}
    for name, box, n in (("3x", 3.0, n_starts), ("10x", 10.0, n_far)):
        if n > 0:
            starts = random_starts(region.lo, region.hi, n, box, seed)
            runs[name] = monitored_rollouts(policy, starts, region.dt, max_steps, radius, max_step)

    def arrival(run, label):
        moved = run.steps > 0
        no_drop = int(np.sum(~(run.v_end[moved] < run.v_start[moved])))
        ok = bool(run.reached.all() and not run.nonfinite.any() and no_drop == 0)
        distance = np.max(np.linalg.norm(run.final - np.asarray(policy.goal), axis=-1))
        text = (
            f"{run.reached.mean():.2%} of {len(run.reached)} starts in the {label} box reached the goal "
            f"(radius {radius:.3g}) within {max_steps} steps (max final distance {distance:.3g}); "
            f"{no_drop} rollouts did not end below their start's V"
        )
        if run.nonfinite.any():
            text += f"; {int(run.nonfinite.sum())} met a non-finite field"
        values = {
            "n_starts": len(run.reached),
            "fraction_reached": float(run.reached.mean()),
            "max_final_distance": float(distance),
            "rollouts_without_decrease": no_drop,
            "n_nonfinite": int(run.nonfinite.sum()),
            "max_steps_taken": int(run.steps.max()),
        }
        return ok, text, values

    checks = []
    if "3x" in runs:
        ok, text, values = arrival(runs["3x"], "3x")
        checks.append(Check("convergence", ok, text, values=values))
    checks.append(lyapunov_check(list(runs.values())))
    if "10x" in runs:
        ok, text, values = arrival(runs["10x"], "10x")
        checks.append(Check("far_field", ok, text, advisory=True, values=values))
    return checks


def lyapunov_check(all_runs: list[MonitoredRollouts]) -> Check:
    """``lyapunov``: the continuous-time guarantee along every path of ``all_runs``, far ones included."""
    vdot = max(float(np.max(r.worst_vdot)) for r in all_runs)
    nonfinite = sum(int(r.nonfinite.sum()) for r in all_runs)
    steps = sum(int(r.steps.sum()) for r in all_runs)
    rises = sum(int(r.v_rises.sum()) for r in all_runs)
    worst_rise = max(float(np.max(r.worst_rise)) for r in all_runs)
    ok = bool(vdot < 0 and nonfinite == 0)
    text = (
        f"max dV/dt = {vdot:.3g} at the starts and every {VDOT_EVERY}th state of every path (must be < 0); "
        f"single Euler steps raised V at {rises / max(steps, 1):.2%} of {steps} steps "
        f"(worst +{max(worst_rise, 0.0):.2%}; a finite step is not the ODE)"
    )
    if nonfinite:
        # dV/dt is then undefined; the maximum above only covers the finite values
        text = f"{nonfinite} rollouts met a non-finite f or V (dV/dt undefined there); " + text
    values = {
        "max_vdot": vdot,
        "n_nonfinite": nonfinite,
        "euler_steps": steps,
        "euler_steps_raising_v": rises,
        "worst_relative_rise": worst_rise,
    }
    return Check("lyapunov", ok, text, values=values)


@jax.jit
def _jacobians(policy: Policy, x_n):
    return policy.flow.jacobian(x_n)


#: The most feature values in flight while the field checks evaluate a batch of points: points ×
#: n tangents × m (Jacobians), points × Σ_k m_k (velocities, which keep every layer's features for
#: the inverse JVP). At once, 1,000 Jacobians of an n = 64, K = 64, m = 4096 model asked XLA for
#: 3.1 GB, its 512 float32 velocities for 574 MB; a default model's points all fit in one chunk.
MAX_CHUNK_FEATURES = 1 << 22


def _in_chunks(fn, policy: Policy, x, per_point: int) -> np.ndarray:
    """``fn(policy, x)`` (float64) over the rows of ``x``, at most ``MAX_CHUNK_FEATURES / per_point`` at
    a time (the last chunk padded with copies, so that one compilation serves every chunk)."""
    x = jnp.asarray(x)
    chunk = max(1, min(len(x), MAX_CHUNK_FEATURES // max(per_point, 1)))
    padded = jnp.concatenate([x, jnp.repeat(x[-1:], -len(x) % chunk, axis=0)])
    parts = [np.asarray(fn(policy, padded[i : i + chunk]), np.float64) for i in range(0, len(padded), chunk)]
    return np.concatenate(parts)[: len(x)]


def _widths(policy: Policy) -> list[int]:
    return [int(layer.features.phases.shape[0]) for layer in policy.flow.layers]


def _dense_jacobians(policy: Policy, x_n) -> np.ndarray:
    """J_ψ ``[P, n, n]`` (float64) at normalised points ``x_n`` ``[P, n]``, in chunks (:data:`MAX_CHUNK_FEATURES`)."""
    return _in_chunks(_jacobians, policy, x_n, policy.n_dim * max(_widths(policy)))


def _jacobian(policy: Policy, region: DataRegion, n: int, seed: int) -> Check:
    x = random_starts(region.lo, region.hi, n, 1.0, seed + 1)
    J = _dense_jacobians(policy, policy.normalize(jnp.asarray(x, policy.goal.dtype)))
    if not np.all(np.isfinite(J)):
        return Check("jacobian", False, "J_psi is not finite on the data box", values={"finite": False})
    sign, _ = np.linalg.slogdet(J)
    cond = np.linalg.cond(J)
    det_min = float(np.min(np.linalg.det(J)))
    ok = bool(np.all(sign > 0) and np.all(np.isfinite(cond)) and np.max(cond) <= COND_BOUND)
    text = (
        f"on {n} data-box points: min det J = {det_min:.3g} (> 0), max cond J = {np.max(cond):.3g} (<= {COND_BOUND:g})"
    )
    return Check(
        "jacobian", ok, text, values={"min_det": det_min, "max_cond": float(np.max(cond)), "bound": COND_BOUND}
    )


def _speed_near_goal(policy: Policy, seed: int) -> Check:
    from sdsef.core.potentials import potential_gradient

    n = policy.n_dim
    d = np.random.default_rng(seed + 2).standard_normal((64, n))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    goal_n = jnp.asarray(policy.goal_normalized)
    J = _jacobians(policy, goal_n[None])[0]
    alpha = policy.speed_factor * (policy.speed(goal_n)[0] if policy.speed is not None else 1.0)

    @jax.jit
    def observed_and_linear(policy, rho):
        dirs = jnp.asarray(d, goal_n.dtype)
        v = policy.velocity_normalized(goal_n + rho * dirs)
        lin = (
            -alpha
            * jnp.linalg.solve(
                J, potential_gradient(policy.potential_name, rho * dirs @ J.T, policy.epsilon)[..., None]
            )[..., 0]
        )
        return v, lin

    speeds, lin_speeds, errors = [], [], []
    for rho in RADII:
        v, lin = (np.asarray(a, np.float64) for a in observed_and_linear(policy, rho))
        speeds.append(float(np.mean(np.linalg.norm(v, axis=-1))))
        lin_speeds.append(float(np.mean(np.linalg.norm(lin, axis=-1))))
        errors.append(float(np.max(np.linalg.norm(v - lin, axis=-1) / np.linalg.norm(lin, axis=-1))))
    slope = lambda s: float(np.log(s[2] / s[1]) / np.log(RADII[2] / RADII[1]))
    obs, lin = slope(speeds), slope(lin_speeds)
    ok = bool(np.all(np.isfinite(speeds)) and errors[2] <= LINEARISATION_TOL and abs(obs - lin) <= SLOPE_TOL)
    text = (
        f"{policy.potential_name}: mean speed (normalised) {', '.join(f'{s:.3g}' for s in speeds)} at radii "
        f"{', '.join(f'{r:g}' for r in RADII)}; speed ~ radius^{obs:.2f} (linearisation: ^{lin:.2f}); "
        f"max deviation from the linearisation {errors[2]:.2%} at {RADII[2]:g} (<= {LINEARISATION_TOL:.0%}; "
        f"{errors[1]:.2%} at {RADII[1]:g})"
    )
    return Check(
        "speed_near_goal",
        ok,
        text,
        values={"radii": list(RADII), "speeds": speeds, "slope": obs, "expected_slope": lin, "deviation": errors},
    )


def float32_error(policy: Policy, points) -> float:
    """Largest relative error of the float32 velocity at ``points`` against float64.

    The float64 reference is the same code run with JAX's 64-bit mode (exact
    sin/cos instead of the fast float32 ones); errors are relative to the
    float64 speed, floored at 1e-6 of its median so that a near-zero velocity
    does not dominate.
    """
    points = np.asarray(points, np.float64)
    features = sum(_widths(policy))  # evaluated in chunks (MAX_CHUNK_FEATURES), each row on its own
    v32 = _in_chunks(_velocity, policy, jnp.asarray(points, jnp.float32), features)
    with jax.enable_x64(True):
        p64 = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), policy)
        v64 = _in_chunks(_velocity, p64, jnp.asarray(points, jnp.float64), 2 * features)
    speed = np.linalg.norm(v64, axis=-1)
    floor = 1e-6 * np.median(speed) if np.all(np.isfinite(speed)) else 0.0
    rel = np.linalg.norm(v32 - v64, axis=-1) / np.maximum(speed, max(floor, 1e-300))
    return float(np.max(rel)) if np.all(np.isfinite(rel)) else float("inf")


_velocity = jax.jit(lambda policy, x: policy(x))


def _precision(policy: Policy, region: DataRegion, seed: int) -> Check:
    points = np.concatenate(
        [
            random_starts(region.lo, region.hi, 256, 1.0, seed + 3),
            random_starts(region.lo, region.hi, 256, 3.0, seed + 4),
        ]
    )
    err = float32_error(policy, points)
    ok = err <= PRECISION_BOUND
    text = f"float32 vs float64 velocity: max relative error {err:.3g} (<= {PRECISION_BOUND:g})"
    return Check("precision", ok, text, values={"max_relative_error": err, "bound": PRECISION_BOUND})


def certify(
    policy: Policy,
    region: DataRegion,
    n_starts: int = 10_000,
    n_far: int = 1000,
    n_jacobian: int = 1000,
    seed: int = 0,
    where: str = "policy",
) -> Certificate:
    """Run every check of the module docstring on ``policy``; a failed check is a line of the certificate.

    What is asked for is checked against the budget first (:func:`rollout_budget`): beyond it,
    a one-line ConfigError (naming ``where``, the model file) before anything runs.

    Args:
        region: the training data's box, time step and longest demo.
        n_starts: starts in the 3× box; n_far: starts in the 10× box.
    """
    budget = rollout_budget(policy, region, n_starts, n_far, where)
    start = time.perf_counter()
    checks = [_equilibrium(policy)]
    checks += _rollout_checks(policy, region, budget, seed)
    checks += field_checks(policy, region, n_jacobian, seed)
    return Certificate(checks=tuple(checks), seconds=time.perf_counter() - start, budget=budget)


def field_checks(policy: Policy, region: DataRegion, n_jacobian: int = 1000, seed: int = 0) -> list[Check]:
    """The checks of the field itself, no rollouts: ``jacobian``, ``speed_near_goal``, ``precision``."""
    return [
        _jacobian(policy, region, n_jacobian, seed),
        _speed_near_goal(policy, seed),
        _precision(policy, region, seed),
    ]
