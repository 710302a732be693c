"""Floor 4: work on many processes or machines: executors, Dask clusters, many fits at once.

- :mod:`~sdsef.parallel.executors`: tasks on any ``concurrent.futures`` executor, with retries and
  worker settings (threads per worker, JAX options);
- :mod:`~sdsef.parallel.cluster`: ``--cluster local[:N] | tcp://HOST:PORT | FILE.json`` (Dask, the
  ``cluster`` extra);
- :mod:`~sdsef.parallel.fits`: many skills fitted side by side (:func:`fit_many`).
"""

from sdsef.parallel.cluster import Cluster, ClusterSpec, open_cluster, parse_cluster
from sdsef.parallel.executors import InlineExecutor, map_on_executor, usable_cpus
from sdsef.parallel.fits import fit_many

__all__ = [
    "Cluster",
    "ClusterSpec",
    "InlineExecutor",
    "fit_many",
    "map_on_executor",
    "open_cluster",
    "parse_cluster",
    "usable_cpus",
]
