"""``sdsef sim MODEL --scenario NAME``: drive a simulated Franka Panda with the policy (:mod:`sdsef.sim`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sdsef.cli.common import add_data_options, data_spec, load_data, number, whole, wrote
from sdsef.cli.kinds import kind_of
from sdsef.core.errors import SdsefError
from sdsef.core.outputs import check_output, data_inputs

__all__ = ["MAX_SIM_STARTS", "add_parser", "run"]

SCENARIO_NAMES = ("reproduce", "push", "moved-goal", "outside", "obstacle")
#: The most starts one `sdsef sim` drives (each a simulated run of seconds to a minute): data with
#: more demos needs --starts N, so that a file's demo count cannot set the run time.
MAX_SIM_STARTS = 100


# The parser checks that numbers are finite and of the right sign; their caps are SimConfig's
# (sdsef.sim.scenarios.MAX_*), checked when the options become a SimConfig, before any file is
# read. Importing sdsef.sim here would import PyBullet for every command's --help.


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected 3 numbers X,Y,Z, got {len(parts)}")
    coordinate = number()
    try:
        values = tuple(coordinate(p) for p in parts)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, each a finite number, got {text!r}") from None
    return values[0], values[1], values[2]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sim",
        help="run the policy on a simulated Franka Panda (pip install 'sdsef[sim]')",
        description="Closed loop on a simulated Franka Panda (PyBullet, headless): 1 kHz control, the policy's "
        "velocity at the end effector mapped to the joints. Positions are metres in the robot's base frame. "
        "Writes OUT/<scenario>_filmstrip.png, _paths.png and .json (and .gif with --gif); exit status 1 where a start misses the "
        "acceptance (final error <= 5 mm and no joint limit reached; for reproduce, moved-goal and obstacle also "
        "the path within 1 cm of the policy's own rollout; for obstacle also the hand outside the sphere).",
    )
    p.add_argument("model", metavar="MODEL", help="a .sdsef model fitted on positions in metres")
    p.add_argument("data", metavar="DATA", nargs="?", help="the demonstrations (default: the model's own)")
    p.add_argument("--scenario", required=True, choices=SCENARIO_NAMES)
    p.add_argument("--c", action="store_true", help="drive the compiled C export (through ctypes), not numpy")
    p.add_argument("--out", default="sim", metavar="DIR", help="folder for the figures and the report (default: sim)")
    p.add_argument(
        "--base",
        type=_triple,
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,Z",
        help="where the robot's base stands in the demonstrations' frame, m (default 0,0,0)",
    )
    p.add_argument(
        "--starts",
        type=whole(1, MAX_SIM_STARTS),
        metavar="N",
        help=f"use only the first N starts (at most {MAX_SIM_STARTS}; needed where the data has more demos)",
    )
    p.add_argument("--frames", type=whole(0), default=6, help="filmstrip images (0: none; at most 200)")
    p.add_argument(
        "--gif", action="store_true", help="also write OUT/<scenario>.gif of the first start (try --frames 40)"
    )
    p.add_argument(
        "--push-force",
        type=number(0.0, above=True),
        metavar="NEWTON",
        help="push: a force on the hand for 0.1 s instead of a 10 cm joint-space offset (at most 1000)",
    )
    p.add_argument(
        "--obstacle-size",
        type=number(0.0, above=True),
        default=0.1,
        metavar="F",
        help="obstacle: the sphere's radius as a fraction of the data's largest axis range (default 0.1, at most 1)",
    )
    add_data_options(p)
    p.set_defaults(func=run)


def _policy(args, out: Path):
    from sdsef import runtime

    policy = runtime.load(args.model)
    kind = kind_of(policy)
    if not kind.simulated:
        raise SdsefError(f"{args.model}: a {kind.noun}; `sdsef sim` drives position models only")
    if not args.c:
        return policy, "numpy runtime"
    from sdsef.export_c.library import CompiledPolicy

    (out / "c").mkdir(parents=True, exist_ok=True)
    return CompiledPolicy.build(policy, out / "c", name="sdsef_sim"), "C export (ctypes)"


def _print(result, what: str, source: str) -> None:
    print(
        f"{result.name}: {source}, {what}, {len(result.reports)} starts, {result.wall_seconds:.1f} s "
        f"({result.cpu_seconds:.1f} s CPU)"
    )
    print(
        f"  {'start':>5}  {'reached s':>9}  {'final mm':>8}  {'path dev mm':>11}  {'tick dev mm':>11}  "
        f"{'margin rad':>10}  {'max |qdot|':>10}  {'of limit':>8}"
    )
    for i, r in enumerate(result.reports):
        reached = "-" if r.time_to_goal is None else f"{r.time_to_goal:.2f}"
        print(
            f"  {i:>5}  {reached:>9}  {r.final_error * 1000:8.2f}  {r.path_deviation * 1000:11.2f}  "
            f"{r.tick_deviation * 1000:11.2f}  {r.min_joint_margin:10.3f}  {r.max_joint_speed:10.3f}  "
            f"{r.max_speed_fraction:8.0%}"
        )
    for i, r in enumerate(result.reports):
        if r.hand_gamma is not None:
            print(
                f"  start {i}: end effector's smallest Gamma to the obstacle {r.hand_gamma:.4f} (> 1: outside), "
                f"arm's closest approach {r.arm_clearance * 1000:.1f} mm (not modulated; < 0: overlap)"
            )
    for line in result.skipped:
        print(f"  skipped {line}")


def run(args: argparse.Namespace) -> int:
    from sdsef.sim import SimConfig, run_scenario
    from sdsef.sim.figures import save_figures

    if args.gif and args.frames < 2:  # the options first: before any file is read
        raise SdsefError(f"--gif needs --frames 2 or more, got {args.frames}")
    config = SimConfig(
        base_position=args.base, frames=args.frames, push_force=args.push_force, obstacle_size=args.obstacle_size
    )
    spec = data_spec(args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise SdsefError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    stem = out / args.scenario
    inputs = [args.model, *data_inputs(spec[0])]
    for suffix in ("_filmstrip.png", "_paths.png", ".json", ".gif"):
        check_output(f"{stem}{suffix}", inputs, what="--out file")
    if args.c and (out / "c").is_dir():
        for name in ("sdsef_sim_model.h", "sdsef_sim_model.c", "libsdsef_sim.so", "libsdsef_sim_moved.so"):
            check_output(out / "c" / name, inputs, what="--c output")
    demos = load_data(*spec)
    if args.starts is None and demos.n_demos > MAX_SIM_STARTS:
        raise SdsefError(
            f"{demos.name}: {demos.n_demos} demos, more than the {MAX_SIM_STARTS} starts `sdsef sim` drives; "
            "pass --starts N"
        )
    trajectories = list(demos.trajectories[: args.starts])
    policy, what = _policy(args, out)
    result = run_scenario(args.scenario, policy, trajectories, config)
    _print(result, what, demos.name)
    for path in save_figures(result, list(demos.trajectories), stem, gif=args.gif):
        wrote(path)
        print(f"wrote {path}")
    doc = {
        "model": str(args.model),
        "data": demos.name,
        "scenario": result.name,
        "policy": what,
        "wall_seconds": result.wall_seconds,
        "cpu_seconds": result.cpu_seconds,
        "starts": result.starts.tolist(),
        "skipped": result.skipped,
        "obstacles": [{"center": ob.center.tolist(), "radius": ob.radius} for ob in result.obstacles],
        "reports": [r.to_json() for r in result.reports],
        "misses": result.misses(),
    }
    from sdsef.core.modelfile import atomic_write_bytes

    atomic_write_bytes(f"{stem}.json", (json.dumps(doc, indent=2) + "\n").encode())
    wrote(f"{stem}.json")
    print(f"wrote {stem}.json")
    for miss in result.misses():
        print(f"sdsef: {miss}")
    return 1 if result.misses() else 0
