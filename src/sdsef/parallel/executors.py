"""Tasks on any :class:`concurrent.futures.Executor`: outcomes as they finish, lost workers retried.

The engine behind an executor does not matter here: a spawned
:class:`~concurrent.futures.ProcessPoolExecutor`, a Dask cluster
(:mod:`sdsef.parallel.cluster`), or any executor a user brings. Two kinds of failure
are told apart:

* the task raised (bad data, a fit that failed): :func:`run_task` catches it
  in the worker and sends it back as a value, so it is reported once and never
  retried (the same input fails the same way again);
* the task never came back: ``future.result()`` itself raised (the worker
  process died or was killed, the pool broke, the cluster lost the worker).
  Such a task is submitted again, at most ``retries`` times; Dask sends it to
  a live worker.

Each task's outcome is an :class:`Outcome`; :func:`iter_outcomes` yields them
in the order they finish, never raising for one task, so that a caller can
record a failure and go on (``sdsef sweep``) or stop at the first one
(:func:`~sdsef.parallel.fits.fit_many`). A worker's answer that is not what
:func:`run_task` sends (a worker of another version, a user's executor that
returns something else) is that task's failure, not a lost worker and never
an exception here; what the value itself holds is for the caller to check.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections import deque
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "DEFAULT_RETRIES",
    "INHERITED_JAX_OPTIONS",
    "MAX_IN_FLIGHT",
    "InlineExecutor",
    "Outcome",
    "apply_worker_settings",
    "describe_error",
    "error_line",
    "iter_outcomes",
    "map_on_executor",
    "parent_jax_options",
    "run_task",
    "usable_cpus",
]

#: How often a task whose worker was lost is submitted again before it is reported as failed.
DEFAULT_RETRIES = 2

#: The JAX options a worker takes over from the parent (the persistent compilation cache).
INHERITED_JAX_OPTIONS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
)

#: Tasks submitted but not finished at any time: enough to keep a large cluster busy,
#: few enough that the arguments of a 1500-cell sweep are not all held by the scheduler at once.
MAX_IN_FLIGHT = 256

#: The most characters of a task's error kept in its one-line message (a worker may send any).
MAX_MESSAGE = 500


class InlineExecutor(Executor):
    """An executor that runs each task in this process when it is submitted (no workers, nothing to lose)."""

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as e:
            future.set_exception(e)
        return future


@dataclass
class Outcome:
    """What became of one task.

    Attributes:
        index: the task's position in the argument list.
        value: what the function returned (None where it failed).
        error: the exception the function raised, as the worker sent it back; or
            None. A non-:class:`~sdsef.core.errors.SdsefError` arrives as a RuntimeError
            naming its type (its own class may not exist on this side).
        lost: one line per try whose worker was lost (the engine's error).
        pid: the process id of the worker that ran the last try (None if it never came back;
            0 if its answer named none, being malformed).
    """

    index: int
    value: Any = None
    error: BaseException | None = None
    lost: list[str] = field(default_factory=list)
    pid: int | None = None

    @property
    def ok(self) -> bool:
        return self.error is None and self.pid is not None

    @property
    def message(self) -> str:
        """The failure in one line ("" when the task succeeded)."""
        if self.error is not None:
            return _clip(" ".join(str(self.error).split())) or type(self.error).__name__
        if self.pid is None:
            return f"the worker was lost {len(self.lost)} time(s); last: {self.lost[-1] if self.lost else '?'}"
        return ""


def _sdsef_error() -> type:
    from sdsef.core.errors import SdsefError

    return SdsefError


def parent_jax_options() -> dict[str, Any]:
    """This process's settings of :data:`INHERITED_JAX_OPTIONS` ({} where JAX is not imported yet)."""
    jax = sys.modules.get("jax")  # not imported yet: nothing was set
    if jax is None:
        return {}
    options = {}
    for name in INHERITED_JAX_OPTIONS:
        try:
            value = getattr(jax.config, name)
        except AttributeError:
            continue
        if value is not None:
            options[name] = value
    return options


def _worker_warning(message, category, filename, lineno, line=None) -> str:
    from sdsef.core.errors import warning_line

    return f"sdsef: warning: {warning_line(message, category, filename, lineno)}\n"


def apply_worker_settings(xla_flags: str | None, jax_options: dict[str, Any]) -> None:
    """Make a worker like its parent: ``xla_flags`` appended to ``XLA_FLAGS``, the JAX options set.

    XLA's flags are read when its backend starts, so they count only before the
    worker's first JAX computation. Setting the same options again is harmless.
    """
    if not os.environ.get("SDSEF_DEBUG"):
        # A worker's stderr is the command's: its warnings one line each, as the command prints its own.
        warnings.formatwarning = _worker_warning
    if xla_flags:
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {xla_flags}".strip()
    if jax_options:
        import jax

        for name, value in jax_options.items():
            if getattr(jax.config, name, None) != value:
                jax.config.update(name, value)


def _portable(e: Exception) -> Exception:
    """``e`` where its class is sdsef's (known on both sides), else a RuntimeError naming its type."""
    if isinstance(e, _sdsef_error()):
        return e
    return RuntimeError(f"{type(e).__name__}: {' '.join(str(e).split())}")


def run_task(fn: Callable, args: tuple, jax_options: dict[str, Any]) -> tuple[int, Any, Exception | None]:
    """``(pid, fn(*args), None)``, or ``(pid, None, the exception)``: what a worker runs for each task."""
    apply_worker_settings(None, jax_options)
    try:
        return os.getpid(), fn(*args), None
    except Exception as e:  # sent back as a value: a task's own failure is not retried
        return os.getpid(), None, _portable(e)


def describe_error(e: BaseException) -> str:
    """``"Type: message"`` on one line (at most 300 characters of message)."""
    text = " ".join(str(e).split())[:300]
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _clip(text: str) -> str:
    return text if len(text) <= MAX_MESSAGE else text[: MAX_MESSAGE - 3] + "..."


def error_line(e: BaseException) -> str:
    """An error as a user reads it, on one line: an SdsefError's own message, any other :func:`describe_error`."""
    if isinstance(e, _sdsef_error()):
        return _clip(" ".join(str(e).split())) or type(e).__name__
    return describe_error(e)


def _answer(answer: Any) -> tuple[int, Any, Exception | None]:
    """``(pid, value, error)`` of a worker's answer; a malformed one as pid 0 and a ClusterError saying so."""
    if isinstance(answer, tuple) and len(answer) == 3:
        pid, value, error = answer
        if isinstance(pid, int) and not isinstance(pid, bool) and (error is None or isinstance(error, Exception)):
            return pid, value, error
    from sdsef.core.errors import ClusterError

    shown = type(answer).__name__ + (f" of {len(answer)}" if isinstance(answer, tuple) else "")
    return 0, None, ClusterError(f"the worker's answer is malformed ({shown}, not (pid, value, error))")


def iter_outcomes(
    executor: Executor,
    fn: Callable,
    args_list: Sequence[tuple],
    retries: int = DEFAULT_RETRIES,
    jax_options: dict[str, Any] | None = None,
    max_in_flight: int = MAX_IN_FLIGHT,
) -> Generator[Outcome, None, None]:
    """One :class:`Outcome` per ``fn(*args)``, in the order they finish; never raises for a task.

    ``fn`` and its arguments must be picklable by the executor (a module-level
    function). A try whose worker is lost (``future.result()`` raises, or the
    executor refuses the submission) is submitted again, at most ``retries``
    times. ``jax_options`` (default: this process's, :func:`parent_jax_options`)
    are set in the worker before the task. At most ``max_in_flight`` tasks are
    submitted and not yet finished at any time (1 for an :class:`InlineExecutor`,
    so that each outcome is yielded as soon as it exists). Closing the iterator
    early (an exception, Ctrl-C in the caller) cancels the tasks not yet finished.
    """
    from sdsef.core.errors import ConfigError

    if retries < 0:
        raise ConfigError(f"retries must be >= 0, got {retries}")
    options = parent_jax_options() if jax_options is None else jax_options
    waiting = deque(range(len(args_list)))
    outcomes = {i: Outcome(i) for i in waiting}
    running: dict[Future, int] = {}
    try:
        while waiting or running:
            while waiting and len(running) < max_in_flight:
                i = waiting.popleft()
                try:
                    running[executor.submit(run_task, fn, args_list[i], options)] = i
                except Exception as e:  # a broken pool refuses at once: one lost try
                    outcomes[i].lost.append(describe_error(e))
                    if len(outcomes[i].lost) <= retries:
                        waiting.append(i)
                    else:
                        yield outcomes.pop(i)
            if not running:
                continue
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                i = running.pop(future)
                try:
                    answer = future.result()
                except Exception as e:  # the worker never answered: lost, not failed
                    outcomes[i].lost.append(describe_error(e))
                    if len(outcomes[i].lost) <= retries:
                        waiting.appendleft(i)
                        continue
                    yield outcomes.pop(i)
                    continue
                outcome = outcomes.pop(i)
                outcome.pid, outcome.value, outcome.error = _answer(answer)
                yield outcome
    finally:
        for future in running:
            future.cancel()


def map_on_executor(
    executor: Executor,
    fn: Callable,
    args_list: Sequence[tuple],
    on_result: Callable[[int, Any], None] | None = None,
    retries: int = DEFAULT_RETRIES,
    lost_message: str | None = None,
) -> list:
    """``[fn(*args) for args in args_list]`` on ``executor``; the first failure is raised, the rest cancelled.

    ``on_result(index, result)`` is called in this process as each result
    arrives (in completion order). A task's own exception is raised as the
    worker sent it back (:func:`run_task`); a task whose worker was lost more
    than ``retries`` times raises a :class:`~sdsef.core.errors.ClusterError`
    (``lost_message``, else one naming the task and the engine's last error).
    """
    from sdsef.core.errors import ClusterError

    results: list = [None] * len(args_list)
    outcomes = iter_outcomes(executor, fn, args_list, retries)
    try:
        for outcome in outcomes:
            if outcome.error is not None:
                raise outcome.error
            if not outcome.ok:
                raise ClusterError(lost_message or f"task {outcome.index}: {outcome.message}")
            results[outcome.index] = outcome.value
            if on_result is not None:
                on_result(outcome.index, outcome.value)
    finally:
        outcomes.close()
    return results


def usable_cpus() -> int:
    """The cores this process may run on (its affinity mask on Linux, else all)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
