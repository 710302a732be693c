"""Fitting many independent skills: one process, or a pool of worker processes.

Each skill is fitted by :func:`sdsef.training.train` exactly as if it were fitted on
its own (same configuration, same seed, same result up to float rounding); only
where the fits run changes:

* ``workers=1``: one after the other in this process. The training step is
  compiled once per configuration and the data are padded to size buckets, so
  from the second skill on no time goes to compiling.
* ``workers=W > 1``: a :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (JAX does not survive ``fork``). Each worker compiles
  once and then fits skill after skill as they are handed out. The parent's
  persistent compilation cache settings are passed on, so that with the CLI's
  cache a worker need not compile at all.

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

Not built (future work for GPUs): fitting a batch of skills as one ``vmap``-ped
step over stacked parameter sets. The step's sample weights already allow it,
but on the 2-core development CPU the batched step was measured slower than
fitting the skills one by one, so there is no such path here yet.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from sdsef.errors import ConfigError

if TYPE_CHECKING:  # JAX is imported in a worker only after its initializer has run
    from sdsef.data.demos import Demonstrations
    from sdsef.training import FitConfig, TrainingResult

__all__ = ["DEFAULT_WORKERS", "fit_many", "map_in_workers"]

#: The default number of processes of :func:`fit_many` (see the module docstring).
DEFAULT_WORKERS = 1

# The JAX options a worker takes over from the parent (the persistent compilation cache).
_INHERITED_JAX_OPTIONS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
)


def _parent_jax_options() -> dict[str, Any]:
    import sys

    jax = sys.modules.get("jax")  # not imported yet: nothing was set
    if jax is None:
        return {}
    options = {}
    for name in _INHERITED_JAX_OPTIONS:
        try:
            value = getattr(jax.config, name)
        except AttributeError:
            continue
        if value is not None:
            options[name] = value
    return options


def _init_worker(xla_flags: str | None, jax_options: dict[str, Any]) -> None:
    """Runs first in each worker: XLA's flags are read when its backend starts, i.e. later."""
    if xla_flags:
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {xla_flags}".strip()
    if jax_options:
        import jax

        for name, value in jax_options.items():
            jax.config.update(name, value)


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
    cancelled.
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    results: list = [None] * len(args_list)
    if not args_list:
        return results
    context = multiprocessing.get_context("spawn")
    executor = ProcessPoolExecutor(
        max_workers=min(workers, len(args_list)),
        mp_context=context,
        initializer=_init_worker,
        initargs=(xla_flags, _parent_jax_options()),
    )
    try:
        pending = {executor.submit(fn, *args): i for i, args in enumerate(args_list)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                i = pending.pop(future)
                try:
                    results[i] = future.result()
                except BrokenProcessPool:
                    raise RuntimeError("a worker process died (out of memory?); try fewer workers") from None
                if on_result is not None:
                    on_result(i, results[i])
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    return results


def to_host(result: TrainingResult) -> TrainingResult:
    """``result`` with its policy's arrays copied to host memory (picklable, device-free)."""
    import jax

    return replace(result, policy=jax.device_get(result.policy))


def _to_device(result: TrainingResult) -> TrainingResult:
    import jax
    import jax.numpy as jnp

    return replace(result, policy=jax.tree.map(jnp.asarray, result.policy))


def _train_in_worker(demos: Demonstrations, config: FitConfig) -> TrainingResult:
    from sdsef.training import train

    # Numpy arrays travel between processes; JAX arrays are for the process that made them.
    return to_host(train(demos, config))


def fit_many(
    demos_list: Sequence[Demonstrations],
    config: FitConfig | Sequence[FitConfig] | None = None,
    workers: int = DEFAULT_WORKERS,
    on_result: Callable[[int, TrainingResult], None] | None = None,
) -> list[TrainingResult]:
    """Fit one independent policy per entry of ``demos_list``; results in the same order.

    Args:
        config: one configuration for all, or one per skill; None is the default.
        workers: processes to fit in (1: sequentially in this one). More than
            one hides the per-skill progress bars (``FitConfig.progress``).
        on_result: called as ``on_result(index, result)`` after each fit, in
            the order the fits finish (e.g. to advance a progress bar).

    Raises:
        ConfigError: ``workers`` < 1, or a list of configs of the wrong length.
        TrainingError: a fit failed (the first one to, with the others abandoned).
    """
    from sdsef.training import FitConfig

    demos_list = list(demos_list)
    if config is None or isinstance(config, FitConfig):
        configs = [config or FitConfig()] * len(demos_list)
    else:
        configs = list(config)
        if len(configs) != len(demos_list):
            raise ConfigError(f"{len(configs)} configurations for {len(demos_list)} skills")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")

    if workers == 1 or len(demos_list) == 1:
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
        results[i] = _to_device(result)
        if on_result is not None:
            on_result(i, results[i])

    map_in_workers(_train_in_worker, args, workers, on_result=arrived)
    return results
