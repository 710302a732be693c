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

``orientation_metrics(qa, qb)``
    The same three for orientations, unit quaternions ``[T, 4]`` (w, x, y, z), with
    the geodesic angle ``d(i, j) = 2 atan2(||vec(qa_i* ⊗ qb_j)||, |w(qa_i* ⊗ qb_j)|)``
    (the angle of the rotation between them, in [0°, 180°], the same for q and −q)
    as the point distance, in degrees.

Implementation, in memory linear in ``Ta + Tb``: the dynamic programme is swept
one anti-diagonal ``i + j = k`` at a time; every cell of an anti-diagonal depends
only on the two previous anti-diagonals, so DTW and Fréchet are swept together
over three rolling diagonal buffers each (``Ta + Tb - 1`` steps of a handful of
vectorised operations, no Python loop over cells). No ``[Ta, Tb]`` cost matrix is
built: the costs are computed from the points for a block of consecutive
anti-diagonals at a time (``_BLOCK_CELLS`` cells, or one anti-diagonal when the
shorter curve is longer than that), with the same floating-point operations as a full
matrix would use (per-coordinate squared differences summed in coordinate
order, then the square root), so the results do not depend on the block size.

Invalid input (not 2-D, empty, non-finite, mismatched dimensions, and for RMSE
mismatched lengths) raises :class:`sdsef.core.errors.DataError`, a ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from sdsef.core import rotations
from sdsef.core.errors import DataError
from sdsef.core.rotations import QUATERNION_NORM_TOLERANCE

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


#: Cells of cost computed at once (a block of anti-diagonals): 64 Ki doubles, 512 KiB a buffer.
_BLOCK_CELLS = 1 << 16
#: At most this many anti-diagonals a block (beyond it the per-block overhead is already negligible).
_BLOCK_DIAGONALS = 256

# A block function ``fill(k0, nb, c0, w)`` returns an ``[nb, w, ...]`` array over the cells
# (i, k - i) for anti-diagonals k = k0 .. k0+nb-1 (rows of the block) and sweep rows
# i = c0 .. c0+w-1 (columns): a cost provider the ``[nb, w]`` costs, where cells outside
# the grid get finite garbage that is never read.
CostFill = Callable[[int, int, int, int], np.ndarray]


def _block_diagonals(rows: int, cols: int) -> int:
    """How many anti-diagonals one cost block spans: a single row takes all of them at once."""
    if rows == 1:
        return cols
    return max(1, min(_BLOCK_DIAGONALS, _BLOCK_CELLS // rows))


def _reversed_windows(cols: np.ndarray, rows: int) -> CostFill:
    """``win(k0, nb, c0, w)[r, c] = cols[k0 + r - (c0 + c)]`` along axis 0, a strided view.

    ``cols`` is stored reversed, padded with ``rows - 1`` zeros at both ends, so that
    every (k, i) of a block indexes inside it (the padding only feeds unread cells);
    the windows are built once, so a block costs a few slices, not a new view.
    """
    tb, pad = cols.shape[0], rows - 1
    padded = np.zeros((tb + 2 * pad, *cols.shape[1:]))
    padded[pad : pad + tb] = cols[::-1]
    # windows[s, i] = padded[s + i]; cell (k, i) is cols[k - i] = padded[pad + tb - 1 - k + i].
    windows = np.moveaxis(sliding_window_view(padded, rows, axis=0), -1, 1)

    def win(k0: int, nb: int, c0: int, w: int) -> np.ndarray:
        top = pad + tb - k0  # one past the window of diagonal k0
        return windows[top - nb : top, c0 : c0 + w][::-1]

    return win


def _euclidean_costs(rows: np.ndarray, cols: np.ndarray) -> CostFill:
    """Cost provider of ``||rows_i - cols_j||`` for the sweep (``rows`` the shorter curve).

    Per cell the same operations, in the same order, as a full cost matrix
    ``sum_d (a_id - b_jd)^2`` then ``sqrt`` (``(x - y)^2 == (y - x)^2`` exactly, so
    which curve is ``rows`` does not matter): identical numbers, block by block.
    """
    n = rows.shape[1]
    at = np.ascontiguousarray(rows.T)  # [n, Ta]: one contiguous row per coordinate
    wins = [_reversed_windows(cols[:, d], rows.shape[0]) for d in range(n)]
    size = _block_diagonals(rows.shape[0], cols.shape[0]) * rows.shape[0]
    sq_buf, diff_buf = np.empty(size), np.empty(size if n > 1 else 0)

    def fill(k0: int, nb: int, c0: int, w: int) -> np.ndarray:
        sq = sq_buf[: nb * w].reshape(nb, w)
        np.subtract(at[0, c0 : c0 + w], wins[0](k0, nb, c0, w), out=sq)
        np.square(sq, out=sq)
        if n > 1:
            diff = diff_buf[: nb * w].reshape(nb, w)
            for d in range(1, n):
                np.subtract(at[d, c0 : c0 + w], wins[d](k0, nb, c0, w), out=diff)
                np.square(diff, out=diff)
                sq += diff
        return np.sqrt(sq, out=sq)

    return fill


def _warp_dp(ta: int, tb: int, fill: CostFill) -> tuple[float, float]:
    """``(DTW, Fréchet)``: the values at ``(ta-1, tb-1)`` of both recursions, in one sweep.

    ``V(i,j) = combine(cost(i,j), min of the 3 predecessors)`` with ``combine``
    ``np.add`` (DTW) and ``np.maximum`` (Fréchet); ``ta <= tb`` (both recursions
    are symmetric under transposition, so callers put the shorter curve on the
    rows: the diagonal buffers are ``ta + 2`` long).
    """
    block = _block_diagonals(ta, tb)
    if ta == 1:
        # A single row: the path is forced through every cell.
        flat = fill(0, tb, 0, 1).ravel()
        return float(flat.sum()), float(flat.max())

    # Three rotating buffers per recursion, one per anti-diagonal k = i + j. Position
    # p holds row i = p - 1; position 0 is a permanent +inf sentinel for row -1, and
    # position ta + 1 a +inf pad for row ta. Diagonal k only writes its valid rows
    # lo_k..hi_k, so a buffer may keep stale values from diagonal k - 3 outside that
    # range, but those are never read: diagonals k + 1 and k + 2 read rows
    # lo_k - 1 .. hi_k + 1 of it, where row lo_k - 1 is only read while lo stays at
    # 0 (the sentinel), and row hi_k + 1 only while hi is still growing (hi = k),
    # when no earlier diagonal has reached that row (still +inf).
    d2, d1, d0 = (np.full(ta + 2, np.inf) for _ in range(3))  # DTW: diagonals k-2, k-1, k
    f2, f1, f0 = (np.full(ta + 2, np.inf) for _ in range(3))  # Fréchet: the same
    t_buf, u_buf = np.empty(ta + 1), np.empty(ta + 1)
    last = ta + tb - 1
    for k0 in range(0, last, block):
        k1 = min(k0 + block, last)
        c0 = k0 - tb + 1 if k0 >= tb else 0  # first valid row of the block's first diagonal
        cost = fill(k0, k1 - k0, c0, min(k1 - 1, ta - 1) + 1 - c0)
        if k0 == 0:
            d1[1] = f1[1] = cost[0, 0]  # diagonal 0: the single cell (0, 0)
        for k in range(max(k0, 1), k1):
            lo = k - tb + 1 if k >= tb else 0  # first valid row i on this diagonal
            hi = k if k < ta else ta - 1  # last valid row
            c = cost[k - k0, lo - c0 : hi + 1 - c0]
            # predecessors of (i, k-i): (i-1, k-i) and (i, k-i-1) on diagonal k-1,
            # (i-1, k-i-1) on diagonal k-2.
            t, u = t_buf[: hi - lo + 1], u_buf[: hi - lo + 1]
            np.minimum(d1[lo : hi + 1], d1[lo + 1 : hi + 2], out=t)
            np.minimum(t, d2[lo : hi + 1], out=t)
            np.add(c, t, out=d0[lo + 1 : hi + 2])
            np.minimum(f1[lo : hi + 1], f1[lo + 1 : hi + 2], out=u)
            np.minimum(u, f2[lo : hi + 1], out=u)
            np.maximum(c, u, out=f0[lo + 1 : hi + 2])
            d2, d1, d0 = d1, d0, d2
            f2, f1, f0 = f1, f0, f2
    return float(d1[ta]), float(f1[ta])


def _euclidean_warp(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """``(DTW, Fréchet)`` of validated curves ``a``, ``b``."""
    rows, cols = (a, b) if a.shape[0] <= b.shape[0] else (b, a)
    return _warp_dp(rows.shape[0], cols.shape[0], _euclidean_costs(rows, cols))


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
    return _euclidean_warp(a, b)[0]


def average_dtw_distance(a, b) -> float:
    """``dtw_distance(a, b) / len(b)``: DTW normalised by the demonstration's length."""
    a, b = _validate(a, b)
    return _euclidean_warp(a, b)[0] / b.shape[0]


def frechet_distance(a, b) -> float:
    """Discrete Fréchet distance (Eiter & Mannila 1994) with Euclidean point distance."""
    a, b = _validate(a, b)
    return _euclidean_warp(a, b)[1]


def trajectory_metrics(a, b) -> dict[str, float]:
    """``{"rmse", "dtwd", "frechet"}`` of reproduction ``a`` against demonstration ``b``.

    ``a`` and ``b`` must have the same number of points (RMSE pairs them one to
    one); roll the reproduction out for as many steps as the demonstration has.
    """
    a, b = _validate(a, b)
    err = _rmse(a, b)
    dtw, frechet = _euclidean_warp(a, b)
    return {"rmse": err, "dtwd": dtw / b.shape[0], "frechet": frechet}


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
    paired = np.degrees(rotations.geodesic_angle(qa, qb))  # the cells (t, t)
    dtw, frechet = _warp_dp(qa.shape[0], qb.shape[0], _angle_costs(qa, qb))
    return {
        "angle_rmse": float(np.sqrt(np.mean(np.square(paired)))),
        "angle_dtwd": dtw / qb.shape[0],
        "angle_frechet": frechet,
    }


def _angle_costs(qa: np.ndarray, qb: np.ndarray) -> CostFill:
    """Cost provider of the geodesic angle in degrees, ``qa`` on the rows (``len(qa) == len(qb)``).

    :func:`sdsef.core.rotations.geodesic_angle` is elementwise, so a block of cells gets
    the same numbers as the full ``[T, T]`` angle matrix would.
    """
    win = _reversed_windows(qb, qa.shape[0])

    def fill(k0: int, nb: int, c0: int, w: int) -> np.ndarray:
        return np.degrees(rotations.geodesic_angle(qa[None, c0 : c0 + w, :], win(k0, nb, c0, w)))

    return fill
