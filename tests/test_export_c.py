"""The C99 export: compiles cleanly and computes the runtime's field to 1e-9."""

from __future__ import annotations

import re
import shutil
import subprocess

import numpy as np
import pytest

import sdsef.runtime as rt
from sdsef import io
from sdsef.export_c import export_c
from test_runtime import data_box, make_policy, random_points, rel_err

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "NAME_model.h"

/* argv[1]: "velocity" prints f(x) and V(x) per input line;
   "step DT" prints the Euler step and the RK4 step of each input line. */
int main(int argc, char **argv)
{
    double x[PREFIX_DIM], y[PREFIX_DIM], f[PREFIX_DIM];
    int i, mode_step = argc > 1 && strcmp(argv[1], "step") == 0;
    double dt = argc > 2 ? atof(argv[2]) : 0.0;
    for (;;) {
        for (i = 0; i < PREFIX_DIM; ++i)
            if (scanf("%lf", &x[i]) != 1) return 0;
        if (mode_step) {
            for (i = 0; i < PREFIX_DIM; ++i) y[i] = x[i];
            NAME_step(y, dt);
            for (i = 0; i < PREFIX_DIM; ++i) printf("%.17g ", y[i]);
            for (i = 0; i < PREFIX_DIM; ++i) y[i] = x[i];
            NAME_step_rk4(y, dt);
            for (i = 0; i < PREFIX_DIM; ++i) printf("%.17g ", y[i]);
        } else {
            NAME_velocity(x, f);
            for (i = 0; i < PREFIX_DIM; ++i) printf("%.17g ", f[i]);
            printf("%.17g", NAME_potential(x));
        }
        printf("\n");
    }
}
"""


def build(policy_or_path, tmp_path, name="sdsef"):
    out = tmp_path / "gen"
    files = export_c(policy_or_path, out, name=name)
    driver = tmp_path / "driver.c"
    driver.write_text(DRIVER.replace("NAME", name).replace("PREFIX", name.upper()))
    exe = tmp_path / "driver"
    res = subprocess.run(
        [CC, "-O2", "-std=c99", "-Wall", "-Wextra", "-pedantic", f"-I{out}", str(driver),
         str(out / f"{name}_model.c"), "-o", str(exe), "-lm"],
        capture_output=True, text=True,
    )
    assert res.returncode == 0, res.stderr
    generated_warnings = [l for l in res.stderr.splitlines() if f"{name}_model" in l and "warning" in l]
    assert not generated_warnings, res.stderr
    return exe, files


def run(exe, X, *args):
    text = "\n".join(" ".join("%.17g" % v for v in x) for x in X) + "\n"
    res = subprocess.run([str(exe), *args], input=text, capture_output=True, text=True, check=True)
    return np.array([[float(t) for t in line.split()] for line in res.stdout.splitlines()])


CASES = [
    dict(n_dim=2, potential="l2", speed=True),
    dict(n_dim=3, potential="soft-l2", speed=False),
    dict(n_dim=7, potential="quadratic", speed=True),
]


@pytest.mark.parametrize("n_dim", [2, 3])
def test_exact_export_matches_exact_runtime_and_tables_stay_close(tmp_path, n_dim):
    policy_jax, demos = make_policy(n_dim, seed=30 + n_dim)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    exact = rt.load(path, tables=False)
    X = random_points(demos, 300)
    v_exact = exact.velocity(X)
    exe, files = build(exact, tmp_path / "exact")
    assert "_T_" not in files[1].read_text()  # no table in the exact source
    assert rel_err(run(exe, X)[:, :n_dim], v_exact).max() <= 1e-12
    exe, files = build(rt.load(path), tmp_path / "tables")
    assert "_T_" in files[1].read_text()
    assert rel_err(run(exe, X)[:, :n_dim], v_exact).max() <= 1e-9


def test_cli_export_exact_writes_the_small_source(tmp_path):
    from sdsef.cli import main

    policy_jax, _ = make_policy(2, seed=3)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    assert main(["export", str(path), "--c", str(tmp_path / "t")]) == 0
    assert main(["export", str(path), "--c", str(tmp_path / "e"), "--exact"]) == 0
    tabled, exact = (tmp_path / "t" / "sdsef_model.c").stat().st_size, (tmp_path / "e" / "sdsef_model.c").stat().st_size
    assert exact < tabled


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['n_dim']}d-{c['potential']}")
@pytest.mark.parametrize("modified", [False, True], ids=["as-saved", "goal-speed-limit"])
def test_c_matches_runtime(tmp_path, case, modified):
    policy_jax, demos = make_policy(case["n_dim"], potential=case["potential"], speed=case["speed"], seed=case["n_dim"])
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    policy = rt.load(path)
    if modified:
        _, _, span = data_box(demos)
        policy = policy.with_goal(policy.goal + 0.7 * span).with_speed(1.8)
        policy = policy.with_goal(policy.goal - 0.2 * span, preserve="field")
        vmax = float(np.median(np.linalg.norm(policy.velocity(random_points(demos, 200)), axis=1)))
        policy = policy.with_max_speed(vmax)
    exe, _ = build(policy, tmp_path)
    X = random_points(demos, 1000)
    X[0] = policy.goal
    out = run(exe, X)
    n = case["n_dim"]
    v, V = out[:, :n], out[:, n]
    v_ref = policy.velocity(X)
    assert np.array_equal(v[0], np.zeros(n))  # exactly zero at the goal
    assert rel_err(v[1:], v_ref[1:]).max() <= 1e-9
    np.testing.assert_allclose(V, policy.potential(X), rtol=1e-9, atol=1e-12)
    if modified:
        assert np.linalg.norm(v, axis=1).max() <= policy.max_speed * (1 + 1e-12)

    dt = 0.01
    steps = run(exe, X[:200], "step", repr(dt))
    euler, rk4 = steps[:, :n], steps[:, n:]
    for got, method in ((euler, "euler"), (rk4, "rk4")):
        ref = policy.step(X[:200], dt, method=method)
        assert rel_err(got - X[:200], ref - X[:200])[1:].max() <= 1e-9


def test_export_from_a_file_with_a_name(tmp_path):
    policy_jax, demos = make_policy(2, seed=1)
    path = tmp_path / "angle.sdsef"
    io.save(policy_jax, path)
    exe, files = build(path, tmp_path, name="angle")
    assert [f.name for f in files] == ["angle_model.h", "angle_model.c"]
    X = random_points(demos, 50)
    out = run(exe, X)
    assert rel_err(out[:, :2], rt.load(path).velocity(X)).max() <= 1e-9
    header = files[0].read_text()
    assert "#define ANGLE_DIM 2" in header
    assert "void angle_velocity(const double *x, double *xdot);" in header
    assert "void angle_step(double *x, double dt);" in header
    assert "1 kHz" in header and "-O2" in header


def test_generated_code_is_self_contained(tmp_path):
    policy_jax, _ = make_policy(3, seed=2)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    h, c = export_c(path, tmp_path / "gen")
    src = c.read_text()
    includes = re.findall(r"#include\s*([<\"].*?[>\"])", src + h.read_text())
    assert sorted(set(includes)) == ['"sdsef_model.h"', "<math.h>"]
    for banned in ("malloc", "calloc", "free(", "static double", "printf"):
        assert banned not in src
    assert "static const double" in src
    assert "#define SDSEF_DIM 3" in h.read_text()
    # Every weight is written with full precision: the arrays round-trip exactly.
    A = rt.load(path)._layers[0].frequencies.ravel()
    body = re.search(r"sdsef_l0_A_\[\d+\] = \{(.*?)\};", src, re.S).group(1)
    np.testing.assert_array_equal(np.array([float(t) for t in body.replace("\n", " ").split(",")]), A)
    # Written atomically: no temporary files are left behind.
    assert sorted(p.name for p in (tmp_path / "gen").iterdir()) == ["sdsef_model.c", "sdsef_model.h"]


def test_bad_name_is_rejected(tmp_path):
    policy_jax, _ = make_policy(2)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    for bad in ["1abc", "my-model", "", "a b"]:
        with pytest.raises(ValueError, match="C identifier"):
            export_c(path, tmp_path / "gen", name=bad)


SINCOS_DRIVER = r"""
#include <stdio.h>
#include "sdsef_model.c"

int main(void)
{
    double x[M], s[M], c[M];
    int i, n;
    for (;;) {
        for (n = 0; n < M && scanf("%lf", &x[n]) == 1; ++n) {}
        for (i = n; i < M; ++i) x[i] = 0.0;
        sdsef_sincos_M(x, s, c);
        for (i = 0; i < n; ++i) printf("%.17g %.17g\n", s[i], c[i]);
        if (n < M) return 0;
    }
}
"""


def test_c_sincos_is_accurate_over_the_whole_range(tmp_path):
    policy_jax, _ = make_policy(2, n_features=32)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    export_c(path, tmp_path)
    (tmp_path / "sc.c").write_text(SINCOS_DRIVER.replace("sdsef_sincos_M", "sdsef_sincos_32").replace("[M]", "[32]").replace("< M", "< 32"))
    exe = tmp_path / "sc"
    subprocess.run([CC, "-O2", "-std=c99", f"-I{tmp_path}", str(tmp_path / "sc.c"), "-o", str(exe), "-lm"], check=True)
    rng = np.random.default_rng(0)
    theta = np.concatenate([
        rng.uniform(-4, 4, 3000), rng.uniform(-1e3, 1e3, 3000), rng.uniform(-1e5, 1e5, 3000),
        np.arange(-40, 41) * (np.pi / 4), [0.0, 1e-300, 2e5, -1e9],
    ])
    text = "\n".join("%.17g" % t for t in theta) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
    sc = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    assert sc.shape == (len(theta), 2)
    assert np.abs(sc[:, 0] - np.sin(theta)).max() < 4e-16
    assert np.abs(sc[:, 1] - np.cos(theta)).max() < 4e-16
