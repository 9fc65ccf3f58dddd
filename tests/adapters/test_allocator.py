"""glibc's malloc as the service sets it: a large block freed goes back to the system, and
the next one of its size is mapped again (glibc's default would take it from the heap)."""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
from typing import Any, Dict

import pytest

from tests.helpers import ROOT

PROBE = r"""
import ctypes, json
import onboard  # first: the allocator is set before numpy's threads start
from onboard.adapters import allocator
import numpy as np

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split())]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
first = np.ones(3_000_000, np.uint8)  # a decoded frame's size
del first  # glibc's default raises its mmap threshold to this block's size here
before = libc.mallinfo2().hblkhd
second = np.ones(3_000_000, np.uint8)
print(json.dumps({"settings": allocator.SETTINGS, "mapped": libc.mallinfo2().hblkhd - before}))
"""


def _glibc_with_mallinfo2() -> bool:
    try:
        libc = ctypes.CDLL("libc.so.6")
        return hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallinfo2")
    except OSError:
        return False


def _probe(**env: str) -> Dict[str, Any]:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    clean.pop("ONBOARD_MALLOC", None)
    done = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=str(ROOT), env={**clean, **env},
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result: Dict[str, Any] = json.loads(done.stdout)
    return result


@pytest.mark.skipif(not _glibc_with_mallinfo2(), reason="glibc 2.33+ only (mallinfo2)")
def test_a_freed_frame_sized_block_goes_back_and_the_next_is_mapped_again() -> None:
    tuned = _probe()
    assert tuned["settings"] == {"mmap_threshold_bytes": 256 * 1024, "arena_max": 2}
    assert tuned["mapped"] >= 3_000_000
    # glibc's defaults, for comparison: the second block comes from the heap, which keeps
    # it when it is freed (what made the RSS grow in flight).
    default = _probe(ONBOARD_MALLOC="glibc")
    assert default["settings"] == {}
    assert default["mapped"] == 0


@pytest.mark.skipif(not _glibc_with_mallinfo2(), reason="glibc 2.33+ only (mallinfo2)")
def test_the_environments_own_malloc_settings_win() -> None:
    chosen = _probe(MALLOC_ARENA_MAX="4")
    assert chosen["settings"] == {"mmap_threshold_bytes": 256 * 1024}
