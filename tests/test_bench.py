"""The benchmark command and fitting many skills: same results, every output file, clean errors."""

from __future__ import annotations

import csv
import json

import jax
import numpy as np
import pytest

from helpers import synthetic_demos
from sdsef import bench
from sdsef.cli import main
from sdsef.cli.app import use_compilation_cache
from sdsef.model.policy import ModelConfig
from sdsef.parallel.fits import fit_many
from sdsef.training import FitConfig, train

TINY = ModelConfig(n_layers=2, n_features=16)
SHAPES = ["Angle", "Leaf_2"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# An invented table (not measured numbers) in the layout of ../shared/reference/lasa_reference.md.
FAKE_REFERENCE = """\
# Reference

| shape | epochs | train s | s/epoch | RMSE | avg DTWD | Fréchet |
|---|---|---|---|---|---|---|
| Angle | 10 | 111 | 0.5* | 1.25 | 2.50 | 3.75 |
| Other | 10 | 222 | 0.5 | 9.00 | 9.00 | 9.00 |

More text.
"""


def _same_policies(a, b, atol=1e-6):
    for la, lb in zip(jax.tree.leaves(a.policy), jax.tree.leaves(b.policy), strict=True):
        np.testing.assert_allclose(np.asarray(la), np.asarray(lb), atol=atol, rtol=1e-5)


@pytest.mark.slow
def test_fit_many_matches_fitting_each_alone_in_and_out_of_process():
    # As the CLI does: the workers take the cache settings over and need not compile again.
    use_compilation_cache()
    demos = [synthetic_demos(2, seed=0), synthetic_demos(2, n_demos=2, length=50, seed=1)]
    config = FitConfig(model=TINY, steps=30, chunk=10, progress=False)
    alone = [train(d, config) for d in demos]
    arrived = []
    sequential = fit_many(demos, config, workers=1)
    pooled = fit_many(demos, config, workers=2, on_result=lambda i, r: arrived.append(i))
    assert sorted(arrived) == [0, 1]
    for a, s, p in zip(alone, sequential, pooled, strict=True):
        _same_policies(a, s)
        _same_policies(a, p)
        assert a.n_steps == s.n_steps == p.n_steps
        assert a.best_loss == pytest.approx(p.best_loss, rel=1e-5)
        assert p.stop_reason == a.stop_reason
        assert isinstance(jax.tree.leaves(p.policy)[0], jax.Array)  # back as JAX arrays


def test_fit_many_rejects_bad_arguments():
    from sdsef.core.errors import ConfigError

    demos = [synthetic_demos(2)]
    with pytest.raises(ConfigError, match="workers"):
        fit_many(demos, workers=0)
    with pytest.raises(ConfigError, match="configurations"):
        fit_many(demos, [FitConfig(), FitConfig()])
    assert fit_many([], workers=2) == []


def test_reference_table_is_parsed_and_a_missing_file_is_an_error(tmp_path):
    from sdsef.core.errors import ConfigError

    table = bench.parse_reference_table(FAKE_REFERENCE)
    assert set(table) == {"Angle", "Other"}
    assert table["Angle"]["rmse"] == 1.25 and table["Angle"]["dtwd"] == 2.5
    assert table["Angle"]["frechet"] == 3.75 and table["Angle"]["train_seconds"] == 111
    assert table["Angle"]["s_epoch"] == 0.5  # the footnote mark is dropped
    assert bench.parse_reference_table("no table here\n| a | b |\n") == {}
    (tmp_path / "ref.md").write_text(FAKE_REFERENCE, encoding="utf-8")
    assert bench.read_reference(tmp_path / "ref.md") == table
    # Named explicitly, a reference that is not there (or holds no table) is a mistake, not "no table".
    with pytest.raises(ConfigError, match=r"absent\.md: no such reference table"):
        bench.read_reference(tmp_path / "absent.md")
    (tmp_path / "prose.md").write_text("no table here\n| a | b |\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="no markdown table"):
        bench.read_reference(tmp_path / "prose.md")
    assert bench.read_reference(None) == {}


@pytest.mark.slow
def test_bench_lasa_writes_every_file(tmp_path, capsys):
    reference = tmp_path / "reference.md"
    reference.write_text(FAKE_REFERENCE, encoding="utf-8")
    out = tmp_path / "out"
    args = ["bench", "lasa", "--shapes", *SHAPES, "--steps", "30", "--starts", "50",
            "--layers", "2", "--features", "16", "--reference", str(reference), "--out", str(out), "-q"]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "2 shapes" in printed and "results.md" in printed

    expected = ["results.json", "results.csv", "results.md", "boxplot.png", "fields.png"]
    expected += [f"shape_{name}.png" for name in SHAPES] + [f"model_{name}.sdsef" for name in SHAPES]
    for name in expected:
        assert (out / name).is_file(), name
        if name.endswith(".png"):
            assert (out / name).read_bytes()[:8] == PNG_MAGIC, name
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporary files

    assert main(["evaluate", str(out / "model_Angle.sdsef")]) == 0  # the model knows its data
    doc = json.loads((out / "results.json").read_text())
    assert [r["shape"] for r in doc["shapes"]] == SHAPES
    for row in doc["shapes"]:
        assert set(bench.CSV_COLUMNS) <= set(row)
        for m in ("rmse", "dtwd", "frechet"):
            assert len(row[f"{m}_per_demo"]) == 7
            assert row[m] == pytest.approx(np.mean(row[f"{m}_per_demo"]))
        assert row["n_steps"] <= 30 and row["stability_n_starts"] == 50
        assert 0.0 <= row["stability_fraction_reached"] <= 1.0
    assert doc["summary"]["rmse"]["n"] == 14
    assert doc["config"]["model"]["n_layers"] == 2
    assert {"cpu", "cpu_count", "jax", "gpu", "devices", "workers"} <= set(doc["environment"])
    assert doc["reference"]["shapes"] == {"Angle": bench.parse_reference_table(FAKE_REFERENCE)["Angle"]}

    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["shape"] for r in rows] == SHAPES
    assert tuple(rows[0]) == bench.CSV_COLUMNS
    assert len(rows[1]["frechet_per_demo"].split(";")) == 7
    assert float(rows[0]["rmse"]) == pytest.approx(doc["shapes"][0]["rmse"], rel=1e-6)

    md = (out / "results.md").read_text()
    for name in SHAPES:
        assert f"| {name} |" in md
    assert "median" in md and "14 demonstrations" in md and "total wall time" in md
    assert "ref RMSE" in md and "| 1.25 | 2.50 | 3.75 | 111 |" in md  # the reference, side by side
    # Without a reference table the reference columns are left out.
    plain = bench.render_markdown({**doc, "reference": {"path": None, "shapes": {}}})
    assert "ref RMSE" not in plain and "| Angle |" in plain


@pytest.mark.parametrize(
    "argv, message",
    [
        (["bench", "kitti"], "unknown benchmark suite"),
        (["bench", "lasa", "--shapes", "Angel"], "unknown LASA shape"),
        (["bench", "lasa", "--shapes", "Angle", "Angle"], "twice"),
        (["bench", "lasa", "--workers", "0"], "workers"),
        (["bench", "lasa", "--starts", "0"], "start"),
        (["bench", "lasa", "--steps", "0"], "steps"),
        (["bench", "lasa", "--reference", "absent.md"], "absent.md: no such reference table"),
    ],
)
def test_bench_errors_are_one_line_and_write_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()


# -- benchmarks/robottasks.py ----------------------------------------------------


def _robottasks_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "robottasks.py"
    spec = importlib.util.spec_from_file_location("robottasks_benchmark", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, path


def _task_row(**kw):
    row = dict(
        shape="pouring", demo_disagreement=0.19, fit_seconds=30.0, n_steps=2989, stop_reason="steps",
        rewinds=0, best_step=1980, rmse=3.1, dtwd=1.27, dtwd_percent_of_range=2.0, frechet=2.8,
        largest_range=62.28, stability_fraction_reached=1.0, stability_max_final_distance=0.6,
    )  # fmt: skip
    return {**row, **kw}


def test_robottasks_acceptance_flags_each_miss_and_only_misses():
    script, _ = _robottasks_script()
    assert script.misses(_task_row()) == []  # exactly at the bounds passes
    assert script.misses(_task_row(fit_seconds=60.5)) == ["fit 60.5 s > 60 s"]
    assert script.misses(_task_row(dtwd_percent_of_range=2.03)) == ["avg DTWD 2.03 % of range > 2 %"]
    assert script.misses(_task_row(stability_fraction_reached=0.999)) == ["only 99.9% of random starts converged"]
    assert len(script.misses(_task_row(fit_seconds=61, dtwd_percent_of_range=3, stability_fraction_reached=0.5))) == 3


def _robottasks_doc(rows, seeds):
    from dataclasses import asdict

    config = FitConfig(model=ModelConfig(potential="soft-l2", epsilon=0.2))
    return dict(
        data="/data", n_starts=1000, wall_seconds=1.0, config=asdict(config), seeds=seeds, tasks=rows,
        environment=dict(cpu="cpu", cpu_count=2, workers=1, jax="0", backend="cpu", sdsef="0"),
    )  # fmt: skip


def test_robottasks_table_names_the_setting_and_marks_misses():
    script, _ = _robottasks_script()
    rows = [_task_row(shape="openbox", seed=3), _task_row(dtwd_percent_of_range=2.11, seed=3)]
    table = script.render(_robottasks_doc(rows, seeds=[3]))
    assert "potential soft-l2 (ε 0.2), seeds 3." in table
    lines = [line for line in table.splitlines() if line.startswith(("| openbox", "| pouring"))]
    assert lines[0].startswith("| openbox | 3 |") and lines[0].endswith("| pass |")
    assert "**avg DTWD 2.11 % of range > 2 %**" in lines[1]
    assert len(lines) == 2  # one seed: no summary over seeds


def test_robottasks_summary_over_seeds_counts_the_seeds_that_pass():
    script, _ = _robottasks_script()
    rows = [
        _task_row(seed=0, dtwd_percent_of_range=2.0, fit_seconds=31.0),
        _task_row(seed=1, dtwd_percent_of_range=2.6, fit_seconds=29.0),
        _task_row(seed=2, dtwd_percent_of_range=1.9, fit_seconds=30.0),
        _task_row(shape="scoop", seed=0, dtwd_percent_of_range=1.5),
        _task_row(shape="scoop", seed=1, dtwd_percent_of_range=1.7, stability_fraction_reached=0.99),
        _task_row(shape="scoop", seed=2, dtwd_percent_of_range=1.6),
    ]
    table = script.render(_robottasks_doc(rows, seeds=[0, 1, 2]))
    assert "seeds 0, 1, 2." in table
    assert "| pouring | 3 | 2.17 | 1.90 | 2.60 | 31.0 | 2 of 3 |" in table
    assert "| scoop | 3 | 1.60 | 1.50 | 1.70 | 30.0 | 2 of 3 |" in table  # seed 1 missed on stability


def test_robottasks_skips_cleanly_without_the_data(tmp_path):
    import os
    import subprocess
    import sys

    _, path = _robottasks_script()
    env = {**os.environ, "SDSEF_SHARED": str(tmp_path / "absent"), "PYTHONPATH": os.pathsep.join(sys.path)}
    res = subprocess.run(
        [sys.executable, str(path), "--out", str(tmp_path / "out")], capture_output=True, text=True, env=env
    )
    assert res.returncode == 0, res.stderr
    assert "robottasks benchmark skipped: data not found" in res.stdout
    assert not (tmp_path / "out").exists()
