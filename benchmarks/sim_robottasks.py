"""The four RoboTasks skills on the simulated Franka Panda: every scenario, the table of docs/design/sim.md.

    python benchmarks/sim_robottasks.py [--models DIR] [--out runs/sim] [--tasks openbox ...]
                                        [--scenarios reproduce ...] [--c-task openbox]

Data: ``../shared/data/robottasks/<task>.npy`` beside the repository (``SDSEF_SHARED`` overrides;
absent: the script says so and exits 0), columns 0–2 in cm, converted to metres (× 0.01) and
written to ``--models``/<task>_m.npz; a model ``--models``/<task>.sdsef is fitted there with the
default settings (``sdsef fit FILE --dt 0.01``, ~1 min each) unless it exists, so a second run
reuses it. Each scenario (:mod:`sdsef.sim.scenarios`) runs with the numpy runtime, and for
``--c-task`` also with the compiled C export. Writes ``--out``/results.md,
results.json and each run's figures (``<task>/<scenario>_paths.png``, a filmstrip for ``reproduce``
and ``obstacle``); exit status 1 where a start misses the acceptance (``ScenarioResult.misses``:
final error ≤ 5 mm, no joint limit reached, path within 1 cm of the policy's own rollout where
judged, the hand outside the obstacle).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import sdsef.runtime
from robottasks import TASKS, shared_dir
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.sim import SCENARIOS, SimConfig, run_scenario
from sdsef.sim.figures import save_figures


def model_for(task: str, data: Path, folder: Path) -> Path:
    """``folder/<task>.sdsef``, fitted with the defaults on the positions in metres unless it is there."""
    model = folder / f"{task}.sdsef"
    if not model.exists():
        metres = folder / f"{task}_m.npz"
        np.savez(metres, positions=0.01 * np.load(data)[:, :, :3])
        cmd = [sys.executable, "-m", "sdsef", "fit", str(metres), "--dt", "0.01", "--out", str(model), "-q"]
        subprocess.run(cmd, check=True)
    return model


def row(task: str, policy_kind: str, result) -> dict:
    reports = result.reports
    reached = [r.time_to_goal for r in reports if r.time_to_goal is not None]
    return {
        "task": task,
        "policy": policy_kind,
        "scenario": result.name,
        "starts": len(reports),
        "passed": len(reports) - len({m.split(":")[0] for m in result.misses()}),
        "time_to_goal_max_s": max(reached) if len(reached) == len(reports) else None,
        "final_error_max_mm": 1000 * max(r.final_error for r in reports),
        "path_deviation_max_mm": 1000 * max(r.path_deviation for r in reports),
        "tick_deviation_max_mm": 1000 * max(r.tick_deviation for r in reports),
        "joint_margin_min_rad": min(r.min_joint_margin for r in reports),
        "joint_speed_max_rad_s": max(r.max_joint_speed for r in reports),
        "speed_fraction_max": max(r.max_speed_fraction for r in reports),
        "limit_factor_min": min(r.min_scale for r in reports),
        "hand_gamma_min": min((r.hand_gamma for r in reports if r.hand_gamma is not None), default=None),
        "arm_clearance_min_mm": min(
            (1000 * r.arm_clearance for r in reports if r.arm_clearance is not None), default=None
        ),
        "wall_s": result.wall_seconds,
        "cpu_s": result.cpu_seconds,
        "skipped": result.skipped,
    }


def render(rows: list[dict]) -> str:
    head = (
        "| task | policy | scenario | starts passed | time to 5 mm, max s | final error, max mm | path dev, max mm "
        "| same-tick dev, max mm | joint margin, min rad | joint speed, max rad/s (of limit) "
        "| obstacle: hand Γ min (arm clearance mm) | wall s | CPU s |"
    )
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        t = "-" if r["time_to_goal_max_s"] is None else f"{r['time_to_goal_max_s']:.2f}"
        g = r.get("hand_gamma_min")
        ob = "-" if g is None else f"{g:.3f} ({r['arm_clearance_min_mm']:.0f})"
        lines.append(
            f"| {r['task']} | {r['policy']} | {r['scenario']} | {r['passed']}/{r['starts']} | {t} "
            f"| {r['final_error_max_mm']:.2f} | {r['path_deviation_max_mm']:.2f} | {r['tick_deviation_max_mm']:.2f} "
            f"| {r['joint_margin_min_rad']:.3f} | {r['joint_speed_max_rad_s']:.2f} ({r['speed_fraction_max']:.0%}) "
            f"| {ob} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", default="runs/sim/models", help="folder of the fitted models (reused)")
    ap.add_argument("--out", default="runs/sim")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    ap.add_argument("--c-task", choices=TASKS, help="also drive this task with the compiled C export")
    args = ap.parse_args()
    data = shared_dir() / "data" / "robottasks"
    if not all((data / f"{t}.npy").is_file() for t in args.tasks):
        print(f"RoboTasks data not found under {data}; nothing to do")
        return 0
    out, models = Path(args.out), Path(args.models)
    models.mkdir(parents=True, exist_ok=True)
    rows = []
    for task in args.tasks:
        runtime = sdsef.runtime.load(model_for(task, data / f"{task}.npy", models))
        demos = list(0.01 * np.load(data / f"{task}.npy")[:, :, :3])
        kinds = [("numpy", runtime)]
        if task == args.c_task:
            from sdsef.export_c.library import CompiledPolicy

            (out / task / "c").mkdir(parents=True, exist_ok=True)
            kinds.append(("C", CompiledPolicy.build(runtime, out / task / "c", name=f"sim_{task}")))
        for kind, policy in kinds:
            for scenario in args.scenarios:
                frames = 6 if scenario in ("reproduce", "obstacle") and kind == "numpy" else 0
                result = run_scenario(scenario, policy, demos, SimConfig(frames=frames))
                rows.append(row(task, kind, result))
                print(render(rows[-1:]).splitlines()[-1], flush=True)
                save_figures(result, demos, out / task / (scenario if kind == "numpy" else f"{scenario}_c"))
    atomic_write_bytes(out / "results.md", render(rows).encode())
    atomic_write_bytes(out / "results.json", (json.dumps(rows, indent=2) + "\n").encode())
    print(render(rows))
    return 1 if any(r["passed"] < r["starts"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
