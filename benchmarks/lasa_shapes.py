"""Fit and evaluate LASA shapes with the default settings; print a table against the reference.

    python benchmarks/lasa_shapes.py [SHAPE ...] [--starts 1000]

Default shapes: eight of the thirty (the three of the reference table and five others). For
each: fit time (compilation included; shapes share one compiled step), steps, RMSE / average
DTWD / Fréchet distance in LASA units (means over the 7 demos, the paper's protocol), and the
fraction of random starts in a box 3x the data range that reach the goal radius.
"""

from __future__ import annotations

import argparse
import time

from sdsef.analysis.evaluation import evaluate
from sdsef.analysis.stability import check_convergence
from sdsef.data import load_lasa
from sdsef.training import FitConfig, train

# ../shared/reference/lasa_reference.md: the authors' code, default settings, this machine type.
REFERENCE = {
    "Angle": (1173, 6.45, 2.00, 4.72),
    "Leaf_2": (1142, 2.74, 0.87, 2.79),
    "CShape": (2226, 3.69, 1.16, 2.93),
}
DEFAULT_SHAPES = ["Angle", "Leaf_2", "CShape", "GShape", "Sshape", "Snake", "Worm", "heee"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shapes", nargs="*", default=DEFAULT_SHAPES)
    parser.add_argument("--starts", type=int, default=1000, help="random starts for the stability check")
    args = parser.parse_args()

    print("| shape | fit s | steps | RMSE | avg DTWD | Fréchet | reference (s; RMSE/DTWD/Fréchet) | converged |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.shapes:
        demos = load_lasa(name)
        start = time.perf_counter()
        result = train(demos, FitConfig(progress=False))
        seconds = time.perf_counter() - start
        ev = evaluate(result.policy, demos)
        stab = check_convergence(result.policy, demos, n_starts=args.starts)
        ref = REFERENCE.get(name)
        ref_text = f"{ref[0]}; {ref[1]:.2f}/{ref[2]:.2f}/{ref[3]:.2f}" if ref else "—"
        print(
            f"| {name} | {seconds:.1f} | {result.n_steps} | {ev.rmse:.2f} | {ev.dtwd:.2f} | "
            f"{ev.frechet:.2f} | {ref_text} | {stab.fraction_reached:.1%} "
            f"(max final dist {stab.max_final_distance:.2g}) |",
            flush=True,
        )


if __name__ == "__main__":
    main()
