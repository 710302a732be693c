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
silently differs. The reader trusts nothing in the file: sizes are capped
(``MAX_*`` below) and the declared arrays must account for exactly the bytes
present before anything is allocated. This module needs numpy only, so that
:mod:`sdsef.runtime` can read models on machines without JAX.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import stat
import struct
import tempfile
from pathlib import Path

import numpy as np

from sdsef.core.errors import ModelFileError
from sdsef.core.inputs import read_regular
from sdsef.core.modelspec import MAX_LAYERS
from sdsef.core.outputs import refuse_special_output

__all__ = ["FORMAT_VERSION", "atomic_write_bytes", "json_nesting", "read_model_file", "write_model_file"]

FORMAT_VERSION = 1
_MAGIC = b"SDSEF\n"
_DIGEST = 32

# Caps on what a file may declare, checked before anything is allocated for it:
# together they bound a load by about twice the file's size.
MAX_FILE_BYTES = 1 << 30
MAX_HEADER_BYTES = 1 << 20
MAX_JSON_DEPTH = 32
# Arrays and objects in a header: a model's is about a hundred. Capped before
# json.loads builds them, since each is a Python object the collector tracks.
MAX_JSON_CONTAINERS = 1 << 16
MAX_ARRAYS = 4 * MAX_LAYERS + 8  # four per layer, four for the speed, three for the normalisation
MAX_ARRAY_NDIM = 4
MAX_ARRAY_ELEMENTS = MAX_FILE_BYTES // 8


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` is either the old file or the whole new one.

    The bytes go to a temporary file in the same folder, which is renamed over
    ``path`` only once complete: an interrupted run never leaves half a file.
    A symlink is written through (its target is replaced, the link kept), and
    a file that is replaced keeps its permission bits.
    """
    Path(os.path.realpath(path)).parent.mkdir(parents=True, exist_ok=True)
    atomic_write_files([(path, data)])


def atomic_write_files(files: list[tuple[str | os.PathLike, bytes]]) -> None:
    """:func:`atomic_write_bytes` for several files that belong together (their folders must exist).

    Every file is written to its temporary file first, and only then are they
    all renamed into place: unless a rename fails after others succeeded (rare:
    the temporary files already sit beside their targets), either every file
    is new or none is.
    """
    for path, _ in files:  # again at the write: the check before the work may be minutes old
        refuse_special_output(path)
    temps: list[tuple[str, Path]] = []
    try:
        for path, data in files:
            target = Path(os.path.realpath(path))
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
            temps.append((tmp, target))
            with os.fdopen(fd, "wb") as f:
                os.fchmod(f.fileno(), _mode_for(target))
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        while temps:
            tmp, target = temps[0]
            os.replace(tmp, target)
            temps.pop(0)
    finally:
        for tmp, _ in temps:
            Path(tmp).unlink(missing_ok=True)


def _mode_for(target: Path) -> int:
    """The permission bits of the file being replaced, else those a plain open() would give."""
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_model_file(path: str | os.PathLike, header: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write a model file atomically (see the module docstring for the layout)."""
    header = dict(header)
    header["format_version"] = FORMAT_VERSION
    header["arrays"] = [{"name": k, "shape": list(np.shape(a))} for k, a in arrays.items()]
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    body = b"".join(np.ascontiguousarray(a, dtype="<f8").tobytes() for a in arrays.values())
    content = _MAGIC + struct.pack("<Q", len(head)) + head + body
    atomic_write_bytes(path, content + hashlib.sha256(content).digest())


def _reject_constant(name: str):
    raise ValueError(f"{name} is not a number a model file may hold")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text} is out of the float range")
    return value


# json_nesting scans in chunks of this many bytes, so that its temporaries stay small.
_SCAN_CHUNK = 1 << 16


def _delimiters(chunk: np.ndarray, carried: int) -> tuple[np.ndarray, int]:
    """Indices of the quotes in ``chunk`` that delimit strings, and the length of the backslash run ending it.

    A quote is a delimiter unless an odd run of backslashes precedes it;
    ``carried`` is the run that ended the bytes before ``chunk``.
    """
    edges = np.diff((chunk == ord("\\")).view(np.int8), prepend=np.int8(0), append=np.int8(0))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    lengths = ends - starts
    if starts.size and starts[0] == 0:
        lengths[0] += carried
    run_before = np.zeros(chunk.size + 1, dtype=np.int64)  # the backslash run that ends just before each byte
    run_before[0] = carried
    run_before[ends] = lengths
    quotes = np.flatnonzero(chunk == ord('"'))
    trailing = int(lengths[-1]) if ends.size and ends[-1] == chunk.size else 0
    return quotes[run_before[quotes] % 2 == 0], trailing


def json_nesting(text: bytes) -> tuple[int, int]:
    """``(depth, containers)`` of the JSON ``text``: the deepest nesting of ``[`` / ``{``, and how many
    arrays and objects it opens, brackets inside strings not counted.

    Linear by construction: one pass over fixed-size chunks, each scanned by a
    few vectorised operations (never a regex that could rescan from every
    quote), carrying from chunk to chunk whether a string is open, the depth,
    and the backslash run at the end. Quotes not escaped by an odd run of
    backslashes delimit strings, and brackets between an opening and a closing
    one are masked before the running count. Exact for valid JSON (where
    backslashes occur only inside strings), and never below the depth
    :func:`json.loads` reaches before it finds an error in invalid JSON.
    Raises ValueError (one line, naming the byte) for an unterminated string.
    """
    codes = np.frombuffer(text, dtype=np.uint8)
    depth = deepest = inside = carried = containers = 0
    opened = -1  # where the last delimiter stands: an unterminated string's start
    for start in range(0, codes.size, _SCAN_CHUNK):
        chunk = codes[start : start + _SCAN_CHUNK]
        delimiters, carried = _delimiters(chunk, carried)
        flips = np.zeros(chunk.size, dtype=np.uint8)
        flips[delimiters] = 1
        in_string = (np.bitwise_xor.accumulate(flips) ^ inside).astype(bool)
        steps = (chunk == ord("[")).view(np.int8) + (chunk == ord("{")).view(np.int8)
        steps[in_string] = 0
        containers += int(np.count_nonzero(steps))
        steps -= (chunk == ord("]")).view(np.int8) + (chunk == ord("}")).view(np.int8)
        steps[in_string] = 0
        levels = np.cumsum(steps, dtype=np.int64) + depth
        deepest, depth = max(deepest, int(levels.max())), int(levels[-1])
        inside = int(in_string[-1])
        if delimiters.size:
            opened = start + int(delimiters[-1])
    if inside:
        raise ValueError(f"unterminated string starting at byte {opened}")
    return deepest, containers


def _parse_header(text: bytes, where: Path) -> dict:
    """The JSON header; every number finite, nesting at most MAX_JSON_DEPTH deep, at most MAX_JSON_CONTAINERS
    arrays and objects."""
    try:
        depth, containers = json_nesting(text)
    except ValueError as e:
        raise ModelFileError(f"{where}: malformed model header ({e})") from None
    if depth > MAX_JSON_DEPTH:
        raise ModelFileError(f"{where}: model header nests deeper than {MAX_JSON_DEPTH} levels")
    if containers > MAX_JSON_CONTAINERS:
        raise ModelFileError(
            f"{where}: model header holds {containers} JSON arrays and objects, more than {MAX_JSON_CONTAINERS}"
        )
    try:
        header = json.loads(text.decode("utf-8"), parse_constant=_reject_constant, parse_float=_finite_float)
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        raise ModelFileError(f"{where}: malformed model header ({_first_line(e)})") from None
    if not isinstance(header, dict):
        raise ModelFileError(f"{where}: malformed model header (not a JSON object)")
    return header


def _first_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= 120 else text[:117] + "..."


def _manifest(header: dict, where: Path) -> list[tuple[str, tuple[int, ...]]]:
    """The ``arrays`` list as ``(name, shape)``, checked before anything is allocated."""
    version = header.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ModelFileError(f"{where}: malformed model header (format_version {version!r})")
    if version > FORMAT_VERSION:
        raise ModelFileError(
            f"{where}: model file format version {version} is newer than this sdsef "
            f"reads ({FORMAT_VERSION}); upgrade sdsef"
        )
    entries = header.get("arrays")
    if not isinstance(entries, list) or len(entries) > MAX_ARRAYS:
        raise ModelFileError(f"{where}: malformed model header ('arrays' must be a list of at most {MAX_ARRAYS})")
    manifest, seen = [], set()
    for entry in entries:
        name = entry.get("name") if isinstance(entry, dict) else None
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not isinstance(name, str) or not isinstance(shape, list) or len(shape) > MAX_ARRAY_NDIM:
            raise ModelFileError(f"{where}: malformed model header (array entry {str(entry)[:60]})")
        if name in seen:
            raise ModelFileError(f"{where}: malformed model header (array {name[:60]!r} listed twice)")
        seen.add(name)
        for d in shape:
            if isinstance(d, bool) or not isinstance(d, int) or not 0 <= d <= MAX_ARRAY_ELEMENTS:
                raise ModelFileError(f"{where}: array {name[:60]!r} has an invalid shape {str(shape)[:60]}")
        # An empty side counted as 1: an array of no bytes may not declare counts
        # (rows, features) that whoever iterates over its other sides would loop through.
        extent = math.prod(max(d, 1) for d in shape)
        if extent > MAX_ARRAY_ELEMENTS:
            raise ModelFileError(
                f"{where}: array {name[:60]!r} declares the shape {str(shape)[:60]}, {extent} elements with its "
                f"empty sides counted as 1, more than a model file may hold ({MAX_ARRAY_ELEMENTS})"
            )
        manifest.append((name, tuple(shape)))
    return manifest


def read_model_file(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """``(header, arrays)`` of a model file; ModelFileError names any problem.

    Only the container is checked here (size caps, checksum, header syntax, the
    declared array sizes against the bytes present, before any allocation);
    :func:`sdsef.core.modelspec.model_spec` checks what the content means.
    """
    path = Path(path)
    if os.path.isdir(path):
        raise ModelFileError(f"{path}: is a folder, not a model file")
    raw = read_regular(path, MAX_FILE_BYTES, error=ModelFileError, what="model file")
    if not raw.startswith(_MAGIC):
        raise ModelFileError(f"{path}: not an sdsef model file (no SDSEF header)")
    if len(raw) < len(_MAGIC) + 8 + _DIGEST or len(raw) > MAX_FILE_BYTES:
        raise ModelFileError(f"{path}: truncated model file ({len(raw)} bytes)")
    content, digest = memoryview(raw)[:-_DIGEST], raw[-_DIGEST:]
    if hashlib.sha256(content).digest() != digest:
        raise ModelFileError(f"{path}: corrupted or truncated model file (checksum mismatch)")

    (head_len,) = struct.unpack_from("<Q", content, len(_MAGIC))
    start = len(_MAGIC) + 8
    if head_len > min(MAX_HEADER_BYTES, len(content) - start):
        raise ModelFileError(f"{path}: malformed model header (length {head_len})")
    header = _parse_header(bytes(content[start : start + head_len]), path)
    manifest = _manifest(header, path)

    offset = start + head_len
    counts = [math.prod(shape) for _, shape in manifest]
    if 8 * sum(counts) != len(content) - offset:
        raise ModelFileError(
            f"{path}: the header declares {8 * sum(counts)} bytes of arrays, the file holds {len(content) - offset}"
        )
    arrays: dict[str, np.ndarray] = {}
    for (name, shape), count in zip(manifest, counts):
        arrays[name] = np.frombuffer(content, "<f8", count, offset).reshape(shape).copy()
        offset += 8 * count
    return header, arrays
