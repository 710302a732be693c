"""Similarity between a reproduced trajectory and a demonstration.

All metrics take a reproduction ``a`` of shape ``[Ta, n]`` and a demonstration
``b`` of shape ``[Tb, n]`` (any dimension ``n >= 1``) and use the Euclidean
point distance ``d(i, j) = ||a_i - b_j||_2``.

``rmse(a, b)``
    Point-by-point root-mean-square error; defined only when ``Ta == Tb = T``::

        RMSE = sqrt( (1/T) * sum_t ||a_t - b_t||^2 )

``dtw_distance(a, b)``
    Dynamic time warping (Sakoe & Chiba 1978, "Dynamic programming algorithm
    optimization for spoken word recognition") with unit step weights: the
    minimum, over monotone warping paths ``p`` from ``(0, 0)`` to
    ``(Ta-1, Tb-1)`` with steps ``(1,0), (0,1), (1,1)``, of the *sum* of
    ``d(i, j)`` over the cells of the path.  Recursion::

        D(0, 0) = d(0, 0)
        D(i, j) = d(i, j) + min(D(i-1, j), D(i, j-1), D(i-1, j-1))
        DTW     = D(Ta-1, Tb-1)

    (This is ``dtw-python``'s ``symmetric1`` step pattern, un-normalised.)

``average_dtw_distance(a, b)``
    ``dtw_distance(a, b) / Tb`` -- divided by the number of points of the
    demonstration ``b`` (the "DTWD" of the SDS-EF evaluation).

``frechet_distance(a, b)``
    Discrete Fréchet distance (Eiter & Mannila 1994, "Computing discrete
    Fréchet distance", Tech. Rep. CD-TR 94/64, TU Wien): the minimum over the
    same warping paths of the *maximum* of ``d(i, j)`` along the path::

        F(0, 0) = d(0, 0)
        F(i, j) = max(d(i, j), min(F(i-1, j), F(i, j-1), F(i-1, j-1)))
        Frechet = F(Ta-1, Tb-1)

Implementation: the full ``[Ta, Tb]`` cost matrix is computed with numpy, and
the dynamic programme is swept one anti-diagonal ``i + j = k`` at a time; every
cell of an anti-diagonal depends only on the two previous anti-diagonals, so
each step is a handful of vectorised operations on a strided view of the cost
matrix (``Ta + Tb - 1`` steps in total, no Python loop over cells).

``orientation_metrics(qa, qb)``
    The same three for orientations, unit quaternions ``[T, 4]`` (w, x, y, z), with
    the geodesic angle ``d(i, j) = 2 atan2(||vec(qa_i* ⊗ qb_j)||, |w(qa_i* ⊗ qb_j)|)``
    (the angle of the rotation between them, in [0°, 180°], the same for q and −q)
    as the point distance, in degrees.

Invalid input (not 2-D, empty, non-finite, mismatched dimensions, and for RMSE
mismatched lengths) raises :class:`sdsef.errors.DataError`, a ``ValueError``.
"""

from __future__ import annotations

import numpy as np

from sdsef import rotations
from sdsef.errors import DataError
from sdsef.rotations import QUATERNION_NORM_TOLERANCE

__all__ = [
    "average_dtw_distance",
    "dtw_distance",
    "frechet_distance",
    "orientation_metrics",
    "rmse",
    "trajectory_metrics",
]


def _as_curve(x, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} must be a numeric array [T, n]: {exc}") from None
    if arr.ndim != 2:
        raise DataError(f"{name} must be a 2-D array [T, n], got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise DataError(f"{name} must be non-empty, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{name} contains non-finite values (NaN or inf)")
    return arr


def _validate(a, b) -> tuple[np.ndarray, np.ndarray]:
    a = _as_curve(a, "a")
    b = _as_curve(b, "b")
    if a.shape[1] != b.shape[1]:
        raise DataError(f"a and b must have the same point dimension, got shapes {a.shape} and {b.shape}")
    return a, b


def _cost_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``C[i, j] = ||a_i - b_j||``, accumulated one coordinate at a time.

    The direct difference (rather than ``|a|^2 + |b|^2 - 2 a.b``) keeps full
    relative precision for nearby points.
    """
    sq = np.subtract.outer(a[:, 0], b[:, 0])
    np.square(sq, out=sq)
    if a.shape[1] > 1:
        diff = np.empty_like(sq)
        for d in range(1, a.shape[1]):
            np.subtract.outer(a[:, d], b[:, d], out=diff)
            np.square(diff, out=diff)
            sq += diff
    return np.sqrt(sq, out=sq)


def _warp_dp(cost: np.ndarray, combine) -> float:
    """Value at ``(Ta-1, Tb-1)`` of ``V(i,j) = combine(cost(i,j), min of the 3 predecessors)``.

    ``combine`` is ``np.add`` (DTW) or ``np.maximum`` (Fréchet).
    """
    ta, tb = cost.shape
    if ta == 1 or tb == 1:
        # A single row or column: the path is forced through every cell.
        flat = cost.ravel()
        return float(flat.sum() if combine is np.add else flat.max())
    if ta > tb:
        # Both recursions are symmetric under transposition; keep the row count
        # (the width of the diagonal buffers) the smaller one.
        cost = cost.T
        ta, tb = tb, ta
    flat = np.ascontiguousarray(cost).ravel()
    stride = tb - 1  # flat index of (i, k - i) is k + i * (tb - 1)

    # Three rotating buffers, one per anti-diagonal k = i + j. Position p holds
    # row i = p - 1; position 0 is a permanent +inf sentinel for row -1, and
    # position ta + 1 a +inf pad for row ta. Diagonal k only writes its valid rows
    # lo_k..hi_k, so a buffer may keep stale values from diagonal k - 3 outside
    # that range, but those are never read: diagonals k + 1 and k + 2 read rows
    # lo_k - 1 .. hi_k + 1 of it, where row lo_k - 1 is only read while lo stays
    # at 0 (the sentinel), and row hi_k + 1 only while hi is still growing
    # (hi = k), when no earlier diagonal has reached that row (still +inf).
    prev2 = np.full(ta + 2, np.inf)  # diagonal k - 2
    prev1 = np.full(ta + 2, np.inf)  # diagonal k - 1
    cur = np.full(ta + 2, np.inf)
    prev1[1] = flat[0]  # diagonal 0: the single cell (0, 0)
    tmp = np.empty(ta + 1)
    for k in range(1, ta + tb - 1):
        lo = k - tb + 1 if k >= tb else 0  # first valid row i on this diagonal
        hi = k if k < ta else ta - 1  # last valid row
        m = hi - lo + 1
        t = tmp[:m]
        # predecessors of (i, k-i): (i-1, k-i) and (i, k-i-1) on diagonal k-1,
        # (i-1, k-i-1) on diagonal k-2.
        np.minimum(prev1[lo : hi + 1], prev1[lo + 1 : hi + 2], out=t)
        np.minimum(t, prev2[lo : hi + 1], out=t)
        start = k + lo * stride
        combine(flat[start : start + (m - 1) * stride + 1 : stride], t, out=cur[lo + 1 : hi + 2])
        prev2, prev1, cur = prev1, cur, prev2
    return float(prev1[ta])


def rmse(a, b) -> float:
    """Point-by-point RMSE ``sqrt(mean_t ||a_t - b_t||^2)``; requires ``len(a) == len(b)``."""
    a, b = _validate(a, b)
    return _rmse(a, b)


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape[0] != b.shape[0]:
        raise DataError(f"rmse needs trajectories of equal length, got shapes {a.shape} and {b.shape}")
    diff = a - b
    return float(np.sqrt(np.mean(np.einsum("ij,ij->i", diff, diff))))


def dtw_distance(a, b) -> float:
    """Sum of Euclidean costs along the optimal DTW warping path (unit step weights)."""
    a, b = _validate(a, b)
    return _warp_dp(_cost_matrix(a, b), np.add)


def average_dtw_distance(a, b) -> float:
    """``dtw_distance(a, b) / len(b)``: DTW normalised by the demonstration's length."""
    a, b = _validate(a, b)
    return _warp_dp(_cost_matrix(a, b), np.add) / b.shape[0]


def frechet_distance(a, b) -> float:
    """Discrete Fréchet distance (Eiter & Mannila 1994) with Euclidean point distance."""
    a, b = _validate(a, b)
    return _warp_dp(_cost_matrix(a, b), np.maximum)


def trajectory_metrics(a, b) -> dict[str, float]:
    """``{"rmse", "dtwd", "frechet"}`` of reproduction ``a`` against demonstration ``b``.

    ``a`` and ``b`` must have the same number of points (RMSE pairs them one to
    one); roll the reproduction out for as many steps as the demonstration has.
    """
    a, b = _validate(a, b)
    err = _rmse(a, b)
    cost = _cost_matrix(a, b)
    return {
        "rmse": err,
        "dtwd": _warp_dp(cost, np.add) / b.shape[0],
        "frechet": _warp_dp(cost, np.maximum),
    }


def _as_quaternions(q, name: str) -> np.ndarray:
    q = _as_curve(q, name)
    if q.shape[1] != 4:
        raise DataError(f"{name} must be quaternions [T, 4] (w, x, y, z), got shape {q.shape}")
    norms = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norms - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        k = int(bad[0])
        raise DataError(f"{name}: quaternion at sample {k} has norm {norms[k]:.6g}; expected unit quaternions")
    return q / norms[:, None]


def orientation_metrics(qa, qb) -> dict[str, float]:
    """``{"angle_rmse", "angle_dtwd", "angle_frechet"}`` in degrees, of orientations ``qa`` against ``qb``.

    The metrics of :func:`trajectory_metrics` with the geodesic angle between
    orientations as the point distance (module docstring); ``qa`` and ``qb`` are
    unit quaternions ``[T, 4]`` (w, x, y, z) of the same length, each sample's sign free.
    """
    qa, qb = _as_quaternions(qa, "qa"), _as_quaternions(qb, "qb")
    if qa.shape[0] != qb.shape[0]:
        raise DataError(f"orientation metrics need curves of equal length, got shapes {qa.shape} and {qb.shape}")
    cost = np.degrees(rotations.geodesic_angle(qa[:, None, :], qb[None, :, :]))
    return {
        "angle_rmse": float(np.sqrt(np.mean(np.square(np.diagonal(cost))))),
        "angle_dtwd": _warp_dp(cost, np.add) / qb.shape[0],
        "angle_frechet": _warp_dp(cost, np.maximum),
    }
