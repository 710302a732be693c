"""C text that cannot carry code: escaped comments and finite ``%.17g`` literals.

Free text (a file name, a version) passes through :func:`comment_text`; every
number through :func:`number`, which refuses anything not finite with a
one-line :class:`~sdsef.core.errors.ModelFileError` naming what it was.
"""

from __future__ import annotations

import math

import numpy as np

from sdsef.core.errors import ModelFileError

__all__ = ["COMMENT_LIMIT", "array", "comment_text", "finite", "number"]

COMMENT_LIMIT = 200  # characters of free text embedded in a comment


def comment_text(text: str, limit: int = COMMENT_LIMIT) -> str:
    """``text`` as printable ASCII that can go anywhere inside a C ``/* ... */`` comment.

    Printable ASCII stays as it is, except what could end, open or splice a
    comment or look like a directive: a backslash becomes ``\\x5c`` (a
    trailing one would splice lines), ``#`` ``\\x23`` (so that not even a
    naive scan sees an ``#include``), a ``/`` after a ``*`` ``\\x2f``, a ``*``
    after a ``/`` ``\\x2a`` and a ``?`` after a ``?`` ``\\x3f`` (trigraphs);
    the last three also as the first or last character, so that the result is
    safe next to any text. Every other character is escaped: ``\\xNN`` below
    U+0100 (control characters, newlines), ``\\uNNNN`` (lone surrogates too,
    as from a file name that is not UTF-8) or ``\\UNNNNNNNN``. Longer results
    are cut to ``limit`` characters, the last three an ellipsis ``...``.
    """
    text = str(text)
    limit = max(int(limit), 3)
    delims = {"/": "*", "*": "/", "?": "?"}  # escaped after this character (or first, or last)
    pieces: list[str] = []
    prev = ""
    for ch in text:
        o = ord(ch)
        if ch in delims and (prev == "" or prev == delims[ch]):
            piece = f"\\x{o:02x}"
        elif 0x20 <= o < 0x7F and ch not in "\\#":
            piece = ch
        elif o < 0x100:
            piece = f"\\x{o:02x}"
        elif o < 0x10000:
            piece = f"\\u{o:04x}"
        else:
            piece = f"\\U{o:08x}"
        pieces.append(piece)
        prev = piece[-1]
        if sum(map(len, pieces)) > limit:  # enough to know it gets cut
            break
    if pieces and pieces[-1] in delims:
        pieces[-1] = f"\\x{ord(pieces[-1]):02x}"
    if sum(map(len, pieces)) > limit:
        while pieces and sum(map(len, pieces)) > limit - 3:
            pieces.pop()
        pieces.append("...")
    return "".join(pieces)


def finite(value, what: str, error: type[Exception] = ModelFileError) -> float:
    """``value`` as a float; ``error`` ("cannot export: <what> is not finite") unless it is finite."""
    v = float(value)
    if not math.isfinite(v):
        raise error(f"cannot export: {what} is not finite ({v})")
    return v


def number(v: float, what: str = "a generated constant") -> str:
    """A finite float as a C double literal that reads back exactly (``%.17g``, with a ``.0`` if it looks like an int)."""
    s = "%.17g" % finite(v, what)
    if "e" not in s and "." not in s and "n" not in s:
        s += ".0"
    return s


def array(cname: str, values, what: str, per_line: int = 4) -> str:
    """``static const double <cname>[N] = {...};`` of ``values`` flattened."""
    flat = np.asarray(values, dtype=np.float64).ravel()
    if not np.all(np.isfinite(flat)):
        raise ModelFileError(f"cannot export: non-finite values in {what}")
    items = [number(v, what) for v in flat]
    lines = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    body = ",\n    ".join(lines)
    return f"static const double {cname}[{len(flat)}] = {{\n    {body}\n}};\n"
