"""Demonstration disagreement: hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from sdsef.core.errors import ConfigError
from sdsef.data.consistency import disagreement
from sdsef.data.demos import Demonstrations


def _line(start, end, n=101):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(start) + t * (np.asarray(end) - np.asarray(start))


def test_identical_demos_do_not_disagree():
    d = Demonstrations((_line([0, 0], [1, 1]), _line([0, 0], [1, 1])), dt=0.01)
    # Within less than the sample spacing, each sample's only neighbour is its twin.
    result = disagreement(d, radius=0.005)
    assert result.relative == pytest.approx(0.0, abs=1e-12)
    assert result.fraction == 1.0
    # Wider, the resting final sample (velocity 0) is a neighbour of the last few.
    assert 0.0 < disagreement(d, radius=0.03).relative < 0.01


def test_one_line_traversed_both_ways_disagrees_by_four():
    # v against -v: |v - (-v)|^2 / |v|^2 = 4 wherever the paths overlap. The
    # final samples (zero velocity) and their neighbours pull it a little off 4.
    d = Demonstrations((_line([0, 0], [1, 1]), _line([1, 1], [0, 0])), dt=0.01)
    result = disagreement(d, radius=0.015)
    assert 3.8 < result.relative < 4.1
    assert result.fraction == 1.0


def test_demos_that_never_meet_have_no_neighbours():
    d = Demonstrations((_line([0, 0], [1, 0]), _line([0, 1], [1, 1])), dt=0.01)
    assert tuple(disagreement(d)) == (0.0, 0.0)


def test_half_overlapping_demos_count_only_the_shared_part():
    # Two demos share their second half (same velocity there) and run apart before.
    a = np.concatenate([_line([0, 0], [1, 0], 51)[:-1], _line([1, 0], [2, 0], 51)])
    b = np.concatenate([_line([0, 1], [1, 0], 51)[:-1], _line([1, 0], [2, 0], 51)])
    result = disagreement(Demonstrations((a, b), dt=0.01), radius=0.01)
    assert 0.45 < result.fraction < 0.55
    assert result.relative < 0.05


def test_a_bad_radius_is_refused():
    d = Demonstrations((_line([0, 0], [1, 1]),), dt=0.01)
    with pytest.raises(ConfigError, match="radius"):
        disagreement(d, radius=0.0)
