"""The box of the training data, as a model file records it and the certificate reads it.

A leaf module (numpy and the file format's validator only): :func:`sdsef.model.io.save`
writes a :class:`DataRegion` into every model file, and :mod:`sdsef.analysis.certificate`
checks the policy over it, so saving a file does not pull in the certificate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sdsef.core.modelspec import data_record

__all__ = ["MAX_STARTS", "DataRegion"]

#: The most random starts a certificate over a region may ask for, in the 3× box and in the 10×
#: box each (``sdsef check --starts/--far``, :func:`sdsef.analysis.certificate.certify`): 10× the default.
#: Here, not in the certificate, so that the command line can cap them without importing JAX.
MAX_STARTS = 100_000


@dataclass(frozen=True)
class DataRegion:
    """What the certificate needs to know about the training data (data units, seconds)."""

    lo: np.ndarray
    hi: np.ndarray
    dt: float
    max_length: int

    @classmethod
    def from_demos(cls, demos) -> DataRegion:
        lo, hi = demos.bounds()
        return cls(lo=lo, hi=hi, dt=float(demos.dt), max_length=int(max(demos.lengths)))

    @classmethod
    def from_header(cls, header: dict, where: str) -> DataRegion | None:
        """The region stored by :func:`sdsef.model.io.save` (checked); None for files written without it."""
        data = data_record(header, int(header["model"]["n_dim"]), where)
        if data is None:
            return None
        return cls(lo=np.asarray(data["lo"]), hi=np.asarray(data["hi"]), dt=data["dt"], max_length=data["max_length"])

    def to_json(self) -> dict:
        return {"lo": self.lo.tolist(), "hi": self.hi.tolist(), "dt": self.dt, "max_length": self.max_length}
