"""Time and peak memory of the trajectory metrics on long demos; old vs new speed at LASA size.

    python benchmarks/metrics_memory.py [--demos 3] [--samples 30000] [--dim 3]
    python benchmarks/metrics_memory.py --speed [--old REV] [--repeats 15]

(with ``PYTHONPATH=src`` when sdsef is not installed). The first form scores, in a
child process, ``trajectory_metrics`` of DEMOS random-walk reproductions against as
many demos of SAMPLES points in DIM dimensions (30,000 samples: 30 s at 1 kHz,
where a ``[T, T]`` cost matrix would take 7.2 GB), and prints the wall time per demo
and the child's peak RSS (``resource.getrusage``, so the interpreter, numpy and the
data are included; the RSS before the first metric is printed too).

``--speed`` times ``trajectory_metrics`` on 1000 x 1000 points (the LASA size, n = 2,
and n = 3) for this checkout's ``sdsef.analysis.metrics`` and for ``git show
REV:src/sdsef/analysis/metrics.py`` (default ``HEAD``) imported from a temporary file,
interleaved call by call so that both see the same machine load, and prints the
medians and their ratio new / old. The machine's load average is printed too.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from sdsef.analysis import metrics

REPO = Path(__file__).resolve().parent.parent


def _curves(seed: int, t: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    demo = rng.normal(size=(t, n)).cumsum(axis=0)
    return demo + 0.05 * rng.normal(size=(t, n)).cumsum(axis=0), demo


def _peak_rss_mb(who: int) -> float:
    # ru_maxrss is in KiB on Linux (bytes on macOS).
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    return resource.getrusage(who).ru_maxrss * scale / 1e6


def _child(demos: int, samples: int, dim: int) -> None:
    pairs = [_curves(seed, samples, dim) for seed in range(demos)]
    print(f"RSS before the metrics: {_peak_rss_mb(resource.RUSAGE_SELF):.0f} MB", flush=True)
    for k, (rep, demo) in enumerate(pairs):
        start = time.perf_counter()
        out = metrics.trajectory_metrics(rep, demo)
        took = time.perf_counter() - start
        values = ", ".join(f"{name} {value:.6g}" for name, value in out.items())
        print(f"demo {k}: {samples} x {samples}, n={dim}: {took:.1f} s ({values})", flush=True)


def memory(demos: int, samples: int, dim: int) -> None:
    args = [sys.executable, __file__, "--child", f"--demos={demos}", f"--samples={samples}", f"--dim={dim}"]
    start = time.perf_counter()
    subprocess.run(args, check=True)
    took = time.perf_counter() - start
    print(
        f"total {took:.1f} s for {demos} demos; peak RSS of the child: {_peak_rss_mb(resource.RUSAGE_CHILDREN):.0f} MB"
    )


def _old_module(rev: str):
    for where in ("src/sdsef/analysis/metrics.py", "src/sdsef/metrics.py"):  # the path before and after 0.2
        shown = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:{where}"], capture_output=True, text=True)
        if shown.returncode == 0:
            break
    else:
        raise SystemExit(f"{rev}: no sdsef metrics module in that revision")
    source = shown.stdout
    folder = tempfile.mkdtemp(prefix="sdsef-old-metrics-")
    path = Path(folder, "old_metrics.py")
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("old_metrics", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def speed(rev: str, repeats: int) -> None:
    old = _old_module(rev)
    print(f"load average {os.getloadavg()[0]:.2f}; {repeats} interleaved calls each, medians")
    for dim in (2, 3):
        rep, demo = _curves(dim, 1000, dim)
        assert old.trajectory_metrics(rep, demo) == metrics.trajectory_metrics(rep, demo), "numbers differ"
        times: dict[str, list[float]] = {"old": [], "new": []}
        for _ in range(repeats):
            for name, func in (("old", old.trajectory_metrics), ("new", metrics.trajectory_metrics)):
                start = time.perf_counter()
                func(rep, demo)
                times[name].append(time.perf_counter() - start)
        t_old, t_new = (float(np.median(times[k])) for k in ("old", "new"))
        print(
            f"1000 x 1000, n={dim}: old ({rev}) {t_old * 1e3:.1f} ms, new {t_new * 1e3:.1f} ms, "
            f"new / old {t_new / t_old:.2f} (identical numbers)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--demos", type=int, default=3)
    parser.add_argument("--samples", type=int, default=30_000)
    parser.add_argument("--dim", type=int, default=3)
    parser.add_argument("--speed", action="store_true", help="old vs new time on 1000 x 1000 instead")
    parser.add_argument("--old", default="HEAD", help="the git revision of the old sdsef/analysis/metrics.py (--speed)")
    parser.add_argument("--repeats", type=int, default=15, help="calls of each version per case (--speed)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args.demos, args.samples, args.dim)
    elif args.speed:
        speed(args.old, args.repeats)
    else:
        memory(args.demos, args.samples, args.dim)


if __name__ == "__main__":
    main()
