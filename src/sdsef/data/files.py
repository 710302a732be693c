"""Loaders for demonstrations stored in NumPy and CSV files: :func:`load_demos` and the formats it reads.

This module is the reference for users; each format has its module
(:mod:`sdsef.data.numpy_files`, :mod:`sdsef.data.csv_files`), and what they
share is :mod:`sdsef.data.assemble`. Every loader returns a :class:`~sdsef.data.demos.Demonstrations` whose ``name``
is the file's (or folder's) name, with positions in the file's own units.
Every problem with the input raises a one-line :class:`~sdsef.core.errors.DataError`
naming the file and, where it applies, the demonstration index.

Formats
-------
``.npy``
    One numeric array ``[demos, T, n]`` (every demonstration has ``T`` samples;
    save a single demonstration as ``[1, T, n]``). A ``.npy`` file carries no
    time stamps, so ``dt`` must be passed.

``.npz``
    Either all demonstrations of one length:

    ``positions``
        ``[demos, T, n]``;
    ``time`` (optional)
        time stamps in seconds: ``[demos, T]``, or a single ``[T]`` row shared
        by all demonstrations;

    or one array per demonstration, when the lengths differ (demo ``i`` is
    key index ``i``; the indices run 0, 1, ..., N-1 without gaps):

    ``positions_0``, ``positions_1``, ...
        ``[T_i, n]`` each;
    ``time_0``, ``time_1``, ... (optional)
        ``[T_i]`` each;

    and in either layout

    ``dt`` (optional)
        a scalar time step, for files without time stamps.

    The two layouts cannot be mixed. Other arrays in the file are never read.
    For example ``np.savez("demos.npz", positions_0=a, positions_1=b, dt=0.01)``.

CSV (comma-separated; header row optional; blank lines and lines starting with ``#`` skipped)
    a. one demonstration per file: pass the file itself, or a folder whose
       ``*.csv`` files are taken in name order (demo ``i`` is the ``i``-th file);
    b. several demonstrations in one file, told apart by a ``demo`` (or
       ``demo_id``) column; demonstrations are numbered in the order in which
       their id first appears.

    With a header, a column named ``t`` or ``time`` holds time stamps, a column
    named ``demo`` or ``demo_id`` the demonstration id (names are matched
    case-insensitively), and every other column is a position coordinate, in
    file order. A first row with any non-numeric cell is taken as the header;
    without a header every column is a position coordinate. Example::

        demo,t,x,y
        0,0.00,1.0,2.0
        0,0.01,0.9,1.8
        ...

Untrusted files
---------------
Data files are read as data only: nothing in them is ever unpickled (an
unpickled object can run code). A ``.npy`` array or ``.npz`` member holding
Python objects, such as a ragged list of demonstrations saved as an object
array, is refused without being read; save such demonstrations as
``positions_0, positions_1, ...`` instead. Each array's ``.npy`` header is
checked before any of its data is read: only integer and real dtypes are
accepted, and the arrays read from one file may take at most
:data:`MAX_ARRAY_BYTES` as float64; only stored and deflated ``.npz`` members are
read, and a member's size must agree with its header. A ``.csv`` file (or a
folder's ``.csv`` files together) may hold at most :data:`MAX_CSV_BYTES`, with
lines of at most 1 MiB. Only regular files are read (a FIFO, device or socket,
directly or through a symlink, is refused before a byte is read). Every count a
file declares is capped before anything loops over it, arrays of no bytes
included: at most :data:`MAX_DEMOS` demonstrations, at most ``MAX_DIM`` (64)
position columns. A demonstration may have at most ``max_samples``
samples (:data:`MAX_SAMPLES` unless passed), as read or after resampling; the
count is checked before any resampled array is made (a gap in the time stamps is
named: its size and the samples it lies between), and the resampled
demonstrations together may take at most :data:`MAX_ARRAY_BYTES`. Positions and
time stamps must lie within the float32 range (about ±3.4e38): the model
computes in float32. A CSV demo id is a finite number or a non-empty string
(``nan`` is refused: it would merge rows silently).

Time step
---------
Demonstrations must share one uniform time step. Without time stamps it is
``dt`` (the argument, else the ``.npz`` ``dt``), which is then required. With
time stamps, each demonstration's must strictly increase; the step is ``dt`` if
given, else the median of all time differences, and any demonstration not
sampled uniformly at that step is resampled onto it by linear interpolation.
The resampling grid is anchored at each demonstration's *last* time stamp, so
the final sample, the goal a stable policy must reach, is kept exactly.

Goal
----
The policy's goal is the mean of the demonstrations' end points. Files whose
demonstrations end farther apart than 5 % of the data's largest range from that
mean are refused (naming the demonstration, :func:`sdsef.data.demos.check_common_goal`),
rather than bent towards a goal nobody demonstrated; a smaller spread is
blended away at fit time (:func:`sdsef.data.demos.blend_onto_goal`). A
demonstration that never moves (all its samples equal) is refused.

Columns
-------
``columns`` picks position coordinates, after a CSV's demo and time columns are
set aside: a ``slice``, a list of ints, or the same written as a string
(``"0:3"``, ``"0,1,2"``). For example ``slice(0, 3)`` takes the positions out of
an ``[x, y, z, qw, qx, qy, qz]`` pose array.
"""

from __future__ import annotations

import os
from pathlib import Path

from sdsef.core.errors import DataError
from sdsef.data.assemble import MAX_DEMOS, MAX_SAMPLES, Columns, ReadHook, check_max_samples, select_columns
from sdsef.data.csv_files import MAX_CSV_BYTES, load_csv
from sdsef.data.demos import Demonstrations
from sdsef.data.lasa import load_lasa
from sdsef.data.numpy_files import load_npy, load_npz
from sdsef.data.safe_npy import MAX_ARRAY_BYTES

__all__ = [
    "MAX_ARRAY_BYTES",
    "MAX_CSV_BYTES",
    "MAX_DEMOS",
    "MAX_SAMPLES",
    "Columns",
    "load_csv",
    "load_demos",
    "load_npy",
    "load_npz",
]

_LOADERS = {".npy": load_npy, ".npz": load_npz, ".csv": load_csv}


def load_demos(
    spec: str | os.PathLike,
    dt: float | None = None,
    columns: Columns = None,
    *,
    max_samples: int = MAX_SAMPLES,
    hook: ReadHook | None = None,
) -> Demonstrations:
    """Load demonstrations from ``spec``.

    ``spec`` is ``"lasa:NAME"`` (a LASA handwriting shape, preprocessed as in
    the paper), a ``.npy``, ``.npz`` or ``.csv`` file, or a folder of ``.csv``
    files (formats in this module's docstring). ``dt`` is the time step for
    files without time stamps; ``columns`` selects position coordinates;
    ``max_samples`` is the most samples a demonstration may have, as read or
    after resampling; ``hook`` (:class:`~sdsef.data.assemble.ReadHook`) is what a loader of
    poses adds (:func:`sdsef.data.pose.load_pose_demos`). Files are read as data only, never unpickled.
    """
    max_samples = check_max_samples(max_samples)
    text = os.fspath(spec)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if text.startswith("lasa:"):
        if dt is not None:
            raise DataError(f"{text}: dt does not apply to LASA data, which has its own time step")
        if hook is not None:
            raise DataError(f"{text}: LASA shapes are 2-D positions only")
        demos = load_lasa(text[len("lasa:") :])
        return demos if columns is None else select_columns(demos, columns)

    path = Path(text)
    if path.is_dir():
        return load_csv(path, dt=dt, columns=columns, max_samples=max_samples, hook=hook)
    loader = _LOADERS.get(path.suffix.lower())
    if loader is None:
        expected = "expected lasa:NAME, a .npy, .npz or .csv file, or a folder of .csv files"
        if not path.exists():
            raise DataError(f"{text}: not found ({expected})")
        raise DataError(f"cannot read {path.name}: {expected}")
    return loader(path, dt=dt, columns=columns, max_samples=max_samples, hook=hook)
