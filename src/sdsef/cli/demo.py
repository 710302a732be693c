"""``sdsef demo``: fit one LASA shape, print its metrics, write its model and figure."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from sdsef.cli.common import load_data, print_metrics, wrote
from sdsef.cli.fit import fit_and_save
from sdsef.core.errors import SdsefError
from sdsef.core.outputs import check_output

__all__ = ["add_parser", "run"]


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="fit one LASA shape, print its metrics, write its figure")
    p.add_argument("--shape", default="Angle", help="LASA shape (see `sdsef shapes`)")
    p.add_argument("--out-dir", default="sdsef-demo", help="where the model and figure go")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sdsef.analysis.evaluation import evaluate
    from sdsef.plot.policy import plot_policy
    from sdsef.training import FitConfig

    out = Path(args.out_dir)
    if out.exists() and not out.is_dir():
        raise SdsefError(f"--out-dir {out} is a file, not a folder")
    spec = f"lasa:{args.shape}"
    demos = load_data(spec, None, None)
    out.mkdir(parents=True, exist_ok=True)
    model_path = check_output(out / f"{args.shape}.sdsef", what="model")
    figure = check_output(out / f"{args.shape}.png", what="figure")  # now, not after the fit
    start = time.perf_counter()
    result = fit_and_save(
        demos, FitConfig(progress=not args.quiet), str(model_path), {"spec": spec, "dt": None, "columns": None}
    )
    print(f"fitted {spec} in {result.seconds:.1f} s ({result.n_steps} steps) -> {model_path}")
    evaluation = evaluate(result.policy, demos)
    print_metrics(evaluation, spec)
    plot_policy(result.policy, demos, figure, reproductions=evaluation.reproductions)
    wrote(figure)
    print(f"wrote {figure}  (total {time.perf_counter() - start:.1f} s)")
    return 0
