"""The ``sdsef`` command line: fit, evaluate, plot and the built-in demo.

Exit status: 0 success; 1 a stability certificate failed (its report is
printed); 2 any error, printed as one line ``sdsef: error: ...`` (a bad data or
model file, a wrong option, an output that would overwrite an input, and also
an unexpected internal error, so that a crash never reads as a failed
certificate); 130 / 143 interrupted by SIGINT / SIGTERM, with a line that names
the files that were written. Every output path is checked before the work
starts, and files are written atomically.

One module per subcommand (its options and what it does, ``add_parser`` and
``run``); :mod:`sdsef.cli.app` puts them together, :mod:`sdsef.cli.common`
holds what several share.
"""

from sdsef.cli.app import main

__all__ = ["main"]
