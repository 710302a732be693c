"""Where sdsef reads from: regular files only, refused in one line before anything blocks.

A FIFO, a character device (``/dev/zero``, a terminal) or a socket handed to a
reader in place of a file would block the command forever or feed it without
end; ``read()`` of a FIFO with no writer never returns. Every reader therefore
opens its input through :func:`open_regular`:

1. ``stat`` (following symlinks) refuses anything that is not a regular file
   before it is opened;
2. the file is then opened with ``O_NONBLOCK`` (an open of a FIFO that was
   swapped in after the ``stat`` returns at once instead of waiting for a
   writer) and ``O_NOCTTY``, and ``fstat`` of the open descriptor is checked
   again, so what is read is what was checked;
3. the descriptor is switched back to blocking reads (a regular file never
   blocks; the flag only mattered for the open).

:func:`read_regular` reads a whole file whose size is capped before any byte is
allocated. This module needs the standard library only (the numpy runtime
reads model files through it).
"""

from __future__ import annotations

import fcntl
import os
import stat
from pathlib import Path
from typing import BinaryIO

from sdsef.core.errors import SdsefError

__all__ = ["open_regular", "read_regular", "regular_size"]


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _refusal(path: Path, mode: int, what: str) -> str:
    kind = _kind(mode)
    if kind == "not a regular file":
        return f"{path}: {what} is not a regular file"
    return f"{path}: {what} is {kind}, not a regular file"


def regular_size(path: str | os.PathLike, *, error: type[SdsefError] = SdsefError, what: str = "input") -> int:
    """The size in bytes of the regular file ``path``; ``error`` (one line) for anything else."""
    path = Path(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except OSError as e:
        raise error(f"{path}: cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        raise error(_refusal(path, info.st_mode, what))
    return info.st_size


def open_regular(path: str | os.PathLike, *, error: type[SdsefError] = SdsefError, what: str = "input") -> BinaryIO:
    """``path`` opened for binary reading, after checking (before and after opening) that it is a regular file."""
    path = Path(path)
    regular_size(path, error=error, what=what)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise error(f"{path}: cannot be read ({e.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise error(_refusal(path, info.st_mode, what))
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        return open(fd, "rb", closefd=True)
    except BaseException:
        os.close(fd)
        raise


def read_regular(
    path: str | os.PathLike, limit: int, *, error: type[SdsefError] = SdsefError, what: str = "input"
) -> bytes:
    """The bytes of the regular file ``path``, refused (``error``) if it holds more than ``limit``.

    The size is checked on the open descriptor before reading, and one byte
    more than it is read, so a file that grows meanwhile is noticed and cannot
    make the read unbounded. (Not ``read(limit + 1)``: a buffered read
    allocates its argument up front, a 1 GiB buffer for a 200-byte file.)
    """
    path = Path(path)
    with open_regular(path, error=error, what=what) as f:
        size = os.fstat(f.fileno()).st_size
        if size > limit:
            raise error(f"{path}: {size} bytes, more than the {limit} bytes this {what} may hold")
        try:
            data = f.read(size + 1)
        except OSError as e:
            raise error(f"{path}: cannot be read ({e.strerror})") from None
    if len(data) > size:
        raise error(f"{path}: more than the {limit} bytes this {what} may hold (it grew while read)")
    return data
