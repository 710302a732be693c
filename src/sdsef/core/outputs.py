"""Where the command line may write: checked before any work, never onto an input.

A fit takes seconds to minutes; finding out afterwards that ``--out`` names a
folder, an unwritable place or the training data itself would waste it, or
worse, destroy the user's recording. :func:`check_output` is called for every
output path before the work starts.

Outputs are regular files only. Files are written by renaming a complete
temporary file over the target, and a rename over ``/dev/null``, a FIFO or a
terminal would replace the device node itself (as root) or fail late;
``/dev/stdout`` and ``/proc/self/fd/N`` name whatever the descriptor is open
on, which a rename would never reach. :func:`refuse_special_output` refuses
them all, at the check and again just before the write.
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from sdsef.core.errors import SdsefError

__all__ = ["check_output", "data_inputs", "refuse_special_output"]

# Paths that name a process's descriptors, not a file a rename could replace.
_DESCRIPTOR_PATH = re.compile(r"^(/proc/[^/]+/fd/|/dev/fd/|/dev/std(in|out|err)$)")


def refuse_special_output(path: str | os.PathLike, what: str = "output") -> None:
    """SdsefError unless ``path`` is absent or a regular file (through symlinks), and names no file descriptor."""
    text = os.path.abspath(path)
    real = os.path.realpath(path)
    if any(_DESCRIPTOR_PATH.match(p) for p in (text, real)):
        raise SdsefError(f"{what} {path} names a file descriptor, not a file; sdsef writes regular files only")
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as e:
        raise SdsefError(f"cannot write {what} {path} ({e.strerror})") from None
    if stat.S_ISDIR(mode):
        raise SdsefError(f"{what} {path} is a folder; name a file")
    if not stat.S_ISREG(mode):
        raise SdsefError(
            f"{what} {path} exists and is not a regular file (a device, FIFO or socket); sdsef never replaces one"
        )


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

    Raises :class:`~sdsef.core.errors.SdsefError` if ``path`` is a folder or any other
    existing non-regular file (:func:`refuse_special_output`), its folder
    does not exist or cannot be written, or it is (a link to) one of ``inputs``.
    """
    path = Path(path)
    refuse_special_output(path, what)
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
