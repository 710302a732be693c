"""Obstacle avoidance on fitted models: penetrations and convergence from 10⁴ random starts.

    python benchmarks/obstacles.py MODEL [MODEL ...] [--starts 10000] [--method euler|rk4]
                                   [--obstacles 3] [--size 0.1] [--seed 0] [--out DIR] [--figure PNG]

Each MODEL is a ``.sdsef`` file whose data is loaded from what it records (``sdsef fit`` records
the data spec, dt and columns). Its obstacles are placed on the demonstrations by the rule of
:func:`sdsef.sim.obstacle_placement.obstacles_on_path`, nothing tuned per model: the first
``--obstacles`` of a sphere, an ellipsoid and a rounded box at 30 %, 50 % and 70 % of the
demos' mean path, sized ``--size`` × the data's largest axis range (ellipsoid 1.5× along the
path, 0.75× across; box corners rounded at half its half-extent). The script checks that they
neither intersect (boundary points of each, from its Γ, tested against the others by their
definition) nor contain the goal.

Starts: uniform in the data box scaled 3× about its centre, the first ``--starts`` outside every
obstacle (:func:`sdsef.analysis.stability.random_starts`, seed ``--seed``). Each is integrated with
:meth:`sdsef.runtime.RuntimePolicy.rollout` of the policy ``with_obstacles`` — the integrator
actually used, at the data's time step, whose steps shorten themselves to stay outside — in
pieces of one demo length, for at most 20 demo durations, until it is within the goal radius (1 %
of the largest axis range). Every state of every path is checked against every obstacle, by Γ > 1
and by each shape's own membership test. Reports per model: penetrations (states inside, out of
states checked), the fraction that reached the goal, the smallest Γ met, steps and time; writes
``results.json`` and ``results.md`` to ``--out`` and, with ``--figure``, the streamlines of the
first model's modulated field around its obstacles (2-D models). Acceptance (issue 16): zero
penetrations and ≥ 99.9 % reached; the exit status is 1 where a model misses either.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np

import sdsef.runtime as rt
from sdsef.analysis.stability import goal_radius_for, random_starts
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.core.modelspec import source_record
from sdsef.data import load_demos
from sdsef.model.io import read_info
from sdsef.sim.obstacle_placement import DEFAULT_FRACTIONS, DEFAULT_KINDS, obstacles_on_path

MIN_REACHED = 0.999
HORIZON = 20  # demo durations


def boundary_samples(ob, count: int, seed: int = 0) -> np.ndarray:
    """Points of the obstacle's boundary: c + u / Γ(c + u) for random directions u (Γ is homogeneous)."""
    u = np.random.default_rng(seed).standard_normal((count, ob.n_dim))
    return ob.center + u / ob.gamma(ob.center + u)[:, None]


def check_placement(policy, obstacles) -> None:
    """SystemExit naming a pair of obstacles that intersect, or one that contains the goal."""
    for i, ob in enumerate(obstacles):
        if not ob.gamma(policy.goal) > 1.0:
            raise SystemExit(f"obstacle {i}, {ob!r}, contains the goal; the rule does not fit this data")
        for j, other in enumerate(obstacles):
            if j != i and other.contains(boundary_samples(ob, 20000)).any():
                raise SystemExit(f"obstacles {i} and {j} intersect; use fewer (--obstacles) or smaller (--size)")


def starts_outside(lo, hi, obstacles, count: int, seed: int) -> np.ndarray:
    """The first ``count`` of uniform points of the 3× box that lie outside every obstacle."""
    X = random_starts(lo, hi, 2 * count, 3.0, seed)
    X = X[np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)]
    if len(X) < count:
        raise SystemExit("the obstacles cover more than half of the 3x box")
    return X[:count]


def run_model(path: str, args) -> tuple[dict, rt.RuntimePolicy, object, list]:
    """One model: its obstacles, the rollouts from every start, and the figures of the run."""
    source = source_record(read_info(path), path)
    if source is None:
        raise SystemExit(f"{path}: the model does not record its data")
    demos = load_demos(source["spec"], dt=source["dt"], columns=source["columns"])
    policy = rt.load(path)
    k = args.obstacles
    obstacles = obstacles_on_path(demos.trajectories, DEFAULT_KINDS[:k], DEFAULT_FRACTIONS[:k], args.size)
    check_placement(policy, obstacles)
    avoiding = policy.with_obstacles(obstacles)
    lo, hi = demos.bounds()
    radius = goal_radius_for(lo, hi)
    x = starts_outside(lo, hi, obstacles, args.starts, args.seed)
    piece = max(demos.lengths)
    inside = checked = steps = 0
    min_gamma = np.inf
    t0 = time.perf_counter()
    for _ in range(HORIZON):
        path_ = avoiding.rollout(x, demos.dt, piece, until_goal=radius, method=args.method)
        states = path_[1:].reshape(-1, policy.n_dim)
        for ob in obstacles:
            gamma = ob.gamma(states)
            inside += int(np.count_nonzero(~(gamma > 1.0) | ob.contains(states)))
            min_gamma = min(min_gamma, float(gamma.min()))
        checked += len(states)
        steps += len(path_) - 1
        x = path_[-1]
        if np.all(np.linalg.norm(x - policy.goal, axis=1) <= radius):
            break
    reached = np.linalg.norm(x - policy.goal, axis=1) <= radius
    row = {
        "model": path,
        "data": source["spec"],
        "n_dim": policy.n_dim,
        "obstacles": [repr(ob) for ob in obstacles],
        "method": args.method,
        "dt": demos.dt,
        "starts": len(x),
        "states_checked": checked,
        "penetrations": inside,
        "min_gamma": min_gamma,
        "reached": float(np.mean(reached)),
        "not_reached": int(np.count_nonzero(~reached)),
        "steps": steps,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    return row, avoiding, demos, obstacles


def draw(avoiding, demos, obstacles, out: Path) -> None:
    """Streamlines of the modulated field around the obstacles, the demos and rollouts from their starts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image  # matplotlib's own dependency

    lo, hi = demos.bounds()
    span = hi - lo
    a, b = lo - 0.25 * span, hi + 0.25 * span
    gx, gy = np.meshgrid(np.linspace(a[0], b[0], 220), np.linspace(a[1], b[1], 220))
    X = np.stack([gx.ravel(), gy.ravel()], axis=1)
    outside = np.all([ob.gamma(X) > 1.0 for ob in obstacles], axis=0)
    V = np.full_like(X, np.nan)
    V[outside] = avoiding.velocity(X[outside])
    speed = np.linalg.norm(V, axis=1).reshape(gx.shape)
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    ax.streamplot(gx, gy, V[:, 0].reshape(gx.shape), V[:, 1].reshape(gx.shape), color=np.log(speed + 1e-9),
                  cmap="Blues", density=1.6, linewidth=0.7, arrowsize=0.7)  # fmt: skip
    for ob in obstacles:
        t = np.linspace(0.0, 2 * np.pi, 400)
        u = np.stack([np.cos(t), np.sin(t)], axis=1)
        ring = ob.center + u / ob.gamma(ob.center + u)[:, None]
        ax.fill(ring[:, 0], ring[:, 1], color="0.55", alpha=0.85, zorder=3)
    for i, demo in enumerate(demos.trajectories):
        ax.plot(demo[:, 0], demo[:, 1], color="k", lw=1.2, alpha=0.45, label="demonstrations" if i == 0 else None)
    starts = np.stack([d[0] for d in demos.trajectories])
    paths = avoiding.rollout(starts, demos.dt, 20 * max(demos.lengths), until_goal=goal_radius_for(lo, hi))
    for i in range(paths.shape[1]):
        ax.plot(
            paths[:, i, 0], paths[:, i, 1], color="C3", lw=1.6, zorder=4, label="with obstacles" if i == 0 else None
        )
    ax.plot(*avoiding.goal, "k*", ms=12, zorder=5)
    ax.set_xlim(a[0], b[0])
    ax.set_ylim(a[1], b[1])
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{demos.name}: the learned field modulated around {len(obstacles)} obstacles", fontsize=10)
    fig.tight_layout()
    raw = io.BytesIO()
    fig.savefig(raw, format="png", dpi=130)
    plt.close(fig)
    small = io.BytesIO()  # 64 colours: a quarter of the bytes, the same picture
    Image.open(raw).convert("RGB").quantize(colors=64).save(small, format="PNG", optimize=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, small.getvalue())


def table(rows: list[dict]) -> str:
    lines = [
        "| model | n | obstacles | method | starts | states checked | penetrations | min Γ | reached | steps | s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {Path(r['model']).name} | {r['n_dim']} | {len(r['obstacles'])} | {r['method']} | {r['starts']} "
            f"| {r['states_checked']:,} | {r['penetrations']} | {r['min_gamma']:.4f} | {100 * r['reached']:.2f} % "
            f"| {r['steps']} | {r['seconds']} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help=".sdsef files (their data is read from what they record)")
    parser.add_argument("--starts", type=int, default=10_000)
    parser.add_argument("--method", choices=rt.METHODS, default="euler")
    parser.add_argument("--obstacles", type=int, choices=(1, 2, 3), default=3)
    parser.add_argument("--size", type=float, default=0.1, help="obstacle size / the data's largest axis range")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="folder for results.json and results.md")
    parser.add_argument("--figure", type=Path, default=None, help="PNG of the first model's streamlines (2-D)")
    args = parser.parse_args(argv)
    rows = []
    for i, path in enumerate(args.models):
        row, avoiding, demos, obstacles = run_model(path, args)
        rows.append(row)
        print(table([row]).splitlines()[-1], flush=True)
        if i == 0 and args.figure is not None and avoiding.n_dim == 2:
            draw(avoiding, demos, obstacles, args.figure)
    text = table(rows)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(args.out / "results.json", json.dumps(rows, indent=1).encode())
        atomic_write_bytes(args.out / "results.md", text.encode())
    failed = [r for r in rows if r["penetrations"] or r["reached"] < MIN_REACHED]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
