"""The ``sdsef`` command line: fit, evaluate, plot and the built-in demo.

Exit status: 0 success; 1 a stability certificate failed (its report is
printed); 2 any error, printed as one line ``sdsef: error: ...`` (a bad data or
model file, a wrong option, an output that would overwrite an input, and also
an unexpected internal error, so that a crash never reads as a failed
certificate); 130 / 143 interrupted by SIGINT / SIGTERM, with a line that names
the files that were written. Every output path is checked before the work
starts, and files are written atomically.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from sdsef.errors import SdsefError
from sdsef.outputs import check_output, data_inputs

DESCRIPTION = """\
Learn globally stable motion policies from a few demonstrations
(Euclideanizing Flows, Rana et al., L4DC 2020).

  sdsef demo                                  fit a LASA shape, print metrics, draw it
  sdsef fit lasa:Angle --out angle.sdsef      fit a policy to data
  sdsef evaluate angle.sdsef                  RMSE / DTW / Frechet on its data
  sdsef check angle.sdsef                     stability certificate (exit 1 if it fails)
  sdsef plot angle.sdsef --out angle.png      streamlines over the potential
  sdsef export angle.sdsef --c out/           C99 source for a controller
  sdsef shapes                                list the LASA shapes
  sdsef bench lasa --out runs/lasa            fit and score all 30 LASA shapes

DATA is lasa:NAME or a file: .npy [demos, T, n] (needs --dt), .npz with
`positions` [demos, T, n] or positions_0, positions_1, ... (and optional `time`
or time_0, ...), a .csv file or a folder of .csv files. Files are never
unpickled; sizes are capped (README, "Security").
"""


# -- shared options -----------------------------------------------------------


def _add_data_options(p: argparse.ArgumentParser) -> None:
    from sdsef.data.files import MAX_SAMPLES

    p.add_argument("--dt", type=float, help="time step in seconds (needed for .npy files)")
    p.add_argument("--columns", help="position columns to use, e.g. 0:3 or 0,1,2")
    p.add_argument(
        "--max-samples",
        type=int,
        metavar="N",
        help=f"most samples a demo may have, as read or resampled (default {MAX_SAMPLES:,})",
    )


def _load_data(spec: str, dt: float | None, columns: str | None, max_samples: int | None = None):
    from sdsef.data import load_demos
    from sdsef.data.files import MAX_SAMPLES

    return load_demos(spec, dt=dt, columns=columns, max_samples=MAX_SAMPLES if max_samples is None else max_samples)


def _data_spec(args):
    """``(spec, dt, columns, max_samples)``: the DATA on the command line, else the data the model was fitted on."""
    from sdsef.io import read_info
    from sdsef.modelspec import source_record

    if args.data is not None:
        return args.data, args.dt, args.columns, args.max_samples
    source = source_record(read_info(args.model), args.model)
    if source is None:
        raise SdsefError(f"{args.model}: the model does not record its data; pass DATA")
    # The same reader as for any data file (no pickles, bounded sizes): a
    # recorded path is as untrusted as the model that names it, and only a
    # --max-samples given here raises the cap.
    return source["spec"], source["dt"], source["columns"], args.max_samples


# Files written by this run (path -> what it holds), named in the message if it is interrupted.
_written: dict[str, str] = {}


def _wrote(path, note: str = "") -> None:
    _written[str(path)] = note


# -- commands -------------------------------------------------------------------


def _fit_config(args):
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig

    model = ModelConfig(
        n_layers=args.layers,
        n_features=args.features,
        length_scale=args.length_scale,
        potential=args.potential,
        epsilon=args.epsilon,
        learn_speed=not args.no_speed,
    )
    return FitConfig(
        model=model,
        steps=args.steps,
        learning_rate=args.lr,
        batch_size=None if args.batch_size == 0 else args.batch_size,
        loss=args.loss,
        seed=args.seed,
        restarts=args.restarts,
        progress=not args.quiet,
    )


def _fit_and_save(demos, config, out: str, source: dict, checkpoint: str | None = None):
    from sdsef.io import save
    from sdsef.training import train

    def write_checkpoint(policy):
        save(policy, checkpoint, config=config, source=source, demos=demos, extra={"checkpoint": True})
        _wrote(checkpoint, " (the best parameters so far)")

    result = train(demos, config, checkpoint=write_checkpoint if checkpoint else None)
    save(
        result.policy,
        out,
        config=config,
        source=source,
        demos=demos,
        extra=result.record(),
    )
    _wrote(out)
    return result


def cmd_fit(args) -> int:
    inputs = data_inputs(args.data)
    check_output(args.out, inputs, what="--out")
    if args.checkpoint:
        check_output(args.checkpoint, [*inputs, args.out], what="--checkpoint")
    config = _fit_config(args)
    demos = _load_data(args.data, args.dt, args.columns, args.max_samples)
    source = {"spec": _spec_for_record(args.data), "dt": args.dt, "columns": args.columns}
    result = _fit_and_save(demos, config, args.out, source, checkpoint=args.checkpoint)
    print(
        f"fitted {demos.name}: {demos.n_demos} demos, n={demos.n_dim}, "
        f"{result.n_steps} steps in {result.seconds:.1f} s ({result.stop_reason}), "
        f"kept step {result.best_step}, loss {result.best_loss:.4g} -> {args.out}"
    )
    if args.no_check:
        return 0
    from sdsef.certificate import DataRegion, certify

    certificate = certify(result.policy, DataRegion.from_demos(demos), n_starts=QUICK_STARTS, n_far=QUICK_STARTS // 10)
    print(f"check ({QUICK_STARTS} starts): {certificate.verdict()}")
    if not certificate.passed:
        print(*certificate.lines(), sep="\n")
        print(f"sdsef: {args.out} was written but fails the check; see `sdsef check {args.out}`", file=sys.stderr)
        return 1
    return 0


# Starts of the check that `sdsef fit` runs at its end (`sdsef check` defaults to 10,000).
QUICK_STARTS = 1000


def cmd_check(args) -> int:
    from sdsef.certificate import DataRegion, certify
    from sdsef.io import load, read_info
    from sdsef.modelfile import atomic_write_bytes

    if args.starts < 1 or args.far < 0:
        raise SdsefError(f"--starts must be >= 1 and --far >= 0, got {args.starts} and {args.far}")
    policy = load(args.model)
    region = None if args.data else DataRegion.from_header(read_info(args.model), args.model)
    spec = None if region is not None else _data_spec(args)
    if args.json:
        check_output(args.json, [args.model, *(data_inputs(spec[0]) if spec else [])], what="--json")
    if region is None:  # a file written without its data region: read the data
        demos = _load_data(*spec)
        if demos.n_dim != policy.n_dim:
            raise SdsefError(f"{args.model}: the model has dimension {policy.n_dim} but {demos.name} has {demos.n_dim}")
        region = DataRegion.from_demos(demos)
    certificate = certify(policy, region, n_starts=args.starts, n_far=args.far)
    print(f"{args.model}: {certificate.verdict()}")
    print(*certificate.lines(), sep="\n")
    if args.json:
        doc = {"model": str(args.model), **certificate.to_json()}
        atomic_write_bytes(args.json, (json.dumps(doc, indent=2) + "\n").encode())
        _wrote(args.json)
    return 0 if certificate.passed else 1


def _spec_for_record(spec: str) -> str:
    # A relative path would break once the model is used from another folder.
    return spec if spec.startswith("lasa:") else str(Path(spec).resolve())


def _print_metrics(evaluation, name: str) -> None:
    units = evaluation.units
    print(f"{name}  (units: {units})")
    print(f"  {'demo':>4}  {'RMSE':>9}  {'avg DTWD':>9}  {'Frechet':>9}")
    for i, d in enumerate(evaluation.per_demo):
        print(f"  {i:>4}  {d['rmse']:9.3f}  {d['dtwd']:9.3f}  {d['frechet']:9.3f}")
    print(f"  {'mean':>4}  {evaluation.rmse:9.3f}  {evaluation.dtwd:9.3f}  {evaluation.frechet:9.3f}")


def cmd_evaluate(args) -> int:
    from sdsef.evaluation import evaluate
    from sdsef.io import load
    from sdsef.modelfile import atomic_write_bytes

    spec = _data_spec(args)
    if args.json:
        check_output(args.json, [args.model, *data_inputs(spec[0])], what="--json")
    policy = load(args.model)
    demos = _load_data(*spec)
    evaluation = evaluate(policy, demos)
    _print_metrics(evaluation, demos.name)
    if args.json:
        doc = {"model": str(args.model), "data": demos.name, **evaluation.to_json()}
        atomic_write_bytes(args.json, (json.dumps(doc, indent=2) + "\n").encode())
        _wrote(args.json)
    return 0


def cmd_plot(args) -> int:
    from sdsef.io import load
    from sdsef.plot import plot_policy

    spec = _data_spec(args)
    check_output(args.out, [args.model, *data_inputs(spec[0])], what="--out")
    policy = load(args.model)
    demos = _load_data(*spec)
    plot_policy(policy, demos, args.out)
    _wrote(args.out)
    print(f"wrote {args.out}")
    return 0


def cmd_demo(args) -> int:
    from sdsef.evaluation import evaluate
    from sdsef.plot import plot_policy
    from sdsef.training import FitConfig

    out = Path(args.out_dir)
    if out.exists() and not out.is_dir():
        raise SdsefError(f"--out-dir {out} is a file, not a folder")
    spec = f"lasa:{args.shape}"
    demos = _load_data(spec, None, None)
    out.mkdir(parents=True, exist_ok=True)
    model_path = check_output(out / f"{args.shape}.sdsef", what="model")
    start = time.perf_counter()
    result = _fit_and_save(
        demos, FitConfig(progress=not args.quiet), str(model_path), {"spec": spec, "dt": None, "columns": None}
    )
    print(f"fitted {spec} in {result.seconds:.1f} s ({result.n_steps} steps) -> {model_path}")
    evaluation = evaluate(result.policy, demos)
    _print_metrics(evaluation, spec)
    figure = out / f"{args.shape}.png"
    plot_policy(result.policy, demos, figure, reproductions=evaluation.reproductions)
    _wrote(figure)
    print(f"wrote {figure}  (total {time.perf_counter() - start:.1f} s)")
    return 0


BENCH_SUITES = ("lasa",)


def cmd_bench(args) -> int:
    from sdsef.bench import run_lasa_bench
    from sdsef.model.policy import ModelConfig
    from sdsef.training import FitConfig

    if args.suite not in BENCH_SUITES:
        raise SdsefError(f"unknown benchmark suite {args.suite!r}; the suites are: {', '.join(BENCH_SUITES)}")
    config = FitConfig(
        model=ModelConfig(n_layers=args.layers, n_features=args.features), steps=args.steps, seed=args.seed
    )
    doc = run_lasa_bench(
        args.shapes, args.out, config=config, workers=args.workers, n_starts=args.starts, progress=not args.quiet
    )
    summary = doc["summary"]
    print(
        f"{len(doc['shapes'])} shapes in {doc['timing']['wall_seconds']:.1f} s; "
        + ", ".join(f"{m} median {summary[m]['median']:.2f} mean {summary[m]['mean']:.2f}" for m in summary)
        + f" ({doc['units']})"
    )
    converged = len(doc["shapes"]) - len(doc["unstable"])
    print(f"stability: {converged}/{len(doc['shapes'])} shapes converged from every start")
    print(f"wrote {args.out}/results.md (and .json, .csv, boxplot.png, fields.png, shape_*.png, model_*.sdsef)")
    return 0


def cmd_export(args) -> int:
    from sdsef import runtime
    from sdsef.export_c import export_c

    outdir = Path(args.c)
    if outdir.exists() and not outdir.is_dir():
        raise SdsefError(f"--c {outdir} is a file, not a folder")
    if outdir.is_dir():  # else export_c creates it, and nothing in it can be an input
        for suffix in (".h", ".c"):
            check_output(outdir / f"{args.name}_model{suffix}", [args.model], what="--c output")
    policy = runtime.load(args.model, tables=not args.exact)
    for path in export_c(policy, args.c, name=args.name, source=Path(args.model).name):
        _wrote(path)
        print(f"wrote {path}")
    return 0


def cmd_shapes(args) -> int:
    from sdsef.data import LASA_SHAPES

    print("\n".join(f"lasa:{name}" for name in LASA_SHAPES))
    return 0


# -- parser -----------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from sdsef.model.potentials import POTENTIALS

    parser = argparse.ArgumentParser(
        prog="sdsef", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("fit", help="fit a stable policy to demonstrations")
    p.add_argument("data", metavar="DATA", help="lasa:NAME or a data file / folder")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (.sdsef)")
    _add_data_options(p)
    g = p.add_argument_group("training (defaults are the library's)")
    g.add_argument("--steps", type=int, default=_default("steps"), help="optimiser steps (default: by the data's size)")
    g.add_argument("--lr", type=float, default=_default("learning_rate"), help="peak learning rate")
    g.add_argument("--batch-size", type=int, default=_default("batch_size"), help="0 = full batch")
    g.add_argument("--loss", choices=("mse", "smooth-l1"), default=_default("loss"))
    g.add_argument("--seed", type=int, default=_default("seed"))
    g.add_argument("--restarts", type=int, default=_default("restarts"), help="fits with other seeds; the best is kept")
    g = p.add_argument_group("model")
    g.add_argument("--layers", type=int, default=_default_model("n_layers"), help="coupling layers K")
    g.add_argument("--features", type=int, default=_default_model("n_features"), help="Fourier features m")
    g.add_argument("--length-scale", type=float, default=_default_model("length_scale"))
    g.add_argument("--potential", choices=POTENTIALS, default=_default_model("potential"))
    g.add_argument(
        "--epsilon", type=float, default=_default_model("epsilon"),
        help="smoothing radius of the soft-l2 potential, normalised units",
    )  # fmt: skip
    g.add_argument("--no-speed", action="store_true", help="do not learn the speed factor")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--checkpoint",
        metavar="FILE",
        help="write the best parameters so far to FILE (atomically) every 30 s and when interrupted",
    )
    p.add_argument(
        "--no-check", action="store_true", help=f"skip the quick certificate ({QUICK_STARTS} starts) at the end"
    )
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("check", help="numerical stability certificate of a model (exit 1 if it fails)")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="only for model files that do not record their data region")
    p.add_argument("--starts", type=int, default=10_000, help="random starts in the 3x data box (default 10000)")
    p.add_argument("--far", type=int, default=1000, help="random starts in the 10x data box (default 1000)")
    p.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    _add_data_options(p)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("evaluate", help="RMSE, average DTW and Frechet distance of a model")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="default: the data the model was fitted on")
    p.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    _add_data_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("plot", help="draw the policy: streamlines, potential, demos, rollouts")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("data", metavar="DATA", nargs="?", help="default: the data the model was fitted on")
    p.add_argument("--out", required=True, metavar="FIG.png")
    _add_data_options(p)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("demo", help="fit one LASA shape, print its metrics, write its figure")
    p.add_argument("--shape", default="Angle", help="LASA shape (see `sdsef shapes`)")
    p.add_argument("--out-dir", default="sdsef-demo", help="where the model and figure go")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench", help="fit, score, stability-check and draw a benchmark suite")
    p.add_argument("suite", metavar="SUITE", help="the benchmark: lasa (all LASA shapes)")
    p.add_argument("--shapes", nargs="+", metavar="NAME", help="only these shapes (default: all)")
    p.add_argument("--out", default="runs/lasa", metavar="DIR", help="output folder (default runs/lasa)")
    p.add_argument(
        "--steps", type=int, default=_default("steps"), help="optimiser steps per fit (default: by the data's size)"
    )
    p.add_argument("--seed", type=int, default=_default("seed"))
    p.add_argument("--layers", type=int, default=_default_model("n_layers"), help="coupling layers K")
    p.add_argument("--features", type=int, default=_default_model("n_features"), help="Fourier features m")
    p.add_argument(
        "--workers", type=int, help="processes working on shapes side by side (default: 2 on a CPU, 1 on a GPU)"
    )
    p.add_argument("--starts", type=int, default=1000, help="random starts per stability check")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("export", help="write the policy as self-contained C99 source")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("--c", required=True, metavar="OUTDIR", help="folder for <name>_model.h/.c")
    p.add_argument("--name", default="sdsef", help="C prefix of the exported symbols")
    p.add_argument(
        "--exact", action="store_true", help="no Chebyshev tables: a source several times smaller, queries ~10x slower"
    )
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("shapes", help="list the LASA shapes")
    p.set_defaults(func=cmd_shapes)
    return parser


def _default(name: str):
    from sdsef.training import FitConfig

    return getattr(FitConfig(), name)


def _default_model(name: str):
    from sdsef.model.policy import ModelConfig

    return getattr(ModelConfig(), name)


def _use_compilation_cache() -> None:
    """Keep XLA's compiled programs on disk, so a second ``sdsef fit`` skips compiling.

    Compiling the training step takes ~10 s on a 2-core CPU, a third of a
    fit. The cache lives in ``$XDG_CACHE_HOME/sdsef/jax`` (default
    ``~/.cache``); set ``SDSEF_NO_CACHE=1`` to do without it.
    """
    if os.environ.get("SDSEF_NO_CACHE"):
        return
    import jax

    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    jax.config.update("jax_compilation_cache_dir", str(root / "sdsef" / "jax"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where SIGINT would be, so that both leave the same files (a checkpoint)."""


def _raise_terminated(signum, frame):
    raise Terminated()


def _interrupted_message(e: KeyboardInterrupt) -> str:
    # Files are written whole or not at all (atomic renames), so the list is the truth.
    if not _written:
        return "no file was written"
    return "written before the interruption: " + ", ".join(path + note for path, note in _written.items())


def _one_line(text: str) -> str:
    return " ".join(text.split())


def main(argv: list[str] | None = None) -> int:
    # A path that is not UTF-8 must not turn a message into a UnicodeEncodeError.
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    _written.clear()
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    try:
        if args.command != "shapes":
            _use_compilation_cache()
        return args.func(args)
    except SdsefError as e:
        print(f"sdsef: error: {_one_line(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(
            f"sdsef: {'terminated' if isinstance(e, Terminated) else 'interrupted'}; {_interrupted_message(e)}",
            file=sys.stderr,
        )
        return 143 if isinstance(e, Terminated) else 130
    except MemoryError:
        print("sdsef: error: out of memory", file=sys.stderr)
        return 2
    except Exception as e:  # a bug, not bad input: still one line and exit 2, never exit 1
        if os.environ.get("SDSEF_DEBUG"):
            raise
        print(
            f"sdsef: error: internal error ({type(e).__name__}: {_one_line(str(e))[:300]}); "
            "please report it (SDSEF_DEBUG=1 shows the traceback)",
            file=sys.stderr,
        )
        return 2
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
