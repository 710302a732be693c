"""Regular files only: what sdsef reads (sdsef.core.inputs) and what it writes over (sdsef.core.outputs).

Every case that would block (a FIFO with no writer) runs under an alarm, so a
regression fails instead of hanging the suite.
"""

from __future__ import annotations

import os
import signal
import socket
import tracemalloc

import pytest

from sdsef.core.errors import ModelFileError, SdsefError
from sdsef.core.inputs import open_regular, read_regular, regular_size
from sdsef.core.modelfile import atomic_write_bytes
from sdsef.core.outputs import check_output


@pytest.fixture
def alarm():
    def expired(*_):
        raise TimeoutError("blocked: the special file was opened")

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(5)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _specials(tmp_path):
    """``{kind: path}`` of things that are not regular files (no device node is created)."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    link = tmp_path / "link-to-fifo"
    link.symlink_to(fifo)
    zero = tmp_path / "link-to-dev-zero"
    zero.symlink_to("/dev/zero")
    sock_path = tmp_path / "sock"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    return {
        "a FIFO": fifo,
        "a link to a FIFO": link,
        "a link to /dev/zero": zero,
        "a socket": sock_path,
        "a folder": tmp_path,
    }, sock


@pytest.mark.parametrize("reader", ["regular_size", "open_regular", "read_regular"])
def test_special_files_are_refused_in_one_line_before_reading(tmp_path, alarm, reader):
    specials, sock = _specials(tmp_path)
    try:
        for kind, path in specials.items():
            with pytest.raises(ModelFileError) as e:
                if reader == "regular_size":
                    regular_size(path, error=ModelFileError, what="model file")
                elif reader == "open_regular":
                    open_regular(path, error=ModelFileError, what="model file").close()
                else:
                    read_regular(path, 1 << 20, error=ModelFileError, what="model file")
            message = str(e.value)
            assert message.startswith(f"{path}: model file is") and "not a regular file" in message, (kind, message)
            assert "\n" not in message
    finally:
        sock.close()


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(SdsefError, match=r"absent\.sdsef: no such model file$"):
        read_regular(tmp_path / "absent.sdsef", 10, what="model file")


def test_read_regular_caps_the_size_and_allocates_by_the_file_not_the_cap(tmp_path):
    small = tmp_path / "small"
    small.write_bytes(b"x" * 200)
    tracemalloc.start()
    try:
        assert read_regular(small, 1 << 30) == b"x" * 200
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1 << 16  # read(limit + 1) would allocate the whole 1 GiB cap
    with pytest.raises(SdsefError, match="201 bytes, more than the 200 bytes"):
        small.write_bytes(b"x" * 201)
        read_regular(small, 200)


def test_an_opened_file_reads_normally_after_the_nonblocking_open(tmp_path):
    path = tmp_path / "data"
    path.write_bytes(b"abc" * 1000)
    with open_regular(path) as f:
        assert f.read() == b"abc" * 1000


@pytest.mark.parametrize("target", ["/dev/stdout", "/proc/self/fd/1", "/dev/fd/2"])
def test_outputs_naming_a_descriptor_are_refused(target):
    with pytest.raises(SdsefError, match="names a file descriptor"):
        check_output(target)
    with pytest.raises(SdsefError, match="names a file descriptor"):
        atomic_write_bytes(target, b"never written")


def test_outputs_that_exist_and_are_not_regular_files_are_refused_at_check_and_write(tmp_path, alarm):
    specials, sock = _specials(tmp_path)
    try:
        for kind, path in specials.items():
            mode = os.stat(path).st_mode
            with pytest.raises(SdsefError) as e:
                check_output(path)
            assert str(path) in str(e.value), kind
            with pytest.raises(SdsefError):
                atomic_write_bytes(path, b"never written")
            assert os.stat(path).st_mode == mode, kind  # still the FIFO, socket or device, not a new file
    finally:
        sock.close()


def test_a_regular_output_is_replaced_atomically(tmp_path):
    path = tmp_path / "out.bin"
    path.write_bytes(b"old")
    check_output(path)
    atomic_write_bytes(path, b"new")
    assert path.read_bytes() == b"new"
