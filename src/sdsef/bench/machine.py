"""Where a benchmark ran: the CPU, the cores this process may use, the accelerator, the versions."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import jax
import jaxlib

from sdsef.core.version import __version__
from sdsef.parallel.executors import usable_cpus

__all__ = ["default_workers", "environment_info", "usable_cpus"]


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def environment_info(workers: int) -> dict:
    """Where the benchmark ran: CPU, cores, accelerator, versions and thread settings."""
    devices = jax.devices()
    return {
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": usable_cpus(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "sdsef": __version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in devices],
        "gpu": any(d.platform == "gpu" for d in devices),
        "workers": workers,
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
    }


def default_workers() -> int:
    """Processes :func:`~sdsef.bench.run_lasa_bench` uses unless told: 2 on a CPU with 2 cores or more, else 1.

    Measured on the 2-core development CPU: one fit alone keeps ~1.8 cores
    busy, two side by side ~1 each at ~1.5x the time each (see
    :mod:`sdsef.parallel.fits`); the whole benchmark did the same CPU work either
    way (~14.5 min) and 4 shapes took 60 s with one process against 48 s with
    two. On a GPU one process: each would claim the device's memory.
    """
    if jax.default_backend() != "cpu":
        return 1
    return min(2, usable_cpus())
