"""The affine normalisation that SDS-EF learns in.

Learning happens in a normalised space where every axis spans [-0.5, 0.5]
(Rana et al. 2020, Sec. 5): that is what lets one set of hyper-parameters
(length scale 0.45, learning rate) serve 2-D handwriting and 7-D joint data
alike. :class:`Normalizer` is that map together with its inverse, so every
number reported to a user is in data units.

A leaf module (numpy only): the data loaders, the model and the training loop
all use it, and none of them needs the others for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdsef.errors import DataError

__all__ = ["Normalizer"]


@dataclass(frozen=True)
class Normalizer:
    """Per-axis affine map ``x_n = x * scale + offset`` onto [-0.5, 0.5].

    Velocities transform with the linear part only: ``v_n = v * scale``.
    """

    scale: np.ndarray
    offset: np.ndarray

    @classmethod
    def fit(cls, points: np.ndarray) -> Normalizer:
        """The map that sends the bounding box of ``points`` ``[N, n]`` to [-0.5, 0.5]^n."""
        points = np.asarray(points, dtype=np.float64)
        lo, hi = points.min(axis=0), points.max(axis=0)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            span = hi - lo
            # A constant axis (a planar motion recorded in 3-D, say) has no range to
            # scale; leave its scale at 1 rather than divide by zero.
            span = np.where(span > 0.0, span, 1.0)
            scale = 1.0 / span
            offset = -lo * scale - 0.5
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
