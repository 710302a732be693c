"""The ``sdsef`` program: the parser of every subcommand, and how a run ends (exit status, signals, errors)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import signal
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

from sdsef.cli import bench, check, demo, evaluate, export, fit, plot, shapes, sim, sweep
from sdsef.cli.common import written
from sdsef.core.errors import SdsefError, warning_line

__all__ = ["DESCRIPTION", "MAX_WARNINGS", "Terminated", "UsageError", "build_parser", "main", "use_compilation_cache"]

DESCRIPTION = """\
Learn globally stable motion policies from a few demonstrations
(Euclideanizing Flows, Rana et al., L4DC 2020).

  sdsef demo                                  fit a LASA shape, print metrics, draw it
  sdsef fit lasa:Angle --out angle.sdsef      fit a policy to data
  sdsef evaluate angle.sdsef                  RMSE / DTW / Frechet on its data
  sdsef check angle.sdsef                     stability certificate (exit 1 if it fails)
  sdsef plot angle.sdsef --out angle.png      streamlines over the potential
  sdsef export angle.sdsef --c out/           C99 source for a controller
  sdsef sim reach.sdsef --scenario push       drive a simulated Franka Panda
  sdsef shapes                                list the LASA shapes
  sdsef bench lasa --out runs/lasa            fit and score all 30 LASA shapes
  sdsef sweep grid.toml --out runs/grid       data sets x seeds x settings, resumable (--cluster)

DATA is lasa:NAME or a file: .npy [demos, T, n] (needs --dt), .npz with
`positions` [demos, T, n] or positions_0, positions_1, ... (and optional `time`
or time_0, ...), a .csv file or a folder of .csv files. Files are never
unpickled; sizes are capped (docs/guide/security.md).
"""

# The subcommands, in the order `sdsef --help` lists them.
COMMANDS = (fit, check, evaluate, plot, demo, bench, sweep, export, sim, shapes)

#: The most distinct Python warnings a command reports (one line each) at its end.
MAX_WARNINGS = 10


class UsageError(SdsefError):
    """A command line the parser refuses (an unknown option, a missing argument, a value out of range)."""


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one line (``sdsef: error: ...``, exit 2) like every other error.

    argparse's own prints the usage (several lines) and exits; the subcommands' parsers are
    made by this class too (``add_subparsers`` uses the parent's class).
    """

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message} (`{self.prog} --help` lists the options)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sdsef", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def use_compilation_cache() -> None:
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
    if not written:
        return "no file was written"
    return "written before the interruption: " + ", ".join(path + note for path, note in written.items())


def _one_line(text: str) -> str:
    return " ".join(text.split())


@contextlib.contextmanager
def _warnings_held(held: list[str]) -> Iterator[None]:
    """Python warnings (numpy's RuntimeWarnings, say) collected as one line each in ``held``, not printed.

    Python prints a warning as ``file:line: Category: message`` and the source line: two lines
    beside a command's own, and before its one-line error. Held, each distinct warning becomes
    one line ``sdsef: warning: ...`` once the command has run (:func:`main`), and none where it
    ends in an error, whose line is the message. ``SDSEF_DEBUG=1`` leaves warnings as Python shows them.
    """
    if os.environ.get("SDSEF_DEBUG"):
        yield
        return

    seen: set[tuple[str, str]] = set()

    def hold(message, category, filename, lineno, file=None, line=None):
        key = (category.__name__, _one_line(str(message))[:300])
        if key not in seen and len(held) < MAX_WARNINGS:  # the same message from elsewhere: no new line
            seen.add(key)
            held.append(warning_line(message, category, filename, lineno))

    with warnings.catch_warnings():
        warnings.showwarning = hold
        yield


def main(argv: list[str] | None = None) -> int:
    # A path that is not UTF-8 must not turn a message into a UnicodeEncodeError.
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as e:
        print(f"sdsef: error: {_one_line(str(e))}", file=sys.stderr)
        return 2
    if args.command is None:
        parser.print_help()
        return 2
    held: list[str] = []
    with _warnings_held(held):
        code = _run(args)
    if code in (0, 1):  # an error's, or an interruption's, one line is the whole message
        for text in held:
            print(f"sdsef: warning: {text}", file=sys.stderr)
    return code


def _run(args: argparse.Namespace) -> int:
    """``args.func(args)``; every error one line on stderr and its exit status (module docstring of sdsef.cli)."""
    written.clear()
    previous = signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: leave SIGTERM alone
        previous = None
    # The library logs what a user should know (a fit that diverged and was
    # rewound, ...); the command shows it on stderr like its own messages.
    log = logging.StreamHandler(sys.stderr)
    log.setFormatter(logging.Formatter("sdsef: %(message)s"))
    logging.getLogger("sdsef").addHandler(log)
    try:
        if args.command != "shapes":
            use_compilation_cache()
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
        logging.getLogger("sdsef").removeHandler(log)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
