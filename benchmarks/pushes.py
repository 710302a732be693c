"""Where a fitted field goes after a push: the RoboTasks skills pushed 10 cm off their reproductions.

    python benchmarks/pushes.py [--tasks openbox ...] [--seed 0] [--funnel 0.05] [--funnel-time 0.1]
                                [--normalization per-axis]
                                [--push 0.10] [--out runs/pushes]

The table of docs/design/off-the-demos.md. For each skill (positions cm × 0.01 = metres, dt 0.01 s, read as
benchmarks/robottasks.py reads them) a fit with the given settings (the library's defaults
otherwise). Then, from each demo's start, its Euler reproduction is taken at 20, 40 and 60 % of its
time to the goal. Each such state is pushed ``--push`` metres across the motion (horizontally, both
ways) and up and down, and each pushed state is rolled out (Euler, 10 ms, up to 60 s).

Per skill it reports:

* the average DTWD of the reproductions, as a % of the data's largest range;
* how many pushed rollouts reached the goal (5 mm);
* their *excursion*, each rollout's largest distance from the demonstrations: median, p90 and max;
* how many pass more than 0.9 m from the Panda's shoulder (joint 2's axis, 0.333 m above the base;
  the arm reaches ~0.96 m with the hand).

Writes ``--out``/results.md and results.json. Where the data is absent the script says so and
exits with status 0.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import sdsef
from robottasks import TASKS, shared_dir
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.data import Demonstrations

SHOULDER = np.array([0.0, 0.0, 0.333])
REACH_WARNING = 0.9  # m from the shoulder
GOAL_RADIUS = 0.005  # m
DT = 0.01
FRACTIONS = (0.2, 0.4, 0.6)


def pushed_states(policy, demos: Demonstrations, push: float) -> np.ndarray:
    """The reproductions' states at ``FRACTIONS`` of their time to the goal, each pushed four ways."""
    goal = np.asarray(policy.goal)
    starts = np.array([t[0] for t in demos.trajectories])
    paths = np.asarray(sdsef.rollout(policy, starts, DT, 3000, goal_radius=GOAL_RADIUS).positions)
    up = np.array([0.0, 0.0, 1.0])
    out = []
    for start, path in zip(starts, paths):
        near = np.linalg.norm(path - goal, axis=-1) < GOAL_RADIUS
        arrival = int(np.argmax(near)) if near.any() else len(path)
        across = np.cross(goal - start, up)
        across /= np.linalg.norm(across)
        for fraction in FRACTIONS:
            state = path[int(fraction * arrival)]
            out.extend(state + push * d for d in (across, -across, up, -up))
    return np.array(out)


def excursions(paths: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Each path's largest distance from the nearest of ``points`` (every 5th state, every 10th point)."""
    from scipy.spatial import KDTree

    tree = KDTree(points[::10])
    return np.array([tree.query(p[::5])[0].max() for p in paths])


def probe(task: str, positions: np.ndarray, config, push: float) -> dict:
    demos = Demonstrations(tuple(positions), dt=DT, name=task, units="m")
    begun = time.perf_counter()
    policy = sdsef.fit(demos, config)
    fit_seconds = time.perf_counter() - begun
    points = positions.reshape(-1, 3)
    span = float(np.ptp(points, axis=0).max())
    pushed = pushed_states(policy, demos, push)
    rolled = sdsef.rollout(policy, pushed, DT, 6000, goal_radius=GOAL_RADIUS)
    paths = np.asarray(rolled.positions)
    far = np.linalg.norm(paths - SHOULDER, axis=-1).max(axis=1)
    exc = excursions(paths, points)
    return {
        "task": task,
        "dtwd_percent_of_range": 100 * sdsef.evaluate(policy, demos).dtwd / span,
        "pushes": len(pushed),
        "reached": int(np.asarray(rolled.reached).sum()),
        "excursion_median_cm": 100 * float(np.median(exc)),
        "excursion_p90_cm": 100 * float(np.quantile(exc, 0.9)),
        "excursion_max_cm": 100 * float(exc.max()),
        "beyond_reach_warning": int(np.sum(far > REACH_WARNING)),
        "fit_seconds": fit_seconds,
    }


def render(rows: list[dict], settings: str) -> str:
    lines = [
        f"Pushed rollouts ({settings})",
        "",
        "| skill | DTWD, % of range | reached | excursion median / p90 / max, cm | beyond 0.9 m | fit s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['dtwd_percent_of_range']:.2f} | {r['reached']}/{r['pushes']} "
            f"| {r['excursion_median_cm']:.1f} / {r['excursion_p90_cm']:.1f} / {r['excursion_max_cm']:.1f} "
            f"| {r['beyond_reach_warning']} | {r['fit_seconds']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--funnel", type=float, help="FitConfig.funnel_width (0: none; default: the library's)")
    ap.add_argument("--funnel-time", type=float, help="FitConfig.funnel_time (default: the library's)")
    ap.add_argument("--normalization", choices=("per-axis", "shared"))
    ap.add_argument("--push", type=float, default=0.10, help="push distance, m (default 0.10)")
    ap.add_argument("--out", default="runs/pushes")
    args = ap.parse_args()
    data = shared_dir() / "data" / "robottasks"
    if not data.is_dir():
        print(f"no RoboTasks data at {data}: nothing to do (set SDSEF_SHARED)")
        return 0
    model = sdsef.ModelConfig() if args.normalization is None else sdsef.ModelConfig(normalization=args.normalization)
    options: dict = {"model": model, "seed": args.seed, "progress": False}
    if args.funnel is not None:
        options["funnel_width"] = args.funnel or None
    if args.funnel_time is not None:
        options["funnel_time"] = args.funnel_time
    config = sdsef.FitConfig(**options)
    settings = (
        f"seed {args.seed}, funnel {config.funnel_width}, {model.normalization} normalisation, push {args.push} m"
    )
    rows = []
    for task in args.tasks:
        positions = 0.01 * np.load(data / f"{task}.npy")[:, :, :3]
        rows.append(probe(task, positions, config, args.push))
        print(render(rows[-1:], settings).splitlines()[-1], flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "results.md", render(rows, settings).encode())
    atomic_write_bytes(
        out / "results.json", (json.dumps({"settings": settings, "rows": rows}, indent=2) + "\n").encode()
    )
    print(render(rows, settings))
    return 0


if __name__ == "__main__":
    sys.exit(main())
