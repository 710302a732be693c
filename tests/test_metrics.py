"""Tests of sdsef.analysis.metrics: hand-worked cases, properties, and reference libraries."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest

from sdsef.analysis import metrics
from sdsef.analysis.metrics import (
    average_dtw_distance,
    dtw_distance,
    frechet_distance,
    orientation_metrics,
    rmse,
    trajectory_metrics,
)
from sdsef.core import rotations
from sdsef.core.errors import DataError

# Shapes chosen to exercise the anti-diagonal sweep: single rows/columns, squares,
# and both orientations of a rectangle (the implementation transposes when Ta > Tb).
SHAPES = [(1, 1), (1, 5), (5, 1), (2, 2), (2, 7), (7, 2), (3, 3), (4, 9), (9, 4), (13, 13), (20, 31), (31, 20)]


def _curves(seed: int, ta: int, tb: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(ta, n)).cumsum(axis=0), rng.normal(size=(tb, n)).cumsum(axis=0)


def _reference_dp(a: np.ndarray, b: np.ndarray, combine) -> float:
    """Textbook cell-by-cell recursion, written independently of the vectorised sweep."""
    ta, tb = len(a), len(b)
    table = [[math.inf] * tb for _ in range(ta)]
    for i in range(ta):
        for j in range(tb):
            cost = math.dist(a[i], b[j])
            if i == 0 and j == 0:
                table[i][j] = cost
                continue
            best = min(
                table[i - 1][j] if i > 0 else math.inf,
                table[i][j - 1] if j > 0 else math.inf,
                table[i - 1][j - 1] if i > 0 and j > 0 else math.inf,
            )
            table[i][j] = combine(cost, best)
    return table[-1][-1]


# ---------------------------------------------------------------------------
# Hand-computed cases
# ---------------------------------------------------------------------------


def test_hand_1d_three_vs_two_points():
    # a = [0, 1, 2], b = [0, 2]; cost |a_i - b_j|:
    #          b0=0  b1=2
    #   a0=0    0     2
    #   a1=1    1     1
    #   a2=2    2     0
    # DTW:  D00=0, D01=2, D10=1, D11=1+min(1,2,0)=1, D20=3, D21=0+min(D11=1,D20=3,D10=1)=1
    # Frechet: F00=0, F01=2, F10=1, F11=max(1,min(1,2,0))=1, F20=2,
    #          F21=max(0, min(F11=1, F20=2, F10=1)) = 1
    a = np.array([[0.0], [1.0], [2.0]])
    b = np.array([[0.0], [2.0]])
    assert dtw_distance(a, b) == pytest.approx(1.0, abs=1e-15)
    assert average_dtw_distance(a, b) == pytest.approx(0.5, abs=1e-15)  # 1 / len(b)
    assert frechet_distance(a, b) == pytest.approx(1.0, abs=1e-15)


def test_hand_2d_three_vs_two_points():
    # a = (0,0),(1,0),(2,0); b = (0,1),(2,1); Euclidean costs:
    #            b0=(0,1)  b1=(2,1)
    #   a0        1         sqrt5
    #   a1        sqrt2     sqrt2
    #   a2        sqrt5     1
    # DTW: D00=1, D01=1+sqrt5, D10=1+sqrt2, D11=sqrt2+min(1+sqrt2, 1+sqrt5, 1)=1+sqrt2,
    #      D20=1+sqrt2+sqrt5, D21=1+min(D11, D20, D10)=2+sqrt2
    # Frechet: F00=1, F01=sqrt5, F10=sqrt2, F11=max(sqrt2, min(sqrt2, sqrt5, 1))=sqrt2,
    #          F20=sqrt5, F21=max(1, min(sqrt2, sqrt5, sqrt2))=sqrt2
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    b = np.array([[0.0, 1.0], [2.0, 1.0]])
    r2 = math.sqrt(2.0)
    assert dtw_distance(a, b) == pytest.approx(2.0 + r2, rel=1e-14)
    assert average_dtw_distance(a, b) == pytest.approx((2.0 + r2) / 2.0, rel=1e-14)
    assert frechet_distance(a, b) == pytest.approx(r2, rel=1e-14)


def test_hand_single_point_against_curve():
    # One point p=(0,0) against b = (3,4),(0,0),(6,8): the path must visit every b_j,
    # costs 5, 0, 10 -> DTW = 15, Frechet = 10.
    p = np.array([[0.0, 0.0]])
    b = np.array([[3.0, 4.0], [0.0, 0.0], [6.0, 8.0]])
    assert dtw_distance(p, b) == pytest.approx(15.0, rel=1e-15)
    assert dtw_distance(b, p) == pytest.approx(15.0, rel=1e-15)
    assert frechet_distance(p, b) == pytest.approx(10.0, rel=1e-15)
    assert frechet_distance(b, p) == pytest.approx(10.0, rel=1e-15)
    # The average divides by the number of points of the demonstration (second argument).
    assert average_dtw_distance(p, b) == pytest.approx(5.0, rel=1e-15)
    assert average_dtw_distance(b, p) == pytest.approx(15.0, rel=1e-15)


def test_hand_dtw_prefers_unit_weight_diagonal():
    # a = [0, 10], b = [1, 11]: costs 1 | 11 / 9 | 1.  With unit weights the diagonal
    # path (0,0)->(1,1) costs 1 + 1 = 2 (a diagonal weight of 2, as in dtw-python's
    # symmetric2, would give 3); the detours cost 1+11+1 or 1+9+1.
    a = np.array([[0.0], [10.0]])
    b = np.array([[1.0], [11.0]])
    assert dtw_distance(a, b) == pytest.approx(2.0, rel=1e-15)
    assert frechet_distance(a, b) == pytest.approx(1.0, rel=1e-15)


def test_hand_rmse():
    # errors (3,4) and (0,0): squared norms 25 and 0, mean 12.5 -> sqrt(12.5).
    # (Not the mean norm, 2.5, nor the per-coordinate RMS, sqrt(25/4) = 2.5.)
    a = np.array([[0.0, 0.0], [1.0, 1.0]])
    b = np.array([[3.0, 4.0], [1.0, 1.0]])
    assert rmse(a, b) == pytest.approx(math.sqrt(12.5), rel=1e-15)


def test_trajectory_metrics_keys_and_values():
    a, b = _curves(3, 17, 17, 2)
    out = trajectory_metrics(a, b)
    assert set(out) == {"rmse", "dtwd", "frechet"}
    assert all(type(v) is float for v in out.values())
    assert out["rmse"] == rmse(a, b)
    assert out["dtwd"] == pytest.approx(average_dtw_distance(a, b), rel=1e-15)
    assert out["frechet"] == pytest.approx(frechet_distance(a, b), rel=1e-15)


# ---------------------------------------------------------------------------
# Against an independent cell-by-cell recursion
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("ta,tb", SHAPES)
@pytest.mark.parametrize("n", [1, 2, 3])
def test_matches_reference_recursion(ta, tb, n):
    a, b = _curves(100 * ta + 10 * tb + n, ta, tb, n)
    assert dtw_distance(a, b) == pytest.approx(_reference_dp(a, b, lambda c, m: c + m), rel=1e-12)
    assert frechet_distance(a, b) == pytest.approx(_reference_dp(a, b, max), rel=1e-12)


# ---------------------------------------------------------------------------
# Linear memory: against a full-matrix reference, and the peak allocation
# ---------------------------------------------------------------------------


def _full_matrix_dp(cost: np.ndarray) -> tuple[float, float]:
    """(DTW, Fréchet) from the whole ``[Ta, Tb]`` cost matrix: the O(Ta·Tb)-memory textbook DP."""
    ta, tb = cost.shape
    dtw = np.full((ta + 1, tb + 1), np.inf)  # row / column 0: the +inf border
    fre = np.full((ta + 1, tb + 1), np.inf)
    dtw[0, 0] = fre[0, 0] = 0.0  # feeds exactly cost[0, 0] into cell (0, 0)
    for i in range(ta):
        for j in range(tb):
            dtw[i + 1, j + 1] = cost[i, j] + min(dtw[i, j + 1], dtw[i + 1, j], dtw[i, j])
            fre[i + 1, j + 1] = max(cost[i, j], min(fre[i, j + 1], fre[i + 1, j], fre[i, j]))
    return float(dtw[ta, tb]), float(fre[ta, tb])


def _euclidean_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1))


def _unit_quaternions(rng: np.random.Generator, t: int) -> np.ndarray:
    q = rng.normal(size=(t, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _random_shapes(count: int) -> list[tuple[int, int, int]]:
    rng = np.random.default_rng(24)
    shapes = [(1, 1, 1), (1, 17, 2), (17, 1, 3), (1, 40, 4), (40, 1, 1), (2, 33, 2), (33, 2, 4)]
    while len(shapes) < count:
        ta, tb = (int(x) for x in rng.integers(2, 60, size=2))
        if ta != tb:
            shapes.append((ta, tb, len(shapes) % 4 + 1))
    return shapes


def _close(got: float, want: float) -> bool:
    return abs(got - want) <= 1e-12 * max(abs(want), 1.0)


@pytest.mark.parametrize("ta,tb,n", _random_shapes(28))
def test_linear_memory_sweep_matches_full_matrix_dp(ta, tb, n):
    a, b = _curves(7000 + 97 * ta + tb, ta, tb, n)
    want_dtw, want_frechet = _full_matrix_dp(_euclidean_matrix(a, b))
    assert _close(dtw_distance(a, b), want_dtw)
    assert _close(average_dtw_distance(a, b), want_dtw / tb)
    assert _close(frechet_distance(a, b), want_frechet)
    # trajectory_metrics pairs points one to one: the leading min(Ta, Tb) of both.
    t = min(ta, tb)
    got = trajectory_metrics(a[:t], b[:t])
    want_dtw, want_frechet = _full_matrix_dp(_euclidean_matrix(a[:t], b[:t]))
    assert _close(got["dtwd"], want_dtw / t)
    assert _close(got["frechet"], want_frechet)


@pytest.mark.parametrize("t", [1, 2, 3, 8, 25, 61])
def test_orientation_metrics_match_full_matrix_dp(t):
    rng = np.random.default_rng(300 + t)
    qa, qb = _unit_quaternions(rng, t), _unit_quaternions(rng, t)
    cost = np.degrees(rotations.geodesic_angle(qa[:, None, :], qb[None, :, :]))  # the definition
    want_dtw, want_frechet = _full_matrix_dp(cost)
    got = orientation_metrics(qa, qb)
    assert _close(got["angle_rmse"], float(np.sqrt(np.mean(np.diagonal(cost) ** 2))))
    assert _close(got["angle_dtwd"], want_dtw / t)
    assert _close(got["angle_frechet"], want_frechet)


@pytest.mark.parametrize("cells,diagonals", [(1, 1), (40, 3), (300, 1000)])
def test_results_do_not_depend_on_the_cost_block_size(monkeypatch, cells, diagonals):
    # Blocks of one anti-diagonal, of a few, and of many: the very same numbers.
    cases = [_curves(5 + n, ta, tb, n) for ta, tb, n in [(37, 23, 3), (23, 37, 2), (1, 9, 1), (30, 30, 4)]]
    rng = np.random.default_rng(8)
    qa, qb = _unit_quaternions(rng, 29), _unit_quaternions(rng, 29)
    before = [(dtw_distance(a, b), frechet_distance(a, b)) for a, b in cases], orientation_metrics(qa, qb)
    monkeypatch.setattr(metrics, "_BLOCK_CELLS", cells)
    monkeypatch.setattr(metrics, "_BLOCK_DIAGONALS", diagonals)
    after = [(dtw_distance(a, b), frechet_distance(a, b)) for a, b in cases], orientation_metrics(qa, qb)
    assert after == before


def _peak_bytes(func, *args) -> int:
    tracemalloc.start()
    try:
        func(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_peak_memory_is_far_below_a_cost_matrix():
    # 3000 x 3000 doubles would be 72 MB for the cost matrix alone (and 288 MB for the
    # [T, T, 4] quaternion products); the sweep holds O(Ta + Tb) plus one cost block.
    a, b = _curves(1, 3000, 3000, 3)
    assert _peak_bytes(trajectory_metrics, a, b) < 6e6
    assert _peak_bytes(dtw_distance, a, b[:1000]) < 6e6
    rng = np.random.default_rng(2)
    assert _peak_bytes(orientation_metrics, _unit_quaternions(rng, 1500), _unit_quaternions(rng, 1500)) < 12e6


@pytest.mark.slow
def test_peak_memory_of_20000_samples_stays_under_50_mb():
    # The cost matrix would be 3.2 GB.
    a, b = _curves(2, 20_000, 20_000, 3)
    assert _peak_bytes(trajectory_metrics, a, b) < 50e6


# ---------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_identical_curves_are_at_distance_zero(n):
    a, _ = _curves(n, 25, 1, n)
    assert rmse(a, a.copy()) == 0.0
    assert dtw_distance(a, a.copy()) == 0.0
    assert average_dtw_distance(a, a.copy()) == 0.0
    assert frechet_distance(a, a.copy()) == 0.0


@pytest.mark.parametrize("ta,tb", SHAPES)
def test_symmetry(ta, tb):
    a, b = _curves(7 * ta + tb, ta, tb, 2)
    assert dtw_distance(a, b) == pytest.approx(dtw_distance(b, a), rel=1e-12)
    assert frechet_distance(a, b) == pytest.approx(frechet_distance(b, a), rel=1e-12)


@pytest.mark.parametrize("ta,tb", SHAPES)
@pytest.mark.parametrize("n", [2, 3])
def test_frechet_bounds(ta, tb, n):
    a, b = _curves(11 * ta + tb + n, ta, tb, n)
    f = frechet_distance(a, b)
    pairwise = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    endpoints = max(np.linalg.norm(a[0] - b[0]), np.linalg.norm(a[-1] - b[-1]))
    assert f >= endpoints - 1e-12
    assert f <= pairwise.max() + 1e-12
    # Every path visits at least max(Ta, Tb) cells, each no cheaper than the path's
    # cheapest cell; and the max along a path never exceeds its sum.
    assert f <= dtw_distance(a, b) + 1e-12
    assert dtw_distance(a, b) >= max(ta, tb) * pairwise.min() - 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_reparametrisation_with_repeated_points_is_free(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(15, 3)).cumsum(axis=0)
    repeats = rng.integers(1, 4, size=len(a))  # every point kept, some repeated
    b = np.repeat(a, repeats, axis=0)
    assert len(b) > len(a)
    assert dtw_distance(a, b) == 0.0
    assert dtw_distance(b, a) == 0.0
    assert frechet_distance(a, b) == 0.0


def test_translation_shifts_rmse_by_the_offset_norm():
    a, _ = _curves(5, 30, 1, 3)
    offset = np.array([1.0, -2.0, 2.0])  # norm 3
    assert rmse(a + offset, a) == pytest.approx(3.0, rel=1e-12)
    assert frechet_distance(a + offset, a) == pytest.approx(3.0, rel=1e-12)


def test_accepts_lists_and_does_not_modify_inputs():
    a = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    b = np.array([[0.0, 1.0], [2.0, 1.0]])
    b_before = b.copy()
    assert frechet_distance(a, b) == pytest.approx(math.sqrt(2.0), rel=1e-14)
    np.testing.assert_array_equal(b, b_before)


def test_long_curves_match_reference_in_rectangular_band():
    # A longer, strongly rectangular pair, so that the sweep runs through all three
    # phases (growing, full-width and shrinking diagonals) many times over.
    a, b = _curves(42, 60, 9, 2)
    assert dtw_distance(a, b) == pytest.approx(_reference_dp(a, b, lambda c, m: c + m), rel=1e-12)
    assert frechet_distance(a, b) == pytest.approx(_reference_dp(a, b, max), rel=1e-12)


# ---------------------------------------------------------------------------
# Reference libraries (test-only dependencies)
# ---------------------------------------------------------------------------

LIB_CASES = [
    (seed, ta, tb, n)
    for seed, (ta, tb) in enumerate([(5, 5), (12, 30), (47, 19), (64, 64), (80, 33), (1, 9)])
    for n in (2, 3)
]


@pytest.mark.parametrize("seed,ta,tb,n", LIB_CASES)
def test_dtw_matches_dtw_python_symmetric1(seed, ta, tb, n):
    dtw = pytest.importorskip("dtw")
    a, b = _curves(1000 + seed, ta, tb, n)
    # symmetric1: g[i,j] = d[i,j] + min(g[i-1,j-1], g[i,j-1], g[i-1,j]), un-normalised.
    expected = dtw.dtw(a, b, dist_method="euclidean", step_pattern=dtw.symmetric1).distance
    assert dtw_distance(a, b) == pytest.approx(expected, rel=1e-9)
    assert average_dtw_distance(a, b) == pytest.approx(expected / tb, rel=1e-9)


@pytest.mark.parametrize("seed,ta,tb,n", LIB_CASES)
def test_frechet_matches_similaritymeasures(seed, ta, tb, n):
    sm = pytest.importorskip("similaritymeasures")
    a, b = _curves(2000 + seed, ta, tb, n)
    assert frechet_distance(a, b) == pytest.approx(sm.frechet_dist(a, b), rel=1e-9)


# ---------------------------------------------------------------------------
# Input validation
# ---------------------------------------------------------------------------

GOOD = np.zeros((4, 2))

BAD_INPUTS = [
    (np.zeros(4), "2-D"),
    (np.zeros((4, 2, 1)), "2-D"),
    (np.zeros((0, 2)), "non-empty"),
    (np.zeros((4, 0)), "non-empty"),
    (np.array([[0.0, np.nan], [1.0, 1.0]]), "non-finite"),
    (np.array([[0.0, np.inf], [1.0, 1.0]]), "non-finite"),
    (np.zeros((4, 3)), "dimension"),
    ([["x", "y"]], "numeric"),
]


@pytest.mark.parametrize("func", [rmse, dtw_distance, average_dtw_distance, frechet_distance, trajectory_metrics])
@pytest.mark.parametrize("bad,fragment", BAD_INPUTS)
@pytest.mark.parametrize("side", ["a", "b"])
def test_invalid_inputs_raise_one_line_value_error(func, bad, fragment, side):
    args = (bad, GOOD) if side == "a" else (GOOD, bad)
    with pytest.raises(ValueError, match=fragment) as info:
        func(*args)
    assert isinstance(info.value, DataError)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("func", [rmse, trajectory_metrics])
def test_length_mismatch_is_rejected_where_pairing_is_point_by_point(func):
    with pytest.raises(ValueError) as info:
        func(np.zeros((4, 2)), np.zeros((5, 2)))
    msg = str(info.value)
    assert "(4, 2)" in msg and "(5, 2)" in msg
    assert "\n" not in msg


def test_length_mismatch_is_fine_for_warping_metrics():
    a, b = _curves(9, 4, 5, 2)
    for func in (dtw_distance, average_dtw_distance, frechet_distance):
        assert math.isfinite(func(a, b))


# -- orientations -------------------------------------------------------------


def _about_z(degrees: np.ndarray) -> np.ndarray:
    half = np.radians(degrees) / 2
    return np.stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)], axis=1)


def test_orientation_metrics_about_one_axis_are_the_metrics_of_the_angles():
    # Rotations about one axis, less than 180 degrees apart: the geodesic angle between two
    # of them is the difference of their angles, so every metric is that of the angle curves.
    rng = np.random.default_rng(3)
    a = np.cumsum(rng.uniform(0, 2, 40)) - 20
    b = np.cumsum(rng.uniform(0, 2, 40)) - 25
    got = orientation_metrics(_about_z(a), _about_z(b))
    want = trajectory_metrics(a[:, None], b[:, None])
    assert got["angle_rmse"] == pytest.approx(want["rmse"], rel=1e-9)
    assert got["angle_dtwd"] == pytest.approx(want["dtwd"], rel=1e-9)
    assert got["angle_frechet"] == pytest.approx(want["frechet"], rel=1e-9)


def test_orientation_metrics_ignore_quaternion_signs_and_see_90_degrees():
    q = _about_z(np.array([0.0, 30.0, 60.0]))
    flipped = q * np.array([[1.0], [-1.0], [1.0]])
    assert orientation_metrics(q, flipped) == {"angle_rmse": 0.0, "angle_dtwd": 0.0, "angle_frechet": 0.0}
    x90 = np.tile([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0], (3, 1))
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    assert orientation_metrics(x90, identity)["angle_frechet"] == pytest.approx(90.0, rel=1e-12)


def test_orientation_metrics_refuse_non_unit_quaternions_and_other_shapes():
    good = _about_z(np.zeros(5))
    bad = good.copy()
    bad[2] *= 1.01
    with pytest.raises(DataError, match=r"qb: quaternion at sample 2 has norm 1\.01"):
        orientation_metrics(good, bad)
    with pytest.raises(DataError, match=r"quaternions \[T, 4\]"):
        orientation_metrics(good[:, :3], good[:, :3])
