"""Ray against Dask distributed, as the issue-17 engine choice was measured: start-up and per-task overhead.

    python -m venv /tmp/venv-dask && /tmp/venv-dask/bin/pip install distributed
    python -m venv /tmp/venv-ray && /tmp/venv-ray/bin/pip install ray
    /tmp/venv-dask/bin/python benchmarks/cluster_engines.py dask
    /tmp/venv-ray/bin/python benchmarks/cluster_engines.py ray

Needs neither sdsef nor the other engine: each run starts 2 local worker
processes with one task slot each, then times the import, the start (up to
the first task's result), ``--tasks`` empty tasks one at a time (round trip)
and the same all at once (throughput). Install size: ``du`` of each
environment's site-packages less pip and setuptools.
"""

from __future__ import annotations

import argparse
import os
import time


def _noop(x):
    return x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("engine", choices=["dask", "ray"])
    parser.add_argument("--tasks", type=int, default=200)
    args = parser.parse_args()
    start = time.perf_counter()
    if args.engine == "ray":
        import ray

        imported = time.perf_counter() - start
        ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
        task = ray.remote(num_cpus=1)(_noop)

        def submit(i):
            return task.remote(i)

        gather, close = ray.get, ray.shutdown
    else:
        import distributed

        imported = time.perf_counter() - start
        cluster = distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        )
        client = distributed.Client(cluster)

        def submit(i):
            return client.submit(_noop, i, pure=False)

        def close():
            client.close()
            cluster.close()

        gather = client.gather
    gather([submit(0)])
    up = time.perf_counter() - start
    t = time.perf_counter()
    for i in range(args.tasks):
        gather([submit(i)])
    one = 1e3 * (time.perf_counter() - t) / args.tasks
    t = time.perf_counter()
    gather([submit(i) for i in range(args.tasks)])
    many = 1e3 * (time.perf_counter() - t) / args.tasks
    close()
    print(
        f"{args.engine}: import {imported:.2f} s; import + 2 workers + first task {up:.2f} s; empty task one at a "
        f"time {one:.2f} ms, {args.tasks} at once {many:.2f} ms per task; load average {os.getloadavg()[0]:.1f}"
    )


if __name__ == "__main__":
    main()
