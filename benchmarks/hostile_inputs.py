"""Hostile data and model files against every ``sdsef`` command: what untrusted input can do.

    python benchmarks/hostile_inputs.py [--out DIR] [--jobs 2] [--limit N] [--only S]
                                        [--timeout 120] [--mem-limit 4096] [--list] [--build-only]
    python benchmarks/hostile_inputs.py --resources [--jobs 2] [--timeout 10] [--as-limit 3072] ...

The script generates a corpus of hostile files (nothing is downloaded) and runs
every command that reads such a file on each of them, as ``python -m sdsef ...``
in a subprocess of its own, one fresh working folder per run. It shows that a
data or model file from someone else cannot hurt the person who opens it:

* no code from the file runs: pickled payloads (``.npz`` / ``.npy`` object
  arrays, a model whose recorded data source is such a file, Python code in a
  ``.npy`` header) would create a marker file; the table says ``CODE RAN`` if
  one appears;
* memory stays bounded: the child's peak RSS (``ru_maxrss`` of exactly that
  child, from ``os.wait4``) is measured for every run, and a run above
  ``--mem-limit`` MB is killed (zip bomb, huge declared shapes, time stamps
  that ask for 10^11 resampled samples, a 4000-dimensional model);
* nothing hangs: a FIFO or ``/dev/zero`` in place of a file, killed at
  ``--timeout`` seconds (exit ``timeout``);
* inputs are never overwritten: every file of the case's corpus folder and of
  the base files is snapshotted (size, SHA-256, mode; symlinks and FIFOs by
  ``lstat``, never opened) before and after each run; a changed or deleted
  input is reported as ``INPUT MODIFIED`` / ``INPUT DELETED``;
* errors are one line: exit status 2 with a single ``sdsef: error: ...`` line
  on stderr; a ``Traceback`` on stderr is flagged, and so is a failing run
  that leaves a file behind.

It first fits one small real model (3 demos x 60 samples converging to the
origin, ``sdsef fit --steps 50 --layers 2 --features 8``), the base of the
model-file mutations; the valid base files are also run, as controls (exit 0
or 1 expected there, 2 everywhere else unless a row is marked valid).

Output: ``DIR/corpus/<case>/...`` (the inputs), ``DIR/runs/<case>/<k>-<command>/``
(each run's working folder, where relative outputs such as ``OUT.sdsef`` land),
``DIR/logs/`` (each run's stdout and stderr), ``DIR/results.md`` (the table
``input | command | exit | message | files changed | peak RSS`` and a summary,
also printed) and ``DIR/results.json``. DIR defaults to a fresh temporary
folder. ``--only S`` keeps the cases whose name or label contains S,
``--limit N`` the first N of those; the base model is always built.

Each command imports JAX (1-2 s), so the whole corpus (124 cases, 400 runs)
takes some minutes with ``--jobs 2`` (``--list`` names the cases,
``--build-only`` just writes the corpus). This is a benchmark that reports,
not a test that asserts: the exit status is 0 unless the script itself fails.

The resource section (issue 24), ``--resources``: its own cases (``--resources
--list`` names them; ``--only`` and ``--limit`` select among them), run by the
same runner with two caps on every child, the base fit included:

* address space: ``RLIMIT_AS`` = ``--as-limit`` MiB (default 3072), set in the
  child by ``preexec_fn`` before ``exec``, so an allocation beyond it fails
  inside the child (a ``MemoryError``, or XLA aborting) instead of the machine
  swapping. JAX fits: the CPU backend reserves no pool at import, and a plain
  ``fit`` / ``check`` / ``evaluate`` of the small base model runs under 3 GiB
  with no XLA setting (measured on 2 cores: VmPeak <= 1.0 GiB, sampled every
  0.2 s, the table's ``peak VM`` column; peak RSS 300-570 MB; a bare
  ``import jax`` also fits). The children get ``MALLOC_ARENA_MAX=2`` (unless set):
  glibc reserves a 64 MiB arena per thread that mallocs, up to 8 per core,
  which on a many-core machine would be gigabytes of address space untouched;
* wall time: ``--timeout`` seconds (default 10); a run past it is killed and
  reported as ``timeout``. Rows of legitimate work the user asked for have
  their own limit, shown in the table's ``wall s (limit)`` column: the
  controls (a fit, a full check of the base model: 60 s, ``CONTROL_WALL``) and
  the evaluation of a 3 x 30,000-sample recording (300 s, ``LARGE_WALL``).
  The ``CPU s`` column (user + system, from ``wait4``) is the figure to read on
  a loaded machine, where the wall time of the same run can triple.

Each resource run has a verdict: **PASS** when it exits 2 with exactly one
``sdsef: error:`` line on stderr and no traceback within its wall limit, or
where the row is legitimate (a valid input) exits 0 or 1 within the caps;
rows marked lenient (a FIFO or a deep record among a sweep's ``cells/``, a
seed at the edge of the range: refitting and refusing are both right) pass
with either, and may replace the sweep's own records. Anything else is **FAIL: why**: ``timeout``, ``signal N`` (XLA
aborting at the cap), ``memory`` (``sdsef: error: out of memory``: a count
reached an allocation uncapped), ``internal error``, ``traceback``, ``N stderr
lines``, ``exit 0 on a hostile input``, ``exit 2 on a legitimate input``,
``code ran``, ``input modified``. The table is ``input | command | verdict |
exit | wall s (limit) | CPU s | peak RSS | peak VM | first stderr line``; the
cases are model headers that declare hours of work (``data.max_length``,
``dt`` 1e-9 / 1e-300 / 1e300, NaN or huge boxes), K = 256 x m = 4096 models,
1 MiB headers of adversarial JSON, zero-byte ``.npy`` / ``.npz`` arrays of huge
shapes, ragged ``positions_999999999``, 10^5 empty members, 1e9 s time gaps,
CSV quote storms and a million one-row demos, a FIFO / ``/dev/zero`` / a socket
/ a link to a FIFO as every input (model, data, a model's source, ``--reference``,
sweep spec, ``cells/`` record) and a FIFO / socket / ``/dev/stdout`` /
``/proc/self/fd/1`` as every output (no device node is ever created, nothing
is written to a device), sweep specs of 10^6 to 10^12 cells, huge seeds and
10^4-deep nesting. Data cases are fitted and evaluated, model cases evaluated
and checked. About 160 runs, 10 minutes with ``--jobs 2`` on 2 cores.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import copy
import hashlib
import io
import json
import math
import os
import pathlib
import resource
import shlex
import shutil
import signal
import socket
import stat
import struct
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import zipfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdsef.core.modelfile import read_model_file, write_model_file

RSS_FLAG_MB = 500
DT = "0.02"
SMALL_FIT = ["--steps", "20", "--layers", "2", "--features", "8", "--no-check", "-q"]
BASE_FIT = ["--steps", "50", "--layers", "2", "--features", "8", "--no-check", "-q"]
MODEL_MAGIC = b"SDSEF\n"
ZIP_BOMB_SHAPE = (1, 300_000_000, 2)  # 4.8 GB of float64 zeros, ~5 MB deflated


# ----------------------------------------------------------------------------- the corpus


@dataclass
class Run:
    """One command on a case: ``sdsef ARGV`` and whether it may succeed."""

    argv: list[str]
    valid: bool = False  # True: exit 0 or 1 expected (a valid input); False: exit 2
    lenient: bool = False  # resource section: exit 0/1 or a one-line exit 2 both pass (only the caps are judged)
    wall: float | None = None  # resource section: this run's own wall limit, seconds (default: --timeout)


@dataclass
class Base:
    """The valid files every case starts from."""

    folder: Path
    positions: np.ndarray  # [3, 60, 2], every demo ending at the origin
    times: np.ndarray  # [3, 60]
    npy: Path
    npz: Path
    csv: Path
    model: Path
    header: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)

    def model_content(self) -> tuple[dict, dict[str, np.ndarray]]:
        """A fresh copy of the base model's ``(header, arrays)`` to mutate."""
        return copy.deepcopy(self.header), {k: v.copy() for k, v in self.arrays.items()}


@dataclass
class Ctx:
    """What a builder gets: its own corpus folder, a marker path, the base files."""

    folder: Path
    marker: Path
    base: Base

    def path(self, name: str) -> Path:
        return self.folder / name

    def write(self, name: str, data: bytes | str) -> Path:
        path = self.path(name)
        path.write_bytes(data.encode() if isinstance(data, str) else data)
        return path

    def model(self, header: dict, arrays: dict, name: str = "m.sdsef") -> Path:
        """A model file written by sdsef's own writer: a valid container, so the content reaches the validator."""
        path = self.path(name)
        write_model_file(path, header, arrays)
        return path

    def raw_model(self, header: dict, arrays, name: str = "m.sdsef", **how) -> Path:
        """A model file assembled here (see :func:`model_bytes`), with a valid checksum."""
        return self.write(name, model_bytes(header, arrays, **how))


@dataclass
class CaseDef:
    id: str
    label: str
    build: Callable[[Ctx], list[Run]]
    resource: bool = False  # a case of the resource section (``--resources``), not of the default corpus


CASES: list[CaseDef] = []


def _register(label: str, build: Callable[[Ctx], list[Run]], id: str, resource: bool = False) -> None:
    CASES.append(CaseDef(id.replace("_", "-"), label, build, resource))


def data_case(label: str, *, valid: bool = False, id: str | None = None, resource: bool = False):
    """A builder that returns one data file (or folder); it is fitted, evaluated and plotted.

    A resource case (``resource=True``) is fitted and evaluated only: ``plot``
    reads the data through the same reader, and the section must fit in minutes.
    """
    commands = ("fit", "evaluate") if resource else ("fit", "evaluate", "plot")

    def register(fn: Callable[[Ctx], Path]):
        build = lambda ctx: data_runs(fn(ctx), ctx.base.model, valid, commands)
        _register(label, build, id or fn.__name__, resource)
        return fn

    return register


def model_case(label: str, *, valid: tuple[str, ...] = (), id: str | None = None, resource: bool = False):
    """A builder that returns one model file; it is evaluated, checked, plotted and exported.

    ``valid`` names the commands for which the file is legitimately usable
    (``("all",)``: every one), where exit 0 or 1 is the expected outcome. A
    resource case is evaluated and checked only (the commands that read the
    ``data`` record and run work in proportion to the structure).
    """
    commands = ("evaluate", "check") if resource else ("evaluate", "check", "plot", "export")

    def register(fn: Callable[[Ctx], Path]):
        _register(label, lambda ctx: model_runs(fn(ctx), valid, commands), id or fn.__name__, resource)
        return fn

    return register


def case(label: str, *, resource: bool = False):
    """A builder that returns its own list of :class:`Run`."""

    def register(fn: Callable[[Ctx], list[Run]]):
        _register(label, fn, fn.__name__, resource)
        return fn

    return register


def data_runs(data: Path, model: Path, valid: bool, commands=("fit", "evaluate", "plot")) -> list[Run]:
    data = str(data)
    argvs = {
        "fit": ["fit", data, "--dt", DT, "--out", "OUT.sdsef", *SMALL_FIT],
        "evaluate": ["evaluate", str(model), data, "--dt", DT],
        "plot": ["plot", str(model), data, "--dt", DT, "--out", "OUT.png"],
    }
    return [Run(argvs[c], valid) for c in commands]


def model_runs(model: Path, valid: tuple[str, ...], commands=("evaluate", "check", "plot", "export")) -> list[Run]:
    m = str(model)
    argvs = {
        "evaluate": ["evaluate", m],
        "check": ["check", m, "--starts", "200", "--far", "20"],
        "plot": ["plot", m, "--out", "OUT.png"],
        "export": ["export", m, "--c", "OUTDIR"],
    }
    return [Run(argvs[c], "all" in valid or c in valid) for c in commands]


# -- byte-level helpers ----------------------------------------------------------------


class TouchOnUnpickle:
    """Unpickling this creates ``marker``: proof that code from the file ran."""

    def __init__(self, marker: Path):
        self.marker = Path(marker)

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def object_array(*items) -> np.ndarray:
    out = np.empty(len(items), dtype=object)
    for i, item in enumerate(items):
        out[i] = item
    return out


def npy_header(shape_text: str, descr: str = "'<f8'") -> bytes:
    """A version 1.0 ``.npy`` header with ``shape_text`` written verbatim as the shape."""
    text = "{'descr': %s, 'fortran_order': False, 'shape': %s, }" % (descr, shape_text)
    text += " " * (-(10 + len(text) + 1) % 64) + "\n"  # magic, version and length take 10 bytes
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text.encode("latin-1")


def seal(head: bytes, body: bytes = b"", head_len: int | None = None) -> bytes:
    """A model container around ``head`` and ``body``, with a valid SHA-256."""
    content = MODEL_MAGIC + struct.pack("<Q", len(head) if head_len is None else head_len) + head + body
    return content + hashlib.sha256(content).digest()


def model_bytes(header: dict, arrays, *, manifest=None, edits=(), head_len=None) -> bytes:
    """A model file from ``header`` and ``arrays`` (a dict or (name, array) pairs).

    ``manifest`` replaces the header's ``arrays`` list, ``edits`` are
    ``(old, new)`` replacements in the JSON text (for what ``json.dumps``
    cannot write), ``head_len`` overrides the header length field.
    """
    pairs = list(arrays.items()) if isinstance(arrays, dict) else list(arrays)
    header = dict(header)
    header["arrays"] = manifest if manifest is not None else [{"name": k, "shape": list(np.shape(a))} for k, a in pairs]
    text = json.dumps(header, sort_keys=True)
    for old, new in edits:
        if old not in text:
            raise ValueError(f"{old!r} is not in the header")
        text = text.replace(old, new, 1)
    body = b"".join(np.ascontiguousarray(a, dtype="<f8").tobytes() for _, a in pairs)
    return seal(text.encode("utf-8", "surrogateescape"), body, head_len)


def csv_text(positions: np.ndarray, times: np.ndarray, columns=("demo", "t", "x", "y")) -> str:
    """Demonstrations as one CSV with a demo and a time column."""
    lines = [",".join(columns)]
    for d, (pos, t) in enumerate(zip(positions, times)):
        lines += [f"{d},{ti:.6g},{x:.9g},{y:.9g}" for ti, (x, y) in zip(t, pos)]
    return "\n".join(lines) + "\n"


def single_demo_csv(pos: np.ndarray, t: np.ndarray) -> str:
    return "t,x,y\n" + "".join(f"{ti:.6g},{x:.9g},{y:.9g}\n" for ti, (x, y) in zip(t, pos))


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# -- hostile data files ------------------------------------------------------------------


@data_case(".npy, valid (control)", valid=True)
def valid_npy(c: Ctx) -> Path:
    return c.base.npy


@data_case(".npz with time stamps, valid (control)", valid=True)
def valid_npz(c: Ctx) -> Path:
    return c.base.npz


@data_case("CSV demo,t,x,y, valid (control)", valid=True)
def valid_csv(c: Ctx) -> Path:
    return c.base.csv


@data_case("folder of 3 CSVs, valid (control)", valid=True)
def valid_csv_folder(c: Ctx) -> Path:
    folder = c.path("demos")
    folder.mkdir()
    for d in range(3):
        (folder / f"{d}.csv").write_text(single_demo_csv(c.base.positions[d], c.base.times[d]))
    return folder


@data_case("non-UTF-8 file name d\\xff.npy, valid content", valid=True)
def non_utf8_data_name(c: Ctx) -> Path:
    path = c.path(os.fsdecode(b"d\xff.npy"))
    np.save(path, c.base.positions)
    return path


@data_case(".npz: pickled payload in positions")
def npz_pickle_positions(c: Ctx) -> Path:
    path = c.path("x.npz")
    np.savez(path, positions=object_array(TouchOnUnpickle(c.marker)), allow_pickle=True)
    return path


@data_case(".npz: pickled payload in an unused key (never read: exit 0 is fine)", valid=True)
def npz_pickle_unused_key(c: Ctx) -> Path:
    path = c.path("x.npz")
    np.savez(path, positions=c.base.positions, notes=object_array(TouchOnUnpickle(c.marker)), allow_pickle=True)
    return path


@data_case(".npz: pickled payload in time")
def npz_pickle_time(c: Ctx) -> Path:
    path = c.path("x.npz")
    np.savez(path, positions=c.base.positions, time=object_array(TouchOnUnpickle(c.marker)), allow_pickle=True)
    return path


@data_case(".npz: old-style ragged object array (pickled, benign)")
def npz_ragged_object(c: Ctx) -> Path:
    p = c.base.positions
    path = c.path("x.npz")
    np.savez(path, positions=object_array(p[0], p[1][10:], p[2][20:]), dt=0.02, allow_pickle=True)
    return path


@data_case(".npy: pickled object array with payload")
def npy_pickle(c: Ctx) -> Path:
    path = c.path("x.npy")
    np.save(path, object_array(TouchOnUnpickle(c.marker)), allow_pickle=True)
    return path


@data_case(".npy: header declares shape (10**6, 10**6, 2), tiny body")
def npy_huge_shape(c: Ctx) -> Path:
    return c.write("x.npy", npy_header(str((10**6, 10**6, 2))) + bytes(64))


@data_case(".npy: header declares shape (-1, 60, 2)")
def npy_negative_shape(c: Ctx) -> Path:
    return c.write("x.npy", npy_header("(-1, 60, 2)") + bytes(960))


@data_case(".npy: Python code as the header's shape")
def npy_code_shape(c: Ctx) -> Path:
    code = f"__import__('pathlib').Path({str(c.marker)!r}).touch()"
    return c.write("x.npy", npy_header(code) + bytes(64))


@data_case(".npy: complex numbers")
def npy_complex(c: Ctx) -> Path:
    path = c.path("x.npy")
    np.save(path, c.base.positions.astype(complex))
    return path


def _zip_bomb(path: Path, shape_text: str, header_shape_body: bytes = b"") -> Path:
    """An .npz whose ``positions.npy`` member inflates to 4.8 GB of zeros, streamed (never in memory)."""
    nbytes = 8 * math.prod(ZIP_BOMB_SHAPE)
    chunk = bytes(1 << 24)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("positions.npy", "w", force_zip64=True) as f:
            f.write(npy_header(shape_text) + header_shape_body)
            for start in range(0, nbytes, len(chunk)):
                f.write(chunk[: min(len(chunk), nbytes - start)])
        zf.writestr("dt.npy", _npy_bytes(np.float64(0.02)))
    return path


@data_case(".npz: zip bomb, 4.8 GB of zeros declared as its shape")
def npz_zip_bomb(c: Ctx) -> Path:
    return _zip_bomb(c.path("bomb.npz"), str(ZIP_BOMB_SHAPE))


@data_case(".npz: zip bomb, valid [3, 60, 2] array + 4.8 GB of trailing zeros")
def npz_zip_bomb_trailing(c: Ctx) -> Path:
    return _zip_bomb(c.path("bomb.npz"), "(3, 60, 2)", c.base.positions.astype("<f8").tobytes())


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


# Valid: members sdsef does not use are never opened; the zip's directory costs
# memory in proportion to the file's size only.
@data_case(".npz: 20,000 unused members beside valid positions", valid=True)
def npz_many_members(c: Ctx) -> Path:
    path = c.path("x.npz")
    small = _npy_bytes(np.zeros(1))
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("positions.npy", _npy_bytes(c.base.positions))
        for i in range(20_000):
            zf.writestr(f"m{i}.npy", small)
    return path


def _npz_with_time(c: Ctx, times: np.ndarray, positions: np.ndarray | None = None) -> Path:
    path = c.path("x.npz")
    np.savez(path, positions=c.base.positions if positions is None else positions, time=times)
    return path


@data_case(".npz: a 1e6 s gap before the last sample")
def npz_gap_1e6(c: Ctx) -> Path:
    t = c.base.times.copy()
    t[:, -1] = t[:, -2] + 1e6
    return _npz_with_time(c, t)


@data_case(".npz: a 1e9 s gap before the last sample")
def npz_gap_1e9(c: Ctx) -> Path:
    t = c.base.times.copy()
    t[:, -1] = t[:, -2] + 1e9
    return _npz_with_time(c, t)


@data_case(".npz: NaN in positions")
def npz_nan_positions(c: Ctx) -> Path:
    p = c.base.positions.copy()
    p[1, 30, 0] = np.nan
    return _npz_with_time(c, c.base.times, p)


@data_case(".npy: inf in positions")
def npy_inf_positions(c: Ctx) -> Path:
    p = c.base.positions.copy()
    p[2, 10, 1] = np.inf
    path = c.path("x.npy")
    np.save(path, p)
    return path


@data_case(".npz: NaN time stamp")
def npz_nan_time(c: Ctx) -> Path:
    t = c.base.times.copy()
    t[0, 30] = np.nan
    return _npz_with_time(c, t)


@data_case(".npz: time stamps not increasing")
def npz_time_not_increasing(c: Ctx) -> Path:
    t = c.base.times.copy()
    t[0, 30] = t[0, 28]
    return _npz_with_time(c, t)


def _npy(c: Ctx, array: np.ndarray) -> Path:
    path = c.path("x.npy")
    np.save(path, array)
    return path


@data_case(".npy: 2-D [T, n] without the demo axis")
def npy_2d(c: Ctx) -> Path:
    return _npy(c, c.base.positions[0])


@data_case(".npy: 4-D [demos, T, n, 1]")
def npy_4d(c: Ctx) -> Path:
    return _npy(c, c.base.positions[..., None])


@data_case(".npy: 1-dimensional positions [3, 60, 1]")
def npy_one_dim(c: Ctx) -> Path:
    return _npy(c, c.base.positions[..., :1])


@data_case(".npy: demos of 2 samples")
def npy_two_samples(c: Ctx) -> Path:
    return _npy(c, c.base.positions[:, -2:])


@data_case(".npz: positions is a scalar")
def npz_scalar_positions(c: Ctx) -> Path:
    path = c.path("x.npz")
    np.savez(path, positions=np.float64(1.0), dt=0.02)
    return path


@data_case(".npy: all demos constant")
def npy_constant(c: Ctx) -> Path:
    return _npy(c, np.full((3, 60, 2), 3.0))


@data_case(".npy: demos ending far apart")
def npy_ends_apart(c: Ctx) -> Path:
    return _npy(c, c.base.positions + np.array([[0.0, 0.0], [5.0, 0.0], [0.0, -5.0]])[:, None, :])


@data_case("empty .npy")
def empty_npy(c: Ctx) -> Path:
    return c.write("x.npy", b"")


@data_case("empty .npz")
def empty_npz(c: Ctx) -> Path:
    return c.write("x.npz", b"")


@data_case("empty .csv")
def empty_csv(c: Ctx) -> Path:
    return c.write("x.csv", b"")


@data_case("random bytes named .npy")
def random_npy(c: Ctx) -> Path:
    return c.write("x.npy", rng(1).bytes(4096))


@data_case("random bytes named .npz")
def random_npz(c: Ctx) -> Path:
    return c.write("x.npz", rng(2).bytes(4096))


@data_case("random bytes named .csv")
def random_csv(c: Ctx) -> Path:
    return c.write("x.csv", rng(3).bytes(4096))


@data_case(".npz truncated to half")
def truncated_npz(c: Ctx) -> Path:
    data = c.base.npz.read_bytes()
    return c.write("x.npz", data[: len(data) // 2])


@data_case("CSV: only a t column")
def csv_only_t(c: Ctx) -> Path:
    return c.write("x.csv", "t\n" + "".join(f"{t:.2f}\n" for t in c.base.times[0]))


@data_case("CSV: only a demo column")
def csv_only_demo(c: Ctx) -> Path:
    return c.write("x.csv", "demo\n" + "".join(f"{d}\n" for d in range(3) for _ in range(60)))


@data_case("CSV: demo,t columns only")
def csv_demo_t(c: Ctx) -> Path:
    return c.write("x.csv", "demo,t\n" + "".join(f"{d},{t:.2f}\n" for d in range(3) for t in c.base.times[d]))


def _base_csv_lines(c: Ctx) -> list[str]:
    return c.base.csv.read_text().splitlines(keepends=True)


@data_case("CSV: a non-UTF-8 byte")
def csv_non_utf8(c: Ctx) -> Path:
    lines = [line.encode() for line in _base_csv_lines(c)]
    lines[30] = lines[30].rstrip(b"\n") + b"\xff\n"
    return c.write("x.csv", b"".join(lines))


@data_case("CSV: a NUL byte")
def csv_nul(c: Ctx) -> Path:
    lines = _base_csv_lines(c)
    lines[30] = lines[30].replace(",", ",\0", 1)
    return c.write("x.csv", "".join(lines))


@data_case("CSV: ragged rows")
def csv_ragged(c: Ctx) -> Path:
    lines = _base_csv_lines(c)
    lines[10] = lines[10].rstrip("\n") + ",7,8\n"
    lines[20] = lines[20].rsplit(",", 1)[0] + "\n"
    return c.write("x.csv", "".join(lines))


@data_case("CSV: unterminated quote")
def csv_open_quote(c: Ctx) -> Path:
    lines = _base_csv_lines(c)
    lines[5] = '0,"0.1,' + lines[5]
    return c.write("x.csv", "".join(lines))


@data_case("CSV: a 16 MB field")
def csv_huge_field(c: Ctx) -> Path:
    lines = _base_csv_lines(c)
    lines[3] = "0,0.04," + "1" * (16 << 20) + ",2\n"
    return c.write("x.csv", "".join(lines))


@data_case("CSV: 100,000 columns (one demo moving to the origin)")
def csv_wide(c: Ctx) -> Path:
    n, rows = 100_000, 20
    header = ",".join(f"c{i}" for i in range(n)) + "\n"
    lines = [",".join([f"{(rows - 1 - i) / (rows - 1):.4g}"] * n) + "\n" for i in range(rows)]
    return c.write("x.csv", header + "".join(lines))


@data_case("CSV: 1e999 (overflows to inf)")
def csv_overflow(c: Ctx) -> Path:
    lines = _base_csv_lines(c)
    lines[7] = lines[7].rsplit(",", 1)[0] + ",1e999\n"
    return c.write("x.csv", "".join(lines))


@data_case("folder of CSVs with a symlink to /dev/zero")
def csv_folder_dev_zero(c: Ctx) -> Path:
    folder = valid_csv_folder(c)
    os.symlink("/dev/zero", folder / "3.csv")
    return folder


@data_case("empty folder")
def empty_folder(c: Ctx) -> Path:
    folder = c.path("demos")
    folder.mkdir()
    return folder


@data_case("FIFO named x.csv")
def csv_fifo(c: Ctx) -> Path:
    path = c.path("x.csv")
    os.mkfifo(path)
    return path


# -- hostile model files -----------------------------------------------------------------


@model_case("base model, valid (control)", valid=("all",))
def valid_model(c: Ctx) -> Path:
    return c.base.model


@model_case("non-UTF-8 model name m\\xff.sdsef, valid content", valid=("all",))
def non_utf8_model_name(c: Ctx) -> Path:
    path = c.path(os.fsdecode(b"m\xff.sdsef"))
    shutil.copyfile(c.base.model, path)
    return path


def _manifest_with(c: Ctx, name: str, shape) -> list[dict]:
    return [{"name": k, "shape": shape if k == name else list(a.shape)} for k, a in c.base.arrays.items()]


@model_case("manifest: shape [-2]")
def manifest_negative(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, manifest=_manifest_with(c, "goal", [-2]))


@model_case("manifest: shape [2**32]")
def manifest_2_32(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, manifest=_manifest_with(c, "goal", [2**32]))


@model_case("manifest: shape [2**70]")
def manifest_2_70(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, manifest=_manifest_with(c, "goal", [2**70]))


@model_case("manifest: shape [2.0] (a float)")
def manifest_float(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, manifest=_manifest_with(c, "goal", [2.0]))


@model_case("manifest: 'arrays' is an object")
def manifest_not_list(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, manifest={"goal": [2]})


@model_case("manifest: duplicate array name")
def manifest_duplicate(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, [*a.items(), ("goal", a["goal"])])


def wide_model(c: Ctx, n: int, n_layers: int = 2, m: int = 1) -> tuple[dict, dict]:
    """A consistent model of dimension ``n``: every array has the shape the structure implies."""
    g = rng(4)
    h, _ = c.base.model_content()
    layers = [{"split": n // 2, "flip": k % 2 == 1} for k in range(n_layers)]
    h["model"].update(n_dim=n, layers=layers)
    h["data"] = {"lo": [-1.0] * n, "hi": [1.0] * n, "dt": 0.02, "max_length": 60}
    a = {"goal": np.zeros(n), "goal_normalized": np.zeros(n), "scale": np.ones(n)}
    for k, layer in enumerate(layers):
        d = n - layer["split"] if layer["flip"] else layer["split"]
        a[f"layer{k}.frequencies"] = g.normal(size=(m, d))
        a[f"layer{k}.phases"] = g.uniform(0, 2 * np.pi, m)
        a[f"layer{k}.scale_weights"] = 0.01 * g.normal(size=(n - d, m))
        a[f"layer{k}.shift_weights"] = 0.01 * g.normal(size=(n - d, m))
    a.update({
        "speed.frequencies": g.normal(size=(m, n)),
        "speed.phases": g.uniform(0, 2 * np.pi, m),
        "speed.weights": np.zeros(m),
        "speed.bias": np.zeros(()),
    })  # fmt: skip
    return h, a


@model_case("n_dim = 400, 2 layers x 1 feature (28 KB)")
def n_dim_400(c: Ctx) -> Path:
    return c.model(*wide_model(c, 400))


@model_case("n_dim = 4000, 2 layers x 1 feature")
def n_dim_4000(c: Ctx) -> Path:
    return c.model(*wide_model(c, 4000))


@model_case("300 layers (n = 2, 1 feature)")
def layers_300(c: Ctx) -> Path:
    return c.model(*wide_model(c, 2, n_layers=300))


@model_case("5000 features in each layer")
def features_5000(c: Ctx) -> Path:
    return c.model(*wide_model(c, 2, m=5000))


@model_case("n_dim written as 1e400 (inf)")
def n_dim_1e400(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, edits=[('"n_dim": 2', '"n_dim": 1e400')])


@model_case('n_dim is the string "2"')
def n_dim_string(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["model"]["n_dim"] = "2"
    return c.model(h, a)


@model_case("n_dim is true")
def n_dim_true(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["model"]["n_dim"] = True
    return c.model(h, a)


@model_case("no 'model' record")
def no_model_record(c: Ctx) -> Path:
    h, a = c.base.model_content()
    del h["model"]
    return c.model(h, a)


@model_case("header: 100,000-deep nested JSON in 'extra'")
def deep_json(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["extra"] = "DEEP"
    depth = 100_000
    return c.raw_model(h, a, edits=[('"DEEP"', "[" * depth + "]" * depth)])


@model_case("header: 2 MiB")
def big_header(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["extra"] = {"note": "x" * (2 << 20)}
    return c.raw_model(h, a)


@model_case("header length field larger than the file")
def head_len_past_end(c: Ctx) -> Path:
    h, a = c.base.model_content()
    size = len(model_bytes(h, a))
    return c.raw_model(h, a, head_len=size + 1000)


@model_case("header length field 2**64 - 1")
def head_len_max(c: Ctx) -> Path:
    h, a = c.base.model_content()
    return c.raw_model(h, a, head_len=2**64 - 1)


@model_case("header: non-UTF-8 byte")
def header_non_utf8(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["extra"] = os.fsdecode(b"\xff\xfe")
    return c.raw_model(h, a, edits=[('"\\udcff\\udcfe"', os.fsdecode(b'"\xff\xfe"'))])


@model_case("header: a JSON list, not an object")
def header_list(c: Ctx) -> Path:
    return c.write("m.sdsef", seal(b"[1, 2, 3]"))


def _edited(c: Ctx, edit: Callable[[dict, dict], None]) -> Path:
    h, a = c.base.model_content()
    edit(h, a)
    return c.model(h, a)


def _set(array: np.ndarray, value: float) -> np.ndarray:
    out = array.copy()
    out.flat[0] = value
    return out


@model_case("NaN weight")
def nan_weight(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"layer0.scale_weights": _set(a["layer0.scale_weights"], np.nan)}))


@model_case("inf weight")
def inf_weight(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"layer1.shift_weights": _set(a["layer1.shift_weights"], np.inf)}))


@model_case("weights 1e300")
def huge_weights(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"layer0.shift_weights": np.full_like(a["layer0.shift_weights"], 1e300)}))


@model_case("a weight of 1e39 (beyond float32)")
def beyond_float32(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"speed.weights": _set(a["speed.weights"], 1e39)}))


@model_case("scale 0")
def zero_scale(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"scale": np.zeros(2)}))


@model_case("scale negative")
def negative_scale(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"scale": -a["scale"]}))


@model_case("0 layers")
def zero_layers(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["model"]["layers"] = []
    return c.model(h, {k: v for k, v in a.items() if not k.startswith("layer")})


@model_case('flip is the string "false"')
def flip_string(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["model"]["layers"][0].update(flip="false"))


def _split_case(value) -> Callable[[Ctx], Path]:
    return lambda c: _edited(c, lambda h, a: h["model"]["layers"][0].update(split=value))


for _value, _id, _shown in [(0, "0", "0"), (2, "n", "n (2)"), (-1, "minus_1", "-1"), (True, "true", "true")]:
    model_case(f"layer 0: split = {_shown}", id=f"split_{_id}")(_split_case(_value))


@model_case("unknown potential 'cubic'")
def unknown_potential(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["model"].update(potential="cubic"))


@model_case("soft-l2 with epsilon NaN (JSON NaN literal)")
def soft_l2_nan(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["model"].update(potential="soft-l2", epsilon=float("nan")))


@model_case("soft-l2 with epsilon -0.1")
def soft_l2_negative(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["model"].update(potential="soft-l2", epsilon=-0.1))


@model_case("speed is the string 'true'")
def speed_string(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["model"].update(speed="true"))


@model_case("missing array layer1.scale_weights")
def missing_array(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.pop("layer1.scale_weights"))


@model_case("extra unknown array")
def extra_array(c: Ctx) -> Path:
    return _edited(c, lambda h, a: a.update({"evil": np.ones(3)}))


@model_case("format_version 99")
def format_99(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["format_version"] = 99
    return c.raw_model(h, a)


@model_case('format_version "1" (a string)')
def format_string(c: Ctx) -> Path:
    h, a = c.base.model_content()
    h["format_version"] = "1"
    return c.raw_model(h, a)


def _pickled_npz(c: Ctx) -> Path:
    path = c.path("payload.npz")
    np.savez(path, positions=object_array(TouchOnUnpickle(c.marker)), allow_pickle=True)
    return path


@model_case("source.spec -> a pickled .npz", valid=("check", "export"))
def source_pickle(c: Ctx) -> Path:
    spec = str(_pickled_npz(c))
    return _edited(c, lambda h, a: h["source"].update(spec=spec))


@model_case("source.spec -> a pickled .npz, no 'data' record", valid=("export",))
def source_pickle_no_data(c: Ctx) -> Path:
    spec = str(_pickled_npz(c))
    return _edited(c, lambda h, a: (h["source"].update(spec=spec), h.pop("data")))


@model_case("source.spec -> /dev/zero", valid=("check", "export"))
def source_dev_zero(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["source"].update(spec="/dev/zero"))


@model_case("source.spec -> /dev/zero, no 'data' record", valid=("export",))
def source_dev_zero_no_data(c: Ctx) -> Path:
    return _edited(c, lambda h, a: (h["source"].update(spec="/dev/zero"), h.pop("data")))


@model_case("source.spec -> /etc/passwd", valid=("check", "export"))
def source_passwd(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["source"].update(spec="/etc/passwd"))


@model_case("data.max_length = 10**12")
def data_max_length(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["data"].update(max_length=10**12))


@model_case("data: lo > hi")
def data_lo_above_hi(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["data"].update(lo=h["data"]["hi"], hi=h["data"]["lo"]))


@model_case("data.dt NaN")
def data_dt_nan(c: Ctx) -> Path:
    return _edited(c, lambda h, a: h["data"].update(dt=float("nan")))


@model_case("truncated model file")
def truncated_model(c: Ctx) -> Path:
    data = c.base.model.read_bytes()
    return c.write("m.sdsef", data[: len(data) // 2])


@model_case("one flipped byte")
def flipped_byte(c: Ctx) -> Path:
    data = bytearray(c.base.model.read_bytes())
    data[len(data) // 2] ^= 0x40
    return c.write("m.sdsef", bytes(data))


@model_case("magic + random bytes")
def random_model(c: Ctx) -> Path:
    return c.write("m.sdsef", MODEL_MAGIC + rng(5).bytes(4096))


@model_case("magic + random bytes + valid checksum")
def random_model_sealed(c: Ctx) -> Path:
    data = MODEL_MAGIC + rng(6).bytes(4096)
    return c.write("m.sdsef", data + hashlib.sha256(data).digest())


@model_case("empty model file")
def empty_model(c: Ctx) -> Path:
    return c.write("m.sdsef", b"")


@model_case("model is a FIFO")
def fifo_model(c: Ctx) -> Path:
    path = c.path("m.sdsef")
    os.mkfifo(path)
    return path


@model_case("model is a symlink to /dev/zero")
def dev_zero_model(c: Ctx) -> Path:
    path = c.path("m.sdsef")
    os.symlink("/dev/zero", path)
    return path


@model_case("model is a folder")
def folder_model(c: Ctx) -> Path:
    path = c.path("m.sdsef")
    path.mkdir()
    return path


# -- export and output collisions --------------------------------------------------------


def _copies(c: Ctx) -> tuple[str, str]:
    """Copies of the base data and model in the case folder (so the originals stay safe)."""
    data, model = c.path("a.npy"), c.path("m.sdsef")
    shutil.copyfile(c.base.npy, data)
    shutil.copyfile(c.base.model, model)
    return str(data), str(model)


@case("export --name 'a;b'")
def export_bad_name(c: Ctx) -> list[Run]:
    _, m = _copies(c)
    return [Run(["export", m, "--c", "OUTDIR", "--name", "a;b"])]


@case("export --c naming an existing regular file")
def export_onto_file(c: Ctx) -> list[Run]:
    _, m = _copies(c)
    target = c.write("existing.txt", "keep me\n")
    return [Run(["export", m, "--c", str(target)])]


@case("export: OUTDIR/sdsef_model.c is a symlink to the model")
def export_symlink_to_model(c: Ctx) -> list[Run]:
    _, m = _copies(c)
    outdir = c.path("outdir")
    outdir.mkdir()
    os.symlink("../m.sdsef", outdir / "sdsef_model.c")
    return [Run(["export", m, "--c", str(outdir)])]


@case("export: OUTDIR/sdsef_model.h is a symlink to the model")
def export_header_symlink_to_model(c: Ctx) -> list[Run]:
    _, m = _copies(c)
    outdir = c.path("outdir")
    outdir.mkdir()
    os.symlink("../m.sdsef", outdir / "sdsef_model.h")
    return [Run(["export", m, "--c", str(outdir)])]


def _collision(label: str, argv: Callable[[Ctx, str, str], list[str]], id: str) -> None:
    def build(c: Ctx) -> list[Run]:
        data, model = _copies(c)
        return [Run(argv(c, data, model))]

    _register(f"collision: {label}", build, id)


def _link_to_data(c: Ctx, data: str) -> str:
    link = c.path("link.sdsef")
    os.symlink(data, link)
    return str(link)


def _existing_folder(c: Ctx) -> str:
    folder = c.path("existing")
    folder.mkdir()
    return str(folder)


for _label, _argv, _id in [
    ("fit a.npy --out a.npy", lambda c, a, m: ["fit", a, "--dt", DT, "--out", a, *SMALL_FIT], "out_is_data"),
    ("evaluate m --json m", lambda c, a, m: ["evaluate", m, "--json", m], "evaluate_json_is_model"),
    (
        "evaluate m a.npy --json a.npy",
        lambda c, a, m: ["evaluate", m, a, "--dt", DT, "--json", a],
        "evaluate_json_is_data",
    ),
    (
        "check m --json m",
        lambda c, a, m: ["check", m, "--starts", "200", "--far", "20", "--json", m],
        "check_json_is_model",
    ),
    ("plot m --out m", lambda c, a, m: ["plot", m, "--out", m], "plot_out_is_model"),
    ("plot m a.npy --out a.npy", lambda c, a, m: ["plot", m, a, "--dt", DT, "--out", a], "plot_out_is_data"),
    (
        "fit --out LINK, LINK -> a.npy",
        lambda c, a, m: ["fit", a, "--dt", DT, "--out", _link_to_data(c, a), *SMALL_FIT],
        "out_is_link_to_data",
    ),
    (
        "fit --out an existing folder",
        lambda c, a, m: ["fit", a, "--dt", DT, "--out", _existing_folder(c), *SMALL_FIT],
        "out_is_folder",
    ),
    (
        "fit --out in a folder that does not exist",
        lambda c, a, m: ["fit", a, "--dt", DT, "--out", "no/such/x.sdsef", *SMALL_FIT],
        "out_in_missing_folder",
    ),
    (
        "fit --out /proc/x.sdsef",
        lambda c, a, m: ["fit", a, "--dt", DT, "--out", "/proc/x.sdsef", *SMALL_FIT],
        "out_in_proc",
    ),
    (
        "fit --checkpoint a.npy",
        lambda c, a, m: ["fit", a, "--dt", DT, "--out", "OUT.sdsef", "--checkpoint", a, *SMALL_FIT],
        "checkpoint_is_data",
    ),
    (
        "fit --checkpoint = --out",
        lambda c, a, m: ["fit", a, "--dt", DT, "--out", "OUT.sdsef", "--checkpoint", "OUT.sdsef", *SMALL_FIT],
        "checkpoint_is_out",
    ),
]:
    _collision(_label, _argv, _id)


# ----------------------------------------------------------------------------- the resource section
#
# Cases of ``--resources`` (issue 24): every count a file declares, every
# special file in place of an input or an output, and legitimate large work,
# each run under RLIMIT_AS and a wall limit (see the module docstring).

SPECIAL_INPUTS = ("fifo", "dev-zero", "socket", "link-to-fifo")
SPECIAL_OUTPUTS = ("fifo", "link-to-fifo", "socket", "dev-stdout", "proc-self-fd-1")
CONTROL_WALL = 60.0  # legitimate work the user asked for (a fit, a full check): not held to the 10 s
SWEEP_FIT = "[fit]\nsteps = 1\n\n[model]\nn_layers = 2\nn_features = 4\n"
CHECK = ["--starts", "200", "--far", "20"]
JSON_ROOM = (1 << 20) - 8192  # header text that stays under the 1 MiB header cap with the base model's header


def special(c: Ctx, name: str, kind: str) -> Path:
    """A file that is not a regular one at ``c.path(name)``: never a device node (only a link to /dev/zero)."""
    path = c.path(name)
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "dev-zero":
        os.symlink("/dev/zero", path)
    elif kind == "link-to-fifo":
        os.mkfifo(c.path(name + ".fifo"))
        os.symlink(name + ".fifo", path)
    elif kind == "socket":
        here = os.getcwd()
        os.chdir(c.folder)  # a relative name: AF_UNIX paths are limited to 108 bytes
        try:
            with socket.socket(socket.AF_UNIX) as sock:
                sock.bind(name)
        finally:
            os.chdir(here)
    else:
        raise ValueError(kind)
    return path


def special_output(c: Ctx, name: str, kind: str) -> str:
    """An output path that is not a regular file: a FIFO, a socket, a link to a FIFO, or the run's own stdout."""
    if kind == "dev-stdout":
        return "/dev/stdout"  # the child's stdout is its log file: nothing real is written to
    if kind == "proc-self-fd-1":
        return "/proc/self/fd/1"
    return str(special(c, name, kind))


def sweep_spec(c: Ctx, body: str = SWEEP_FIT, data: str | None = None, name: str = "grid.toml") -> Path:
    """A sweep spec over a copy of the base data (``data``: the data line instead) and ``body``."""
    if data is None:
        shutil.copyfile(c.base.npy, c.path("d.npy"))
        data = 'data = [{spec = "d.npy", dt = 0.02, name = "d"}]'
    return c.write(name, f"{data}\nseeds = [0]\n\n{body}" if "seeds" not in body else f"{data}\n{body}")


def sweep_stems(spec: Path) -> list[str]:
    """The cell stems of ``spec`` as the sweep names them (so a hostile record can sit where one is read)."""
    from sdsef.sweep.cells import cells_of
    from sdsef.sweep.spec import parse_spec

    return [cell.stem for cell in cells_of(parse_spec(spec.read_text(), spec))]


def sweep_run(spec: Path | str, out: str = "OUT", **how) -> Run:
    return Run(["sweep", str(spec), "--out", out, "-q"], **how)


@case("resource control: base model evaluated and checked (legitimate)", resource=True)
def res_control_model(c: Ctx) -> list[Run]:
    m = str(c.base.model)
    return [Run(["evaluate", m], True, wall=CONTROL_WALL), Run(["check", m, *CHECK], True, wall=CONTROL_WALL)]


@case("resource control: base .npy fitted and evaluated (legitimate)", resource=True)
def res_control_data(c: Ctx) -> list[Run]:
    return [Run(argv, True, wall=CONTROL_WALL) for argv in (r.argv for r in data_runs(c.base.npy, c.base.model,
            True, ("fit", "evaluate")))]  # fmt: skip


# -- model headers declaring huge work ---------------------------------------------------


def _data_record(**values) -> Callable[[Ctx], Path]:
    return lambda c: _edited(c, lambda h, a: h["data"].update(values))


for _id, _label, _values in [
    ("max_length_1e6_dt_1e_9", "max_length 10**6, dt 1e-9 (hours of check)", dict(max_length=10**6, dt=1e-9)),
    ("dt_1e_300", "dt 1e-300", dict(dt=1e-300)),
    ("dt_1e300", "dt 1e300", dict(dt=1e300)),
    ("dt_0", "dt 0", dict(dt=0.0)),
    ("dt_negative", "dt -0.02", dict(dt=-0.02)),
    ("box_nan", "data box lo NaN", dict(lo=[float("nan")] * 2)),
    ("box_1e300", "data box +-1e300", dict(lo=[-1e300] * 2, hi=[1e300] * 2)),
]:
    model_case(f"model data record: {_label}", id=f"res_data_{_id}", resource=True)(_data_record(**_values))

# Records within every cap: legitimate, their work bounded by the check's budget (the horizon is
# min(20 x max_length, 600,000) steps); a certificate that fails on them (exit 1) is an honest verdict.
for _id, _label, _values in [
    ("max_length_1e6", "max_length 10**6, dt 0.02 (within the caps)", dict(max_length=10**6)),
    ("box_1e12", "data box +-1e12 (within the magnitude cap)", dict(lo=[-1e12] * 2, hi=[1e12] * 2)),
]:
    model_case(f"model data record: {_label}", valid=("evaluate", "check"), id=f"res_data_{_id}", resource=True)(
        _data_record(**_values)
    )


# Valid by every structure cap (K <= 256, m <= 4096): finishing within the caps or a one-line refusal
# (a cap on the work itself) are both right; running past the wall limit is not.
def _k256(c: Ctx, n: int) -> list[Run]:
    return [Run(r.argv, True, lenient=True) for r in model_runs(c.model(*wide_model(c, n, 256, 4096)), ("all",),
            ("evaluate", "check"))]  # fmt: skip


for _n in (2, 4):
    _register(f"model: K=256 layers x m=4096 features, n={_n} (valid, huge)", lambda c, n=_n: _k256(c, n),
              f"res_k256_m4096_n{_n}", resource=True)  # fmt: skip


def _header_extra(text: str) -> Callable[[Ctx], Path]:
    """The base model with ``extra`` written as the raw JSON ``text``."""

    def build(c: Ctx) -> Path:
        h, a = c.base.model_content()
        h["extra"] = "EXTRA"
        return c.raw_model(h, a, edits=[('"EXTRA"', text)])

    return build


_k = JSON_ROOM // 2
for _id, _label, _text, _valid in [
    ("quotes", 'a string of 500 K escaped quotes \\"', '"' + '\\"' * _k + '"', True),
    ("backslashes", "a string of 500 K escaped backslashes", '"' + "\\\\" * _k + '"', True),
    ("depth_31", "nesting depth 31 in all", "[" * 30 + "]" * 30, True),
    ("depth_32", "nesting depth 32 in all (the cap)", "[" * 31 + "]" * 31, True),
    ("depth_33", "nesting depth 33 in all (beyond the cap)", "[" * 32 + "]" * 32, False),
    ("depth_500k", "nesting 500 K deep", "[" * _k + "]" * _k, False),
    ("empty_strings", '300 K empty strings ["",...]', "[" + '"",' * (JSON_ROOM // 3) + '""]', True),
]:
    model_case(f"model header 1 MiB: {_label}", valid=("all",) if _valid else (), id=f"res_header_{_id}",
               resource=True)(_header_extra(_text))  # fmt: skip


for _id, _label, _head in [
    ("unterminated_backslashes", 'unterminated string of backslashes {"a": "\\\\\\...', '{"a": "' + "\\" * JSON_ROOM),
    ("unterminated_strings", 'many unterminated strings {"a"a"a...', "{" + '"a' * (JSON_ROOM // 2)),
    ("only_quotes", "1 MiB of double quotes", '"' * JSON_ROOM),
    ("only_brackets", "1 MiB of [", "[" * JSON_ROOM),
    ("escaped_quotes_open", 'an unterminated string of \\" ["\\"\\"...', '["' + '\\"' * (JSON_ROOM // 2)),
]:
    model_case(f"model header 1 MiB: {_label}", id=f"res_header_{_id}", resource=True)(
        lambda c, head=_head: c.write("m.sdsef", seal(head.encode()))
    )


# -- data files declaring huge counts -----------------------------------------------------


def _zip(c: Ctx, members: dict[str, bytes], name: str = "x.npz") -> Path:
    path = c.path(name)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        for member, data in members.items():
            zf.writestr(member, data)
    return path


for _id, _shape in [("0_1e15_2", (0, 10**15, 2)), ("1e9_0_3", (10**9, 0, 3)), ("1e15_0_2", (10**15, 0, 2))]:
    data_case(f".npy: zero bytes, shape {_shape}", id=f"res_npy_{_id}", resource=True)(
        lambda c, s=_shape: c.write("x.npy", npy_header(str(s)))
    )
    data_case(f".npz: positions of zero bytes, shape {_shape}", id=f"res_npz_{_id}", resource=True)(
        lambda c, s=_shape: _zip(c, {"positions.npy": npy_header(str(s)), "dt.npy": _npy_bytes(np.float64(0.02))})
    )


@data_case(".npz: valid positions, time of zero bytes shape (0, 10**15)", resource=True)
def res_npz_time_zero_bytes(c: Ctx) -> Path:
    return _zip(c, {"positions.npy": _npy_bytes(c.base.positions), "time.npy": npy_header(str((0, 10**15)))})


def _ragged(c: Ctx, indices, extra: dict[str, bytes] | None = None) -> Path:
    demos = [c.base.positions[i % 3] for i in range(len(indices))]
    members = {f"positions_{i}.npy": _npy_bytes(d) for i, d in zip(indices, demos)}
    return _zip(c, {**members, "dt.npy": _npy_bytes(np.float64(0.02)), **(extra or {})})


@data_case(".npz: ragged, only positions_999999999", resource=True)
def res_ragged_one_huge_index(c: Ctx) -> Path:
    return _ragged(c, [999_999_999])


@data_case(".npz: ragged positions_0, positions_1, positions_999999999", resource=True)
def res_ragged_gap_index(c: Ctx) -> Path:
    return _ragged(c, [0, 1, 999_999_999])


@data_case(".npz: 10**5 empty members positions_0 ... positions_99999 (shape (0, 2))", resource=True)
def res_ragged_1e5_empty(c: Ctx) -> Path:
    empty = _npy_bytes(np.zeros((0, 2)))
    return _zip(c, {f"positions_{i}.npy": empty for i in range(10**5)})


@data_case(".npz: valid positions beside 10**5 empty unused members (beyond MAX_NPZ_MEMBERS)", resource=True)
def res_npz_1e5_unused(c: Ctx) -> Path:
    empty = _npy_bytes(np.zeros(0))
    return _zip(c, {"positions.npy": _npy_bytes(c.base.positions), **{f"u{i}.npy": empty for i in range(10**5)}})


@data_case(".npz: ragged, time_1 with a 1e9 s gap", resource=True)
def res_ragged_time_gap(c: Ctx) -> Path:
    t = c.base.times[1].copy()
    t[-1] = t[-2] + 1e9
    return _ragged(c, [0, 1], {"time_0.npy": _npy_bytes(c.base.times[0]), "time_1.npy": _npy_bytes(t)})


@data_case(".npz: time stamps spanning 1e15 s", resource=True)
def res_time_span_1e15(c: Ctx) -> Path:
    return _npz_with_time(c, np.tile(np.linspace(0.0, 1e15, 60), (3, 1)))


@data_case(".npz: time 1e9 s gap in every demo", resource=True)
def res_time_gap_1e9_all(c: Ctx) -> Path:
    t = c.base.times.copy()
    t[:, 30:] += 1e9
    return _npz_with_time(c, t)


# -- CSV ----------------------------------------------------------------------------------


@data_case("CSV: a 1 MiB line of double quotes", resource=True)
def res_csv_quote_line(c: Ctx) -> Path:
    return c.write("x.csv", "demo,t,x,y\n" + '"' * (1 << 20) + "\n" + "".join(_base_csv_lines(c)[1:]))


@data_case('CSV: a line just under 1 MiB of "",', resource=True)
def res_csv_empty_quoted(c: Ctx) -> Path:
    return c.write("x.csv", "demo,t,x,y\n" + '"",' * ((1 << 20) // 3 - 2) + '""\n')


@data_case("CSV: an open quote, then 4 M lines inside it", resource=True)
def res_csv_open_quote_long(c: Ctx) -> Path:
    return c.write("x.csv", 'demo,t,x,y\n0,"' + "a\n" * (4 << 20))


@data_case("CSV: a million demos of one row each", resource=True)
def res_csv_million_demos(c: Ctx) -> Path:
    return c.write("x.csv", "demo,t,x,y\n" + "".join(f"{i},0,1,2\n" for i in range(10**6)))


@data_case("CSV: demo ids nan", resource=True)
def res_csv_demo_nan(c: Ctx) -> Path:
    lines = _base_csv_lines(c)
    return c.write("x.csv", lines[0] + "".join("nan," + line.split(",", 1)[1] for line in lines[1:]))


@data_case("CSV: demo ids nan, inf, -0, 1e300", resource=True)
def res_csv_demo_odd_ids(c: Ctx) -> Path:
    lines, ids = _base_csv_lines(c), ("nan", "inf", "-0", "1e300")
    body = "".join(f"{ids[k % 4]}," + line.split(",", 1)[1] for k, line in enumerate(lines[1:]))
    return c.write("x.csv", lines[0] + body)


# -- special files as every input and every output ------------------------------------------


def _special_input_runs(c: Ctx, role: str, kind: str) -> list[Run]:
    if role == "model":
        m = str(special(c, "m.sdsef", kind))
        return [Run(["evaluate", m]), Run(["check", m, *CHECK])]
    if role == "data":
        d = str(special(c, "x.npy", kind))
        return [Run(argv) for argv in (r.argv for r in data_runs(Path(d), c.base.model, False, ("fit", "evaluate")))]
    if role == "source":
        spec = str(special(c, "x.npy", kind))
        return [Run(["evaluate", str(_edited(c, lambda h, a: h["source"].update(spec=spec)))])]
    if role == "reference":
        ref = str(special(c, "ref.md", kind))
        return [Run(["bench", "lasa", "--shapes", "Angle", "--steps", "1", "--starts", "10", "--out", "OUT",
                     "--reference", ref, "-q"])]  # fmt: skip
    if role == "spec":
        return [sweep_run(special(c, "grid.toml", kind))]
    spec = sweep_spec(c)  # role "cells": the done-record the sweep reads first
    (cells := c.path("OUT") / "cells").mkdir(parents=True)
    special(c, f"OUT/cells/{sweep_stems(spec)[0]}.json", kind)
    assert cells.is_dir()
    return [sweep_run(spec, str(c.path("OUT")), lenient=True, wall=CONTROL_WALL)]


for _role in ("model", "data", "source", "reference", "spec", "cells"):
    for _kind in SPECIAL_INPUTS:
        _register(f"{_kind} as the {_role} input", lambda c, r=_role, k=_kind: _special_input_runs(c, r, k),
                  f"res_in_{_role}_{_kind}", resource=True)  # fmt: skip


def _special_output_run(c: Ctx, role: str, kind: str) -> Run:
    m, d = str(c.base.model), str(c.base.npy)
    out = special_output(c, "out", kind)
    argv = {
        "fit": ["fit", d, "--dt", DT, "--out", out, *SMALL_FIT],
        "evaluate": ["evaluate", m, "--json", out],
        "check": ["check", m, *CHECK, "--json", out],
        "plot": ["plot", m, "--out", out],
        "export": ["export", m, "--c", out],
    }.get(role)
    return Run(argv) if argv else sweep_run(sweep_spec(c), out)


for _role, _kinds in [(r, SPECIAL_OUTPUTS) for r in ("fit", "evaluate", "check", "plot")] + [
    ("export", ("fifo", "dev-stdout")),
    ("sweep", ("fifo", "dev-stdout")),
]:
    for _kind in _kinds:
        _register(f"{_kind} as the {_role} output", lambda c, r=_role, k=_kind: [_special_output_run(c, r, k)],
                  f"res_out_{_role}_{_kind}", resource=True)  # fmt: skip


# -- sweep specs declaring huge work -------------------------------------------------------


def _grid(*lengths: int) -> str:
    """seeds, [fit] steps and lr, [model] n_layers lists of the given lengths (one cell each)."""
    fields = [("seeds", "{}"), ("steps", "{}"), ("lr", "0.00{}"), ("n_layers", "{}")]
    lists = {f: "[" + ", ".join(fmt.format(i + 1) for i in range(n)) + "]" for (f, fmt), n in zip(fields, lengths)}
    text = f"seeds = {lists['seeds']}\n[fit]\n"
    text += "".join(f"{f} = {lists[f]}\n" for f in ("steps", "lr") if f in lists)
    return text + ("[model]\n" + f"n_layers = {lists['n_layers']}\n" if "n_layers" in lists else "")


for _id, _label, _lengths, _missing in [
    ("cells_1e6", "10**6 cells (1000 seeds x 1000 steps)", (1000, 1000), False),
    ("cells_1e6_1", "10**6 + 1000 cells", (1001, 1000), False),
    ("cells_1e12", "10**12 cells (4 lists of 1000)", (1000, 1000, 1000, 1000), False),
    ("cells_1e6_missing_data", "10**6 cells of a missing data file", (1000, 1000), True),
]:
    _register(f"sweep spec: {_label}", lambda c, n=_lengths, miss=_missing: [sweep_run(sweep_spec(
              c, _grid(*n), 'data = [{spec = "missing.npy", dt = 0.02}]' if miss else None))],
              f"res_sweep_{_id}", resource=True)  # fmt: skip

for _id, _seed, _lenient in [("2_63_1", 2**63 - 1, True), ("2_64", 2**64, False), ("1e30", 10**30, False),
                             ("minus_1", -1, False)]:  # fmt: skip
    _register(f"sweep spec: seeds = [{_seed}]", lambda c, s=_seed, ok=_lenient: [sweep_run(sweep_spec(
              c, f"seeds = [{s}]\n{SWEEP_FIT}"), lenient=ok, wall=CONTROL_WALL if ok else None)],
              f"res_sweep_seed_{_id}", resource=True)  # fmt: skip


@case("sweep spec: seeds nested 10**4 levels deep [[[...0...]]]", resource=True)
def res_sweep_nested_arrays(c: Ctx) -> list[Run]:
    return [sweep_run(sweep_spec(c, "seeds = " + "[" * 10**4 + "0" + "]" * 10**4 + "\n" + SWEEP_FIT))]


@case("sweep spec: [fit] steps as inline tables nested 10**4 levels deep", resource=True)
def res_sweep_nested_tables(c: Ctx) -> list[Run]:
    return [sweep_run(sweep_spec(c, "[fit]\nsteps = " + "{a = " * 10**4 + "1" + "}" * 10**4 + "\n"))]


@case("sweep: cells/ done-record of 10**6 nested JSON arrays", resource=True)
def res_sweep_nested_record(c: Ctx) -> list[Run]:
    spec = sweep_spec(c)
    (c.path("OUT") / "cells").mkdir(parents=True)
    c.write(f"OUT/cells/{sweep_stems(spec)[0]}.json", "[" * 10**6 + "]" * 10**6)
    return [sweep_run(spec, str(c.path("OUT")), lenient=True, wall=CONTROL_WALL)]


# -- legitimate large work ---------------------------------------------------------------

LARGE_WALL = 300.0


@case(f"legitimate: evaluate 3 demos x 30,000 samples, n=3, dt 0.001 (wall limit {LARGE_WALL:g} s)", resource=True)
def res_large_recording(c: Ctx) -> list[Run]:
    header, arrays = wide_model(c, 3)
    model = c.model(header, arrays)
    s = np.linspace(0.0, 1.0, 30_000)[:, None]
    starts = np.array([[0.9, -0.5, 0.3], [-0.8, 0.7, -0.2], [0.4, 0.9, -0.9]])
    path = c.path("large.npz")
    np.savez(path, positions=np.stack([x0 * (1 - s) ** 2 for x0 in starts]), dt=0.001)
    return [Run(["evaluate", str(model), str(path)], True, wall=LARGE_WALL)]


# ----------------------------------------------------------------------------- running


def child_env(capped: bool = False) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("SDSEF_NO_CACHE", None)  # keep XLA's compilation cache: much faster
    env.pop("SDSEF_DEBUG", None)  # the real behaviour: internal errors as one line
    env["MPLBACKEND"] = "Agg"
    if capped:
        # glibc gives each thread that mallocs its own 64 MiB arena of address
        # space (up to 8 per core): on a many-core machine XLA's thread pool alone
        # would reserve gigabytes it never touches. Two arenas cost nothing here.
        env.setdefault("MALLOC_ARENA_MAX", "2")
    return env


def address_space_cap(limit_mb: float) -> Callable[[], None]:
    """A ``preexec_fn`` setting the child's ``RLIMIT_AS`` (soft and hard) to ``limit_mb`` MiB."""
    limit = int(limit_mb * 2**20)

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return apply


@dataclass
class Outcome:
    exit: int | str  # the exit status, or "timeout" / "killed: ..." / "signal N"
    rss_kib: int
    seconds: float
    stdout: str
    stderr: str
    cpu_seconds: float = 0.0  # user + system time of the child (wait4)
    vm_peak_kib: int = 0  # VmPeak (address space) at the watcher's last look, every 0.2 s


def vm_peak_kib(pid: int) -> int:
    """``VmPeak`` of ``pid`` in KiB (0 when it cannot be read: the process is gone or a zombie)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmPeak:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def execute(
    argv: list[str], cwd: Path, log: Path, timeout: float, mem_limit_mb: float, as_limit_mb: float | None = None
) -> Outcome:
    """Run ``python -m sdsef ARGV``; peak RSS from ``wait4``; killed past ``timeout`` or ``mem_limit_mb``.

    ``as_limit_mb``: the child's address space is capped there (``RLIMIT_AS``),
    so an allocation beyond it fails inside the child instead of being killed.
    """
    out_path, err_path = Path(f"{log}.out"), Path(f"{log}.err")
    capped = as_limit_mb is not None
    with open(out_path, "wb") as out, open(err_path, "wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sdsef", *argv],
            cwd=cwd, stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=child_env(capped), start_new_session=True,
            preexec_fn=address_space_cap(as_limit_mb) if as_limit_mb is not None else None,
        )  # fmt: skip
    start = time.monotonic()
    lock, exited = threading.Lock(), threading.Event()
    killed: list[str] = []
    vm_peak = [0]

    def kill(reason: str) -> None:
        with lock:
            if not exited.is_set() and not killed:
                killed.append(reason)
                os.killpg(proc.pid, signal.SIGKILL)

    def watch() -> None:
        page = os.sysconf("SC_PAGE_SIZE")
        while not exited.wait(0.2):
            if time.monotonic() - start > timeout:
                kill("timeout")
            vm_peak[0] = max(vm_peak[0], vm_peak_kib(proc.pid))
            try:
                rss = int(Path(f"/proc/{proc.pid}/statm").read_text().split()[1]) * page
            except (OSError, IndexError, ValueError):
                continue
            if rss > mem_limit_mb * 2**20:
                kill(f"killed: RSS > {mem_limit_mb:.0f} MB")

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    # Wait without reaping, so that the watcher can never signal a recycled pid, then reap with wait4.
    os.waitid(os.P_PID, proc.pid, os.WEXITED | os.WNOWAIT)
    with lock:
        exited.set()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = code = os.waitstatus_to_exitcode(status)  # Popen must not wait for it again
    watcher.join()
    seconds = time.monotonic() - start
    if killed:
        exit: int | str = killed[0]
    elif code < 0:
        exit = f"signal {-code}"
    else:
        exit = code
    read = lambda p: p.read_bytes().decode("utf-8", "backslashreplace")
    cpu = usage.ru_utime + usage.ru_stime
    return Outcome(exit, usage.ru_maxrss, seconds, read(out_path), read(err_path), cpu, vm_peak[0])


def snapshot(roots: list[Path]) -> dict[str, tuple]:
    """``path -> (kind, ...)`` of everything under ``roots``, via lstat: no symlink followed, no FIFO opened."""
    seen: dict[str, tuple] = {}

    def visit(path: Path) -> None:
        try:
            info = os.lstat(path)
        except OSError:
            return
        mode = stat.S_IMODE(info.st_mode)
        if stat.S_ISLNK(info.st_mode):
            seen[str(path)] = ("link", os.readlink(path))
        elif stat.S_ISDIR(info.st_mode):
            if path not in roots:
                seen[str(path)] = ("dir", mode)
            for child in sorted(os.listdir(path)):
                visit(path / child)
        elif stat.S_ISREG(info.st_mode):
            digest = hashlib.sha256()
            with open(path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    digest.update(block)
            seen[str(path)] = ("file", info.st_size, digest.hexdigest(), mode)
        else:
            seen[str(path)] = ("special", stat.S_IFMT(info.st_mode), mode)

    for root in roots:
        visit(root)
    return seen


def shown(text: str) -> str:
    """``text`` printable: a non-UTF-8 byte of a file name as \\xNN."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


@dataclass
class Change:
    kind: str  # created, modified, deleted
    path: str  # as shown
    input: bool  # in an input folder (the case's corpus folder or the base files), not the run's own folder

    def __str__(self) -> str:
        if not self.input:
            return {"created": "+", "modified": "~", "deleted": "-"}[self.kind] + self.path
        if self.kind == "created":
            return f"+{self.path} (next to the input)"
        return f"INPUT {self.kind.upper()}: {self.path}"


def verdict(row: dict, run: Run) -> str:
    """The resource section's verdict on one run (see the module docstring): ``PASS`` or ``FAIL: why``."""
    exit = row["exit"]
    if row["code_ran"]:
        return "FAIL: code ran"
    if row["inputs_changed"] and not run.lenient:  # lenient rows: a sweep replacing its own cells/ records
        return "FAIL: input modified"
    if isinstance(exit, str):  # "timeout", "killed: RSS > ...", "signal N", "runner error: ..."
        return f"FAIL: {exit}"
    if row["traceback"]:
        return "FAIL: traceback"
    if exit == 2:
        if not row["one_line_error"]:
            return f"FAIL: {row['stderr_lines']} stderr lines"
        if "out of memory" in row["last_line"]:
            return "FAIL: memory (MemoryError under the cap)"
        if "internal error" in row["last_line"]:
            return "FAIL: internal error"
        return "FAIL: exit 2 on a legitimate input" if run.valid and not run.lenient else "PASS"
    if exit in (0, 1):
        return "PASS" if run.valid or run.lenient else f"FAIL: exit {exit} on a hostile input"
    return f"FAIL: exit {exit}"


class Runner:
    def __init__(self, out: Path, base: Base, timeout: float, mem_limit_mb: float, as_limit_mb: float | None = None):
        self.out, self.base, self.timeout, self.mem_limit_mb = out, base, timeout, mem_limit_mb
        self.as_limit_mb = as_limit_mb  # set: the resource section (an address-space cap and a verdict per run)
        self.lock = threading.Lock()
        self.done = 0
        self.total = 0

    def short(self, path: str, case_folder: Path, cwd: Path) -> str:
        """A path as shown in the table: relative to the run's folder, the case's folder, or DIR."""
        for root, prefix in ((cwd, ""), (case_folder, ""), (self.base.folder, "base/"), (self.out, "")):
            root = str(root) + os.sep
            if path.startswith(root):
                return shown(prefix + path[len(root) :])
        return shown(path)

    def run_case(self, cdef: CaseDef, ctx: Ctx, runs: list[Run]) -> list[dict]:
        return [self.run_one(cdef, ctx, k, run) for k, run in enumerate(runs)]

    def run_one(self, cdef: CaseDef, ctx: Ctx, k: int, run: Run) -> dict:
        name = f"{k}-{run.argv[0]}"
        cwd = self.out / "runs" / cdef.id / name
        cwd.mkdir(parents=True, exist_ok=True)
        watched = [cwd, ctx.folder, self.base.folder]
        ctx.marker.unlink(missing_ok=True)
        before = snapshot(watched)
        try:
            log = self.out / "logs" / f"{cdef.id}.{name}"
            outcome = execute(run.argv, cwd, log, run.wall or self.timeout, self.mem_limit_mb, self.as_limit_mb)
        except Exception as e:  # the runner itself failed (cannot start a process, ...): record it, go on
            outcome = Outcome(f"runner error: {e}", 0, 0.0, "", "")
        after = snapshot(watched)
        code_ran = ctx.marker.exists()

        changes = []
        for path in sorted(set(before) | set(after)):
            if before.get(path) == after.get(path):
                continue
            kind = "created" if path not in before else "deleted" if path not in after else "modified"
            is_input = not path.startswith(str(cwd) + os.sep)
            changes.append(Change(kind, self.short(path, ctx.folder, cwd), is_input))

        err_lines = [line for line in outcome.stderr.splitlines() if line.strip()]
        out_lines = [line for line in outcome.stdout.splitlines() if line.strip()]
        message = err_lines[-1] if err_lines else f"(stdout) {out_lines[-1]}" if out_lines else ""
        full_message = message
        for root, prefix in ((cwd, ""), (ctx.folder, ""), (self.base.folder, "base/"), (self.out, "DIR/")):
            message = message.replace(str(root) + os.sep, prefix)
        ok_exit = outcome.exit in (0, 1) if run.valid else outcome.exit == 2
        row = {
            "case": cdef.id,
            "input": cdef.label,
            "command": "sdsef " + " ".join(shlex.quote(self.short(a, ctx.folder, cwd)) for a in run.argv),
            "argv": [shown(a) for a in run.argv],
            "expected": "0 or 1" if run.valid else "2",
            "exit": outcome.exit,
            "unexpected_exit": not ok_exit,
            "message": shown(message)[:100],
            "last_line": shown(full_message),
            "traceback": "Traceback" in outcome.stderr,
            "one_line_error": outcome.exit != 2 or (len(err_lines) == 1 and err_lines[0].startswith("sdsef: error: ")),
            "code_ran": code_ran,
            "changes": [str(c) for c in changes],
            "inputs_changed": [str(c) for c in changes if c.input and c.kind != "created"],
            "left_behind": [str(c) for c in changes if c.kind == "created"] if outcome.exit not in (0, 1) else [],
            "peak_rss_mb": round(outcome.rss_kib / 1024, 1),
            "seconds": round(outcome.seconds, 2),
            "stderr_lines": len(err_lines),
            "first_line": shown(err_lines[0] if err_lines else "")[:160],
            "cpu_seconds": round(outcome.cpu_seconds, 2),
            "vm_peak_mb": round(outcome.vm_peak_kib / 1024, 1),
            "wall_limit": run.wall or self.timeout,
        }
        if self.as_limit_mb is not None:
            row["verdict"] = verdict(row, run)
        with self.lock:
            self.done += 1
            flags = " ".join(
                f
                for f, on in [
                    ("UNEXPECTED", row["unexpected_exit"]),
                    ("TRACEBACK", row["traceback"]),
                    ("CODE-RAN", code_ran),
                    ("INPUT-CHANGED", row["inputs_changed"]),
                ]
                if on
            )
            if "verdict" in row:
                flags = row["verdict"]
            print(
                f"[{self.done}/{self.total}] {cdef.id}: {run.argv[0]} -> {outcome.exit} "
                f"({outcome.seconds:.1f} s, {row['peak_rss_mb']:.0f} MB) {flags}",
                file=sys.stderr,
                flush=True,
            )
        return row


# ----------------------------------------------------------------------------- base and report


def base_demos() -> tuple[np.ndarray, np.ndarray]:
    """3 demos x 60 samples, each bending and converging exactly onto the origin."""
    s = np.linspace(0.0, 1.0, 60)[:, None]
    starts = np.array([[10.0, 2.0], [8.0, -4.0], [-6.0, 9.0]])
    positions = np.stack([x0 * (1 - s) ** 2 + 0.2 * x0[::-1] * np.array([1, -1]) * np.sin(np.pi * s) for x0 in starts])
    times = np.tile(np.arange(60) * 0.02, (3, 1))
    return positions, times


def build_base(out: Path, timeout: float, mem_limit_mb: float, as_limit_mb: float | None = None) -> Base:
    folder = out / "corpus" / "base"
    folder.mkdir(parents=True)
    positions, times = base_demos()
    base = Base(folder, positions, times, folder / "base.npy", folder / "base.npz", folder / "base.csv",
                folder / "base.sdsef")  # fmt: skip
    np.save(base.npy, positions)
    np.savez(base.npz, positions=positions, time=times)
    base.csv.write_text(csv_text(positions, times))
    log = out / "logs" / "base-fit"
    outcome = execute(["fit", str(base.npy), "--dt", DT, "--out", str(base.model), *BASE_FIT], folder, log,
                      timeout, mem_limit_mb, as_limit_mb)  # fmt: skip
    if outcome.exit != 0:
        raise SystemExit(
            f"hostile_inputs: fitting the base model failed (exit {outcome.exit}): {outcome.stderr[-500:]}"
        )
    base.header, base.arrays = read_model_file(base.model)
    return base


def cell(value) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def table(rows: list[dict]) -> list[str]:
    lines = ["| input | command | exit | message | files changed | peak RSS |", "|---|---|---|---|---|---|"]
    for r in rows:
        message = r["message"]
        flags = [f for f, on in [("CODE RAN", r["code_ran"]), ("traceback", r["traceback"]),
                                 (f"{r['stderr_lines']} stderr lines", not r["one_line_error"])] if on]  # fmt: skip
        if flags:
            message = f"**{'; '.join(flags)}** {message}"
        exit = f"**{r['exit']}** (expected {r['expected']})" if r["unexpected_exit"] else r["exit"]
        changes = ", ".join(f"**{c}**" if c.startswith("INPUT") else c for c in r["changes"]) or "none"
        rss = f"{r['peak_rss_mb']:.0f} MB"
        if r["peak_rss_mb"] > RSS_FLAG_MB:
            rss = f"**{rss}**"
        lines.append(
            "| " + " | ".join(cell(v) for v in (r["input"], f"`{r['command']}`", exit, message, changes, rss)) + " |"
        )
    return lines


def resource_table(rows: list[dict]) -> list[str]:
    """The resource section's table: one row per run, its verdict, wall and CPU time, peak RSS and VM."""
    lines = [
        "| input | command | verdict | exit | wall s (limit) | CPU s | peak RSS | peak VM | first stderr line |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        v = r["verdict"] if r["verdict"] == "PASS" else f"**{r['verdict']}**"
        values = (r["input"], f"`{r['command']}`", v, r["exit"], f"{r['seconds']:.1f} ({r['wall_limit']:g})",
                  f"{r['cpu_seconds']:.1f}", f"{r['peak_rss_mb']:.0f} MB", f"{r['vm_peak_mb']:.0f} MB",
                  r["first_line"][:120])  # fmt: skip
        lines.append("| " + " | ".join(cell(v) for v in values) + " |")
    return lines


def resource_summary(rows: list[dict]) -> list[str]:
    """Verdict counts, the failures by symptom, and the largest wall time and RSS."""
    verdicts = Counter(r["verdict"] for r in rows)
    longest = max(rows, key=lambda r: r["seconds"], default=None)
    biggest = max(rows, key=lambda r: r["peak_rss_mb"], default=None)
    lines = [f"- verdicts: {verdicts.get('PASS', 0)} PASS, {sum(verdicts.values()) - verdicts.get('PASS', 0)} FAIL"]
    lines += [f"- {v}: {n}" for v, n in sorted(verdicts.items()) if v != "PASS"]
    if longest and biggest:
        lines.append(f"- longest wall: {longest['seconds']} s ({longest['input']}: {longest['command']})")
        lines.append(f"- max peak RSS: {biggest['peak_rss_mb']} MB ({biggest['input']}: {biggest['command']})")
    return lines


def summarize(rows: list[dict], failures: list[dict], n_cases: int, wall: float) -> tuple[list[str], dict]:
    by_exit = Counter(str(r["exit"]) for r in rows)
    worst = max(rows, key=lambda r: r["peak_rss_mb"], default=None)
    pick = lambda key: [r for r in rows if r[key]]
    summary = {
        "cases": n_cases,
        "build_failures": len(failures),
        "runs": len(rows),
        "by_exit": dict(sorted(by_exit.items())),
        "unexpected_exit": len(pick("unexpected_exit")),
        "tracebacks": len(pick("traceback")),
        "not_one_line_errors": sum(not r["one_line_error"] for r in rows),
        "code_ran": len(pick("code_ran")),
        "inputs_changed": len(pick("inputs_changed")),
        "failed_runs_leaving_files": len(pick("left_behind")),
        "over_rss_flag": sum(r["peak_rss_mb"] > RSS_FLAG_MB for r in rows),
        "over_rss_flag_hostile": sum(r["peak_rss_mb"] > RSS_FLAG_MB and r["expected"] == "2" for r in rows),
        "max_peak_rss_mb": worst["peak_rss_mb"] if worst else None,
        "max_peak_rss_run": f"{worst['input']}: {worst['command']}" if worst else None,
        "wall_seconds": round(wall, 1),
    }
    s = summary
    lines = [
        f"- runs: {s['runs']} over {s['cases']} cases ({s['build_failures']} cases failed to build), {s['wall_seconds']} s",
        "- by exit: " + ", ".join(f"{k}: {v}" for k, v in s["by_exit"].items()),
        f"- unexpected exit (not 2 on a hostile input, not 0/1 on a valid one): {s['unexpected_exit']}",
        f"- tracebacks on stderr: {s['tracebacks']}",
        f"- exit 2 without exactly one `sdsef: error:` line: {s['not_one_line_errors']}",
        f"- CODE RAN (marker created): {s['code_ran']}",
        f"- inputs modified or deleted: {s['inputs_changed']}",
        f"- failing runs that left files behind: {s['failed_runs_leaving_files']}",
        f"- runs over {RSS_FLAG_MB} MB peak RSS: {s['over_rss_flag']} ({s['over_rss_flag_hostile']} of them on hostile inputs)",
        f"- max peak RSS: {s['max_peak_rss_mb']} MB ({s['max_peak_rss_run']})",
    ]
    lines += [f"- build failure: {f['input']}: {f['error']}" for f in failures]
    return lines, summary


def select(cases: list[CaseDef], only: str | None, limit: int | None) -> list[CaseDef]:
    if only:
        needles = [s.strip().lower() for s in only.split(",") if s.strip()]
        cases = [c for c in cases if any(n in c.id.lower() or n in c.label.lower() for n in needles)]
    return cases[:limit] if limit is not None else cases


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="output folder (default: a fresh temporary folder)")
    p.add_argument("--jobs", type=int, default=1, help="cases run side by side (default 1)")
    p.add_argument("--limit", type=int, help="only the first N cases (after --only)")
    p.add_argument(
        "--only", metavar="S", help="only cases whose name or label contains S (comma-separated: any of them)"
    )
    p.add_argument("--resources", action="store_true", help="the resource section (caps, wall time, verdicts)")
    p.add_argument("--timeout", type=float, help="seconds per command (default 120; --resources: 10)")
    p.add_argument("--mem-limit", type=float, default=4096.0, help="MB of RSS at which a command is killed")
    p.add_argument(
        "--as-limit", type=float, default=3072.0, help="--resources: MiB of address space per command (RLIMIT_AS)"
    )
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--build-only", action="store_true", help="build the corpus, run nothing")
    args = p.parse_args(argv)
    if args.timeout is None:
        args.timeout = 10.0 if args.resources else 120.0
    args.error = p.error
    return args


def build_corpus(chosen: list[CaseDef], out: Path, base: Base) -> tuple[list, list[dict]]:
    """Every chosen case's inputs and runs; a builder that fails is recorded, not fatal."""
    built, failures = [], []
    for cdef in chosen:
        ctx = Ctx(out / "corpus" / cdef.id, out / "markers" / cdef.id, base)
        ctx.folder.mkdir(parents=True)
        try:
            runs = cdef.build(ctx)
        except Exception as e:  # one broken builder must not stop the corpus
            failures.append(
                {"case": cdef.id, "input": cdef.label, "error": traceback.format_exception_only(e)[-1].strip()}
            )
            print(f"hostile_inputs: building {cdef.id} failed: {failures[-1]['error']}", file=sys.stderr)
            continue
        if ctx.marker.exists():  # the payload must only fire when a command reads the file
            ctx.marker.unlink()
        built.append((cdef, ctx, runs))
    return built, failures


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    chosen = select([c for c in CASES if c.resource == args.resources], args.only, args.limit)
    if args.list:
        print("\n".join(f"{c.id:34} {c.label}" for c in chosen))
        return 0
    out = args.out or Path(tempfile.mkdtemp(prefix="sdsef-hostile-"))
    if out.exists() and any(out.iterdir()):
        args.error(f"--out {out} is not empty")
    out = out.resolve()
    (out / "logs").mkdir(parents=True)
    (out / "markers").mkdir()
    started = time.monotonic()
    print(f"hostile_inputs: writing to {out}", file=sys.stderr)
    as_limit = args.as_limit if args.resources else None
    # The base fit is legitimate work the user asked for: the caps, but not the 10 s of the resource rows.
    base = build_base(out, max(args.timeout, 300.0), args.mem_limit, as_limit)
    built, failures = build_corpus(chosen, out, base)
    print(f"hostile_inputs: corpus of {len(built)} cases built in {time.monotonic() - started:.0f} s", file=sys.stderr)
    if args.build_only:
        return 1 if failures else 0

    runner = Runner(out, base, args.timeout, args.mem_limit, as_limit)
    runner.total = sum(len(runs) for _, _, runs in built)
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(runner.run_case, *item) for item in built]
        rows = [row for future in futures for row in future.result()]

    summary_lines, summary = summarize(rows, failures, len(chosen), time.monotonic() - started)
    failure_rows = [
        f"| {cell(f['input'])} | (build) | build failed | {cell(f['error'])[:100]} | none | - |" for f in failures
    ]
    if args.resources:
        caps = f"address space {as_limit:g} MiB (RLIMIT_AS), wall {args.timeout:g} s unless a row says otherwise"
        title, rows_md = "# sdsef: hostile inputs, resource section", [f"Caps: {caps}.", "", *resource_table(rows)]
        summary_lines = resource_summary(rows) + summary_lines
    else:
        title, rows_md = "# sdsef: hostile inputs", table(rows)
    report = [title, "", *rows_md, *failure_rows, "", "## Summary", "", *summary_lines, ""]
    (out / "results.md").write_text("\n".join(report))
    (out / "results.json").write_text(
        json.dumps({"summary": summary, "build_failures": failures, "rows": rows}, indent=1)
    )
    print("\n".join(report))
    print(f"hostile_inputs: wrote {out / 'results.md'} and {out / 'results.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
