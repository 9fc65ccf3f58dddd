"""The process's C allocator (glibc's malloc), set for a long flight before any thread starts.

Every frame passes arrays of megabytes through the C heap (a decoded 1280 × 720 frame is
2.8 MB; the synthetic camera's layers are 11 MB each). With glibc's defaults two things
keep such memory after it is freed, so the RSS of a service that is not leaking grows
flight-long in steps (``bench soak``: +3.9 % after READY=1 for ``onboard run``, +6.4 %
for ``onboard sim``, against a goal of 2 %):

- the *dynamic* mmap threshold: once a block of N bytes that came from ``mmap`` is
  freed, glibc raises its threshold to N, so from then on blocks of that size come from
  the heap, and a heap gives back only its top;
- one arena per thread (up to 8 per core): the freed memory of each stays in it.

:func:`tune` sets a fixed threshold (``M_MMAP_THRESHOLD``: a block this large or larger
is mapped, and unmapped when freed) and at most ``M_ARENA_MAX`` arenas. With both,
``onboard run``'s heap holds about 1 MB free instead of 17–43 MB, and its RSS after
READY=1 stays within about 1 %. It must run before the first thread (numpy's OpenBLAS
threads start when numpy is imported): :mod:`onboard` calls it first thing.

``ONBOARD_MALLOC=glibc`` in the environment leaves glibc's defaults (what ``bench soak
--malloc glibc`` compares with), as do glibc's own ``MALLOC_ARENA_MAX`` and
``MALLOC_MMAP_THRESHOLD_`` when set (the environment's choice wins). Elsewhere than
glibc (musl, macOS) nothing is done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from typing import Dict

#: mallopt's parameters (glibc's malloc.h).
M_MMAP_THRESHOLD = -3
M_ARENA_MAX = -8

#: Blocks from 256 KiB up are mapped and given back when freed.
MMAP_THRESHOLD_BYTES = 256 * 1024
#: Two arenas: the detector thread and the camera's need not wait on the event loop's.
ARENA_MAX = 2

#: What :func:`tune` set, for the status and the manual ("glibc": nothing).
SETTINGS: Dict[str, int] = {}


def tune() -> Dict[str, int]:
    """Set the fixed mmap threshold and the arena limit on glibc, once; returns what was
    set (empty: glibc's defaults kept, or not glibc)."""
    if SETTINGS or os.environ.get("ONBOARD_MALLOC", "") == "glibc":
        return SETTINGS
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 — present on glibc only
    except (OSError, AttributeError):
        return SETTINGS
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    wanted = {
        "mmap_threshold_bytes": (M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES, "MALLOC_MMAP_THRESHOLD_"),
        "arena_max": (M_ARENA_MAX, ARENA_MAX, "MALLOC_ARENA_MAX"),
    }
    for name, (parameter, value, variable) in wanted.items():
        if variable not in os.environ and mallopt(parameter, value) == 1:
            SETTINGS[name] = value
    return SETTINGS
