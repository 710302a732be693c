"""The ``.sdsef`` model file: a JSON header and float64 arrays, checksummed.

Layout (all integers little-endian)::

    b"SDSEF\\n"                 6 bytes, magic
    header length H            8 bytes, uint64
    header                     H bytes, UTF-8 JSON
    arrays                     the arrays listed in the header, in order, '<f8', C order
    SHA-256                    32 bytes, of everything above

The header holds ``format_version``, the model's structure and metadata, and
``arrays``: a list of ``{"name", "shape"}``. The trailing checksum makes a
truncated or bit-flipped file an error at load time instead of a policy that
silently differs. This module needs numpy only, so that :mod:`sdsef.runtime`
can read models on machines without JAX.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from sdsef.errors import ModelFileError

__all__ = ["FORMAT_VERSION", "read_model_file", "write_model_file", "atomic_write_bytes"]

FORMAT_VERSION = 1
_MAGIC = b"SDSEF\n"
_DIGEST = 32


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` is either the old file or the whole new one.

    The bytes go to a temporary file in the same folder, which is renamed over
    ``path`` only once complete: an interrupted run never leaves half a file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file owner-only; give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_model_file(path: str | os.PathLike, header: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write a model file atomically (see the module docstring for the layout)."""
    header = dict(header)
    header["format_version"] = FORMAT_VERSION
    header["arrays"] = [{"name": k, "shape": list(np.shape(a))} for k, a in arrays.items()]
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    body = b"".join(np.ascontiguousarray(a, dtype="<f8").tobytes() for a in arrays.values())
    content = _MAGIC + struct.pack("<Q", len(head)) + head + body
    atomic_write_bytes(path, content + hashlib.sha256(content).digest())


def read_model_file(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """``(header, arrays)`` of a model file; ModelFileError names any problem."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such model file") from None
    except IsADirectoryError:
        raise ModelFileError(f"{path}: is a folder, not a model file") from None
    except OSError as e:
        raise ModelFileError(f"{path}: cannot be read ({e.strerror})") from None
    if not raw.startswith(_MAGIC):
        raise ModelFileError(f"{path}: not an sdsef model file (no SDSEF header)")
    if len(raw) < len(_MAGIC) + 8 + _DIGEST:
        raise ModelFileError(f"{path}: truncated model file ({len(raw)} bytes)")
    content, digest = raw[:-_DIGEST], raw[-_DIGEST:]
    if hashlib.sha256(content).digest() != digest:
        raise ModelFileError(f"{path}: corrupted or truncated model file (checksum mismatch)")

    (head_len,) = struct.unpack_from("<Q", content, len(_MAGIC))
    start = len(_MAGIC) + 8
    try:
        header = json.loads(content[start : start + head_len].decode("utf-8"))
        version = int(header["format_version"])
        manifest = [(str(a["name"]), tuple(int(d) for d in a["shape"])) for a in header["arrays"]]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise ModelFileError(f"{path}: malformed model header") from None
    if version > FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: model file format version {version} is newer than this sdsef "
            f"reads ({FORMAT_VERSION}); upgrade sdsef"
        )

    arrays: dict[str, np.ndarray] = {}
    offset = start + head_len
    for name, shape in manifest:
        count = int(np.prod(shape, dtype=np.int64))
        end = offset + 8 * count
        if end > len(content):
            raise ModelFileError(f"{path}: array {name!r} runs past the end of the file")
        arrays[name] = np.frombuffer(content, "<f8", count, offset).reshape(shape).copy()
        offset = end
    if offset != len(content):
        raise ModelFileError(f"{path}: {len(content) - offset} unexpected bytes after the arrays")
    return header, arrays
