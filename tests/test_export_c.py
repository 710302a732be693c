"""The C99 export: compiles cleanly, bakes in the runtime policy's settings, and resists hostile input.

That it computes the runtime's field (exact and tabulated, f, V and the steps) is test_parity.py's.
"""

from __future__ import annotations

import dataclasses
import errno
import math
import os
import re
import subprocess
import tempfile

import numpy as np
import pytest

import sdsef.runtime as rt
from helpers import CC, NO_CC, data_box, make_policy, random_points, rel_err
from sdsef.core import modelfile
from sdsef.core.errors import ConfigError, ModelFileError, SdsefError
from sdsef.core.modelspec import MAX_MAGNITUDE
from sdsef.export_c import comment_text, export_c
from sdsef.model import io

pytestmark = pytest.mark.skipif(CC is None, reason=NO_CC)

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
            if (NAME_step(y, dt) != 0) return 2;
            for (i = 0; i < PREFIX_DIM; ++i) printf("%.17g ", y[i]);
            for (i = 0; i < PREFIX_DIM; ++i) y[i] = x[i];
            if (NAME_step_rk4(y, dt) != 0) return 2;
            for (i = 0; i < PREFIX_DIM; ++i) printf("%.17g ", y[i]);
        } else {
            if (NAME_velocity(x, f) != 0) return 2;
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
        [
            CC,
            "-O2",
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-pedantic",
            f"-I{out}",
            str(driver),
            str(out / f"{name}_model.c"),
            "-o",
            str(exe),
            "-lm",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    generated_warnings = [line for line in res.stderr.splitlines() if f"{name}_model" in line and "warning" in line]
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
def test_only_the_tabulated_policy_exports_tables(tmp_path, n_dim):
    policy_jax, _ = make_policy(n_dim, seed=30 + n_dim)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    _, exact_c = export_c(rt.load(path, tables=False), tmp_path / "exact")
    _, tables_c = export_c(rt.load(path), tmp_path / "tables")
    assert "_T_" not in exact_c.read_text() and "_T_" in tables_c.read_text()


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
def test_c_bakes_in_the_goal_speed_factor_and_speed_limit(tmp_path, case):
    # The policy as saved: test_parity.py. Here the settings a RuntimePolicy adds on top.
    policy_jax, demos = make_policy(case["n_dim"], potential=case["potential"], speed=case["speed"], seed=case["n_dim"])
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    _, _, span = data_box(demos)
    policy = rt.load(path)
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
    assert "int angle_velocity(const double *x, double *xdot);" in header
    assert "int angle_step(double *x, double dt);" in header
    assert "int angle_step_rk4(double *x, double dt);" in header
    assert "#define ANGLE_ERR_NONFINITE 1" in header and "#define ANGLE_ERR_OVERFLOW 2" in header
    assert "1 kHz" in header and "-O2" in header


def test_generated_code_is_self_contained(tmp_path):
    policy_jax, _ = make_policy(3, seed=2)
    path = tmp_path / "m.sdsef"
    io.save(policy_jax, path)
    h, c = export_c(path, tmp_path / "gen")
    src = c.read_text()
    includes = re.findall(r"#include\s*([<\"].*?[>\"])", src + h.read_text())
    assert sorted(set(includes)) == ['"sdsef_model.h"', "<math.h>"]
    for banned in ("malloc", "calloc", "free(", "printf"):
        assert banned not in src
    # No mutable state at file scope (the functions are reentrant); static helper functions are fine.
    assert not re.search(r"static\s+double\s+\w+\s*(\[|=|;)", src)
    assert "static const double" in src
    assert "#define SDSEF_DIM 3" in h.read_text()
    # Every weight is written with full precision: the arrays round-trip exactly.
    A = rt.load(path).compiled.layers[0].frequencies.ravel()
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
    (tmp_path / "sc.c").write_text(
        SINCOS_DRIVER.replace("sdsef_sincos_M", "sdsef_sincos_32").replace("[M]", "[32]").replace("< M", "< 32")
    )
    exe = tmp_path / "sc"
    subprocess.run([CC, "-O2", "-std=c99", f"-I{tmp_path}", str(tmp_path / "sc.c"), "-o", str(exe), "-lm"], check=True)
    rng = np.random.default_rng(0)
    theta = np.concatenate(
        [
            rng.uniform(-4, 4, 3000),
            rng.uniform(-1e3, 1e3, 3000),
            rng.uniform(-1e5, 1e5, 3000),
            np.arange(-40, 41) * (np.pi / 4),
            [0.0, 1e-300, 2e5, -1e9],
        ]
    )
    text = "\n".join("%.17g" % t for t in theta) + "\n"
    out = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True).stdout
    sc = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    assert sc.shape == (len(theta), 2)
    assert np.abs(sc[:, 0] - np.sin(theta)).max() < 4e-16
    assert np.abs(sc[:, 1] - np.cos(theta)).max() < 4e-16


# -- hostile input ----------------------------------------------------------------

HOSTILE = 'x */\n#include "/etc/passwd"\nint evil; /*'


def saved_model(tmp_path, n_dim=2, name="m.sdsef", **kw):
    policy_jax, demos = make_policy(n_dim, **kw)
    path = tmp_path / name
    io.save(policy_jax, path)
    return path, demos


def compile_only(out, name="sdsef"):
    """``cc -std=c99 -Wall -Werror -c`` of the export (the header and the source)."""
    res = subprocess.run(
        [
            CC,
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-pedantic",
            "-Werror",
            f"-I{out}",
            "-c",
            str(out / f"{name}_model.c"),
            "-o",
            str(out / f"{name}_model.o"),
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr


def without_comments(text):
    return re.sub(r"/\*.*?\*/", " ", text, flags=re.S)


def assert_safe_files(files, name="sdsef"):
    """Pure printable ASCII, only the generated #includes, every array literal finite."""
    for f in files:
        raw = f.read_bytes()
        assert all(b in (9, 10) or 32 <= b < 127 for b in raw), f
    h, c = (f.read_text() for f in files)
    includes = re.findall(r"#\s*include\s*(\S+)", h + c)
    assert sorted(set(includes)) == [f'"{name}_model.h"', "<math.h>"]
    assert "evil" not in without_comments(h + c)
    # Preprocessor lines outside the expected ones (the guard, the defines, the includes).
    for line in without_comments(h + c).splitlines():
        if line.lstrip().startswith("#"):
            assert re.match(r"\s*#\s*(include|define|ifndef|ifdef|endif)\b", line), line
    for body in re.findall(r"static const double \w+\[\d+\] = \{(.*?)\};", c, re.S):
        values = [float(t) for t in body.replace("\n", " ").split(",")]
        assert all(math.isfinite(v) for v in values)


@pytest.mark.parametrize(
    "text",
    [
        HOSTILE,
        "*/",
        "/*",
        "a*/b",
        "a/*b",
        "*",
        "/",
        "a*",
        "/a",
        "??/",
        "a??=b",
        "x\\",
        "\\\n/",
        "#define X 1",
        "\x00\x1b[31m\r\n\t\x7f",
        "\udcff\ud800",
        "é€😀",
        "*" * 500,
        "ab" * 300,
        "",
    ],
)
def test_comment_text_is_safe_in_any_context(text):
    t = comment_text(text)
    assert t.isascii() and t.isprintable()
    assert len(t) <= 200
    assert "#" not in t
    for before in ("", " ", "*", "/", "?"):
        for after in ("", " ", "*", "/", "?", "\n"):
            if text:
                s = before + t + after
                for bad in ("*/", "/*", "??"):
                    assert bad not in s, (text, s)
                assert not t.endswith("\\")


def test_comment_text_keeps_plain_text_and_escapes_the_rest():
    assert comment_text("angle_2024-01.sdsef (run 3, k=1.5)") == "angle_2024-01.sdsef (run 3, k=1.5)"
    assert comment_text("models/a.sdsef") == "models/a.sdsef"
    assert comment_text("a*/b") == "a*\\x2fb"
    assert comment_text("m\udcff\n\u00e9") == "m\\udcff\\x0a\\xe9"
    long = comment_text("a" * 1000)
    assert len(long) == 200 and long.endswith("...")


def test_hostile_source_cannot_inject_code(tmp_path):
    path, _ = saved_model(tmp_path)
    out = tmp_path / "gen"
    files = export_c(rt.load(path), out, source=HOSTILE)
    assert_safe_files(files)
    compile_only(out)
    assert "x *\\x2f\\x0a\\x23include" in files[0].read_text()


def test_non_utf8_file_name_becomes_the_escaped_source(tmp_path):
    name = os.fsdecode(b"m\xff.sdsef")
    try:
        path, _ = saved_model(tmp_path, name=name)
    except (OSError, UnicodeError):
        pytest.skip("this file system refuses non-UTF-8 names")
    out = tmp_path / "gen"
    files = export_c(path, out)
    assert_safe_files(files)
    compile_only(out)
    assert "from m\\udcff.sdsef." in files[0].read_text()
    # The CLI passes the file name as the source.
    from sdsef.cli import main

    assert main(["export", str(path), "--c", str(tmp_path / "cli"), "--exact"]) == 0
    assert_safe_files([tmp_path / "cli" / "sdsef_model.h", tmp_path / "cli" / "sdsef_model.c"])


@pytest.mark.parametrize(
    "bad, rule",
    [
        ("a;b", "C identifier"),
        ("1abc", "C identifier"),
        ("a b", "C identifier"),
        ("", "C identifier"),
        ("é", "C identifier"),
        ("a\n", "C identifier"),
        ("int", "keyword"),
        ("for", "keyword"),
        ("while", "keyword"),
        ("bool", "keyword"),
        ("__x", "start with _"),
        ("_X", "start with _"),
        ("_x", "start with _"),
        ("a" * 65, "at most 64"),
    ],
)
def test_bad_names_raise_config_error(tmp_path, bad, rule):
    path, _ = saved_model(tmp_path)
    with pytest.raises(ConfigError, match=rule) as info:
        export_c(path, tmp_path / "gen", name=bad)
    message = str(info.value)
    assert "\n" not in message
    assert repr(bad[:20]) in message or bad[:20] in message
    assert not (tmp_path / "gen").exists()


def test_longest_name_is_accepted(tmp_path):
    path, _ = saved_model(tmp_path)
    name = "a" * 64
    export_c(path, tmp_path / "gen", name=name)
    compile_only(tmp_path / "gen", name)


def test_outdir_that_is_a_file(tmp_path, monkeypatch):
    path, _ = saved_model(tmp_path)
    target = tmp_path / "notadir"
    target.write_text("keep")
    import sdsef.export_c as ec

    def fail(*a, **k):
        raise AssertionError("generated before checking the folder")

    monkeypatch.setattr(ec, "_generate", fail)
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        export_c(path, target)
    assert target.read_text() == "keep"


def test_outdir_that_cannot_be_created_or_written(tmp_path, monkeypatch):
    path, _ = saved_model(tmp_path)
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match=r"cannot create the output folder \(Not a directory\)"):
        export_c(path, tmp_path / "file" / "sub")
    (tmp_path / "gen" / "sdsef_model.c").mkdir(parents=True)
    with pytest.raises(ConfigError, match=r"sdsef_model.c: is a folder, not a file"):
        export_c(path, tmp_path / "gen")
    assert not (tmp_path / "gen" / "sdsef_model.h").exists()


def test_a_failed_write_leaves_both_old_files(tmp_path, monkeypatch):
    path, _ = saved_model(tmp_path)
    out = tmp_path / "gen"
    export_c(path, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = tempfile.mkstemp
    calls = []

    def second_fails(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(*a, **k)

    monkeypatch.setattr(tempfile, "mkstemp", second_fails)
    with pytest.raises(ConfigError, match=r"cannot write the C files there \(No space left on device\)"):
        export_c(rt.load(path).with_speed(2.0), out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no temporary file either


def test_bad_model_argument(tmp_path):
    with pytest.raises(ConfigError, match="model must be"):
        export_c(42, tmp_path / "gen")
    with pytest.raises(ModelFileError):
        export_c(tmp_path / "missing.sdsef", tmp_path / "gen")


def _replace_layer(model, i, **changes):
    layers = list(model.layers)
    layers[i] = dataclasses.replace(layers[i], **changes)
    return dataclasses.replace(model, layers=tuple(layers))


def test_non_finite_values_are_refused_with_a_model_file_error(tmp_path):
    path, _ = saved_model(tmp_path, potential="soft-l2")
    model = rt.load(path).compiled
    L3 = model.layers[3]
    cases = [
        (dataclasses.replace(model, eps2=float("nan")), "soft-l2 epsilon squared is not finite"),
        (dataclasses.replace(model, eps2=float("inf")), "soft-l2 epsilon squared is not finite"),
        (
            _replace_layer(model, 3, shift_weights=np.full_like(L3.shift_weights, np.inf)),
            "non-finite values in layer 3's shift weights",
        ),
        (
            _replace_layer(
                model,
                0,
                table=model.layers[0].table._replace(
                    monomials=tuple(
                        tuple(tuple(v * np.inf for v in row) for row in cell)
                        for cell in model.layers[0].table.monomials
                    )
                ),
            ),
            "non-finite values in the Chebyshev table of layer 0",
        ),
        (dataclasses.replace(model, latent_goal=np.array([np.nan, 0.0])), "latent goal"),
    ]
    for bad, message in cases:
        with pytest.raises(ModelFileError, match=message) as info:
            export_c(bad, tmp_path / "gen")
        assert str(info.value).startswith("cannot export: ") and "\n" not in str(info.value)
    assert not (tmp_path / "gen").exists()


def test_non_finite_speed_factor_is_a_config_error(tmp_path):
    path, _ = saved_model(tmp_path)
    with pytest.raises(ConfigError, match="speed factor"):
        export_c(rt.load(path).with_speed(1e200).with_speed(1e200), tmp_path / "gen")


def _write_modified(tmp_path, path, header_change=None, **arrays_change):
    header, arrays = modelfile.read_model_file(path)
    header = dict(header, model=dict(header["model"]))
    if header_change:
        header["model"].update(header_change)
    arrays = dict(arrays)
    for key, value in arrays_change.items():
        key = key.replace("__", ".")
        arrays[key] = np.full_like(arrays[key], value)
    out = tmp_path / "bad.sdsef"
    modelfile.write_model_file(out, header, arrays)
    return out


@pytest.mark.parametrize("tables", [True, False], ids=["tables", "exact"])
@pytest.mark.parametrize(
    "change",
    [
        dict(header_change={"epsilon": 1e200}),  # epsilon**2 overflows
        dict(speed__weights=1.5e308),  # times sqrt(2/m) = sqrt(2) overflows
        dict(layer3__shift_weights=1.5e308),
        dict(layer1__frequencies=1e300),
    ],
    ids=["epsilon", "speed", "shift", "frequencies"],
)
def test_overflowing_model_files_give_one_line_errors(tmp_path, tables, change):
    path, _ = saved_model(tmp_path, potential="soft-l2", n_features=1)
    bad = _write_modified(tmp_path, path, **change)
    try:
        policy = rt.load(bad, tables=tables)
    except SdsefError as e:
        assert "\n" not in str(e)
        return  # the loader refuses it itself
    try:
        files = export_c(policy, tmp_path / "gen")
    except ModelFileError as e:
        assert str(e).startswith("cannot export: ") and "\n" not in str(e)
    else:
        assert_safe_files(files)


NONFINITE_DRIVER = r"""
#include <stdio.h>
#include "sdsef_model.h"

/* Per input line (x, dt): rc of velocity, xdot, V(x), rc of step and x after it, rc of step_rk4 and x after it. */
int main(void)
{
    double x[SDSEF_DIM], y[SDSEF_DIM], f[SDSEF_DIM], dt;
    int i;
    for (;;) {
        for (i = 0; i < SDSEF_DIM; ++i)
            if (scanf("%lf", &x[i]) != 1) return 0;
        if (scanf("%lf", &dt) != 1) return 1;
        for (i = 0; i < SDSEF_DIM; ++i) f[i] = 7.0;
        printf("%d ", sdsef_velocity(x, f));
        for (i = 0; i < SDSEF_DIM; ++i) printf("%.17g ", f[i]);
        printf("%.17g ", sdsef_potential(x));
        for (i = 0; i < SDSEF_DIM; ++i) y[i] = x[i];
        printf("%d ", sdsef_step(y, dt));
        for (i = 0; i < SDSEF_DIM; ++i) printf("%.17g ", y[i]);
        for (i = 0; i < SDSEF_DIM; ++i) y[i] = x[i];
        printf("%d ", sdsef_step_rk4(y, dt));
        for (i = 0; i < SDSEF_DIM; ++i) printf("%.17g ", y[i]);
        printf("\n");
    }
}
"""


def build_nonfinite_driver(policy, tmp_path):
    out = tmp_path / "gen"
    export_c(policy, out)
    (tmp_path / "nf.c").write_text(NONFINITE_DRIVER)
    exe = tmp_path / "nf"
    res = subprocess.run(
        [
            CC,
            "-O2",
            "-std=c99",
            "-Wall",
            "-Werror",
            f"-I{out}",
            str(tmp_path / "nf.c"),
            str(out / "sdsef_model.c"),
            "-o",
            str(exe),
            "-lm",
        ],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr
    return exe


def run_nonfinite(exe, rows, n):
    text = "\n".join(" ".join("%.17g" % v for v in r) for r in rows) + "\n"
    res = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    out = [[float(t) for t in line.split()] for line in res.stdout.splitlines()]
    parsed = []
    for o in out:
        rc_v, f, V = int(o[0]), np.array(o[1 : 1 + n]), o[1 + n]
        rc_e, xe = int(o[2 + n]), np.array(o[3 + n : 3 + 2 * n])
        rc_r, xr = int(o[3 + 2 * n]), np.array(o[4 + 2 * n : 4 + 3 * n])
        parsed.append((rc_v, f, V, rc_e, xe, rc_r, xr))
    return parsed


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['n_dim']}d-{c['potential']}")
def test_c_refuses_non_finite_states(tmp_path, case):
    n = case["n_dim"]
    path, demos = saved_model(tmp_path, n, potential=case["potential"], speed=case["speed"], seed=n)
    policy = rt.load(path).with_max_speed(1.0)
    exe = build_nonfinite_driver(policy, tmp_path)
    header = (tmp_path / "gen" / "sdsef_model.h").read_text()
    assert "#define SDSEF_ERR_NONFINITE 1" in header and "#define SDSEF_ERR_OVERFLOW 2" in header
    good = random_points(demos, 1)[0]
    rows = []
    for bad in (np.nan, np.inf, -np.inf):
        for i in range(n):
            x = good.copy()
            x[i] = bad
            rows.append([*x, 0.01])
    rows.append([*good, np.nan])  # a non-finite dt
    rows.append([*good, 0.01])  # a good state
    results = run_nonfinite(exe, rows, n)
    for (rc_v, f, V, rc_e, xe, rc_r, xr), row in zip(results[:-2], rows[:-2]):
        x = np.array(row[:n])
        assert rc_v == 1 and np.array_equal(f, np.zeros(n))
        assert math.isnan(V)
        assert rc_e == 1 and rc_r == 1
        np.testing.assert_array_equal(xe, x)  # unchanged (NaN compares equal here)
        np.testing.assert_array_equal(xr, x)
    rc_v, f, V, rc_e, xe, rc_r, xr = results[-2]  # dt = NaN: the steps' own code (was ERR_NONFINITE)
    assert rc_v == 0 and np.all(np.isfinite(f)) and math.isfinite(V)
    assert rc_e == rc_r == header_codes(header)["DT"]
    np.testing.assert_array_equal(xe, good)
    np.testing.assert_array_equal(xr, good)
    rc_v, f, V, rc_e, xe, rc_r, xr = results[-1]
    assert (rc_v, rc_e, rc_r) == (0, 0, 0)
    assert rel_err(f, policy.velocity(good[None])[0]) <= 1e-9


def header_codes(header: str) -> dict[str, int]:
    """``{NAME: value}`` of every ``#define <P>_ERR_<NAME> <value>`` of a generated header."""
    found = re.findall(r"^#define \w+?_ERR_(\w+) (\S+)", header, flags=re.M)
    assert len({name for name, _ in found}) == len(found), found  # each defined once
    return {name: int(value) for name, value in found}


def test_error_codes_are_distinct_nonzero_and_the_table(tmp_path):
    from sdsef.export_c.header import ERROR_CODES

    path, _ = saved_model(tmp_path, 2, seed=6)
    h, _ = export_c(rt.load(path), tmp_path / "gen")
    codes = header_codes(h.read_text())
    assert set(codes) == {"NONFINITE", "OVERFLOW", "DT", "OBSTACLE", "INSIDE"}  # the pose ones: test_export_c_pose
    assert len(set(codes.values())) == len(codes) and 0 not in codes.values()
    assert codes == {name: ERROR_CODES[name][0] for name in codes}
    assert len({code for code, _ in ERROR_CODES.values()}) == len(ERROR_CODES)


BAD_DTS = [0.0, -0.0, -1.0, -1e-300, math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['n_dim']}d-{c['potential']}")
def test_c_steps_refuse_the_dt_the_runtime_refuses(tmp_path, case):
    n = case["n_dim"]
    path, demos = saved_model(tmp_path, n, potential=case["potential"], speed=case["speed"], seed=n)
    policy = rt.load(path)
    exe = build_nonfinite_driver(policy, tmp_path)
    codes = header_codes((tmp_path / "gen" / "sdsef_model.h").read_text())
    good = random_points(demos, 1)[0]
    dts = BAD_DTS + [5e-324, 1e-300, 0.01]
    results = run_nonfinite(exe, [[*good, dt] for dt in dts], n)
    for dt, (_rc_v, _f, _V, rc_e, xe, rc_r, xr) in zip(dts, results):
        try:
            policy.step(good, dt)
            refused = False
        except ConfigError as e:
            refused = "dt" in str(e)
        assert refused == (not (dt > 0 and math.isfinite(dt))), dt  # the rule both follow
        for rc, x_after in ((rc_e, xe), (rc_r, xr)):
            if refused:
                assert rc == codes["DT"], (dt, rc)
                np.testing.assert_array_equal(x_after, good)  # unchanged, as documented
            else:
                assert rc == 0 and np.all(np.isfinite(x_after)), (dt, rc)
    # x is checked before dt, as the runtime checks it: a NaN state with dt = 0 is ERR_NONFINITE.
    bad_x = good.copy()
    bad_x[0] = math.nan
    _, _, _, rc_e, _, rc_r, _ = run_nonfinite(exe, [[*bad_x, 0.0]], n)[0]
    assert rc_e == rc_r == codes["NONFINITE"]
    with pytest.raises(ValueError, match="not finite"):
        policy.step(bad_x, 0.0)


def test_c_reports_overflow_at_finite_states(tmp_path):
    path, demos = saved_model(tmp_path, 2, seed=4)
    policy = rt.load(path)
    exe = build_nonfinite_driver(policy, tmp_path)
    rows = [[1e308, -1e308, 0.01], [1e300, 1e300, 0.01], [0.5, 0.5, 1e308]]
    results = run_nonfinite(exe, rows, 2)
    assert results[0][0] == 2  # (x - goal) * scale overflows
    for rc_v, f, _V, rc_e, xe, rc_r, xr in results:
        assert rc_v in (0, 2)
        if rc_v == 2:
            assert np.array_equal(f, np.zeros(2))
        else:
            assert np.all(np.isfinite(f))
        for rc, x_after in ((rc_e, xe), (rc_r, xr)):
            assert rc in (0, 2) and np.all(np.isfinite(x_after))
    # A huge step overflows the new state: refused, x unchanged.
    rc_v, f, _V, rc_e, xe, rc_r, xr = run_nonfinite(exe, [[*random_points(demos, 1)[0], 1e308]], 2)[0]
    assert rc_v == 0 and np.any(f != 0)
    if np.any(np.abs(f) > 1.0):
        assert rc_e == 2 and rc_r == 2


@pytest.mark.parametrize("tables", [True, False], ids=["tables", "exact"])
def test_huge_finite_weights_export_finite_literals(tmp_path, tables):
    """Weights at the loader's magnitude cap: the tables stay finite (or the export refuses); C never returns NaN with rc 0."""
    path, demos = saved_model(tmp_path, 2, seed=5)
    bad = _write_modified(tmp_path, path, layer3__shift_weights=MAX_MAGNITUDE)
    policy = rt.load(bad, tables=tables)
    try:
        files = export_c(policy, tmp_path / "gen")
    except ModelFileError as e:
        assert str(e).startswith("cannot export: ")
        return
    assert_safe_files(files)
    exe = build_nonfinite_driver(policy, tmp_path)
    rows = [[*x, 0.01] for x in random_points(demos, 50)]
    for rc_v, f, _V, _rc_e, _xe, _rc_r, _xr in run_nonfinite(exe, rows, 2):
        assert rc_v in (0, 2)
        assert np.all(np.isfinite(f))
        if rc_v == 2:
            assert np.array_equal(f, np.zeros(2))
