"""ModelConfig.normalization: one scale per axis ("per-axis", the paper's) or one for the positions ("shared")."""

from __future__ import annotations

import numpy as np
import pytest

from sdsef.core.errors import ConfigError
from sdsef.core.normalization import Normalizer, normalization_groups
from sdsef.data import Demonstrations
from sdsef.model.policy import ModelConfig
from sdsef.training import FitConfig, initial_policy


def _thin_box_demos() -> Demonstrations:
    # A motion 60 units long and 12 across, like RoboTasks' bottle2shelf in cm.
    t = np.linspace(0.0, 1.0, 50)[:, None]
    paths = [np.hstack([6.0 * np.sin(3 * t) + k, 60.0 * (1 - t), 10.0 + 3.0 * t * k]) for k in (0.0, 1.0, 2.0)]
    for p in paths:
        p[-1] = [0.0, 0.0, 10.0]
    return Demonstrations(tuple(paths), dt=0.1, name="thin")


def test_shared_groups_every_axis_not_in_a_group_of_the_data():
    assert normalization_groups((), 3, "shared") == ((0, 1, 2),)
    assert normalization_groups((), 3, "per-axis") == ()
    # A pose chart: its Gibbs axes keep their own group, the positions get one.
    assert normalization_groups(((3, 4, 5),), 6, "shared") == ((3, 4, 5), (0, 1, 2))
    assert normalization_groups(((3, 4, 5),), 6, "per-axis") == ((3, 4, 5),)
    assert normalization_groups(((1, 2),), 3, "shared") == ((1, 2),)  # one axis left: nothing to share
    with pytest.raises(ValueError, match="unknown normalization 'iso'"):
        normalization_groups((), 3, "iso")
    with pytest.raises(ConfigError, match="unknown normalization 'iso'; choose one of per-axis, shared"):
        ModelConfig(normalization="iso")


def test_shared_normalisation_keeps_the_shape_of_the_data_box():
    demos = _thin_box_demos()
    points = np.concatenate(demos.trajectories)
    span = np.ptp(points, axis=0)
    shared = initial_policy(demos, FitConfig(model=ModelConfig(normalization="shared"), progress=False)).normalizer
    scale = np.asarray(shared.scale)
    assert scale[0] == scale[1] == scale[2] == pytest.approx(1.0 / span.max())
    x = Normalizer(np.asarray(shared.scale), np.asarray(shared.offset)).normalize(points)
    np.testing.assert_allclose(np.ptp(x, axis=0), span / span.max(), rtol=1e-6)  # 0.2 across, 1 along
    np.testing.assert_allclose(x.max(axis=0) + x.min(axis=0), 0.0, atol=1e-6)  # centred in [-0.5, 0.5]
    assert ModelConfig().normalization == "per-axis"  # the paper's, the default
    per_axis = initial_policy(demos, FitConfig(progress=False))
    np.testing.assert_allclose(np.asarray(per_axis.normalizer.scale), 1.0 / span, rtol=1e-6)


def test_the_command_line_passes_the_choice_to_the_fit():
    from sdsef.cli.app import build_parser
    from sdsef.cli.fit import _fit_config

    parser = build_parser()
    default = _fit_config(parser.parse_args(["fit", "lasa:Angle", "--out", "a.sdsef"]))
    chosen = _fit_config(
        parser.parse_args(["fit", "lasa:Angle", "--out", "a.sdsef", "--normalization", "shared", "--funnel", "0"])
    )
    assert default.model.normalization == "per-axis" and chosen.model.normalization == "shared"
    assert default.funnel_width == 0.05 and chosen.funnel_width is None  # --funnel 0: the demos alone
    bench = parser.parse_args(["bench", "lasa", "--normalization", "shared"])
    assert bench.normalization == "shared"
