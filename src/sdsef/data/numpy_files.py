"""Demonstrations from NumPy files: a ``.npy`` array ``[demos, T, n]``, or a ``.npz`` in one of two layouts.

The layouts and their keys are in :mod:`sdsef.data.files` ("Formats"); every
array is read by :mod:`sdsef.data.safe_npy`, as data only and within a byte
budget, and :func:`~sdsef.data.assemble.assemble` makes the demonstrations.
"""

from __future__ import annotations

import os
import re

import numpy as np

from sdsef.core.errors import DataError
from sdsef.data.assemble import (
    MAX_SAMPLES,
    Columns,
    RawDemo,
    ReadHook,
    assemble,
    check_demo_count,
    check_max_samples,
    existing_file,
)
from sdsef.data.demos import Demonstrations, check_dt
from sdsef.data.safe_npy import NpzArchive, read_npy

__all__ = ["load_npy", "load_npz"]

_RAGGED_KEY = re.compile(r"(positions|time)_([0-9]+)")
_RAGGED_HINT = (
    "Save ragged demos as positions_0, positions_1, ... (and time_0, ...): see docs/guide/robot-data.md, 'File formats'"
)


def _as_float(arr: np.ndarray) -> np.ndarray:
    return np.asarray(arr, dtype=np.float64)


def load_npy(
    path: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
    hook: ReadHook | None = None,
) -> Demonstrations:
    """Demonstrations from a ``.npy`` array ``[demos, T, n]``; ``dt`` is required."""
    max_samples = check_max_samples(max_samples)
    path = existing_file(path, ".npy")
    arr = read_npy(
        path,
        pickle_hint="Save demos as a numeric array [demos, T, n], or ragged ones in a .npz "
        "as positions_0, positions_1, ...: see docs/guide/robot-data.md, 'File formats'",
    )
    if arr.ndim != 3:
        raise DataError(
            f"{path.name}: expected an array [demos, T, n], got shape {arr.shape} (save one demonstration as [1, T, n])"
        )
    check_demo_count(arr.shape[0], f"{path.name}: its array of shape {arr.shape} declares")
    demos = [RawDemo(f"{path.name}: demo {i}", _as_float(d)) for i, d in enumerate(arr)]
    return assemble(path.name, demos, dt, columns, max_samples=max_samples, hook=hook)


def _first(keys: dict[int, str]) -> str:
    """The key of the lowest index (long indices, stored negative, last)."""
    return keys[min(keys, key=lambda i: (i < 0, abs(i)))]


def _ragged_keys(npz: NpzArchive) -> tuple[dict[int, str], dict[int, str]]:
    """``positions_<i>`` and ``time_<i>`` keys by demo index ``i``."""
    found: dict[str, dict[int, str]] = {"positions": {}, "time": {}}
    for key in npz.members:
        m = _RAGGED_KEY.fullmatch(key)
        if m is None:
            continue
        kind, digits = m.groups()
        if digits != "0" and digits.startswith("0"):
            raise DataError(f"{npz.name}: '{key}': number the demos {kind}_0, {kind}_1, ... without leading zeros")
        # A long index is past any contiguous run; -1 - k keeps such keys distinct.
        index = int(digits) if len(digits) <= 12 else -1 - len(found[kind])
        found[kind][index] = key
    return found["positions"], found["time"]


def _npz_regular(npz: NpzArchive, time_keys: dict[int, str]) -> list[RawDemo]:
    name = npz.name
    if time_keys:
        first = time_keys[min(time_keys)]
        raise DataError(
            f"{name} holds '{first}' with 'positions': time stamps for positions [demos, T, n] "
            "are 'time' [demos, T] or [T]"
        )
    positions = npz.read("positions")
    if positions.ndim != 3:
        raise DataError(
            f"{name}: expected positions [demos, T, n] (or positions_0, positions_1, ... "
            f"for demos of different lengths), got shape {positions.shape}"
        )
    n_demos = positions.shape[0]
    check_demo_count(n_demos, f"{name}: 'positions' of shape {positions.shape} declares")
    times: list[np.ndarray | None] = [None] * n_demos
    if "time" in npz.members:
        raw = npz.read("time")
        if raw.ndim == 1:
            # One row of stamps shared by all demonstrations.
            times = [_as_float(raw)] * n_demos
        elif raw.ndim == 2:
            if raw.shape[0] != n_demos:
                raise DataError(f"{name}: 'time' has {raw.shape[0]} rows for {n_demos} demonstrations")
            times = list(_as_float(raw))
        else:
            raise DataError(f"{name}: expected time [demos, T] or [T], got shape {raw.shape}")
    return [RawDemo(f"{name}: demo {i}", _as_float(p), t) for i, (p, t) in enumerate(zip(positions, times))]


def _npz_ragged(npz: NpzArchive, pos_keys: dict[int, str], time_keys: dict[int, str]) -> list[RawDemo]:
    name = npz.name
    if "time" in npz.members:
        raise DataError(
            f"{name} holds 'time' with '{_first(pos_keys)}': give ragged demos their time stamps as time_0, time_1, ..."
        )
    n_demos = len(pos_keys)
    check_demo_count(n_demos, f"{name}: its positions_<i> arrays make")
    missing = next((i for i in range(n_demos) if i not in pos_keys), None)
    if missing is not None:
        raise DataError(
            f"{name} has no 'positions_{missing}' (its {n_demos} positions_<i> arrays must be "
            f"numbered 0 to {n_demos - 1})"
        )
    stray = {i: key for i, key in time_keys.items() if i not in pos_keys}
    if stray:
        raise DataError(f"{name}: '{_first(stray)}' has no matching positions array")
    demos = []
    for i in range(n_demos):
        positions = _as_float(npz.read(pos_keys[i]))
        time = _as_float(npz.read(time_keys[i])) if i in time_keys else None
        demos.append(RawDemo(f"{name}: demo {i}", positions, time))
    return demos


def load_npz(
    path: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
    hook: ReadHook | None = None,
) -> Demonstrations:
    """Demonstrations from a ``.npz``: ``positions`` [demos, T, n] and optional
    ``time``, or ``positions_0, positions_1, ...`` and optional ``time_0, ...``;
    optional ``dt`` (see module doc). Other arrays are never read."""
    max_samples = check_max_samples(max_samples)
    path = existing_file(path, ".npz")
    with NpzArchive(path, pickle_hint=_RAGGED_HINT) as npz:
        pos_keys, time_keys = _ragged_keys(npz)
        if "positions" in npz.members:
            if pos_keys:
                raise DataError(
                    f"{path.name} holds both 'positions' and '{_first(pos_keys)}': "
                    "use positions [demos, T, n] or positions_0, positions_1, ..., not both"
                )
            demos = _npz_regular(npz, time_keys)
        elif pos_keys:
            demos = _npz_ragged(npz, pos_keys, time_keys)
        else:
            raise DataError(f"{path.name} has no 'positions' array (its arrays: {npz.listing()})")
        file_dt = None
        if "dt" in npz.members:
            raw_dt = npz.read("dt")
            if raw_dt.size != 1:
                raise DataError(f"{path.name}: 'dt' must be one number, got shape {raw_dt.shape}")
            file_dt = check_dt(raw_dt, f"{path.name}: 'dt': ")
    return assemble(path.name, demos, dt, columns, file_dt=file_dt, max_samples=max_samples, hook=hook)
