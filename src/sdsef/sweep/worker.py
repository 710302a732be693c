"""What a worker does for one cell of a sweep: fit, score, send the policy and the row back.

The worker writes nothing: the driver saves the model and the done-record
(:mod:`sdsef.sweep.cells`), so that workers need no file system shared with
it, and a model fitted anywhere is written by the same code as one fitted here.
"""

from __future__ import annotations

__all__ = ["fit_cell"]


def fit_cell(demos, config, starts: int) -> dict:
    """``{"result": TrainingResult on the host, "row": its metrics}`` for one cell (:func:`~sdsef.bench.score_fit`)."""
    from sdsef.bench.jobs import score_fit
    from sdsef.fit_many import to_host
    from sdsef.training import train

    result = train(demos, config)
    row, _ = score_fit(result, demos, starts)
    return {"result": to_host(result), "row": row}
