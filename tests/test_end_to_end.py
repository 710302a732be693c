"""End to end on real LASA data with the default settings (slow: a real fit)."""

from __future__ import annotations

import json

import pytest

from sdsef.cli import main
from sdsef.io import load
from sdsef.data import load_lasa
from sdsef.stability import check_convergence

# The authors' implementation, ../shared/reference/lasa_reference.md (LASA units).
REFERENCE = {"Angle": {"rmse": 6.45, "dtwd": 2.00, "frechet": 4.72}}


@pytest.mark.slow
def test_default_fit_beats_the_reference_and_converges_from_everywhere(tmp_path):
    model = tmp_path / "angle.sdsef"
    report = tmp_path / "angle.json"
    assert main(["fit", "lasa:Angle", "--out", str(model), "-q"]) == 0
    assert main(["evaluate", str(model), "--json", str(report)]) == 0
    metrics = json.loads(report.read_text())
    for key, limit in REFERENCE["Angle"].items():
        assert metrics[key] <= limit, f"{key} {metrics[key]:.3f} > reference {limit}"

    # The guarantee, numerically: 1000 random starts in a box 3x the data range.
    stability = check_convergence(load(model), load_lasa("Angle"), n_starts=1000, box_factor=3.0)
    assert stability.fraction_reached == 1.0, stability
