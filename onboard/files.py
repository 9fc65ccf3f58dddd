"""Every file the service or a command reads whole, read one way: bounded, and only if it ends.

A path in a configuration or on the command line can name anything: ``/dev/zero``
never ends (``labels_file = "/dev/zero"`` grew ``config check`` to 23.9 GB), a FIFO
blocks the reader until someone writes (``onboard detect`` on one hung for ever), a
terminal waits for a user. :func:`read_bounded` opens the path without blocking,
checks on the open descriptor (not on the name, which can change between the two)
that it is a regular file, refuses one larger than its kind's limit, and reads at
most that much. Each kind has one limit, here; the refusal is one line naming the
setting or flag, the path and why.

Files read by another library (the TLS files Zenoh reads, the model onnxruntime
reads, images OpenCV reads) are checked the same way by :func:`check_file` before
the path is handed over.
"""

from __future__ import annotations

import os
import stat
from typing import BinaryIO, Dict, Optional

from onboard.errors import OnboardError

MIB = 1 << 20
#: The most each kind of file may hold (bytes). Generous for any real file of the kind,
#: far below what hurts a Jetson's 8–32 GB.
LIMITS: Dict[str, int] = {
    "labels": 1 * MIB,  # class names, one a line: 80 COCO names are 700 bytes
    "dictionary": 1 * MIB,  # user:password lines for Zenoh
    "tls": 1 * MIB,  # a PEM certificate chain or key: a few KiB
    "config": 1 * MIB,
    "image": 256 * MIB,  # a 100 MP TIFF
    "model": 2048 * MIB,  # onnxruntime's protobuf limit is 2 GiB
    "engine": 2048 * MIB,
    "log": 64 * 1024 * MIB,  # a long flight's MCAP or DataFlash log
    "subtitles": 256 * MIB,  # a DJI .SRT: 2 hours at 60 fps, 300 bytes a cue, is 130 MB
}


class FileRefused(OnboardError):
    """A file not read: not there, not a regular file, too large, unreadable; the message
    names what it was for and why."""


def _named(what: str, path: str) -> str:
    """``what`` and ``path`` as the start of a refusal; the path alone when ``what`` is ""."""
    return f"{what} {path}" if what else path


def open_regular(path: str, what: str) -> int:
    """A descriptor of ``path`` opened for reading without blocking; a FileRefused unless it
    is a regular file."""
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise FileRefused(f"{_named(what, path)}: no such file") from None
    except IsADirectoryError:
        raise FileRefused(f"{_named(what, path)}: is a directory") from None
    except PermissionError:
        raise FileRefused(f"{_named(what, path)}: permission denied") from None
    except OSError as error:
        raise FileRefused(f"{_named(what, path)}: cannot open: {error.strerror or error}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = (
            "is a directory"
            if stat.S_ISDIR(mode)
            else "not a regular file (a device, FIFO or socket)"
        )
        raise FileRefused(f"{_named(what, path)}: {kind}")
    return fd


def _within(path: str, kind: str, what: str) -> int:
    """A descriptor of the regular file ``path``, at most ``kind``'s limit long."""
    fd = open_regular(path, what)
    size = os.fstat(fd).st_size
    limit = LIMITS[kind]
    if size > limit:
        os.close(fd)
        raise FileRefused(
            f"{_named(what, path)}: {size:,} bytes, more than {kind} files may hold ({limit:,})"
        )
    return fd


def check_file(path: str, kind: str, what: str) -> int:
    """The size of ``path`` when it is a regular file within ``kind``'s limit, for a library
    that reads it itself; else a FileRefused naming ``what`` (the setting or flag)."""
    fd = _within(path, kind, what)
    try:
        return os.fstat(fd).st_size
    finally:
        os.close(fd)


def open_stream(path: str, kind: str, what: str) -> BinaryIO:
    """``path`` opened for reading in binary, for a reader that streams it (a log): a regular
    file within ``kind``'s limit; else a FileRefused naming ``what``."""
    return os.fdopen(_within(path, kind, what), "rb")


def read_bounded(path: str, kind: str, what: str) -> bytes:
    """The whole of ``path``, a regular file of at most ``kind``'s limit, read with the limit
    (a file that grows while read is refused too); else a FileRefused naming ``what``."""
    fd = open_regular(path, what)
    limit = LIMITS[kind]
    try:
        with os.fdopen(fd, "rb") as handle:
            data = handle.read(limit + 1)
    except OSError as error:
        raise FileRefused(f"{_named(what, path)}: cannot read: {error.strerror or error}") from None
    if len(data) > limit:
        raise FileRefused(
            f"{_named(what, path)}: more than {kind} files may hold ({limit:,} bytes)"
        )
    return data


def read_text_bounded(path: str, kind: str, what: str) -> str:
    """:func:`read_bounded` as UTF-8 text; bytes that are not UTF-8 are a FileRefused."""
    try:
        return read_bounded(path, kind, what).decode("utf-8")
    except UnicodeDecodeError as error:
        raise FileRefused(f"{_named(what, path)}: not UTF-8 text ({error.reason})") from None


def file_problem(path: str, kind: str, what: str) -> Optional[str]:
    """:func:`check_file`'s refusal as text, None for a file the reader will take (for
    ``config check``, which lists every problem)."""
    try:
        check_file(path, kind, what)
    except FileRefused as error:
        return str(error)
    return None
