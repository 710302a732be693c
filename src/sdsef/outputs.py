"""Where the command line may write: checked before any work, never onto an input.

A fit takes seconds to minutes; finding out afterwards that ``--out`` names a
folder, an unwritable place or the training data itself would waste it, or
worse, destroy the user's recording. :func:`check_output` is called for every
output path before the work starts.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

from sdsef.errors import SdsefError

__all__ = ["check_output", "data_inputs"]


def _same_file(a: Path, b: Path) -> bool:
    # Resolved paths catch symlinks; inodes catch hard links and bind mounts.
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_output(path: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (), *, what: str = "output") -> Path:
    """``path`` as a Path, after checking that it can be written and is none of ``inputs``.

    Raises :class:`~sdsef.errors.SdsefError` if ``path`` is a folder, its folder
    does not exist or cannot be written, or it is (a link to) one of ``inputs``.
    """
    path = Path(path)
    if path.is_dir():
        raise SdsefError(f"{what} {path} is a folder; name a file")
    for source in inputs:
        if _same_file(path, Path(source)):
            raise SdsefError(f"{what} {path} is the input {source}; sdsef never overwrites its inputs")
    parent = Path(os.path.realpath(path)).parent
    if not parent.is_dir():
        raise SdsefError(f"output folder {parent} does not exist")
    try:
        # Permission bits do not tell (root, read-only mounts): try it.
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as e:
        raise SdsefError(f"cannot write {what} {path}: no file can be created in {parent} ({e.strerror})") from None
    return path


def data_inputs(spec: str) -> list[Path]:
    """The files a data spec reads (a folder of CSVs: each of them; ``lasa:NAME``: none)."""
    if spec.startswith("lasa:"):
        return []
    path = Path(spec)
    if path.is_dir():
        return [p for p in path.iterdir() if p.is_file()]
    return [path]
