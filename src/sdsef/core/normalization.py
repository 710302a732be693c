"""The affine normalisation that SDS-EF learns in.

Learning happens in a normalised space where every axis spans [-0.5, 0.5]
(Rana et al. 2020, Sec. 5): that is what lets one set of hyper-parameters
(length scale 0.45, learning rate) serve 2-D handwriting and 7-D joint data
alike. :class:`Normalizer` is that map together with its inverse, so every
number reported to a user is in data units. Axes may be grouped to share one
scale (``Normalizer.fit(points, groups=...)``): the Gibbs components of a pose
skill are, so that an axis the demos barely rotate about keeps its small span.

A leaf module (numpy only): the data loaders, the model and the training loop
all use it, and none of them needs the others for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sdsef.core.errors import DataError

__all__ = ["NORMALIZATIONS", "Normalizer", "check_groups", "normalization_groups"]

#: The ways a model may normalise its data (``ModelConfig.normalization``).
NORMALIZATIONS = ("per-axis", "shared")


def check_groups(groups: Sequence[Sequence[int]] | None, n_dim: int) -> tuple[tuple[int, ...], ...]:
    """``groups`` as a tuple of int tuples, after checking each is non-empty, in ``range(n_dim)`` and disjoint.

    Raises:
        DataError: naming the offending group.
    """
    if groups is None:
        return ()
    out: list[tuple[int, ...]] = []
    seen: set[int] = set()
    for group in groups:
        try:
            axes = tuple(group)
        except TypeError:
            raise DataError(f"axis group {group!r} is not a tuple of axis indices") from None
        if not axes:
            raise DataError("an axis group is empty; every group names at least one axis")
        for k in axes:
            if isinstance(k, bool) or not isinstance(k, int | np.integer):
                raise DataError(f"axis group {axes!r}: {k!r} is not an axis index")
            if not 0 <= k < n_dim:
                raise DataError(f"axis group {axes!r}: axis {k} out of range for {n_dim} axes")
            if k in seen:
                raise DataError(f"axis group {axes!r}: axis {k} appears more than once (groups must be disjoint)")
            seen.add(int(k))
        out.append(tuple(int(k) for k in axes))
    return tuple(out)


def normalization_groups(
    groups: Sequence[Sequence[int]] | None, n_dim: int, normalization: str
) -> tuple[tuple[int, ...], ...]:
    """The axis groups :meth:`Normalizer.fit` gets for a model's ``normalization``.

    ``"per-axis"``: ``groups`` as given (the data's own, e.g. a pose chart's Gibbs axes).
    ``"shared"``: those, and one more group of every axis in none of them, so that the
    positions keep the shape of their box (a 12 cm by 59 cm box stays 0.2 by 1, not 1 by 1).
    """
    groups = check_groups(groups, n_dim)
    if normalization == "per-axis":
        return groups
    if normalization != "shared":
        raise ValueError(f"unknown normalization {normalization!r}; choose one of {', '.join(NORMALIZATIONS)}")
    grouped = {k for g in groups for k in g}
    rest = tuple(k for k in range(n_dim) if k not in grouped)
    return (*groups, rest) if len(rest) > 1 else groups


@dataclass(frozen=True)
class Normalizer:
    """Affine map ``x_n = x * scale + offset`` onto [-0.5, 0.5], per axis or with groups of axes sharing a scale.

    Velocities transform with the linear part only: ``v_n = v * scale``.
    """

    scale: np.ndarray
    offset: np.ndarray

    @classmethod
    def fit(cls, points: np.ndarray, groups: Sequence[Sequence[int]] | None = None) -> Normalizer:
        """The map that sends the bounding box of ``points`` ``[N, n]`` to [-0.5, 0.5]^n.

        ``groups``: tuples of axis indices (disjoint) whose axes share **one** scale, 1 / the
        largest span among them, so that an axis the data barely covers is not blown up to a
        unit span (the three Gibbs components of a pose skill, say). Each grouped axis is still
        centred: its [lo, hi] lands on the sub-interval of [-0.5, 0.5] of width span / largest
        span centred at 0. Axes in no group (all of them for ``None``) are scaled one by one.
        """
        points = np.asarray(points, dtype=np.float64)
        lo, hi = points.min(axis=0), points.max(axis=0)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            span = hi - lo
            # A constant axis (a planar motion recorded in 3-D, say) has no range to
            # scale; leave its scale at 1 rather than divide by zero.
            span = np.where(span > 0.0, span, 1.0)
            scale = 1.0 / span
            offset = -lo * scale - 0.5
            for group in check_groups(groups, points.shape[1]):
                axes = list(group)
                widest = np.max(hi[axes] - lo[axes])
                shared = 1.0 / widest if widest > 0.0 else 1.0
                scale[axes] = shared
                offset[axes] = -(0.5 * lo[axes] + 0.5 * hi[axes]) * shared
        # A range too wide (hi - lo overflows) or too narrow (1 / span
        # overflows) for float64 would give a scale of 0 or inf: refuse it.
        bad = np.flatnonzero(~(np.isfinite(scale) & (scale > 0.0) & np.isfinite(offset)))
        if bad.size:
            k = int(bad[0])
            raise DataError(
                f"axis {k} of the data runs from {lo[k]:g} to {hi[k]:g}, a range sdsef "
                "cannot normalise in float64; rescale the data (change its units)"
            )
        return cls(scale=scale, offset=offset)

    @classmethod
    def identity(cls, n_dim: int) -> Normalizer:
        return cls(scale=np.ones(n_dim), offset=np.zeros(n_dim))

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x) * self.scale + self.offset

    def denormalize(self, x_n: np.ndarray) -> np.ndarray:
        return (np.asarray(x_n) - self.offset) / self.scale

    def normalize_velocity(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(v) * self.scale

    def denormalize_velocity(self, v_n: np.ndarray) -> np.ndarray:
        return np.asarray(v_n) / self.scale
