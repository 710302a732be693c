"""Hostile and malformed data files: each gives a one-line DataError, fast, without
unpickling anything and without allocating what the file merely declares."""

from __future__ import annotations

import contextlib
import math
import os
import pathlib
import re
import signal
import time
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sdsef.core.errors import DataError
from sdsef.data import Demonstrations, Normalizer, assemble, csv_files, load_demos, safe_npy
from sdsef.data.files import MAX_ARRAY_BYTES, MAX_CSV_BYTES, MAX_SAMPLES, load_csv, load_npy, load_npz

MB = 1 << 20


def _curves(n_demos: int = 3, length: int = 50, n_dim: int = 2, seed: int = 0) -> np.ndarray:
    # Random walks shifted to end at one common goal, as demonstrations do.
    rng = np.random.default_rng(seed)
    walks = rng.normal(size=(n_demos, length, n_dim)).cumsum(axis=1)
    return walks - walks[:, -1:]


def _refused(path, match: str, **kwargs) -> str:
    """The message of the DataError that loading ``path`` raises; checks it is one line."""
    with pytest.raises(DataError, match=match) as info:
        load_demos(path, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    assert type(info.value) is DataError
    return message


def _refused_lean(path, match: str, limit: int = 100 * MB, seconds: float = 1.0, **kwargs) -> str:
    """As _refused, and the attempt stays under ``limit`` traced bytes and ``seconds``."""
    tracemalloc.start()
    start = time.perf_counter()
    try:
        message = _refused(path, match, **kwargs)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < limit, f"peak traced memory {peak} bytes"
    assert time.perf_counter() - start < seconds
    return message


def _npy(header: str, version: tuple[int, int] = (1, 0), body: bytes = b"") -> bytes:
    """A .npy file with the header text given as is (padded as numpy pads it)."""
    size_len = 2 if version[0] == 1 else 4
    text = header.encode("latin1")
    pad = -(6 + 2 + size_len + len(text) + 1) % 64
    text += b" " * pad + b"\n"
    return b"\x93NUMPY" + bytes(version) + len(text).to_bytes(size_len, "little") + text + body


def _header(shape, descr: str = "<f8") -> str:
    return f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape!r}, }}"


def _zip(path: Path, members: dict[str, bytes], method: int = zipfile.ZIP_STORED) -> Path:
    with zipfile.ZipFile(path, "w", compression=method) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _npy_of(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


# ----------------------------------------------------------------------- pickles


class _Touch:
    """Unpickling this creates ``path``: a stand-in for arbitrary code."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (pathlib.Path.touch, (self.path,))


def _payload(marker: Path) -> np.ndarray:
    arr = np.empty(2, dtype=object)
    arr[:] = [_Touch(marker), np.zeros((5, 2))]
    return arr


def test_pickled_positions_are_refused_without_running_code(tmp_path: Path):
    marker = tmp_path / "pwned"
    np.savez(tmp_path / "demos.npz", positions=_payload(marker), allow_pickle=True)
    message = _refused(tmp_path / "demos.npz", r"^demos\.npz: 'positions' is a pickled object array")
    assert "sdsef never unpickles" in message
    assert "positions_0, positions_1" in message and "time_0" in message and "docs/guide/robot-data.md" in message
    assert not marker.exists()
    # The file is live: numpy's own unpickling loader runs the payload.
    with np.load(tmp_path / "demos.npz", allow_pickle=True) as z:
        z["positions"]
    assert marker.exists()


def test_pickled_unused_key_is_never_read(tmp_path: Path):
    marker = tmp_path / "pwned"
    arr = _curves()
    np.savez(tmp_path / "d.npz", positions=arr, notes=_payload(marker), dt=0.1, allow_pickle=True)
    demos = load_demos(tmp_path / "d.npz")
    assert demos.n_demos == 3 and demos.dt == 0.1
    assert not marker.exists()

    np.savez(tmp_path / "e.npz", notes=_payload(marker), allow_pickle=True)
    _refused(tmp_path / "e.npz", r"^e\.npz has no 'positions' array \(its arrays: notes\)$", dt=0.1)
    assert not marker.exists()


def test_pickled_ragged_member_and_time_are_refused(tmp_path: Path):
    marker = tmp_path / "pwned"
    arr = _curves(2, 10)
    np.savez(tmp_path / "r.npz", positions_0=arr[0], positions_1=_payload(marker), allow_pickle=True)
    _refused(tmp_path / "r.npz", r"^r\.npz: 'positions_1' is a pickled object array; sdsef never unpickles", dt=0.1)
    np.savez(tmp_path / "t.npz", positions=arr, time=_payload(marker), allow_pickle=True)
    _refused(tmp_path / "t.npz", r"^t\.npz: 'time' is a pickled object array")
    assert not marker.exists()


def test_old_ragged_layout_gets_the_conversion_hint(tmp_path: Path):
    ragged = np.empty(2, dtype=object)
    ragged[:] = [np.ones((5, 2)), np.ones((7, 2))]
    np.savez(tmp_path / "demos.npz", positions=ragged)
    message = _refused(tmp_path / "demos.npz", "pickled object array")
    assert message == (
        "demos.npz: 'positions' is a pickled object array; sdsef never unpickles (it can run code). "
        "Save ragged demos as positions_0, positions_1, ... (and time_0, ...): see docs/guide/robot-data.md, 'File formats'"
    )


def test_pickled_npy_is_refused(tmp_path: Path):
    marker = tmp_path / "pwned"
    np.save(tmp_path / "x.npy", _payload(marker), allow_pickle=True)
    _refused(tmp_path / "x.npy", r"^x\.npy is a pickled object array; sdsef never unpickles", dt=0.1)
    assert not marker.exists()


def test_object_dtype_inside_a_structured_dtype_is_refused(tmp_path: Path):
    body = b"\0" * 16
    header = "{'descr': [('a', '<f8'), ('b', '|O')], 'fortran_order': False, 'shape': (1,), }"
    (tmp_path / "s.npy").write_bytes(_npy(header, body=body))
    _refused(tmp_path / "s.npy", r"^s\.npy is a pickled object array", dt=0.1)


@pytest.mark.parametrize(
    "arr",
    [
        np.array([[["a", "b"]] * 3]),
        np.ones((1, 3, 2), dtype=complex),
        np.ones((1, 3, 2), dtype=bool),
        np.ones((1, 3, 2), dtype="datetime64[s]"),
        np.zeros((1, 3), dtype=[("x", "<f8"), ("y", "<f8")]),
    ],
    ids=["str", "complex", "bool", "datetime", "structured"],
)
def test_non_numeric_dtypes_are_refused(tmp_path: Path, arr):
    np.save(tmp_path / "x.npy", arr)
    _refused(tmp_path / "x.npy", r"^x\.npy holds .* values, not real numbers$", dt=0.1)
    np.savez(tmp_path / "x.npz", positions=arr)
    _refused(tmp_path / "x.npz", r"^x\.npz: 'positions' holds .* values, not real numbers$", dt=0.1)


def test_numeric_dtypes_byte_orders_and_fortran_order_load(tmp_path: Path):
    arr = _curves(2, 20, 3)
    for k, variant in enumerate(
        [arr.astype(">f8"), arr.astype(np.float32), np.round(arr * 100).astype(np.int16), np.asfortranarray(arr)]
    ):
        np.save(tmp_path / f"a{k}.npy", variant)
        np.savez_compressed(tmp_path / f"a{k}.npz", positions=variant)
        for ext in (".npy", ".npz"):
            demos = load_demos(tmp_path / f"a{k}{ext}", dt=0.1)
            for got, want in zip(demos.trajectories, variant):
                np.testing.assert_array_equal(got, want.astype(np.float64))


# --------------------------------------------------------------- hostile headers


def test_huge_declared_shape_in_a_tiny_npy(tmp_path: Path):
    (tmp_path / "h.npy").write_bytes(_npy(_header((2**70, 2)), body=b"\0" * 64))
    message = _refused_lean(tmp_path / "h.npy", r"^h\.npy: an array of shape \(1180591620717411303424, 2\) needs")
    assert f"more than the limit of {MAX_ARRAY_BYTES} bytes (MAX_ARRAY_BYTES)" in message


def test_declared_shape_under_the_cap_but_beyond_the_file(tmp_path: Path):
    # 240 MB declared, 64 bytes present: refused before anything is allocated.
    (tmp_path / "h.npy").write_bytes(_npy(_header((10, 1_000_000, 3)), body=b"\0" * 64))
    message = _refused_lean(tmp_path / "h.npy", r"^h\.npy is not a valid \.npy file \(truncated:", limit=10 * MB)
    assert "240000000 bytes" in message and "64 follow" in message


def test_small_types_count_at_float64_size(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(safe_npy, "MAX_ARRAY_BYTES", 1000)
    np.save(tmp_path / "i.npy", np.ones((1, 100, 2), dtype=np.int8))  # 200 bytes, 1600 as float64
    _refused(tmp_path / "i.npy", r"needs 1600 bytes as float64, more than the limit of 1000 bytes", dt=0.1)


@pytest.mark.parametrize(
    "data, detail",
    [
        (_npy(_header((-1, 3, 2))), "its header declares the shape"),
        (_npy(_header((1, 3, 2)), version=(3, 0)), "version 3.0 is not supported"),
        (_npy(_header((1, 3, 2)), version=(9, 9)), "version 9.9 is not supported"),
        (_npy("{'descr': '<f8', 'shape': (1, 3, 2)}"), ""),
        (_npy("__import__('os').system('true')"), ""),
        (_npy("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 3, 2.5), }"), ""),
        (b"\x93NUMPY\x02\x00\xff\xff\xff\xff" + b"{" * 100, "header of 4294967295 bytes"),
        (b"\x93NUMPY\x01\x00\x10", "truncated .npy header"),
        (_npy(_header((1, 3, 2)), body=b"\0" * 40), "truncated"),
    ],
    ids=["negative", "v3", "v9", "keys", "code", "float-dim", "huge-header", "short-size", "short-data"],
)
def test_malformed_npy_headers(tmp_path: Path, data: bytes, detail: str):
    (tmp_path / "m.npy").write_bytes(data)
    message = _refused_lean(tmp_path / "m.npy", r"^m\.npy is not a valid \.npy file \(", dt=0.1)
    assert detail in message


# --------------------------------------------------------------------- hostile zips


def test_non_zip_and_truncated_npz(tmp_path: Path):
    (tmp_path / "a.npz").write_bytes(_npy(_header((1, 3, 2)), body=b"\0" * 48))
    _refused(tmp_path / "a.npz", r"^a\.npz is not a valid \.npz file$", dt=0.1)
    np.savez(tmp_path / "b.npz", positions=_curves())
    data = (tmp_path / "b.npz").read_bytes()
    (tmp_path / "b.npz").write_bytes(data[: len(data) // 2])
    _refused(tmp_path / "b.npz", r"^b\.npz is not a valid \.npz file", dt=0.1)


def test_member_that_is_not_npy(tmp_path: Path):
    _zip(tmp_path / "m.npz", {"positions.npy": b"just some text"})
    _refused(tmp_path / "m.npz", r"^m\.npz is not a valid \.npz file \('positions': no \.npy header\)$", dt=0.1)


def test_truncated_member(tmp_path: Path):
    full = _npy_of(_curves())
    _zip(tmp_path / "t.npz", {"positions.npy": full[: len(full) - 100]})
    _refused(tmp_path / "t.npz", r"^t\.npz is not a valid \.npz file \('positions': truncated:", dt=0.1)


def test_corrupted_member_is_caught_by_its_crc(tmp_path: Path):
    np.savez(tmp_path / "c.npz", positions=_curves())
    data = bytearray((tmp_path / "c.npz").read_bytes())
    data[400] ^= 0xFF  # inside the array data of the stored member
    (tmp_path / "c.npz").write_bytes(bytes(data))
    _refused(tmp_path / "c.npz", r"^c\.npz is not a valid \.npz file \('positions': Bad CRC-32", dt=0.1)


def _bomb(path: Path, header_shape, declared_size: int | None, zeros: int = 4 * MB) -> Path:
    """A deflated member: a .npy header, then ``zeros`` zero bytes; the zip's
    central directory claims ``declared_size`` bytes uncompressed (None: the truth)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("positions.npy", "w", force_zip64=True) as f:
            f.write(_npy(_header(header_shape)))
            f.write(b"\0" * zeros)
        if declared_size is not None:
            z.infolist()[0].file_size = declared_size  # written to the central directory on close
    return path


def test_zip_bomb_declaring_gigabytes(tmp_path: Path):
    shape = (1, 200_000_000, 3)  # 4.8 GB of float64
    path = _bomb(tmp_path / "bomb.npz", shape, declared_size=4_800_000_128)
    assert path.stat().st_size < 100_000
    assert zipfile.ZipFile(path).infolist()[0].file_size == 4_800_000_128
    message = _refused_lean(
        path, r"^bomb\.npz: 'positions': an array of shape \(1, 200000000, 3\) needs 4800000000 bytes"
    )
    assert "MAX_ARRAY_BYTES" in message


def test_zip_member_size_disagreeing_with_its_header(tmp_path: Path):
    # A small array whose member claims 4.8 GB (or a few bytes) uncompressed.
    header = _npy(_header((1, 3, 2)))
    path = _bomb(tmp_path / "big.npz", (1, 3, 2), declared_size=4_800_000_000, zeros=48)
    _refused_lean(
        path,
        rf"^big\.npz: 'positions': the zip member declares 4800000000 bytes, but its \.npy header and array take {len(header) + 48}$",
    )
    # Claiming fewer bytes than it holds: zipfile stops there, and the CRC disagrees.
    path = _bomb(tmp_path / "small.npz", (1, 3, 2), declared_size=len(header) + 8, zeros=48)
    _refused_lean(path, r"^small\.npz is not a valid \.npz file \('positions': Bad CRC-32")


def test_total_of_all_members_is_capped(tmp_path: Path, monkeypatch):
    arr = _curves(1, 50, 2)[0]  # 800 bytes each
    np.savez(tmp_path / "r.npz", **{f"positions_{i}": arr for i in range(3)}, dt=0.1)
    monkeypatch.setattr(safe_npy, "MAX_ARRAY_BYTES", 2000)
    _refused(tmp_path / "r.npz", r"^r\.npz: 'positions_2': with the arrays read before it the file needs 2400 bytes")


def test_unusual_compression_duplicates_and_encryption(tmp_path: Path):
    member = _npy_of(_curves())
    _zip(tmp_path / "b.npz", {"positions.npy": member}, method=zipfile.ZIP_BZIP2)
    _refused(
        tmp_path / "b.npz", r"^b\.npz: 'positions' uses zip compression method 12; only stored and deflated", dt=0.1
    )

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns of the duplicate name
        with zipfile.ZipFile(tmp_path / "d.npz", "w") as z:
            z.writestr("positions.npy", member)
            z.writestr("positions.npy", _npy_of(_curves(seed=1)))
    _refused(tmp_path / "d.npz", r"^d\.npz holds more than one 'positions' array$", dt=0.1)

    _zip(tmp_path / "e.npz", {"positions.npy": member})
    data = bytearray((tmp_path / "e.npz").read_bytes())
    cd = data.rindex(b"PK\x01\x02")
    data[cd + 8] |= 0x1  # the central directory's "encrypted" flag
    (tmp_path / "e.npz").write_bytes(bytes(data))
    _refused(tmp_path / "e.npz", r"^e\.npz: 'positions' is encrypted$", dt=0.1)


def test_regular_layout_shapes(tmp_path: Path):
    np.savez(tmp_path / "p.npz", positions=np.ones((10, 2)))
    _refused(
        tmp_path / "p.npz",
        r"^p\.npz: expected positions \[demos, T, n\] \(or positions_0, .*got shape \(10, 2\)$",
        dt=0.1,
    )
    np.savez(tmp_path / "t.npz", positions=_curves(2, 10), time=np.ones((2, 10, 1)))
    _refused(tmp_path / "t.npz", r"^t\.npz: expected time \[demos, T\] or \[T\], got shape \(2, 10, 1\)$")
    np.savez(tmp_path / "d.npz", positions=_curves(2, 10), dt=np.ones(3))
    _refused(tmp_path / "d.npz", r"^d\.npz: 'dt' must be one number, got shape \(3,\)$")


def test_shared_time_row(tmp_path: Path):
    arr = _curves(2, 10)
    np.savez(tmp_path / "s.npz", positions=arr, time=0.5 * np.arange(10))
    demos = load_demos(tmp_path / "s.npz")
    assert demos.dt == 0.5
    np.testing.assert_array_equal(demos.trajectories[1], arr[1])


# ------------------------------------------------------------------ ragged layout


def test_ragged_round_trip_with_uneven_time_stamps(tmp_path: Path):
    rng = np.random.default_rng(3)
    arrays, raw = {}, []
    for i, n in enumerate((40, 65, 52)):
        t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.15, n - 1))]) + i
        pos = np.column_stack([np.sin(t - t[-1]), (t - t[-1]) ** 2])  # ends at (0, 0)
        arrays[f"positions_{i}"], arrays[f"time_{i}"] = pos, t
        raw.append((t, pos))
    np.savez(tmp_path / "r.npz", **arrays)
    demos = load_demos(tmp_path / "r.npz", dt=0.1)
    assert demos.dt == 0.1 and demos.n_demos == 3
    for got, (t, pos) in zip(demos.trajectories, raw):
        count = int(np.floor((t[-1] - t[0]) / 0.1 * (1 + 1e-9))) + 1
        grid = t[-1] - 0.1 * np.arange(count)[::-1]
        want = np.column_stack([np.interp(grid, t, pos[:, k]) for k in range(2)])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got[-1], pos[-1])
    assert len(set(demos.lengths)) == 3


def test_ragged_with_file_dt_and_no_time(tmp_path: Path):
    trajs = [_curves(1, n, 3, seed=n)[0] for n in (10, 14)]
    np.savez(tmp_path / "r.npz", positions_1=trajs[1], positions_0=trajs[0], dt=0.02, other=np.ones(3))
    demos = load_demos(tmp_path / "r.npz", columns="0:2")
    assert demos.dt == 0.02 and demos.lengths == (10, 14)
    np.testing.assert_array_equal(demos.trajectories[1], trajs[1][:, :2])


@pytest.mark.parametrize(
    "keys, match",
    [
        (
            ("positions_0", "positions_2"),
            r"^r\.npz has no 'positions_1' \(its 2 positions_<i> arrays must be numbered 0 to 1\)$",
        ),
        (("positions_1",), r"^r\.npz has no 'positions_0'"),
        (("positions_0", "positions_99999999999999999999"), r"^r\.npz has no 'positions_1'"),
        (
            ("positions", "positions_0"),
            r"^r\.npz holds both 'positions' and 'positions_0': use positions \[demos, T, n\] or",
        ),
        (
            ("positions_0", "time"),
            r"^r\.npz holds 'time' with 'positions_0': give ragged demos their time stamps as time_0",
        ),
        (("positions", "time_0"), r"^r\.npz holds 'time_0' with 'positions'"),
        (("positions_0", "time_0", "time_3"), r"^r\.npz: 'time_3' has no matching positions array$"),
        (
            ("positions_0", "positions_01"),
            r"^r\.npz: 'positions_01': number the demos positions_0, positions_1, \.\.\. without leading zeros$",
        ),
        (("positions_0", "positions_1", "time_0"), r"^r\.npz: demo 1: has no time stamps but other demonstrations do$"),
    ],
)
def test_ragged_key_problems(tmp_path: Path, keys, match):
    arrays = {}
    for key in keys:
        if key == "positions":
            arrays[key] = _curves(1, 10)
        elif key.startswith("positions"):
            arrays[key] = _curves(1, 10)[0]
        else:
            arrays[key] = np.arange(10.0)
    np.savez(tmp_path / "r.npz", **arrays)
    _refused(tmp_path / "r.npz", match)


def test_ragged_member_of_wrong_rank(tmp_path: Path):
    np.savez(tmp_path / "r.npz", positions_0=_curves(1, 10)[0], positions_1=np.arange(10.0))
    _refused(tmp_path / "r.npz", r"^r\.npz: demo 1: expected an array \[T, n\], got shape \(10,\)$", dt=0.1)


# ------------------------------------------------------------------- resampling


def _gap_file(path: Path, gap: float) -> Path:
    t = np.array([0.0, 0.01, 0.02, 0.03, 0.03 + gap])
    pos = np.column_stack([np.linspace(1, 0, 5), np.linspace(2, 0, 5)])
    np.savez(path, positions=np.stack([pos, pos]), time=np.stack([t, t * 0 + np.arange(5) * 0.01]))
    return path


@pytest.mark.parametrize("gap", [1e6, 1e9, 1e38])
def test_a_gap_in_the_time_stamps_is_refused_before_allocating(tmp_path: Path, gap: float):
    path = _gap_file(tmp_path / "a.npz", gap)
    assert path.stat().st_size < 4096
    message = _refused_lean(path, r"^a\.npz: demo 0: resampling at step 0\.01 s over .* s would make \d+ samples")
    assert f"(limit {MAX_SAMPLES}; pass max_samples=... / --max-samples to allow more)" in message
    # The gap itself, by size and place, is what a user looks for in the file.
    assert message.endswith(f"; its time stamps jump by {gap:g} s from sample 3 to 4")
    if gap == 1e6:
        assert "over 1e+06 s would make 100000004 samples" in message


def test_uncountable_resampling_is_refused(tmp_path: Path):
    # The smallest step a model may record (1e-6 s) over a span of 1e38 s: 1e44 samples, counted, not made.
    t = np.array([0.0, 1.0, 2.0, 1e38])
    pos = np.column_stack([np.linspace(1, 0, 4), np.linspace(2, 0, 4)])
    np.savez(tmp_path / "u.npz", positions=pos[None], time=t[None])
    _refused_lean(tmp_path / "u.npz", r"^u\.npz: demo 0: resampling at step 1e-06 s .* would make", dt=1e-6)


def test_time_stamps_beyond_float32_are_refused(tmp_path: Path):
    # Once "too far apart" (their differences overflowed float64); now refused by value,
    # since the model computes in float32, which holds neither.
    t = np.array([-1.5e308, 0.0, 1.5e308])
    np.savez(tmp_path / "f.npz", positions=_curves(1, 3), time=t[None])
    _refused(
        tmp_path / "f.npz",
        r"^f\.npz: demo 0: time stamp -1\.5e\+308 at sample 0 is beyond the float32 range \(±3\.403e\+38\)$",
    )


def test_max_samples_lets_a_larger_resampling_through(tmp_path: Path):
    t = np.array([0.0, 0.01, 0.02, 20.0])
    pos = np.column_stack([[3.0, 2.0, 1.0, 0.0], [1.0, 1.0, 0.5, 0.0]])
    np.savez(tmp_path / "g.npz", positions=pos[None], time=t[None])
    _refused(tmp_path / "g.npz", r"would make 2001 samples \(limit 1000;", max_samples=1000)
    demos = load_demos(tmp_path / "g.npz", max_samples=2001)
    assert demos.lengths == (2001,) and demos.dt == pytest.approx(0.01)
    np.testing.assert_array_equal(demos.trajectories[0][-1], pos[-1])


def test_max_samples_bounds_demos_as_read(tmp_path: Path):
    np.save(tmp_path / "x.npy", _curves(2, 50))
    _refused(
        tmp_path / "x.npy",
        r"^x\.npy: demo 0: has 50 samples \(limit 20; pass max_samples=\.\.\. / --max-samples to allow more\)$",
        dt=0.1,
        max_samples=20,
    )
    assert load_npy(tmp_path / "x.npy", dt=0.1, max_samples=50).lengths == (50, 50)


def test_resampled_bytes_are_capped(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(assemble, "MAX_ARRAY_BYTES", 10_000)  # the resampling budget
    path = _gap_file(tmp_path / "a.npz", 10.0)  # 1004 samples of 2 coordinates
    _refused(
        path, r"^a\.npz: demo 0: resampling .* would make 1004 samples, bringing the resampled demos to 16064 bytes"
    )


@pytest.mark.parametrize("bad", [0, -5, 1.5, True, "100", None])
def test_max_samples_must_be_a_positive_int(tmp_path: Path, bad):
    np.save(tmp_path / "x.npy", _curves())
    _refused(tmp_path / "x.npy", r"^max_samples must be a positive integer, got ", dt=0.1, max_samples=bad)
    for loader in (load_npy, load_npz, load_csv):
        with pytest.raises(DataError, match="max_samples must be a positive integer"):
            loader(tmp_path / "x.npy", dt=0.1, max_samples=bad)
    with pytest.raises(DataError, match="max_samples"):
        load_demos("lasa:Angle", max_samples=bad)
    assert load_demos(tmp_path / "x.npy", dt=0.1, max_samples=np.int64(50)).n_demos == 3


# ----------------------------------------------------------------------- csv


@pytest.mark.parametrize(
    "header, only",
    [
        ("t", "'t'"),
        ("Time", "'Time'"),
        ("demo", "'demo'"),
        ("demo_id", "'demo_id'"),
        ("demo,t", "'demo', 't'"),
        ("time,demo_id", "'time', 'demo_id'"),
    ],
)
def test_csv_without_position_columns(tmp_path: Path, header: str, only: str):
    width = header.count(",") + 1
    rows = "\n".join(",".join([str(i)] * width) for i in range(5))
    (tmp_path / "x.csv").write_text(header + "\n" + rows + "\n")
    _refused(tmp_path / "x.csv", rf"^x\.csv has no position columns \(only {only}\)$", dt=0.1)


def test_csv_interleaved_demo_ids_keep_first_appearance_order(tmp_path: Path):
    arr = _curves(2, 6)
    lines = ["demo,x,y"]
    for k in range(6):
        for name, traj in (("b", arr[0]), ("a", arr[1])):
            lines.append(f"{name},{float(traj[k, 0])!r},{float(traj[k, 1])!r}")
    (tmp_path / "i.csv").write_text("\n".join(lines) + "\n")
    demos = load_demos(tmp_path / "i.csv", dt=0.1)
    assert demos.lengths == (6, 6)
    np.testing.assert_array_equal(demos.trajectories[0], arr[0])
    np.testing.assert_array_equal(demos.trajectories[1], arr[1])


def test_csv_numeric_ids_agree(tmp_path: Path):
    rows = ["demo,t,x,y", "1,0,3,3", "1.0,1,2,2", "1,2,0,0", "b,0,3,3", "b,1,1,1", "b,2,0,0"]
    (tmp_path / "n.csv").write_text("\n".join(rows) + "\n")
    assert load_demos(tmp_path / "n.csv").lengths == (3, 3)


@pytest.mark.parametrize("bad", ["nan", "NaN", "-nan", "inf", "-Infinity", ""])
def test_csv_demo_ids_that_are_not_finite_or_empty_are_refused(tmp_path: Path, bad: str):
    # Once every NaN id merged into one demo, silently; an id must be a finite number or a non-empty string.
    rows = ["demo,t,x,y", "1,0,3,3", "1,1,2,2", "1,2,0,0", f"{bad},0,3,3", f"{bad},1,1,1", f"{bad},2,0,0"]
    (tmp_path / "n.csv").write_text("\n".join(rows) + "\n")
    shown = repr(bad) if bad else "empty"
    _refused(
        tmp_path / "n.csv",
        rf"^n\.csv: line 5: demo id {re.escape(shown)}; an id must be a finite number or a non-empty string$",
    )


def test_csv_size_caps(tmp_path: Path, monkeypatch):
    (tmp_path / "a.csv").write_text("x,y\n" + "1,2\n3,4\n5,6\n" * 20)
    folder = tmp_path / "f"
    folder.mkdir()
    for k in range(3):
        (folder / f"{k}.csv").write_text("1,2\n3,4\n5,6\n")
    monkeypatch.setattr(csv_files, "MAX_CSV_BYTES", 100)
    _refused(
        tmp_path / "a.csv",
        r"^a\.csv holds 244 bytes, more than the limit of 100 bytes for a \.csv file \(MAX_CSV_BYTES\)$",
        dt=0.1,
    )
    load_demos(folder / "0.csv", dt=0.1)
    monkeypatch.setattr(csv_files, "MAX_CSV_BYTES", 30)
    _refused(folder, r"^f: its \.csv files hold 36 bytes, more than the limit of 30 bytes", dt=0.1)
    assert MAX_CSV_BYTES == 512 * MB and MAX_ARRAY_BYTES == 1 << 30 and MAX_SAMPLES == 1_000_000


def test_csv_line_length_cap(tmp_path: Path):
    (tmp_path / "l.csv").write_text("x,y\n1,2\n" + "1," * (600_000) + "2\n3,4\n")
    _refused_lean(tmp_path / "l.csv", r"^l\.csv: line 3 is longer than 1048576 characters$", limit=20 * MB, dt=0.1)


def test_csv_memory_is_a_small_multiple_of_the_file(tmp_path: Path):
    rng = np.random.default_rng(0)
    n = 20_000
    values = rng.normal(size=(n, 3)).round(6)
    values[n // 2 - 1] = values[-1] = 0.0  # both demos end at the origin
    lines = ["demo,t,x,y,z"] + [
        f"{k // (n // 2)},{0.01 * (k % (n // 2)):.2f},{x},{y},{z}" for k, (x, y, z) in enumerate(values)
    ]
    (tmp_path / "big.csv").write_text("\n".join(lines) + "\n")
    size = (tmp_path / "big.csv").stat().st_size
    tracemalloc.start()
    try:
        demos = load_demos(tmp_path / "big.csv")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert demos.lengths == (n // 2, n // 2)
    assert peak < 4 * size, (peak, size)


# ----------------------------------------------------------------- constant demos


def test_constant_demo_in_npy(tmp_path: Path):
    arr = _curves(5, 100)
    arr[3] = arr[3, -1]
    np.save(tmp_path / "x.npy", arr)
    _refused(tmp_path / "x.npy", r"^x\.npy: demo 3 does not move \(all 100 samples equal\)$", dt=0.1)


def test_constant_demo_in_csv_and_after_column_selection(tmp_path: Path):
    (tmp_path / "c.csv").write_text("demo,x,y\n0,1,1\n0,0,0\n0,0,0\n1,0,0\n1,0,0\n1,0,0\n")
    _refused(tmp_path / "c.csv", r"^c\.csv: demo 1 does not move \(all 3 samples equal\)$", dt=0.1)
    # Moving only in a column left out.
    arr = _curves(2, 10, 3)
    arr[1, :, :2] = 0.0
    np.save(tmp_path / "s.npy", arr)
    _refused(tmp_path / "s.npy", r"^s\.npy: demo 1 does not move \(all 10 samples equal\)$", dt=0.1, columns="0:2")


def test_constant_demo_in_demonstrations():
    moving = np.column_stack([np.linspace(1, 0, 5), np.linspace(1, 0, 5)])
    with pytest.raises(DataError, match=r"^lab: demo 1 does not move \(all 5 samples equal\)$"):
        Demonstrations((moving, np.zeros((5, 2))), dt=0.1, name="lab")
    with pytest.raises(DataError, match=r"^demo 0 does not move \(all 4 samples equal\)$"):
        Demonstrations((np.ones((4, 3)),), dt=0.1)


def test_resampling_that_leaves_a_constant_demo_is_refused(tmp_path: Path):
    # Moves only between the first two stamps, which the grid (anchored at the end) steps over.
    t = np.array([0.0, 0.001, 1.0, 2.0, 3.0])
    pos = np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    np.savez(tmp_path / "r.npz", positions=pos[None], time=t[None])
    _refused(tmp_path / "r.npz", r"^r\.npz: demo 0 does not move \(all 4 samples equal\)$", dt=0.9)


def test_constant_axis_of_the_whole_set_is_fine(tmp_path: Path):
    arr = _curves(2, 20, 3)
    arr[:, :, 2] = 5.0  # a planar motion recorded in 3-D
    np.save(tmp_path / "p.npy", arr)
    demos = load_demos(tmp_path / "p.npy", dt=0.1)
    norm = Normalizer.fit(np.concatenate(demos.trajectories))
    assert norm.scale[2] == 1.0 and np.all(np.isfinite(norm.scale)) and np.all(np.isfinite(norm.offset))


@pytest.mark.parametrize("lo, hi", [(-1e308, 1e308), (0.0, 5e-324)])
def test_normalizer_refuses_a_range_float64_cannot_scale(lo, hi):
    points = np.array([[lo, 0.0], [hi, 1.0]])
    with pytest.raises(DataError, match=r"^axis 0 of the data runs from .* a range sdsef cannot normalise"):
        Normalizer.fit(points)


def test_odd_member_names_keep_the_message_on_one_line(tmp_path: Path):
    _zip(tmp_path / "o.npz", {"a\nb.npy": _npy_of(np.ones(3))})
    _refused(tmp_path / "o.npz", r"^o\.npz has no 'positions' array \(its arrays: 'a\\nb'\)$", dt=0.1)


def test_fifos_and_device_links_are_refused_not_read_or_skipped(tmp_path: Path):
    os.mkfifo(tmp_path / "x.csv")
    _refused(tmp_path / "x.csv", r"^x\.csv is not a regular file$", dt=0.1)  # opening it would block
    folder = tmp_path / "demos"
    folder.mkdir()
    for i in range(2):
        (folder / f"{i}.csv").write_text("\n".join(f"{1 - k / 9:.3f},{k / 9:.3f}" for k in range(10)))
    (folder / "2.csv").symlink_to("/dev/zero")
    _refused(folder, r"^demos/2\.csv is not a regular file$", dt=0.1)


# ------------------------------------------- declared counts, zero-byte arrays included


@pytest.mark.parametrize(
    "shape, match",
    [
        (
            (0, 10**15, 2),
            r"^z\.npy: an empty array of shape \(0, 1000000000000000, 2\) declares 2000000000000000 elements",
        ),
        ((10**12, 0, 3), r"^z\.npy: an empty array of shape \(1000000000000, 0, 3\) declares 3000000000000 elements"),
        ((10**9, 0), r"^z\.npy: an empty array of shape \(1000000000, 0\) declares 1000000000 elements"),
        # Within what an array may hold, but more demonstrations than a data set may.
        ((20_000, 0, 3), r"^z\.npy: its array of shape \(20000, 0, 3\) declares 20000 demonstrations, more than "),
        ((5, 0, 3), r"^z\.npy: demo 0: has 0 point\(s\)"),
        ((3, 4, 0), r"^z\.npy: demo 0: has no position columns \(shape \(4, 0\)\)$"),
        ((1,) * 9, r"^z\.npy is not a valid \.npy file \(its header declares 9 dimensions, more than 8\)$"),
    ],
)
def test_counts_of_zero_byte_npy_arrays_are_capped_before_any_loop(tmp_path: Path, shape, match):
    body = b"\0" * (8 * math.prod(shape))
    (tmp_path / "z.npy").write_bytes(_npy(_header(shape), body=body))
    _refused_lean(tmp_path / "z.npy", match, dt=0.1)


def test_counts_of_zero_byte_npz_members_are_capped(tmp_path: Path):
    empty = {"positions.npy": _npy(_header((10**12, 0, 3)))}
    _refused_lean(_zip(tmp_path / "p.npz", empty), r"^p\.npz: 'positions': an empty array of shape", dt=0.1)
    many = {"positions.npy": _npy(_header((20_000, 0, 3)))}
    _refused_lean(
        _zip(tmp_path / "q.npz", many),
        r"^q\.npz: 'positions' of shape \(20000, 0, 3\) declares 20000 demonstrations, more than the limit of "
        r"10000 \(MAX_DEMOS\)$",
        dt=0.1,
    )
    timed = {"positions.npy": _npy_of(_curves(2, 10)), "time.npy": _npy(_header((10**9, 0)))}
    _refused_lean(_zip(tmp_path / "t.npz", timed), r"^t\.npz: 'time': an empty array of shape \(1000000000, 0\)")
    rows = {"positions.npy": _npy_of(_curves(2, 10)), "time.npy": _npy(_header((5000, 0)))}
    _refused_lean(_zip(tmp_path / "r.npz", rows), r"^r\.npz: 'time' has 5000 rows for 2 demonstrations$")


def test_ragged_keys_with_huge_indices_and_many_empty_members(tmp_path: Path, monkeypatch):
    demo = _npy_of(_curves(1, 10)[0])
    far = {"positions_0.npy": demo, "positions_1000000000.npy": demo}
    _refused_lean(_zip(tmp_path / "f.npz", far), r"^f\.npz has no 'positions_1' \(its 2 positions_<i>", dt=0.1)
    monkeypatch.setattr(assemble, "MAX_DEMOS", 5)
    members = {f"positions_{i}.npy": _npy(_header((0, 2))) for i in range(6)}
    _refused_lean(
        _zip(tmp_path / "m.npz", members),
        r"^m\.npz: its positions_<i> arrays make 6 demonstrations, more than the limit of 5 \(MAX_DEMOS\)$",
        dt=0.1,
    )
    monkeypatch.setattr(safe_npy, "MAX_NPZ_MEMBERS", 4)
    _refused_lean(tmp_path / "m.npz", r"^m\.npz holds 6 members, more than the limit of 4$", dt=0.1)


def test_demo_counts_of_csv_files_and_folders_are_capped(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(assemble, "MAX_DEMOS", 3)
    monkeypatch.setattr(csv_files, "MAX_DEMOS", 3)
    rows = ["demo,x,y"] + [f"{d},{1 - k / 2},{k / 2}" for d in range(5) for k in range(3)]
    (tmp_path / "ids.csv").write_text("\n".join(rows) + "\n")
    _refused(
        tmp_path / "ids.csv",
        r"^ids\.csv: line 11: a new demo id makes 4 demonstrations, more than the limit of 3 \(MAX_DEMOS\)$",
        dt=0.1,
    )
    folder = tmp_path / "many"
    folder.mkdir()
    for i in range(5):
        (folder / f"{i}.csv").write_text("1,0\n0.5,0.5\n0,1\n")
    _refused(folder, r"^many: its \.csv files make at least 4 demonstrations, more than the limit of 3", dt=0.1)


# ------------------------------------------------------------ only regular files, at the open


@contextlib.contextmanager
def _deadline(seconds: float):
    """Fails (instead of hanging the run) a block still running after ``seconds``."""

    def expire(*_):
        raise TimeoutError(f"still running after {seconds} s: blocked on a FIFO?")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize("ext", [".npy", ".npz", ".csv"])
@pytest.mark.parametrize("kind", ["fifo", "fifo-link", "device-link"])
def test_a_special_file_swapped_in_after_the_check_is_refused_at_the_open(tmp_path: Path, monkeypatch, ext, kind):
    # The loaders' first look (existing_file) is a stat; what is read is what open_regular opened and fstat-ed.
    from sdsef.data import numpy_files

    for module in (numpy_files, csv_files):
        monkeypatch.setattr(module, "existing_file", lambda path, _kind: Path(path))
    target = tmp_path / f"x{ext}"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "fifo-link":
        os.mkfifo(tmp_path / "pipe")
        target.symlink_to(tmp_path / "pipe")
    else:
        target.symlink_to("/dev/zero")
    noun = "a FIFO" if kind.startswith("fifo") else "a character device"
    with _deadline(5):
        _refused(target, rf"^{re.escape(str(target))}: {re.escape(ext)} file is {noun}, not a regular file$", dt=0.1)


def test_every_file_of_a_csv_folder_is_opened_as_a_regular_file(tmp_path: Path, monkeypatch):
    folder = tmp_path / "demos"
    folder.mkdir()
    (folder / "0.csv").write_text("1,0\n0.5,0.5\n0,1\n")
    os.mkfifo(folder / "1.csv")
    monkeypatch.setattr(Path, "is_file", lambda self: True)  # as if the FIFO came after the listing's check
    with _deadline(5), pytest.raises(DataError, match=r"1\.csv: \.csv file is a FIFO, not a regular file$"):
        load_csv(folder, dt=0.1)


# --------------------------------------------------------------- float32 range, at load


@pytest.mark.parametrize("value", [1e300, -1e39, 3.5e38])
def test_positions_beyond_float32_are_refused_naming_file_demo_and_value(tmp_path: Path, value: float):
    arr = _curves(3, 10)
    arr[2, 4, 1] = value
    np.save(tmp_path / "b.npy", arr)
    _refused(
        tmp_path / "b.npy",
        rf"^b\.npy: demo 2: value {re.escape(f'{value:g}')} at sample 4, column 1 is beyond the float32 range",
        dt=0.1,
    )
    arr[2, 4, 1] = 3.4e38  # within it: read as it is
    np.save(tmp_path / "ok.npy", arr)
    assert load_demos(tmp_path / "ok.npy", dt=0.1).trajectories[2][4, 1] == 3.4e38


def test_values_beyond_float32_in_csv_are_refused(tmp_path: Path):
    (tmp_path / "p.csv").write_text("demo,t,x,y\n0,0,1,1\n0,1,1e39,0.5\n0,2,0,0\n")
    _refused(tmp_path / "p.csv", r"^p\.csv: demo 0: value 1e\+39 at sample 1, column 0 is beyond the float32 range")
    (tmp_path / "t.csv").write_text("demo,t,x,y\n0,-1e39,1,1\n0,1,0.5,0.5\n0,2,0,0\n")
    _refused(tmp_path / "t.csv", r"^t\.csv: demo 0: time stamp -1e\+39 at sample 0 is beyond the float32 range")


# ----------------------------------------------------------------- resampling gaps, CSV


def test_a_gap_in_csv_time_stamps_is_refused_by_name(tmp_path: Path):
    rows = ["demo,t,x,y", "a,0,3,3", "a,1,2,2", "a,2,0,0", "b,0,3,3", "b,0.01,2,2", "b,0.02,1,1", "b,1e9,0,0"]
    (tmp_path / "g.csv").write_text("\n".join(rows) + "\n")
    message = _refused_lean(
        tmp_path / "g.csv", r"^g\.csv: demo 1: resampling at step 0\.01 s over 1e\+09 s would make", dt=0.01
    )
    assert message.endswith("; its time stamps jump by 1e+09 s from sample 2 to 3")


# ---------------------------------------------------------------------- .npy header parsing


@pytest.mark.parametrize(
    "header, detail",
    [
        ("{'descr': '<f8', 'fortran_order': False, 'shape': " + "(" * 20 + "1" + ",)" * 20 + "}", "nests deeper"),
        ("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 3, 2), 'shape': (1, 3, 2)}", "given twice"),
        ("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 3, 2), 'x\\': 1}", "unterminated string at offset"),
        ("{'descr': '<f8', 'fortran_order': 0, 'shape': (1, 3, 2)}", "fortran_order is not True or False"),
        ("{'descr': '<f8', 'fortran_order': False, 'shape': (True, 3, 2)}", "shape is not a tuple of integers"),
        ("{'descr': '<f8', 'fortran_order': False, 'shape': (1" + "0" * 50 + ", 3, 2)}", "integer of 51 digits"),
        ("{'descr': 'xq', 'fortran_order': False, 'shape': (1, 3, 2)}", "descr is not a valid dtype descriptor"),
        ("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 3, 2)} extra", "expected the end of the header"),
    ],
    ids=["deep", "repeated", "unterminated", "order", "bool-dim", "long-int", "descr", "trailing"],
)
def test_npy_headers_are_parsed_strictly(tmp_path: Path, header: str, detail: str):
    (tmp_path / "h.npy").write_bytes(_npy(header, body=b"\0" * 48))
    message = _refused_lean(tmp_path / "h.npy", r"^h\.npy is not a valid \.npy file \(", dt=0.1)
    assert detail in message


def test_npy_header_parser_agrees_with_numpy_on_what_numpy_writes(tmp_path: Path):
    for arr in (np.zeros((2, 3, 4), ">i2"), np.zeros(()), np.zeros((0,), "<u8"), np.asfortranarray(np.zeros((3, 5)))):
        data = _npy_of(arr)
        header_len = int.from_bytes(data[8:10], "little")
        shape, fortran, dtype = safe_npy.npy_header(data[10 : 10 + header_len].decode("latin1"))
        assert (shape, fortran, dtype) == (arr.shape, arr.flags.f_contiguous and arr.ndim > 1, arr.dtype)


def test_npy_header_with_too_many_containers_is_refused():
    from sdsef.data.safe_npy import npy_header

    keys = "'descr': '<f8', 'fortran_order': False, "
    assert npy_header("{" + keys + "'shape': (3, 60, 2), }") == ((3, 60, 2), False, np.dtype("<f8"))
    crowded = "{" + keys + "'shape': (3, 60, 2), 'x': [" + "(), " * 300 + "]}"
    with pytest.raises(ValueError, match="more than 256 tuples, lists and dicts"):
        npy_header(crowded)
