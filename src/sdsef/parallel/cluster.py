"""The cluster engine, Dask distributed (the optional extra ``sdsef[cluster]``): ``--cluster`` to an Executor.

``--cluster`` takes one of:

* ``local`` or ``local:N``: a cluster of N worker processes on this machine
  (default: one per usable core), loopback only, started here and closed at the
  end. Each worker runs one task at a time (one thread: a fit keeps XLA's own
  threads busy) and holds one task only, so that a worker that dies takes one
  task with it.
* ``tcp://HOST:PORT`` (or ``HOST:PORT``): the scheduler of a running cluster
  (``dask scheduler`` and ``dask worker tcp://HOST:PORT`` on the nodes, or a
  cluster manager such as dask-jobqueue or dask-kubernetes).
* ``FILE.json``: a scheduler file (``dask scheduler --scheduler-file FILE.json``,
  the usual way on a batch system with a shared file system).

:func:`open_cluster` returns a :class:`Cluster` whose ``executor`` is a
:class:`concurrent.futures.Executor` (Dask's ``Client.get_executor``), so the
rest of sdsef (:mod:`sdsef.parallel.executors`) knows no engine. Every key is unique
(``pure=False``): a task submitted again after its worker was lost is a new
task, not the failed one. Dask is imported here only, and only when a cluster
is asked for (docs/design/cluster.md has the measurements behind the choice).

**A cluster is trusted like code.** Dask sends tasks and their results as
pickles: whoever runs the scheduler or a worker can run any code in this
process, and this process runs code on them. :func:`open_cluster` therefore
says so on stderr (:func:`trust_warning`, logged as ``sdsef: warning: ...``
by the command line) for every address that is not this machine's loopback
(127.0.0.0/8, ::1, ``localhost``) and for every scheduler file, whose
content decides where to connect. That is decided from the text alone:
nothing is resolved or contacted to decide it.
"""

from __future__ import annotations

import ipaddress
import logging
import os
import re
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sdsef.core.errors import ClusterError, ConfigError
from sdsef.core.inputs import regular_size
from sdsef.parallel.executors import describe_error

__all__ = ["CONNECT_TIMEOUT", "Cluster", "ClusterSpec", "open_cluster", "parse_cluster", "trust_warning"]

logger = logging.getLogger(__name__)

#: Seconds to wait for a cluster's scheduler before giving up with a one-line error.
CONNECT_TIMEOUT = 5.0

_INSTALL = "pip install 'sdsef[cluster]' (Dask distributed)"
_ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc)://\S+$|^[\w.\-\[\]:]+:\d+$")
# A scheduler file is a few hundred bytes of JSON that Dask reads whole.
_MAX_SCHEDULER_FILE_BYTES = 1 << 20


@dataclass(frozen=True)
class ClusterSpec:
    """What ``--cluster`` named: a local cluster of ``n_workers``, an ``address`` or a ``scheduler_file``."""

    text: str
    n_workers: int | None = None
    address: str | None = None
    scheduler_file: str | None = None

    @property
    def local(self) -> bool:
        return self.n_workers is not None


def parse_cluster(text: str) -> ClusterSpec:
    """The :class:`ClusterSpec` of a ``--cluster`` value; a ConfigError naming the value where it is none."""
    text = text.strip()
    if text == "local" or text.startswith("local:"):
        count = text.partition(":")[2]
        if not count:
            from sdsef.parallel.executors import usable_cpus

            return ClusterSpec(text, n_workers=usable_cpus())
        if not count.isdigit() or int(count) < 1:
            raise ConfigError(f"--cluster {text}: local:N needs a whole number of workers N >= 1")
        return ClusterSpec(text, n_workers=int(count))
    if text.endswith(".json"):
        size = regular_size(Path(text), error=ConfigError, what="scheduler file")  # a FIFO would block Dask
        if size > _MAX_SCHEDULER_FILE_BYTES:
            raise ConfigError(f"--cluster {text}: {size} bytes, not a scheduler file (at most 1 MiB)")
        return ClusterSpec(text, scheduler_file=text)
    if not _ADDRESS.match(text):
        raise ConfigError(
            f"--cluster {text!r}: expected local, local:N, tcp://HOST:PORT, HOST:PORT or a scheduler FILE.json"
        )
    return ClusterSpec(text, address=text)


def _host(address: str) -> str:
    """The host part of ``[PROTOCOL://]HOST[:PORT][/...]`` (brackets of an IPv6 literal removed)."""
    rest = address.partition("://")[2] if "://" in address else address
    rest = rest.split("/", 1)[0]
    if rest.startswith("["):
        return rest[1:].partition("]")[0]
    if rest.count(":") > 1:  # a bare IPv6 address, port or not: the whole of it is tried as the host
        return rest
    return rest.partition(":")[0]


def _loopback(host: str) -> bool:
    if host.lower() in ("localhost", "localhost."):
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False  # a name: where it leads is not known without resolving it
    mapped = getattr(ip, "ipv4_mapped", None)
    return bool(ip.is_loopback or (mapped is not None and mapped.is_loopback))


def trust_warning(spec: ClusterSpec) -> str | None:
    """The one-line warning that ``spec`` names a cluster beyond this machine's loopback; None if it does not.

    Decided from the text only (no name is resolved, nothing is contacted):
    ``local[:N]``, ``inproc://`` and an address on 127.0.0.0/8, ``::1`` or
    ``localhost`` need none; any other address, and every scheduler file, does.
    """
    trust = (
        "is trusted like code: Dask moves tasks and results as pickles, so whoever runs the scheduler or a worker "
        "can run code in this process and the reverse (docs/guide/sweeps.md, 'Trust: a cluster is code')"
    )
    if spec.scheduler_file is not None:
        return f"--cluster {spec.text}: a scheduler file names a cluster that {trust}"
    if spec.address is None or spec.address.startswith("inproc://") or _loopback(_host(spec.address)):
        return None
    return f"--cluster {spec.text} is not on this machine's loopback; that cluster {trust}"


class Cluster:
    """A connection to a Dask cluster (started here for ``local``); use it as a context manager.

    Attributes:
        spec: what was asked for.
        executor: a :class:`concurrent.futures.Executor` on the cluster (unique keys).
        client: the :class:`distributed.Client`, for what an executor cannot do.
    """

    def __init__(self, spec: ClusterSpec, client: Any, local_cluster: Any = None, log_level: int | None = None):
        self.spec = spec
        self.client = client
        self._local = local_cluster
        self._log_level = log_level
        self.executor: Executor = client.get_executor(pure=False)

    def n_workers(self) -> int:
        """Workers connected now."""
        return len(self.client.scheduler_info()["workers"])

    def worker_pids(self) -> dict[str, int]:
        """``{worker address: process id}`` of the workers connected now (the pids of their own hosts)."""
        return dict(self.client.run(os.getpid))

    def describe(self) -> str:
        """One line: where the cluster is and how many workers it has."""
        where = "this machine" if self._local is not None else self.client.scheduler.address
        return f"cluster {self.spec.text}: {self.n_workers()} worker(s) at {where}"

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            try:
                if self._local is not None:
                    self._local.close()
            finally:
                if self._log_level is not None:
                    logging.getLogger("distributed").setLevel(self._log_level)

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _import_engine() -> tuple[Any, Any]:
    try:
        import dask
        import distributed
    except ImportError:
        raise ClusterError(f"--cluster needs the optional cluster engine: {_INSTALL}") from None
    return dask, distributed


def _start_local(n_workers: int, dask: Any, distributed: Any) -> Any:
    # allowed-failures 0: a task whose worker dies comes back at once as lost, and
    # sdsef.parallel.executors decides whether to try again (its retries, the one count a user sets);
    # worker-saturation 1.0: a worker holds only the task it runs, so that is all it loses.
    settings = {"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.worker-saturation": 1.0}
    with dask.config.set(settings):
        return distributed.LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
        )


def open_cluster(text: str | ClusterSpec, timeout: float = CONNECT_TIMEOUT) -> Cluster:
    """Connect to the cluster ``text`` names (:func:`parse_cluster`); start it first for ``local``.

    Logs :func:`trust_warning` (logger ``sdsef.parallel.cluster``, level WARNING) before
    connecting to anything beyond this machine's loopback.

    Raises:
        ConfigError: ``text`` names no cluster.
        ClusterError: Dask is not installed, or the scheduler did not answer
            within ``timeout`` seconds (or answered nonsense).
    """
    spec = parse_cluster(text) if isinstance(text, str) else text
    warning = trust_warning(spec)
    if warning is not None:
        logger.warning("warning: %s", warning)
    dask, distributed = _import_engine()
    if spec.local:
        assert spec.n_workers is not None
        # The scheduler of a local cluster runs in this process: its notes on lost workers
        # (which sdsef.parallel.executors reports itself) and on shutting down would only be noise.
        log = logging.getLogger("distributed")
        level = log.level
        log.setLevel(logging.CRITICAL)
        try:
            local = _start_local(spec.n_workers, dask, distributed)
            return Cluster(spec, distributed.Client(local, timeout=timeout), local, log_level=level)
        except Exception as e:
            log.setLevel(level)
            raise ClusterError(
                f"--cluster {spec.text}: could not start a local cluster ({describe_error(e)})"
            ) from None
    try:
        if spec.scheduler_file is not None:
            client = distributed.Client(scheduler_file=spec.scheduler_file, timeout=timeout)
        else:
            client = distributed.Client(spec.address, timeout=timeout)
    except Exception as e:  # timeouts, refused connections, and whatever a wrong service answers
        raise ClusterError(
            f"--cluster {spec.text}: no Dask scheduler answered within {timeout:g} s ({describe_error(e)})"
        ) from None
    return Cluster(spec, client)
