"""Reading ``.npy`` arrays and ``.npz`` archives as numbers only: never unpickled, within a byte budget.

``numpy.load`` hands object arrays to the unpickler once pickles are allowed
(code from the file then runs) and allocates whatever shape a header declares.
Here every array's header is read first, by itself and capped in length, and
parsed by :func:`npy_header` (linear time, nesting capped; never
``ast.literal_eval``); an object dtype is refused before a byte of its data is
read, the declared size is checked against the bytes present and against a
budget per file (:data:`MAX_ARRAY_BYTES` as float64), and so is the shape of an
array of no bytes, its empty sides counted as 1 (``(10**12, 0, 3)`` declares
counts a loop would run through); at most eight dimensions. Only then is the
data read, as raw bytes into a numeric array. Files are opened through
:func:`sdsef.core.inputs.open_regular` (regular files only, checked again on the open
descriptor). An archive holds at most :data:`MAX_NPZ_MEMBERS` members; they are
opened one by one, only those asked for, and only stored or deflated ones whose
declared size agrees with their content (zipfile bounds no other method's output).

Every problem raises a one-line :class:`~sdsef.core.errors.DataError`.
"""

from __future__ import annotations

import math
import os
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np

from sdsef.core.errors import DataError
from sdsef.core.inputs import open_regular

__all__ = ["MAX_ARRAY_BYTES", "MAX_NPZ_MEMBERS", "ArrayBudget", "NpzArchive", "npy_header", "one_line", "read_npy"]

#: Most bytes the arrays read from one ``.npy`` / ``.npz`` file may take as
#: float64 (checked on each array's header, before its data is read); also the
#: most the resampled demonstrations of one data set may take.
MAX_ARRAY_BYTES = 1 << 30

_NPY_MAGIC = b"\x93NUMPY"
# numpy's own limit on a .npy header (numpy.lib.format reads no longer ones by default).
_MAX_HEADER_BYTES = 10_000
# Bytes a .npz member may hold beyond its .npy header and array data.
_MEMBER_SLACK = 4096
# Array data is read in chunks of this many bytes.
_READ_CHUNK = 1 << 20
#: Most members a ``.npz`` may hold, checked on zipfile's listing before anything loops over it.
MAX_NPZ_MEMBERS = 1 << 16
# Most dimensions a .npy array may declare (demonstrations need 3), and most
# levels its header's literal may nest (a structured descr in the dict: 5).
_MAX_NDIM = 8
_MAX_LITERAL_DEPTH = 8
# Most tuples, lists and dicts a header may hold (numpy writes 2: the dict and the shape). Without a
# cap, the garbage collector's scans of many small containers made parsing superlinear (2.4 s for
# 10^6 bytes of nested lists against 95 ms for 10^5), beyond the 10,000-byte file cap or not.
_MAX_LITERAL_CONTAINERS = 256
# One token of a .npy header, a Python literal. Possessive quantifiers: a match
# never backtracks, so each token costs its own length and parsing is linear.
_TOKEN = re.compile(
    r"[ \t\r\n]*+(?:"
    r"(?P<string>'(?:[^'\\\n]|\\[^\n])*+'|\"(?:[^\"\\\n]|\\[^\n])*+\")"
    r"|(?P<int>-?[0-9]++)|(?P<name>[A-Za-z_][A-Za-z0-9_]*+)|(?P<punct>[()\[\]{},:])|(?P<end>\Z))"
)
_SPACE = re.compile(r"[ \t\r\n]*+")
_EXPECTED_KEYS = {"descr", "fortran_order", "shape"}


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (its type's name if it has none)."""
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def _read_exact(f, n: int) -> bytes:
    """Up to ``n`` bytes of ``f``, fewer only at its end."""
    parts, left = [], n
    while left > 0:
        chunk = f.read(left)
        if not chunk:
            break
        parts.append(chunk)
        left -= len(chunk)
    return b"".join(parts)


def _read_npy_header(f) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """``(shape, fortran_order, dtype, header length)`` of the .npy stream ``f``.

    Reads the header only, and no more of it than :data:`_MAX_HEADER_BYTES`
    (numpy's own reader would first read whatever length the file declares).
    Raises ValueError for a malformed header.
    """
    prefix = _read_exact(f, len(_NPY_MAGIC) + 2)
    if len(prefix) < len(_NPY_MAGIC) + 2 or not prefix.startswith(_NPY_MAGIC):
        raise ValueError("no .npy header")
    version = (prefix[-2], prefix[-1])
    if version == (1, 0):
        size_len = 2
    elif version == (2, 0):
        size_len = 4
    else:
        raise ValueError(f".npy format version {version[0]}.{version[1]} is not supported")
    size = _read_exact(f, size_len)
    header_len = int.from_bytes(size, "little")
    if len(size) < size_len:
        raise ValueError("truncated .npy header")
    if header_len > _MAX_HEADER_BYTES:
        raise ValueError(f".npy header of {header_len} bytes, more than {_MAX_HEADER_BYTES}")
    text = _read_exact(f, header_len)
    if len(text) < header_len:
        raise ValueError("truncated .npy header")
    shape, fortran_order, dtype = npy_header(text.decode("latin1"))
    return shape, fortran_order, dtype, len(prefix) + len(size) + header_len


class _Literal:
    """A recursive-descent reader of the Python literals a .npy header is written in.

    Strings, integers, True / False / None, tuples, lists and dicts with string
    keys, nested at most :data:`_MAX_LITERAL_DEPTH` levels, at most
    :data:`_MAX_LITERAL_CONTAINERS` containers in all; each token is read
    once (linear in the text), and ValueError (one line, naming the offset)
    stops at the first thing that is not such a literal.
    """

    def __init__(self, text: str) -> None:
        self.text, self.pos = text, 0
        self.kind, self.token = "", ""
        self.containers = 0
        self.advance()

    def advance(self) -> None:
        m = _TOKEN.match(self.text, self.pos)
        if m is None:
            at = _SPACE.match(self.text, self.pos).end()  # type: ignore[union-attr]  # matches everywhere
            what = "an unterminated string" if self.text[at] in "'\"" else f"{self.text[at]!r}"
            raise ValueError(f"{what} at offset {at} of the header")
        self.pos = m.end()
        self.kind = m.lastgroup or ""
        self.token = m.group(self.kind)

    def fail(self, expected: str) -> ValueError:
        shown = "the end" if self.kind == "end" else repr(self.token[:20])
        return ValueError(f"expected {expected}, found {shown} before offset {self.pos} of the header")

    def value(self, depth: int) -> object:
        kind, token = self.kind, self.token
        if kind == "string":
            self.advance()
            return _unquote(token)
        if kind == "int":
            self.advance()
            if len(token) > 40:
                raise ValueError(f"an integer of {len(token)} digits in the header")
            return int(token)
        if kind == "name" and token in ("True", "False", "None"):
            self.advance()
            return {"True": True, "False": False, "None": None}[token]
        if kind == "punct" and token in "([{":
            if depth >= _MAX_LITERAL_DEPTH:
                raise ValueError(f"the header nests deeper than {_MAX_LITERAL_DEPTH} levels")
            self.containers += 1
            if self.containers > _MAX_LITERAL_CONTAINERS:
                raise ValueError(f"the header holds more than {_MAX_LITERAL_CONTAINERS} tuples, lists and dicts")
            self.advance()
            return self.container(token, depth + 1)
        raise self.fail("a value")

    def container(self, opening: str, depth: int) -> object:
        closing = {"(": ")", "[": "]", "{": "}"}[opening]
        items: list = []
        keys: set[str] = set()
        comma = False
        while not (self.kind == "punct" and self.token == closing):
            item = self.value(depth)
            if opening == "{":
                if not isinstance(item, str) or item in keys:
                    raise ValueError(f"dict key {str(item)[:20]!r} is not a string or is given twice")
                keys.add(item)
                if not (self.kind == "punct" and self.token == ":"):
                    raise self.fail("':'")
                self.advance()
                item = (item, self.value(depth))
            items.append(item)
            if self.kind == "punct" and self.token == ",":
                comma = True
                self.advance()
            elif not (self.kind == "punct" and self.token == closing):
                raise self.fail(f"',' or {closing!r}")
        self.advance()
        if opening == "{":
            return dict(items)
        if opening == "[":
            return items
        return items[0] if len(items) == 1 and not comma else tuple(items)


def _unquote(token: str) -> str:
    body = token[1:-1]
    if "\\" not in body:
        return body
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an unknown escape is kept as written, as Python does
        return body.encode("latin1", "backslashreplace").decode("unicode_escape")


def npy_header(text: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """``(shape, fortran_order, dtype)`` of a .npy header's dict literal; ValueError (one line) if malformed.

    Parsed by :class:`_Literal` (linear time, nesting capped), never by
    ``ast.literal_eval``; then checked as numpy checks it: exactly the keys
    ``descr``, ``fortran_order``, ``shape``, a tuple of ints, a bool, and a
    descr that :func:`numpy.lib.format.descr_to_dtype` accepts.
    """
    reader = _Literal(text)
    header = reader.value(0)
    if reader.kind != "end":
        raise reader.fail("the end of the header")
    if not isinstance(header, dict) or header.keys() != _EXPECTED_KEYS:
        shown = sorted(header) if isinstance(header, dict) else type(header).__name__
        raise ValueError(f"the header is not a dict of descr, fortran_order and shape ({str(shown)[:60]})")
    shape, fortran_order = header["shape"], header["fortran_order"]
    if not isinstance(shape, tuple) or not all(type(d) is int for d in shape):
        raise ValueError(f"shape is not a tuple of integers: {str(shape)[:60]}")
    if not isinstance(fortran_order, bool):
        raise ValueError(f"fortran_order is not True or False: {str(fortran_order)[:20]}")
    try:
        dtype = np.lib.format.descr_to_dtype(header["descr"])
    except Exception as exc:  # whatever numpy makes of a bad descr
        raise ValueError(f"descr is not a valid dtype descriptor ({one_line(exc)[:80]})") from None
    return shape, fortran_order, dtype


class ArrayBudget:
    """The bytes (as float64) that the arrays read from one file may still take."""

    def __init__(self) -> None:
        self.used = 0

    def take(self, need: int, shape: tuple[int, ...], where: str) -> None:
        limit = MAX_ARRAY_BYTES
        if need > limit:
            raise DataError(
                f"{where}: an array of shape {shape} needs {need} bytes as float64, "
                f"more than the limit of {limit} bytes (MAX_ARRAY_BYTES)"
            )
        if self.used + need > limit:
            raise DataError(
                f"{where}: with the arrays read before it the file needs {self.used + need} bytes "
                f"as float64, more than the limit of {limit} bytes (MAX_ARRAY_BYTES)"
            )
        self.used += need


def read_npy(path: Path, pickle_hint: str) -> np.ndarray:
    """The numeric array of the ``.npy`` file ``path`` (``pickle_hint`` ends the message for an object array)."""
    invalid = f"{path.name} is not a valid .npy file"
    with open_regular(path, error=DataError, what=".npy file") as f:
        if f.read(len(_NPY_MAGIC)) != _NPY_MAGIC:
            raise DataError(invalid)
        f.seek(0)
        return _read_array(
            f,
            total=os.fstat(f.fileno()).st_size,
            where=path.name,
            invalid=lambda detail: f"{invalid} ({detail})",
            budget=ArrayBudget(),
            pickle_hint=pickle_hint,
            member=False,
        )


def _read_array(
    f,
    total: int,
    where: str,
    invalid,
    budget: ArrayBudget,
    pickle_hint: str,
    member: bool,
) -> np.ndarray:
    """The numeric array in the .npy stream ``f`` of ``total`` bytes.

    The header is checked (dtype, shape, size against ``total`` and the
    budget) before any data is read; the data is read as bytes into a numeric
    array, so nothing is ever unpickled. ``where`` prefixes content problems,
    ``invalid(detail)`` makes the message for a malformed stream. A ``member``
    of a zip must end (give or take :data:`_MEMBER_SLACK`) where its array does,
    and is read to its end so that zipfile checks its CRC.
    """
    try:
        shape, fortran_order, dtype, header_len = _read_npy_header(f)
    except Exception as exc:  # any malformed header
        raise DataError(invalid(one_line(exc))) from None
    if dtype.hasobject:
        raise DataError(f"{where} is a pickled object array; sdsef never unpickles (it can run code). {pickle_hint}")
    if dtype.kind not in "iuf" or dtype.fields is not None or dtype.subdtype is not None:
        raise DataError(f"{where} holds {dtype} values, not real numbers")
    if any(d < 0 for d in shape):
        raise DataError(invalid(f"its header declares the shape {shape}"))
    if len(shape) > _MAX_NDIM:
        raise DataError(invalid(f"its header declares {len(shape)} dimensions, more than {_MAX_NDIM}"))
    count = math.prod(shape)  # Python ints: no overflow
    nbytes = count * dtype.itemsize
    budget.take(count * max(dtype.itemsize, 8), shape, where)
    # An array of no bytes may still declare a count (10**12 demos of 0 samples)
    # that a loop over its other sides would run through: its sides, an empty one
    # counted as 1, are held to what an array of data may hold.
    extent = math.prod(max(d, 1) for d in shape)
    if extent * 8 > MAX_ARRAY_BYTES:
        raise DataError(
            f"{where}: an empty array of shape {shape} declares {extent} elements with its empty sides "
            f"counted as 1, more than the {MAX_ARRAY_BYTES // 8} an array may hold (MAX_ARRAY_BYTES as float64)"
        )
    available = total - header_len
    if nbytes > available:
        raise DataError(
            invalid(f"truncated: its header declares {nbytes} bytes of array data, {max(available, 0)} follow")
        )
    if member and available - nbytes > _MEMBER_SLACK:
        raise DataError(
            f"{where}: the zip member declares {total} bytes, but its .npy header and array take {header_len + nbytes}"
        )
    try:
        flat = np.empty(count, dtype=dtype)
        raw = flat.view(np.uint8).data  # a writable byte view of the array's memory
        done = 0
        while done < nbytes:
            got = f.readinto(raw[done : done + _READ_CHUNK])
            if not got:
                raise ValueError(f"truncated: {done} of {nbytes} bytes of array data")
            done += got
        if member:
            f.read(_MEMBER_SLACK + 1)  # to the end, where zipfile checks the CRC
    except Exception as exc:  # read, decompression and CRC errors alike
        raise DataError(invalid(one_line(exc))) from None
    if fortran_order:
        return flat.reshape(shape[::-1]).transpose()
    return flat.reshape(shape)


class NpzArchive:
    """The arrays of a ``.npz`` file, each read only when asked for, never unpickled.

    ``members`` maps each key (a member's name without ``.npy``) to its zip
    entry; :meth:`read` reads one, all of them sharing one :class:`ArrayBudget`.
    """

    def __init__(self, path: Path, pickle_hint: str) -> None:
        self.name = path.name
        self._pickle_hint = pickle_hint
        self._file = open_regular(path, error=DataError, what=".npz file")
        try:
            infos = self._open_zip(path.name)
        except BaseException:
            self._file.close()
            raise
        self.members: dict[str, zipfile.ZipInfo] = {}
        self._repeated: set[str] = set()
        for info in infos:
            if info.is_dir():
                continue
            # Keys as numpy names them: the member name without its ".npy".
            name = info.filename
            key = name[: -len(".npy")] if name.endswith(".npy") else name
            if key in self.members:
                self._repeated.add(key)
            self.members[key] = info
        self._budget = ArrayBudget()

    def _open_zip(self, name: str) -> list[zipfile.ZipInfo]:
        invalid = f"{name} is not a valid .npz file"
        # Checked first so that a stray file is never handed to zipfile.
        if not zipfile.is_zipfile(self._file):
            raise DataError(invalid)
        try:
            self._zip = zipfile.ZipFile(self._file)
            infos = self._zip.infolist()
        except Exception as exc:  # any malformed zip
            raise DataError(f"{invalid} ({one_line(exc)})") from None
        if len(infos) > MAX_NPZ_MEMBERS:
            self._zip.close()
            raise DataError(f"{name} holds {len(infos)} members, more than the limit of {MAX_NPZ_MEMBERS}")
        return infos

    def __enter__(self) -> NpzArchive:
        return self

    def __exit__(self, *exc) -> None:
        self._zip.close()
        self._file.close()

    def listing(self) -> str:
        keys = sorted(self.members)
        # Member names are the file's: keep odd characters from breaking the line.
        shown = ", ".join(k if k.isprintable() else repr(k) for k in keys[:10]) or "none"
        return shown if len(keys) <= 10 else f"{shown}, ... ({len(keys)} in all)"

    def read(self, key: str) -> np.ndarray:
        where = f"{self.name}: '{key}'"
        info = self.members[key]
        if key in self._repeated:
            raise DataError(f"{self.name} holds more than one '{key}' array")
        if info.flag_bits & 0x1:
            raise DataError(f"{where} is encrypted")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            # numpy writes stored (savez) or deflated (savez_compressed) members;
            # zipfile decompresses other methods without bounding the output.
            raise DataError(
                f"{where} uses zip compression method {info.compress_type}; only stored and deflated members are read"
            )

        def invalid(detail: str) -> str:
            return f"{self.name} is not a valid .npz file ('{key}': {detail})"

        try:
            with self._zip.open(info) as f:
                return _read_array(
                    f,
                    total=info.file_size,
                    where=where,
                    invalid=invalid,
                    budget=self._budget,
                    pickle_hint=self._pickle_hint,
                    member=True,
                )
        except DataError:
            raise
        except Exception as exc:  # opening the member: bad local header and the like
            raise DataError(invalid(one_line(exc))) from None
