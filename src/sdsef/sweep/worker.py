"""What a worker does for one cell of a sweep: fit, score, send the policy and the row back.

The worker writes nothing: the driver saves the model and the done-record
(:mod:`sdsef.sweep.cells`), so that workers need no file system shared with
it, and a model fitted anywhere is written by the same code as one fitted here.

What a worker sends back is checked by the driver before anything is written
(:func:`checked`): a worker of another sdsef version, a user's executor or a
bug may send anything, and a malformed answer fails its own cell, in one line,
never the sweep.
"""

from __future__ import annotations

import math
from typing import Any

from sdsef.core.errors import SdsefError

__all__ = ["MAX_ROW_ENTRIES", "checked", "checked_row", "fit_cell"]

#: The most entries a cell's metrics row may have (score_fit's has ~25).
MAX_ROW_ENTRIES = 1000


def fit_cell(demos, config, starts: int) -> dict:
    """``{"result": TrainingResult on the host, "row": its metrics}`` for one cell (:func:`~sdsef.bench.score_fit`)."""
    from sdsef.bench.jobs import score_fit
    from sdsef.parallel.fits import to_host
    from sdsef.training import train

    result = train(demos, config)
    row, _ = score_fit(result, demos, starts)
    return {"result": to_host(result), "row": row}


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def checked(value: Any, demos, starts: int) -> tuple[Any, dict]:
    """``(result, row)`` of what :func:`fit_cell` sent back; SdsefError (one line) where it is malformed.

    The rule: a dict with ``result``, a :class:`~sdsef.training.TrainingResult`
    whose policy has the data's dimension, and ``row``, a metrics row as
    :func:`checked_row` takes it.
    """
    from sdsef.parallel.fits import checked_result

    if not isinstance(value, dict) or "result" not in value or "row" not in value:
        raise SdsefError(f"the worker sent back {type(value).__name__}, not {{'result': ..., 'row': ...}}")
    result = checked_result(value["result"], "the worker's result")
    if result.policy.n_dim != demos.n_dim:
        raise SdsefError(f"the worker's policy is {result.policy.n_dim}-D for {demos.n_dim}-D data")
    return result, checked_row(value["row"], starts, "the worker's metrics row")


def checked_row(row: Any, starts: int, what: str) -> dict:
    """``row`` if it is a cell's metrics row; SdsefError naming ``what`` where it is not.

    A row is a dict of at most :data:`MAX_ROW_ENTRIES` entries with string
    keys, holding every metric the tables average
    (:data:`~sdsef.sweep.report.AGGREGATED`; the stability ones only with
    ``starts`` > 0) as a finite number, and no other number that is not finite.
    """
    from sdsef.sweep.report import AGGREGATED

    if not isinstance(row, dict) or len(row) > MAX_ROW_ENTRIES or not all(isinstance(k, str) for k in row):
        raise SdsefError(f"{what} is not a dict of at most {MAX_ROW_ENTRIES} named entries")
    needed = [m for m in AGGREGATED if starts > 0 or not m.startswith("stability")]
    missing = [m for m in needed if not _number(row.get(m))]
    if missing:
        raise SdsefError(f"{what} has no finite {missing[0]} (got {repr(row.get(missing[0]))[:40]})")
    bad = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    if bad:
        raise SdsefError(f"{what} has a non-finite {bad[0][:40]} ({row[bad[0]]})")
    return row
