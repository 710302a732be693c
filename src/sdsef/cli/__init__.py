"""The ``sdsef`` command line: fit, evaluate, plot and the built-in demo.

Exit status: 0 success; 1 the work was done and a result fails: a stability
certificate (``check``, ``fit``'s quick check; the report is printed), a sweep
cell (``sweep``), a start of a scenario (``sim``); 2 any error, printed as one
line ``sdsef: error: ...`` (a bad data or model file, a wrong option or an option
value out of its range, an output that would overwrite an input, and also an
unexpected internal error, so that a crash never reads as a failed check);
130 / 143 interrupted by SIGINT / SIGTERM, with a line that names the files
that were written (docs/guide/cli.md, "Exit codes", has the table). Every output path is
checked before the work starts, and files are written atomically. Python
warnings are held and printed as one line each after a run that ends with 0
or 1 (:func:`sdsef.cli.app.main`).

One module per subcommand (its options and what it does, ``add_parser`` and
``run``); :mod:`sdsef.cli.app` puts them together, :mod:`sdsef.cli.common`
holds what several share.
"""

from sdsef.cli.app import main

__all__ = ["main"]
