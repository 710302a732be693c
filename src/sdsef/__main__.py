"""``python -m sdsef …``: the same command line as the ``sdsef`` console script.

For environments where the script is not on PATH (a venv that is not activated,
a job scheduler that calls the interpreter directly).
"""

import sys

from sdsef.cli import main

sys.exit(main())
