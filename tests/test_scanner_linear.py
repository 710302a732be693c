"""Every scanner of untrusted text runs in linear time: ten times the bytes cost at most twenty times the time.

The inputs are the ones that make a backtracking or rescanning scanner quadratic:
runs of escaped quotes, long backslash runs, many unterminated strings, nesting as
deep as the caps allow, brackets inside strings, many cells. Each is timed at
10^3, 10^4, 10^5 and 10^6 bytes in CPU time (the best of a few runs: other
processes of a loaded machine neither count nor fail it) and each step may grow
the time by at most :data:`GROWTH`; a
quadratic scanner fails at the first step, in a fraction of a second, instead of
running for hours at the last.
"""

from __future__ import annotations

import gc
import hashlib
import struct
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from sdsef.core.errors import DataError, ModelFileError
from sdsef.core.modelfile import read_model_file
from sdsef.data import safe_npy
from sdsef.data.csv_files import load_csv

SIZES = (10**3, 10**4, 10**5, 10**6)
GROWTH = 20  # allowed time ratio per tenfold size
FLOOR = 1e-3  # seconds: below this a timing is clock noise and fixed cost, not the scanner


def _best(run: Callable[[], object], repeats: int = 3, enough: float = 0.5) -> float:
    """The least CPU time of ``repeats`` runs, or of two once they took ``enough`` seconds
    (a long run's CPU time varies little, but the first run at a new size grows the heap)."""
    best = spent = 0.0
    for k in range(repeats):
        # As timeit does, without the garbage collector: a full collection of a test worker's heap
        # (every model the earlier tests built) took 0.5 s inside one timed run once.
        gc.collect()
        gc.disable()
        try:
            start = time.thread_time()  # CPU time: a run preempted by other processes is not slower
            run()
            took = time.thread_time() - start
        finally:
            gc.enable()
        best, spent = took if k == 0 else min(best, took), spent + took
        if k >= 1 and spent > enough:  # never one run alone: the first at a size pays the heap's page faults
            break
    return best


def _assert_linear(run: Callable[[object], object], make: Callable[[int], object]) -> None:
    """``run(make(n))`` for each n in SIZES; each tenfold step at most GROWTH times slower."""
    previous = None
    timings = []
    for n in SIZES:
        data = make(n)
        took = _best(lambda data=data: run(data))
        timings.append(f"{n}: {took * 1e3:.2f} ms")
        if previous is not None:
            assert took <= GROWTH * max(previous, FLOOR), f"superlinear: {', '.join(timings)}"
        previous = took


def _fit(unit: bytes, n: int, head: bytes = b"", tail: bytes = b"") -> bytes:
    """``head + unit * k + tail`` of about ``n`` bytes."""
    return head + unit * max(1, (n - len(head) - len(tail)) // len(unit)) + tail


# ----------------------------------------------------------------- model-file header (JSON)

JSON_TEXTS = {
    "escaped-quotes-unterminated": lambda n: _fit(b'\\"', n, b'{"a": "'),
    "escaped-quotes": lambda n: _fit(b'\\"', n, b'{"a": "', b'"}'),
    "backslash-runs": lambda n: _fit(b"\\\\", n, b'{"a": "', b'"}'),
    "backslash-then-quote-runs": lambda n: _fit(b'"' + b"\\" * 99, n),
    "many-unterminated-strings": lambda n: _fit(b'"\\"\\"\\"\n', n),
    "nesting-at-the-cap": lambda n: _fit(b"[" * 31 + b"]" * 31 + b",", n, b"[", b"0]"),
    "brackets-in-strings": lambda n: _fit(b'"[[{{\\"]]}}",', n, b"[", b"0]"),
}


def _model_file(path: Path, header: bytes) -> Path:
    content = b"SDSEF\n" + struct.pack("<Q", len(header)) + header
    path.write_bytes(content + hashlib.sha256(content).digest())
    return path


def _read_refused(path: Path) -> None:
    with pytest.raises(ModelFileError):
        read_model_file(path)


@pytest.mark.parametrize("kind", sorted(JSON_TEXTS))
def test_model_file_header_scanning_is_linear(tmp_path: Path, kind: str):
    make = JSON_TEXTS[kind]
    _assert_linear(_read_refused, lambda n: _model_file(tmp_path / f"m{n}.sdsef", make(n)))


# ----------------------------------------------------------------------- .npy header literal

_KEYS = "'fortran_order': False, 'shape': (1, 3, 2), 'descr': "
NPY_TEXTS = {
    "escaped-quotes-unterminated": lambda n: _fit(b"\\'", n, b"{'descr': '"),
    "escaped-quotes": lambda n: _fit(b"\\'", n, ("{" + _KEYS + "'").encode(), b"'}"),
    "backslash-runs": lambda n: _fit(b"\\\\", n, ("{" + _KEYS + "'").encode(), b"'}"),
    "many-unterminated-strings": lambda n: _fit(b"'\\'\\'\\'", n, b"{"),
    "nesting-at-the-cap": lambda n: _fit(b"[[[[[[1]]]]]],", n, ("{" + _KEYS + "[").encode(), b"]}"),
    "many-short-strings": lambda n: _fit(b"'a', ", n, ("{" + _KEYS + "[").encode(), b"]}"),
}


def _parse_refused(text: str) -> None:
    with pytest.raises(ValueError):
        safe_npy.npy_header(text)


@pytest.mark.parametrize("kind", sorted(NPY_TEXTS))
def test_npy_header_parsing_is_linear(kind: str):
    # Called on the parser itself: in a file the header is capped at 10,000 bytes
    # before it is parsed, and the parser must be linear whatever the cap.
    make = NPY_TEXTS[kind]
    _assert_linear(_parse_refused, lambda n: make(n).decode("latin1"))


# --------------------------------------------------------------------------- CSV lines

CSV_LINES = {
    "quotes": lambda n: _fit(b'"', n),
    "escaped-quotes": lambda n: _fit(b'""', n, b'"', b'"'),
    "backslash-runs": lambda n: _fit(b"\\", n),
    "many-unterminated-quotes": lambda n: _fit(b'"a,', n),
    "many-cells": lambda n: _fit(b"1,", n, b"", b"1"),
}


def _load_refused(path: Path) -> None:
    with pytest.raises(DataError):
        load_csv(path, dt=0.1)


@pytest.mark.parametrize("kind", sorted(CSV_LINES))
def test_csv_line_reading_is_linear(tmp_path: Path, kind: str):
    make = CSV_LINES[kind]

    def write(n: int) -> Path:
        path = tmp_path / f"l{n}.csv"
        path.write_bytes(make(n) + b"\n1,2\n")
        return path

    _assert_linear(_load_refused, write)
