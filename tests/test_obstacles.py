"""Obstacle avoidance (sdsef.runtime.obstacles, sdsef.runtime.avoidance, sdsef.export_c.obstacles).

Properties over random obstacles (spheres, ellipsoids and rounded boxes of random size, rotation
and velocity in 2-D, 3-D and 7-D) around policies with random weights: Γ = 1 on each boundary
(points built from each shape's definition, not from Γ), Γ homogeneous of degree 1, ∇Γ its
gradient; the modulated velocity's normal component (relative to the obstacle) vanishes on the
boundary where the field approaches and is ≥ 0 elsewhere on it; on one obstacle's boundary the
others do not count; ‖ẋ − f‖ ≤ Σ of the O(1/Γ) bound, so M → I far away; f(x*) = 0 stays exact;
no state of a rollout (Euler or RK4, coarse steps) is inside an obstacle, moving ones included;
the C functions agree with numpy and refuse what numpy refuses.
"""

from __future__ import annotations

import ctypes
import re
import subprocess

import numpy as np
import pytest

import sdsef.runtime as rt
from helpers import CC, NO_CC, data_box, saved
from sdsef.core.errors import ConfigError
from sdsef.export_c import export_c
from sdsef.export_c.obstacles import MAX_OBSTACLES, c_obstacles, obstacle_struct
from sdsef.runtime import Ellipsoid, RoundedBox, Sphere
from sdsef.runtime.avoidance import ObstacleSet, avoiding_steps
from sdsef.sim.obstacle_placement import obstacles_on_path

DIMS = (2, 3, 7)


def rotation(rng, n: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((n, n)))
    return q * np.sign(np.diag(r))


def random_obstacle(rng, n: int, center, scale: float, kind: str | None = None, moving: bool = False):
    kind = kind or rng.choice(["sphere", "ellipsoid", "box"])
    velocity = rng.normal(0.0, scale, n) if moving else None
    if kind == "sphere":
        return Sphere(center, scale * rng.uniform(0.5, 1.5), velocity)
    if kind == "ellipsoid":
        return Ellipsoid(center, scale * rng.uniform(0.3, 1.5, n), rotation(rng, n), velocity)
    h = scale * rng.uniform(0.3, 1.5, n)
    return RoundedBox(center, h, rng.uniform(0.05, 1.0) * h.min(), rotation(rng, n), velocity)


def boundary_points(ob, rng, count: int) -> np.ndarray:
    """Points of ∂O from each shape's definition (not through Γ)."""
    n = ob.n_dim
    u = rng.standard_normal((count, n))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if isinstance(ob, Sphere):
        return ob.center + ob.radius * u
    if isinstance(ob, Ellipsoid):
        return ob.center + (ob.axes * u) @ ob.rotation.T
    core = ob.core
    y = rng.uniform(-2.0, 2.0, (4 * count, n)) * ob.half_extents
    q = np.clip(y, -core, core)
    d = y - q
    norm = np.linalg.norm(d, axis=1)
    keep = norm > 1e-3 * ob.rounding
    local = q[keep] + ob.rounding * d[keep] / norm[keep, None]
    return (ob.center + local @ ob.rotation.T)[:count]


@pytest.fixture(scope="module", params=DIMS)
def model(request, tmp_path_factory):
    """A saved policy of random weights (tests/helpers.py), loaded with the runtime, and its demos."""
    n = request.param
    path, demos = saved(tmp_path_factory.mktemp(f"obs{n}"), n, seed=40 + n)
    return rt.load(path), demos


def obstacles_near(policy, demos, rng, count: int, moving: bool = False) -> list:
    """``count`` random obstacles in the data box, none containing the goal, none within reach of another."""
    lo, hi, span = data_box(demos)
    scale = 0.08 * float(np.linalg.norm(span))
    out: list = []
    for _ in range(100_000):  # rejection sampling, bounded: a test must fail, never hang
        ob = random_obstacle(rng, len(lo), rng.uniform(lo, hi), scale, moving=moving)
        far = all(np.linalg.norm(ob.center - o.center) > bounding_radius(ob) + bounding_radius(o) for o in out)
        if far and ob.gamma(policy.goal) > 1.05:
            out.append(ob)
            if len(out) == count:
                return out
    raise AssertionError(f"no {count} disjoint obstacles found in the {len(lo)}-D data box")


def bounding_radius(ob) -> float:
    """The radius of a ball about the centre that holds the obstacle: disjoint balls, disjoint obstacles."""
    if isinstance(ob, Sphere):
        return ob.radius
    if isinstance(ob, Ellipsoid):
        return float(ob.axes.max())
    return float(np.linalg.norm(ob.half_extents))


# -- the shapes ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", DIMS)
@pytest.mark.parametrize("kind", ["sphere", "ellipsoid", "box"])
def test_gamma_is_one_on_the_boundary_and_grows_linearly_along_rays(n, kind):
    rng = np.random.default_rng(n)
    for _ in range(5):
        ob = random_obstacle(rng, n, rng.normal(0, 3, n), rng.uniform(0.5, 3), kind)
        B = boundary_points(ob, rng, 300)
        assert np.abs(ob.gamma(B) - 1.0).max() < 1e-12
        s = rng.uniform(0.2, 3.0, (len(B), 1))
        X = ob.center + s * (B - ob.center)  # on the ray through a boundary point: Γ = s
        assert np.allclose(ob.gamma(X), s[:, 0], rtol=1e-12)
        clear = np.abs(s[:, 0] - 1.0) > 1e-9
        assert np.array_equal(ob.contains(X)[clear], s[clear, 0] <= 1.0)
        assert ob.contains(X).any() and not ob.contains(X).all()


@pytest.mark.parametrize("n", DIMS)
@pytest.mark.parametrize("kind", ["sphere", "ellipsoid", "box"])
def test_normal_is_the_gradient_of_gamma(n, kind):
    rng = np.random.default_rng(10 + n)
    ob = random_obstacle(rng, n, rng.normal(0, 3, n), 2.0, kind)
    X = ob.center + rng.normal(0.0, 4.0, (100, n))
    eps = 1e-6
    fd = np.stack([(ob.gamma(X + eps * e) - ob.gamma(X - eps * e)) / (2 * eps) for e in np.eye(n)], axis=1)
    N = ob.normal(X)
    assert np.abs(N - fd).max() < 1e-6 * np.abs(N).max()
    assert np.allclose(np.einsum("bi,bi->b", N, X - ob.center), ob.gamma(X), rtol=1e-12)  # Euler's identity


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Sphere([0.0, 0.0], -1.0), "radius must be a finite number > 0"),
        (lambda: Sphere([0.0, np.nan], 1.0), "center must be finite"),
        (lambda: Ellipsoid([0.0, 0.0], [1.0, 0.0]), "axes must be > 0"),
        (lambda: Ellipsoid([0.0, 0.0], [1.0, 2.0], [[1.0, 0.1], [0.0, 1.0]]), "rotation must be orthogonal"),
        (lambda: Ellipsoid([0.0, 0.0], [1.0, 2.0], np.eye(3)), "rotation must have shape (2, 2)"),
        (lambda: RoundedBox([0.0, 0.0], [1.0, 2.0], 1.5), "rounding must be <= the smallest half-extent 1"),
        (lambda: RoundedBox([0.0, 0.0], [1.0, 2.0], 0.0), "rounding must be a finite number > 0"),
        (lambda: Sphere([0.0, 0.0], 1.0, velocity=[1.0]), "velocity must have shape (2,)"),
    ],
)
def test_bad_obstacles_are_refused_in_one_line(make, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")) as info:
        make()
    assert "\n" not in str(info.value)


# -- the modulated field -----------------------------------------------------------------------


def test_the_boundary_is_impenetrable(model):
    policy, demos = model
    rng = np.random.default_rng(1)
    obstacles = obstacles_near(policy, demos, rng, 3, moving=True)
    avoiding = policy.with_obstacles(obstacles)
    for ob in obstacles:
        B = boundary_points(ob, rng, 200)
        B = B[np.all([o.gamma(B) > 1.0 for o in obstacles if o is not ob], axis=0)]
        rel_f = policy.velocity(B) - ob.velocity
        rel = avoiding.velocity(B) - ob.velocity
        N = ob.normal(B)
        scale = np.linalg.norm(N, axis=1) * np.linalg.norm(rel_f, axis=1)
        along = np.einsum("bi,bi->b", N, rel)
        approaching = np.einsum("bi,bi->b", N, rel_f) < 0
        assert approaching.any() and (~approaching).any()
        assert np.abs(along[approaching] / scale[approaching]).max() < 1e-12
        assert (along[~approaching] / scale[~approaching]).min() > -1e-12


def test_on_one_boundary_the_other_obstacles_do_not_count(model):
    policy, demos = model
    rng = np.random.default_rng(2)
    obstacles = obstacles_near(policy, demos, rng, 3)
    for k, ob in enumerate(obstacles):
        B = boundary_points(ob, rng, 100)
        B = B[np.all([o.gamma(B) > 1.0 for o in obstacles if o is not ob], axis=0)]
        alone = policy.with_obstacles([ob]).velocity(B)
        together = policy.with_obstacles(obstacles).velocity(B)
        assert np.abs(together - alone).max() <= 1e-12 * np.abs(alone).max(), k


def test_the_modulation_fades_like_one_over_gamma(model):
    # ‖ẋ − f‖ ≤ max_k (1/Γ_k)(1 + 2‖n_k‖‖x − c_k‖/Γ_k) ‖f‖ everywhere outside: M → I far away.
    policy, demos = model
    rng = np.random.default_rng(3)
    obstacles = obstacles_near(policy, demos, rng, 2)
    lo, hi, span = data_box(demos)
    X = rng.uniform(lo - 20 * span, hi + 20 * span, (2000, len(lo)))
    X = X[np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)]
    f, v = policy.velocity(X), policy.with_obstacles(obstacles).velocity(X)
    bounds = []
    for ob in obstacles:
        g, N, Y = ob.gauge(X)
        bounds.append((1 + 2 * np.linalg.norm(N, axis=1) * np.linalg.norm(Y, axis=1) / g) / g)
    bound = np.max(bounds, axis=0) * np.linalg.norm(f, axis=1)
    diff = np.linalg.norm(v - f, axis=1)
    assert np.all(diff <= bound * (1 + 1e-9) + 1e-15)
    far = np.min([ob.gamma(X) for ob in obstacles], axis=0) > 100
    assert far.sum() > 100 and (diff[far] / np.linalg.norm(f[far], axis=1)).max() < 0.2


def test_the_goal_stays_an_exact_zero(model):
    policy, demos = model
    avoiding = policy.with_obstacles(obstacles_near(policy, demos, np.random.default_rng(4), 3))
    assert np.array_equal(avoiding.velocity(policy.goal), np.zeros(policy.n_dim))
    batch = np.stack([policy.goal, policy.goal + 1.0, policy.goal])
    assert np.array_equal(avoiding.velocity(batch)[[0, 2]], np.zeros((2, policy.n_dim)))


@pytest.mark.parametrize("method", ["euler", pytest.param("rk4", marks=pytest.mark.slow)])  # rk4: 30 s in 2-D
def test_no_rollout_state_enters_an_obstacle(model, method):
    policy, demos = model
    rng = np.random.default_rng(5)
    # Early on the paths: these synthetic demos end in a tight curl, which later fractions would cover with the goal.
    obstacles = obstacles_on_path(demos.trajectories, fractions=(0.15, 0.3, 0.45), size=0.08)
    avoiding = policy.with_obstacles(obstacles)
    lo, hi, span = data_box(demos)
    X = rng.uniform(lo - span, hi + span, (300, len(lo)))
    X = X[np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)]
    # Coarse steps: each moves up to ~5 % of the box's diagonal (the next test: such steps do cross).
    dt = 0.05 * float(np.linalg.norm(span)) / float(np.linalg.norm(policy.velocity(X), axis=1).max())
    path = avoiding.rollout(X, dt, 200, method=method).reshape(-1, len(lo))
    for ob in obstacles:
        assert ob.gamma(path).min() > 1.0 and not ob.contains(path).any()


def test_a_step_that_would_enter_is_shortened_along_its_direction(model):
    policy, demos = model
    if policy.n_dim > 3:  # near a 7-D obstacle the sampled steps along the modulated field all miss it
        pytest.skip("no sampled 7-D step enters an obstacle; the shortening is tested in 2-D and 3-D")
    rng = np.random.default_rng(8)
    obstacles = obstacles_near(policy, demos, rng, 2)
    avoiding = policy.with_obstacles(obstacles)
    # states near either obstacle (Γ from 1.01 to 1.3), and their distance to its centre
    X, reach = [], []
    for ob in obstacles:
        B = boundary_points(ob, rng, 3000)
        near = ob.center + rng.uniform(1.01, 1.3, (len(B), 1)) * (B - ob.center)
        X.append(near)
        reach.append(np.linalg.norm(ob.center - near, axis=1))
    X, reach = np.concatenate(X), np.concatenate(reach)
    outside = np.all([o.gamma(X) > 1.0 for o in obstacles], axis=0)
    X, reach = X[outside], reach[outside]
    V = avoiding.velocity(X)
    # Per state, the shortest of steps 0.02, 0.04, ... 2 times the distance to c long whose end is inside.
    scale = reach / np.linalg.norm(V, axis=1)
    dt = np.full(len(X), np.nan)
    for k in np.linspace(2.0, 0.02, 100):
        inside = np.any([o.contains(X + (k * scale)[:, None] * V) for o in obstacles], axis=0)
        dt[inside] = k * scale[inside]
    enters = np.isfinite(dt)
    assert enters.sum() >= 10
    for x, v, h in list(zip(X[enters], V[enters], dt[enters]))[:40]:
        y = avoiding.step(x, h)
        assert min(o.gamma(y) for o in obstacles) > 1.0
        s = float(np.dot(y - x, v) / (h * np.dot(v, v)))  # y − x = s·h·v, s = 2^-k
        assert np.allclose(y - x, s * h * v, rtol=1e-9, atol=1e-12 * np.linalg.norm(x))
        assert s == 0.0 or (s < 0.75 and abs(np.log2(s) - round(np.log2(s))) < 1e-9)  # halved at least once


def test_moving_obstacles_are_avoided_where_they_are(model):
    policy, demos = model
    rng = np.random.default_rng(6)
    obstacles = obstacles_near(policy, demos, rng, 2, moving=True)
    obstacle_set = ObstacleSet(obstacles, policy.n_dim, policy.goal)

    def velocity_at(X, T):
        return obstacle_set.modulate(X, policy.velocity(X), T)

    lo, hi, span = data_box(demos)
    X = rng.uniform(lo - span, hi + span, (400, len(lo)))
    X = X[np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)]
    T = np.zeros(len(X))
    dt = 0.05 * float(np.linalg.norm(span)) / float(np.linalg.norm(velocity_at(X, T), axis=1).max())
    for _ in range(100):
        X, T = avoiding_steps(velocity_at, obstacle_set, X, T, dt, "euler")
        for ob in obstacles:
            assert ob.gauge(X, T)[0].min() > 1.0
    assert T.max() > 50 * dt  # the obstacles did move


def test_refusals(model):
    policy, _ = model
    goal = policy.goal
    n = policy.n_dim
    with pytest.raises(ConfigError, match=r"obstacle 1, Sphere\(.*\), contains the goal"):
        policy.with_obstacles([Sphere(goal + 100.0, 1.0), Sphere(goal + 0.1, 1.0)])
    e = np.eye(n)[0]  # offsets along one axis: the same distances in every dimension
    avoiding = policy.with_obstacles([Sphere(goal + 3.0 * e, 1.0)])
    with pytest.raises(ConfigError, match="contains the goal"):
        avoiding.with_goal(goal + 3.5 * e)
    with pytest.raises(ConfigError, match=r"the start 1 of the batch, .* is inside \(or on\) obstacle 0"):
        avoiding.rollout(np.stack([goal + 10.0, goal + 3.0 * e]), 0.01, 5)
    with pytest.raises(ConfigError, match="is inside"):
        avoiding.step(goal + 3.2 * e, 0.01)
    with pytest.raises(ConfigError, match="monotone steps are not available with obstacles"):
        avoiding.rollout(goal + 10.0, 0.01, 5, monotone=True)
    with pytest.raises(ConfigError, match=f"is 1-D; the policy is {n}-D"):
        policy.with_obstacles([Sphere([1.0], 1.0)])
    with pytest.raises(ConfigError, match="obstacle 0 must be a Sphere, Ellipsoid or RoundedBox, got dict"):
        policy.with_obstacles([{"center": goal}])
    assert policy.with_obstacles([]).obstacles == () and avoiding.with_obstacles([]).obstacles == ()
    assert "obstacles=1" in repr(avoiding) and "obstacles" not in repr(policy)
    assert avoiding.with_speed(2.0).obstacles == avoiding.obstacles


# -- the C export ------------------------------------------------------------------------------

DOUBLES = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def c_model(model, tmp_path_factory):
    if CC is None:
        pytest.skip(NO_CC)
    policy, demos = model
    name = f"ob{policy.n_dim}"
    folder = tmp_path_factory.mktemp(name)
    vmax = float(np.median(np.linalg.norm(policy.velocity(demos.trajectories[0]), axis=1)))
    policy = policy.with_max_speed(vmax)
    export_c(policy, folder, name=name)
    lib_path = folder / f"lib{name}.so"
    cmd = [CC, "-O2", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-shared", "-fPIC", str(folder / f"{name}_model.c")]
    res = subprocess.run([*cmd, "-o", str(lib_path), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0 and "warning" not in res.stderr, res.stderr
    lib = ctypes.CDLL(str(lib_path))
    functions = {"folder": folder, "lib": lib}  # (lib[...] makes a new function object each time)
    for fn in ("velocity_obstacles", "step_obstacles", "step_rk4_obstacles"):
        last = ctypes.c_double if fn.startswith("step") else DOUBLES
        functions[fn] = lib[f"{name}_{fn}"]
        functions[fn].argtypes = [DOUBLES, ctypes.c_void_p, ctypes.c_int, last]
        functions[fn].restype = ctypes.c_int
    return functions, name, policy, demos


def _call(lib, name: str, fn: str, x, obstacles, last, n_obs=None) -> tuple[int, np.ndarray]:
    arr = c_obstacles(obstacles, len(x)) if not isinstance(obstacles, ctypes.Array) else obstacles
    x = np.array(x, np.float64)
    n_obs = len(arr) if n_obs is None else n_obs
    if fn == "velocity_obstacles":
        out = np.full(len(x), 7.0)
        rc = lib[fn](x.ctypes.data_as(DOUBLES), ctypes.addressof(arr), n_obs, out.ctypes.data_as(DOUBLES))
        return rc, out
    rc = lib[fn](x.ctypes.data_as(DOUBLES), ctypes.addressof(arr), n_obs, last)
    return rc, x


def test_c_computes_the_runtime_modulated_field_and_steps(c_model):
    lib, name, policy, demos = c_model
    rng = np.random.default_rng(7)
    obstacles = obstacles_near(policy, demos, rng, 3, moving=True)
    avoiding = policy.with_obstacles(obstacles)
    lo, hi, span = data_box(demos)
    X = rng.uniform(lo - span, hi + span, (300, len(lo)))
    X = X[np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)]
    V = avoiding.velocity(X)
    got = [_call(lib, name, "velocity_obstacles", x, obstacles, None) for x in X]
    assert all(rc == 0 for rc, _ in got)
    C = np.stack([v for _, v in got])
    assert (np.linalg.norm(C - V, axis=1) / np.linalg.norm(V, axis=1)).max() < 1e-11
    dt = 0.05 * float(np.linalg.norm(span)) / float(np.linalg.norm(V, axis=1).max())
    for fn, method in (("step_obstacles", "euler"), ("step_rk4_obstacles", "rk4")):
        for x in X[:60]:
            rc, y = _call(lib, name, fn, x, obstacles, dt)
            want = avoiding.step(x, dt, method)
            assert rc == 0
            assert np.linalg.norm((y - x) - (want - x)) <= 1e-11 * max(np.linalg.norm(want - x), 1e-3)


def test_c_refuses_what_the_runtime_refuses(c_model):
    lib, name, policy, _ = c_model
    n, goal = policy.n_dim, policy.goal
    text = (lib["folder"] / f"{name}_model.h").read_text()
    codes = {
        k: int(re.search(rf"#define {name.upper()}_{k} (\d+)", text).group(1)) for k in ("ERR_OBSTACLE", "ERR_INSIDE")
    }
    ERR_OBSTACLE, ERR_INSIDE = codes["ERR_OBSTACLE"], codes["ERR_INSIDE"]
    x = goal + 10.0
    for bad in (Sphere(goal + 0.1, 1.0), Ellipsoid(goal + 0.1, np.ones(n))):
        rc, out = _call(lib, name, "velocity_obstacles", x, [bad], None)
        assert rc == ERR_OBSTACLE and np.array_equal(out, np.zeros(n))
    arr = c_obstacles([Ellipsoid(goal + 5.0, np.ones(n))], n)
    arr[0].rotation[1] = 0.5  # not orthogonal
    assert _call(lib, name, "velocity_obstacles", x, arr, None)[0] == ERR_OBSTACLE
    arr = (obstacle_struct(n) * 1)()  # kind 0: never initialised
    assert _call(lib, name, "velocity_obstacles", x, arr, None)[0] == ERR_OBSTACLE
    ok = c_obstacles([Sphere(goal + 5.0, 1.0)], n)
    assert _call(lib, name, "velocity_obstacles", x, ok, None, n_obs=MAX_OBSTACLES + 1)[0] == ERR_OBSTACLE
    assert _call(lib, name, "velocity_obstacles", x, ok, None, n_obs=-1)[0] == ERR_OBSTACLE
    rc, y = _call(lib, name, "step_obstacles", goal + 5.2, ok, 0.01)
    assert rc == ERR_INSIDE and np.array_equal(y, goal + 5.2)
    # No obstacles: the plain field.
    rc, out = _call(lib, name, "velocity_obstacles", x, ok, None, n_obs=0)
    assert rc == 0 and np.allclose(out, policy.velocity(x), rtol=1e-11)


def test_the_velocity_inside_an_obstacle_is_given_and_leads_out(model):
    """Not refused (a control loop whose sensed state lands inside needs a command out, docs of
    sdsef.runtime.avoidance): finite, and its normal component n·ẋ ≥ 0 for an obstacle at rest."""
    policy, demos = model
    rng = np.random.default_rng(11)
    (ob,) = obstacles_near(policy, demos, rng, 1)
    avoiding = policy.with_obstacles([ob])
    # Inside: the centre plus a boundary point's offset scaled into (0, 1).
    X = ob.center + rng.uniform(0.05, 0.95, (200, 1)) * (boundary_points(ob, rng, 200) - ob.center)
    assert np.all(ob.gamma(X) < 1.0)
    V = avoiding.velocity(X)
    assert np.all(np.isfinite(V))
    _, normal, _ = ob.gauge(X)
    normal_speed = np.einsum("bi,bi->b", normal, V)
    assert normal_speed.min() >= -1e-9 * np.linalg.norm(V, axis=1).max()
    np.testing.assert_allclose(avoiding.velocity(X[0]), V[0], rtol=1e-9)  # the single-state path too
    with pytest.raises(ConfigError, match="is inside"):  # the steps still refuse to start there
        avoiding.step(X[0], 0.01)


def test_c_obstacle_steps_refuse_the_dt_the_runtime_refuses(c_model):
    from test_export_c import BAD_DTS, header_codes

    lib, name, policy, _ = c_model
    goal = policy.goal
    codes = header_codes((lib["folder"] / f"{name}_model.h").read_text())
    ok = c_obstacles([Sphere(goal + 5.0, 1.0)], policy.n_dim)
    avoiding = policy.with_obstacles([Sphere(goal + 5.0, 1.0)])
    x = goal + 10.0
    for fn, method in (("step_obstacles", "euler"), ("step_rk4_obstacles", "rk4")):
        for dt in BAD_DTS:
            for n_obs in (0, 1):
                rc, y = _call(lib, name, fn, x, ok, dt, n_obs=n_obs)
                assert rc == codes["DT"] and np.array_equal(y, x), (fn, dt, n_obs)
            with pytest.raises(ConfigError, match="dt must be a finite number > 0"):
                avoiding.step(x, dt, method)
            # dt is checked before "inside", by both.
            assert _call(lib, name, fn, goal + 5.2, ok, dt)[0] == codes["DT"]
            with pytest.raises(ConfigError, match="dt must be"):
                avoiding.step(goal + 5.2, dt, method)
        nan_x = x.copy()
        nan_x[0] = np.nan
        assert _call(lib, name, fn, nan_x, ok, 0.0)[0] == codes["NONFINITE"]
        rc, y = _call(lib, name, fn, x, ok, 5e-324)
        assert rc == 0
    # Inside, the C velocity is given too (not refused), and is the runtime's.
    rc, out = _call(lib, name, "velocity_obstacles", goal + 5.2, ok, None)
    assert rc == 0 and np.allclose(out, avoiding.velocity(goal + 5.2), rtol=1e-9)
