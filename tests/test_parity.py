"""One field, every implementation: JAX, the numpy runtime (exact and tabulated) and the C export agree.

The models iterate the registries: every potential of :data:`sdsef.core.potentials.REGISTRY`
on every chart, the identity (plain position fields) in 2-D, 3-D and 7-D (one and two inputs
per conditioner, tabulated, and three or four, exact, the halves unequal) and each pose chart of
:data:`sdsef.core.modelspec.POSE_CHARTS` on its 6-D field; every position model with and without
a learned speed; random weights of realistic size, saved to a file. Each position model is
evaluated by every path on the same points, and each path is compared with its reference:

=============  ============================================  =============
path           what it is                                    compared with
=============  ============================================  =============
exact          ``runtime.load(path, tables=False)``, batch   (reference)
exact-single   the same, one state at a time                 exact
tables         ``runtime.load(path)``, batch                 exact
tables-single  the same, one state at a time                 tables
c-exact        ``export_c`` of the exact runtime policy      exact
c-tables       ``export_c`` of the tabulated one             tables
jax-x64        ``io.load(path)`` cast to float64             exact
jax            ``io.load(path)`` as loaded (float32)         exact
=============  ============================================  =============

Three point sets: uniform in the demonstrations' bounding box ("inside"); outside
it but within one span of it ("around", the edge of the runtime's tables, which
cover one span around the box); and 1.5 to 6 spans outside it ("far", beyond the
tables). Velocities are compared by ‖a − b‖ / ‖b‖ per point, potentials by
|a − b| / |b|; float32 JAX by the largest error over the largest ‖b‖ (|b|) of the
set, since its rounding is relative to the field's scale there, not to each value.

The tolerances are 10 to 20 times the largest error measured over all these
models (``TOLERANCE``). Far out they are looser for every path, because the
field itself is ill-conditioned there, not because any path is less exact:
moving x by one ulp moves f(x) by up to ~1e-10 relative in these models (the
coupling layers multiply their features' oscillation, see
``test_runtime.test_perturbation_far_off_still_converges_with_decreasing_potential``),
so two float64 implementations that round differently differ by that much too,
and float32 (ulps 2^29 times larger) by ~1e-3 of the field's scale.

f(x*) is exactly zero and V(x*) exactly its minimum on every path: in a batch
on the runtime's batch paths, alone on the others. (Not JAX in a batch: the
batch row's ψ(x*) comes from other kernels than ``latent_goal``'s and may be an
ulp off, which with l2 is a unit latent speed.) One Euler and one RK4 step agree
between the runtime and C.

Each pose model's runtime (:class:`~sdsef.runtime.RuntimePosePolicy`, batch and one pose at a
time) computes the JAX pose policy's (v, ω) and V in float64 to 1e-9 relative, at poses
whose orientations lie within 150° of the goal's.

Each model is saved, loaded, exported and evaluated once (the module-scoped
fixture ``evaluated``); its two C libraries are compiled with
``cc -O2 -std=c99 -shared -fPIC`` and called through ctypes.
"""

from __future__ import annotations

import ctypes
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sdsef.runtime as rt
from helpers import CC, NO_CC, data_box, rel_err, saved
from sdsef.analysis.synthetic import random_policy
from sdsef.core import posechart
from sdsef.core.modelfile import read_model_file, write_model_file
from sdsef.core.modelspec import POSE_CHARTS
from sdsef.core.normalization import Normalizer
from sdsef.core.potentials import REGISTRY
from sdsef.export_c import export_c
from sdsef.model import io
from sdsef.model.policy import ModelConfig
from sdsef.model.pose import PosePolicy

IDENTITY = "identity"  # the chart of a plain position field: z = x
# Position fields: one and two conditioner inputs (tabulated), and 7-D: three or four (exact), halves unequal.
POSITION_DIMS = (2, 3, 7)
POSE_DIM = posechart.ORIENTATION.stop  # a pose chart's field: position and orientation, 6-D
# (chart, n, potential): every potential on every chart, the identity in each of POSITION_DIMS.
CASES = [(IDENTITY, n, potential.name) for n in POSITION_DIMS for potential in REGISTRY] + [
    (chart, POSE_DIM, potential.name) for chart in POSE_CHARTS for potential in REGISTRY
]
POTENTIALS = tuple(potential.name for potential in REGISTRY)
# (n, potential, learned speed): the position models, each with and without a learned speed.
MODELS = [(n, potential, speed) for chart, n, potential in CASES if chart == IDENTITY for speed in (True, False)]
POSE_MODELS = [(chart, potential) for chart, _, potential in CASES if chart != IDENTITY]
N_LAYERS, N_FEATURES = 4, 32  # weights N(0, 0.3²), see helpers.make_policy; deeper fields are stiffer far out
N_POINTS = 400  # per point set
N_SINGLE = 60  # of them, also evaluated one state at a time (and stepped)
STEP_FRACTION = 0.02  # the step dt · max‖f‖ over the set, as a fraction of the data box's diagonal

C_PATHS = ("c-exact", "c-tables")
FLOAT64_PATHS = ("exact", "exact-single", "tables", "tables-single", *C_PATHS, "jax-x64")
# path: (reference path, {point set: relative tolerance on f and on V}), see the module docstring; each about
# 10-20 times the largest error measured (in the comment: inside, around, far) over these models and five draws of
# the points (issue 14, on x86-64 with gcc -O2).
TOLERANCE = {
    "exact-single": ("exact", {"inside": 5e-13, "around": 2e-12, "far": 5e-10}),  # 5.2e-14 1.2e-13 3.8e-11
    "tables": ("exact", {"inside": 3e-11, "around": 5e-11, "far": 2e-9}),  # 3.0e-12 3.6e-12 1.4e-10
    "tables-single": ("tables", {"inside": 5e-13, "around": 1e-12, "far": 5e-10}),  # 4.7e-14 1.0e-13 3.8e-11
    "c-exact": ("exact", {"inside": 2e-12, "around": 5e-12, "far": 3e-9}),  # 1.1e-13 4.1e-13 2.2e-10
    "c-tables": ("tables", {"inside": 3e-12, "around": 2e-11, "far": 3e-9}),  # 2.6e-13 1.2e-12 2.2e-10
    "jax-x64": ("exact", {"inside": 2e-12, "around": 3e-12, "far": 1e-9}),  # 1.5e-13 2.3e-13 5.5e-11
    "jax": ("exact", {"inside": 2e-4, "around": 3e-4, "far": 5e-2}),  # 1.1e-5 2.0e-5 3.8e-3
}
# One Euler and one RK4 step, runtime vs C, on the displacement (see step_error).
STEP_TOLERANCE = {"inside": 5e-12, "around": 5e-12, "far": 2e-10}  # 4.4e-13 4.4e-13 1.0e-11


def model_id(model) -> str:
    n, potential, speed = model
    return f"{n}d-{potential}-{'speed' if speed else 'nospeed'}"


def c_name(model, path: str) -> str:
    """A C prefix of its own for each library (``m_2d_soft_l2_speed_exact``)."""
    return "m_" + f"{model_id(model)}_{path}".replace("-", "_")


class CLibrary:
    """An exported model compiled to a shared library, called through ctypes one state at a time."""

    def __init__(self, policy: rt.RuntimePolicy, folder: Path, name: str):
        export_c(policy, folder, name=name)
        lib_path = folder / f"lib{name}.so"
        cmd = [CC, "-O2", "-std=c99", "-shared", "-fPIC", f"-I{folder}", str(folder / f"{name}_model.c")]
        res = subprocess.run([*cmd, "-o", str(lib_path), "-lm"], capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        lib = ctypes.CDLL(str(lib_path))
        vec = np.ctypeslib.ndpointer(np.float64, ndim=1, flags="C_CONTIGUOUS")
        self._velocity, self._potential = lib[f"{name}_velocity"], lib[f"{name}_potential"]
        self._steps = {"euler": lib[f"{name}_step"], "rk4": lib[f"{name}_step_rk4"]}
        self._velocity.argtypes, self._velocity.restype = [vec, vec], ctypes.c_int
        self._potential.argtypes, self._potential.restype = [vec], ctypes.c_double
        for fn in self._steps.values():
            fn.argtypes, fn.restype = [vec, ctypes.c_double], ctypes.c_int

    def velocity(self, X: np.ndarray) -> np.ndarray:
        X = np.array(X, np.float64, order="C", ndmin=2)
        out = np.empty_like(X)
        for x, f in zip(X, out):
            assert self._velocity(x, f) == 0
        return out

    def potential(self, X: np.ndarray) -> np.ndarray:
        return np.array([self._potential(x) for x in np.array(X, np.float64, order="C", ndmin=2)])

    def step(self, X: np.ndarray, dt: float, method: str) -> np.ndarray:
        out = np.array(X, np.float64, order="C", ndmin=2)
        for y in out:
            assert self._steps[method](y, dt) == 0
        return out


SETS = ("inside", "around", "far")


@dataclass
class Evaluated:
    """One model, its point sets, and every path's f and V on them (and at the goal)."""

    n_dim: int
    potential: str
    goal: np.ndarray
    phi0: float  # V(x*), the minimum of V
    points: dict[str, np.ndarray]  # SETS and "goal" (the goal alone)
    span: float  # the data box's diagonal
    runtime: dict[str, rt.RuntimePolicy] = field(default_factory=dict)
    c: dict[str, CLibrary] = field(default_factory=dict)
    velocity: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # path -> point set -> [N, n]
    value: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)  # path -> point set -> [N]

    def record(self, path: str, velocity, potential, single: bool = False) -> None:
        """Evaluate ``path`` on every point set: in one batch of them all, or one state at a time."""
        if single:
            for k, X in self.points.items():
                self.velocity.setdefault(path, {})[k] = np.array([velocity(x) for x in X[:N_SINGLE]])
                self.value.setdefault(path, {})[k] = np.array([potential(x) for x in X[:N_SINGLE]])
            return
        X = np.concatenate(list(self.points.values()))
        cut = np.cumsum([len(P) for P in self.points.values()])[:-1]
        v, V = np.split(np.asarray(velocity(X), float), cut), np.split(np.asarray(potential(X), float), cut)
        self.velocity[path], self.value[path] = dict(zip(self.points, v)), dict(zip(self.points, V))


def point_sets(demos, count: int, seed: int) -> dict[str, np.ndarray]:
    """Points of the data box; outside it but within a span (the tables' edge); 1.5 to 6 spans outside."""
    lo, hi, span = data_box(demos)
    rng = np.random.default_rng(seed)

    def outside(margin_in, margin_out):
        X = rng.uniform(lo - margin_out * span, hi + margin_out * span, (20 * count, len(lo)))
        X = X[np.any((X < lo - margin_in * span) | (X > hi + margin_in * span), axis=1)][:count]
        assert len(X) == count
        return X

    return {"inside": rng.uniform(lo, hi, (count, len(lo))), "around": outside(0.0, 1.0), "far": outside(1.5, 6.0)}


def evaluate(model, folder: Path) -> Evaluated:
    """Save one random model, load it every way, compile its C, and evaluate every path on the same points."""
    n, potential, speed = model
    seed = 10 * n + 2 * POTENTIALS.index(potential) + speed
    path, demos = saved(
        folder, n, potential=potential, speed=speed, seed=seed, n_layers=N_LAYERS, n_features=N_FEATURES
    )
    exact, tables = rt.load(path, tables=False), rt.load(path)
    assert not exact.tables and tables.tables
    phi0 = exact.epsilon if potential == "soft-l2" else 0.0
    span = float(np.linalg.norm(data_box(demos)[2]))
    points = {**point_sets(demos, N_POINTS, seed), "goal": exact.goal[None]}
    ev = Evaluated(n, potential, exact.goal, phi0, points, span)
    ev.runtime = {"exact": exact, "tables": tables}
    for name, policy in ev.runtime.items():
        ev.record(name, policy.velocity, policy.potential)
        ev.record(f"{name}-single", policy.velocity, policy.potential, single=True)
        if CC is not None:
            ev.c[f"c-{name}"] = lib = CLibrary(policy, folder / name, c_name(model, name))
            ev.record(f"c-{name}", lib.velocity, lib.potential)
    jax_policy = io.load(path)
    for name, dtype in (("jax", jnp.float32), ("jax-x64", jnp.float64)):
        with jax.enable_x64(dtype == jnp.float64):
            cast = jax.tree.map(lambda a, dtype=dtype: jnp.asarray(a, dtype), jax_policy)
            # One call for f and V (one forward sweep), one shape per precision: eager JAX compiles per shape.
            both = cast.velocity_and_potential(jnp.asarray(np.concatenate(list(points.values())), dtype))
            ev.record(name, lambda X, both=both: both[0], lambda X, both=both: both[1])
            # The goal alone: only there is JAX's f(x*) exactly zero. In a batch its row's ψ(x*) comes
            # from other kernels than latent_goal's and may be an ulp off (then, with l2, a unit latent speed).
            v, V = cast.velocity_and_potential(jnp.asarray(exact.goal, dtype))
            ev.velocity[name]["goal"], ev.value[name]["goal"] = np.asarray(v, float)[None], np.asarray(V, float)[None]
    return ev


@pytest.fixture(scope="module", params=MODELS, ids=model_id)
def evaluated(request, tmp_path_factory) -> Evaluated:
    return evaluate(request.param, tmp_path_factory.mktemp(model_id(request.param)))


def needs(path: str) -> None:
    if path in C_PATHS and CC is None:
        pytest.skip(NO_CC)


def errors(ev: Evaluated, path: str, ref: str) -> dict[str, tuple[float, float]]:
    """Per point set: the largest relative error of f and of V of ``path`` against ``ref``."""
    out = {}
    for k in SETS:
        v, V = ev.velocity[path][k], ev.value[path][k]
        v_ref, V_ref = ev.velocity[ref][k][: len(v)], ev.value[ref][k][: len(v)]
        if path == "jax":  # float32: relative to the field's scale on the set
            err_v = np.linalg.norm(v - v_ref, axis=1).max() / np.linalg.norm(v_ref, axis=1).max()
            err_V = np.abs(V - V_ref).max() / np.abs(V_ref).max()
        else:
            err_v, err_V = rel_err(v, v_ref).max(), (np.abs(V - V_ref) / np.abs(V_ref)).max()
        out[k] = float(err_v), float(err_V)
    return out


def step_error(got: np.ndarray, want: np.ndarray, span: float) -> np.ndarray:
    """‖got − want‖ of two steps' displacements over ‖want‖, or over a thousandth of the box's diagonal for states
    that barely move: both round x + Δ to the float64 grid of x, which no displacement can resolve below an ulp."""
    return np.linalg.norm(got - want, axis=1) / np.maximum(np.linalg.norm(want, axis=1), 1e-3 * span)


def step_dt(ev: Evaluated, points: str) -> float:
    """A dt whose steps move at most ``STEP_FRACTION`` of the data box's diagonal on the set."""
    return STEP_FRACTION * ev.span / float(np.linalg.norm(ev.velocity["exact"][points], axis=1).max())


@pytest.mark.parametrize("path", list(TOLERANCE))
def test_every_path_computes_the_same_field(evaluated, path):
    needs(path)
    ref, tolerance = TOLERANCE[path]
    for points, (err_v, err_V) in errors(evaluated, path, ref).items():
        tol = tolerance[points]
        assert err_v <= tol, f"{path} vs {ref}, {points}: velocity relative error {err_v:.3g} > {tol:g}"
        assert err_V <= tol, f"{path} vs {ref}, {points}: potential relative error {err_V:.3g} > {tol:g}"


def test_the_field_is_not_trivial(evaluated):
    # The flow bends the paths: not the identity flow's straight lines towards the goal.
    for k in SETS:
        v, d = evaluated.velocity["exact"][k], evaluated.goal - evaluated.points[k]
        cos = np.einsum("bi,bi->b", v, d) / (np.linalg.norm(v, axis=1) * np.linalg.norm(d, axis=1))
        assert cos.min() < 0.99, k


@pytest.mark.parametrize("path", [*FLOAT64_PATHS, "jax"])
def test_the_goal_is_an_exact_zero_of_f_and_the_minimum_of_v(evaluated, path):
    # In a batch with the other points (the runtime's batch paths), or alone (single-state paths, C, JAX).
    needs(path)
    ev = evaluated
    phi0 = float(np.float32(ev.phi0)) if path == "jax" else ev.phi0
    assert np.array_equal(ev.velocity[path]["goal"], np.zeros((1, ev.n_dim)))
    assert ev.value[path]["goal"][0] == phi0
    for k in SETS:
        assert np.all(ev.value[path][k] > phi0), k


@pytest.mark.parametrize("method", ["euler", "rk4"])
@pytest.mark.parametrize("path", C_PATHS)
def test_one_step_agrees_between_runtime_and_c(evaluated, path, method):
    needs(path)
    policy, lib = evaluated.runtime[path.removeprefix("c-")], evaluated.c[path]
    for k in SETS:
        X, dt = evaluated.points[k][:N_SINGLE], step_dt(evaluated, k)
        want, got = policy.step(X, dt, method) - X, lib.step(X, dt, method) - X
        err, tol = step_error(got, want, evaluated.span).max(), STEP_TOLERANCE[k]
        assert err <= tol, f"{method} step, {k}: relative error {err:.3g} > {tol:g}"


# -- pose charts: the runtime's pose policy against JAX's, in float64 ---------------------------

N_POSES = 48  # per pose model, in one batch; the first N_SINGLE_POSES also one at a time
N_SINGLE_POSES = 8
POSE_TOLERANCE = 1e-9  # relative, per pose, on v, ω and V


def pose_id(model) -> str:
    return "-".join(model)


def saved_pose(folder: Path, chart: str, potential: str, seed: int) -> Path:
    """A random pose model on ``chart``: a 6-D field with a non-trivial normalisation, goal (p*, 0) and q*."""
    rng = np.random.default_rng(seed)
    goal = np.concatenate([rng.uniform(-1.0, 1.0, 3), np.zeros(3)])
    scale = np.concatenate([1.0 / rng.uniform(0.5, 2.0, 3), np.full(3, 1.0 / rng.uniform(0.5, 2.0))])
    normalizer = Normalizer(scale=scale, offset=rng.uniform(-0.2, 0.2, 6) - goal * scale)
    config = ModelConfig(n_layers=N_LAYERS, n_features=N_FEATURES, potential=potential)
    policy = random_policy(POSE_DIM, config, normalizer=normalizer, goal=goal, seed=seed)
    q = rng.normal(size=4)
    path = folder / "pose.sdsef"
    io.save(PosePolicy.from_policy(policy, q / np.linalg.norm(q)), path)
    header, arrays = read_model_file(path)  # the file names the chart; both sides read it from there
    write_model_file(path, {**header, "pose": {**header["pose"], "chart": chart}}, arrays)
    return path


def poses_near(goal_q: np.ndarray, goal_p: np.ndarray, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Positions within ±1.5 of the goal's, orientations (w, x, y, z) within 150° of the goal's."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(count, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    half = np.radians(rng.uniform(5.0, 150.0, count)) / 2
    d = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], axis=1)
    w0, v0, w1, v1 = goal_q[0], goal_q[1:], d[:, 0], d[:, 1:]
    q = np.concatenate([(w1 * w0 - v1 @ v0)[:, None], w1[:, None] * v0 + w0 * v1 + np.cross(v1, v0)], axis=1)
    return goal_p + rng.uniform(-1.5, 1.5, (count, 3)), q


@pytest.mark.parametrize("model", POSE_MODELS, ids=pose_id)
def test_the_runtime_computes_the_jax_pose_field_in_float64(model, tmp_path):
    chart, potential = model
    path = saved_pose(tmp_path, chart, potential, seed=POTENTIALS.index(potential))
    runtime = rt.load_pose(path)
    p, q = poses_near(np.asarray(runtime.goal_quaternion), np.asarray(runtime.goal_position), N_POSES, seed=3)
    single = [runtime.pose_velocity(p[k], q[k]) for k in range(N_SINGLE_POSES)]
    got = {
        "batch": (*runtime.pose_velocity(p, q), runtime.potential(p, q)),
        "single": (
            np.array([v for v, _ in single]),
            np.array([w for _, w in single]),
            np.array([runtime.potential(p[k], q[k]) for k in range(N_SINGLE_POSES)]),
        ),
    }
    with jax.enable_x64(True):
        pose = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), io.load_pose(path))
        assert pose.policy.n_dim == POSE_DIM
        want = [np.asarray(a, float) for a in (*pose.pose_velocity(p, q), pose.potential(p, q))]
    for how, (v, w, V) in got.items():
        n = len(v)
        err = {
            "v": rel_err(v, want[0][:n]).max(),
            "omega": rel_err(w, want[1][:n]).max(),
            "V": (np.abs(V - want[2][:n]) / np.abs(want[2][:n])).max(),
        }
        for what, e in err.items():
            assert e <= POSE_TOLERANCE, f"{chart}, {potential}, {how}: {what} relative error {e:.3g}"
