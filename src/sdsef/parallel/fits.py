"""Fitting many independent skills: one process, a pool of worker processes, or any executor.

Each skill is fitted by :func:`sdsef.training.train` exactly as if it were fitted on
its own (same configuration, same seed, the same parameters bit for bit on
the same platform); only where the fits run changes:

* ``workers=1``: one after the other in this process. The training step is
  compiled once per configuration and the data are padded to size buckets, so
  from the second skill on no time goes to compiling.
* ``workers=W > 1``: a :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (JAX does not survive ``fork``). Each worker compiles
  once and then fits skill after skill as they are handed out. The parent's
  persistent compilation cache settings are passed on, so that with the CLI's
  cache a worker need not compile at all.
* ``executor=``: any :class:`concurrent.futures.Executor`, e.g. a Dask
  cluster's (:mod:`sdsef.parallel.cluster`, ``pip install 'sdsef[cluster]'``, docs/guide/sweeps.md)
  or one a user brings; a fit whose worker is lost is tried again on another
  (:mod:`sdsef.parallel.executors`, at most ``retries`` times).
* ``batched=True``: all skills as one vmapped step in this process
  (:mod:`sdsef.training.batched`, the path meant for GPUs).

Measured on the 2-core development CPU (benchmarks/fit_many.py; LASA, default
configuration): one fit alone keeps ~1.8 cores busy (8.8 s per shape once
compiled); two workers side by side take ~13.5 s per shape each, i.e. 6.8 s
per shape together, but each compiles for itself first (~39 s for the first
two shapes instead of ~25 s for the first one). Sequential / 2 workers: 0.92 for
4 shapes, 1.04 for 8, ~1.2 extrapolated to 30. Limiting each worker's XLA to
one thread (``--xla_cpu_multi_thread_eigen=false``) changed nothing measurable
(13.4 against 13.6 s per fit), so workers keep XLA's default threading. Hence
the default ``workers=1``: no slower for a few skills, no processes to spawn
(which needs an importable ``__main__``), and one compilation.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from sdsef.core.errors import ConfigError, TrainingError
from sdsef.parallel.executors import (
    DEFAULT_RETRIES,
    apply_worker_settings,
    describe_error,
    map_on_executor,
    parent_jax_options,
)

if TYPE_CHECKING:  # JAX is imported in a worker only after its initializer has run
    from sdsef.data.demos import Demonstrations
    from sdsef.training import FitConfig, TrainingResult

__all__ = ["DEFAULT_WORKERS", "checked_result", "fit_many", "map_in_workers", "to_host"]

#: The default number of processes of :func:`fit_many` (see the module docstring).
DEFAULT_WORKERS = 1


def map_in_workers(
    fn: Callable,
    args_list: Sequence[tuple],
    workers: int,
    on_result: Callable[[int, Any], None] | None = None,
    xla_flags: str | None = None,
) -> list:
    """``[fn(*args) for args in args_list]``, computed by ``workers`` spawned processes.

    ``fn`` must be importable by name (a module-level function) and its
    arguments and results picklable. ``on_result(index, result)`` is called in
    this process as each result arrives (in completion order). ``xla_flags``
    are appended to ``XLA_FLAGS`` in each worker before its JAX starts. The
    first exception raised by ``fn`` is raised here, once the other tasks are
    cancelled (:func:`sdsef.parallel.executors.map_on_executor`; a process that dies
    breaks the whole pool, so nothing is retried).
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if not args_list:
        return [None] * len(args_list)
    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(
        max_workers=min(workers, len(args_list)),
        mp_context=context,
        initializer=apply_worker_settings,
        initargs=(xla_flags, parent_jax_options()),
    )
    try:
        return map_on_executor(
            executor,
            fn,
            args_list,
            on_result=on_result,
            retries=0,
            lost_message="a worker process died (out of memory?); try fewer workers",
        )
    finally:
        executor.shutdown(wait=True, cancel_futures=True)


def to_host(result: TrainingResult) -> TrainingResult:
    """``result`` with its policy's arrays copied to host memory (picklable, device-free)."""
    import jax

    return replace(result, policy=jax.device_get(result.policy))


def checked_result(value: Any, what: str) -> TrainingResult:
    """``value`` if it is a :class:`~sdsef.training.TrainingResult` holding a Policy; else TrainingError naming ``what``.

    What a worker sends back is not trusted to be what it should: another sdsef
    version, a user's executor or a bug may send anything, and it must fail in
    one line rather than deep inside whatever uses it.
    """
    from sdsef.model.policy import Policy
    from sdsef.training import TrainingResult

    if not isinstance(value, TrainingResult):
        raise TrainingError(f"{what} is {type(value).__name__}, not a TrainingResult")
    if not isinstance(value.policy, Policy):
        raise TrainingError(f"{what} holds {type(value.policy).__name__}, not a Policy")
    return value


def _to_device(result: Any, what: str) -> TrainingResult:
    """A worker's result, checked (:func:`checked_result`), with its policy's arrays on this process's device."""
    import jax
    import jax.numpy as jnp

    result = checked_result(result, what)
    try:
        return replace(result, policy=jax.tree.map(jnp.asarray, result.policy))
    except Exception as e:  # a Policy whose leaves are not arrays
        raise TrainingError(f"{what}: its policy cannot be used ({describe_error(e)})") from None


def _train_in_worker(demos: Demonstrations, config: FitConfig) -> TrainingResult:
    from sdsef.training import train

    # Numpy arrays travel between processes; JAX arrays are for the process that made them.
    return to_host(train(demos, config))


def _fit_batched(demos_list: list, config, on_result) -> list[TrainingResult]:
    """The vmapped path: :func:`sdsef.training.batched.train_batched` (imports JAX here, as ``workers=1`` does)."""
    from sdsef.training.batched import train_batched

    results = list(train_batched(demos_list, config))
    if on_result is not None:
        for i, result in enumerate(results):
            on_result(i, result)
    return results


def fit_many(
    demos_list: Sequence[Demonstrations],
    config: FitConfig | Sequence[FitConfig] | None = None,
    workers: int = DEFAULT_WORKERS,
    on_result: Callable[[int, TrainingResult], None] | None = None,
    *,
    executor: Executor | None = None,
    retries: int = DEFAULT_RETRIES,
    batched: bool = False,
) -> list[TrainingResult]:
    """Fit one independent policy per entry of ``demos_list``; results in the same order.

    Args:
        config: one configuration for all, or one per skill; None is the default.
        workers: processes to fit in (1: sequentially in this one). More than
            one hides the per-skill progress bars (``FitConfig.progress``).
        on_result: called as ``on_result(index, result)`` after each fit, in
            the order the fits finish (e.g. to advance a progress bar).
        executor: fit on this :class:`concurrent.futures.Executor` instead
            (a cluster's, :func:`sdsef.parallel.cluster.open_cluster`, or any other whose
            workers can import sdsef); ``workers`` must then be left at 1.
        retries: with ``executor``: how often a fit whose worker was lost is
            submitted again before :class:`~sdsef.core.errors.ClusterError` is raised.
        batched: fit all skills as one vmapped step in this process
            (:func:`sdsef.training.batched.train_batched`, for GPUs); not with
            ``workers`` or ``executor``.

    Raises:
        ConfigError: ``workers`` < 1, ``workers`` with ``executor`` or ``batched``,
            or a list of configs of the wrong length.
        TrainingError: a fit failed (the first one to, with the others abandoned),
            or a worker sent back something other than a TrainingResult (:func:`checked_result`).
        ClusterError: a worker of ``executor`` was lost more than ``retries`` times on one fit.
    """
    demos_list = list(demos_list)
    from sdsef.training.config import per_skill

    configs = per_skill(config, len(demos_list))
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    if workers != 1 and (executor is not None or batched):
        raise ConfigError(f"workers={workers} goes with neither executor= nor batched=True; give one of them")
    if batched:
        if executor is not None:
            raise ConfigError("batched=True fits in this process; it takes no executor")
        return _fit_batched(demos_list, config, on_result)

    if executor is None and (workers == 1 or len(demos_list) == 1):
        from sdsef.training import train

        results = []
        for i, (demos, cfg) in enumerate(zip(demos_list, configs)):
            results.append(train(demos, cfg))
            if on_result is not None:
                on_result(i, results[-1])
        return results

    args = [(demos, replace(cfg, progress=False)) for demos, cfg in zip(demos_list, configs)]
    results: list = [None] * len(args)

    def arrived(i: int, result: TrainingResult) -> None:
        results[i] = _to_device(result, f"skill {i}: the worker's result")
        if on_result is not None:
            on_result(i, results[i])

    if executor is not None:
        map_on_executor(executor, _train_in_worker, args, on_result=arrived, retries=retries)
    else:
        map_in_workers(_train_in_worker, args, workers, on_result=arrived)
    return results
