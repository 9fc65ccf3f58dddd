"""Crafted MCAP logs: a chunk that declares, or inflates to, gigabytes is not inflated; what
came before it is kept."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path
from typing import List, Tuple

import pytest
import zstandard

from onboard.logs import MAX_CHUNK_BYTES, read_summary
from tests.helpers import ROOT

GIB = 1 << 30


def _log(path: Path, compression: str) -> None:
    """A small log of 40 messages in several chunks, written by the mcap library."""
    from mcap.writer import CompressionType, Writer

    kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}[compression]
    with open(path, "wb") as file:
        writer = Writer(file, chunk_size=2048, compression=kind)
        writer.start()
        schema = writer.register_schema("test", "jsonschema", b"{}")
        channel = writer.register_channel("/test", "json", schema)
        for i in range(40):
            writer.add_message(
                channel,
                log_time=i,
                publish_time=i,
                data=json.dumps({"i": i, "pad": "x" * 200}).encode(),
            )
        writer.finish()


def _chunks(data: bytes) -> List[Tuple[int, int]]:
    """(offset of the record's body, its length) of every top-level chunk record."""
    found, offset = [], 8  # the magic
    while offset + 9 <= len(data):
        opcode = data[offset]
        (length,) = struct.unpack_from("<Q", data, offset + 1)
        if opcode == 0x06:
            found.append((offset + 9, length))
        if opcode == 0x02:  # the footer
            break
        offset += 9 + length
    return found


#: Runs ``onboard ARGS`` and, as it exits, prints the peak RSS of its own memory map
#: (VmHWM). Not wait4's ru_maxrss: exec carries the parent's high-water mark into it, and
#: the parent here is a test process of a gigabyte and more.
_MEASURED = """
import runpy, sys
sys.argv = ["onboard", *sys.argv[1:]]
try:
    runpy.run_module("onboard", run_name="__main__")
finally:
    with open("/proc/self/status") as status:
        kb = next(line.split()[1] for line in status if line.startswith("VmHWM:"))
    print("VmHWM", kb, file=sys.stderr)
"""


def _peak_rss_mb(*args: str) -> Tuple[str, float]:
    """``onboard ARGS`` run to its end: its stderr, and its own peak RSS in MB."""
    done = subprocess.run(
        [sys.executable, "-c", _MEASURED, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )
    lines = done.stderr.strip().splitlines()
    assert lines, done
    assert lines[-1].startswith("VmHWM "), done.stderr
    return "\n".join(lines[:-1]), int(lines[-1].split()[1]) / 1024.0


def test_a_chunk_that_declares_gigabytes_is_not_inflated(tmp_path: Path) -> None:
    path = tmp_path / "declares.mcap"
    _log(path, "zstd")
    data = bytearray(path.read_bytes())
    chunks = _chunks(bytes(data))
    assert len(chunks) >= 3
    body, _ = chunks[-1]
    struct.pack_into("<Q", data, body + 16, 2 * GIB)  # uncompressed_size
    path.write_bytes(bytes(data))
    summary = read_summary(str(path))
    assert summary.truncated is not None
    assert f"more than {MAX_CHUNK_BYTES:,}: not inflated" in summary.truncated
    assert 0 < summary.messages < 40  # the chunks before it are read


def test_a_real_zstd_bomb_takes_no_memory_in_info_recover_and_replay(tmp_path: Path) -> None:
    # A chunk whose zstd data really inflates to 2 GiB of zeros (64 KB on disk).
    path = tmp_path / "bomb.mcap"
    _log(path, "zstd")
    data = path.read_bytes()
    body, length = _chunks(data)[0]
    compressor = zstandard.ZstdCompressor(level=19, write_content_size=False)
    bomb = compressor.compress(b"\0" * (2 * GIB // 64)) * 64  # 64 frames: 2 GiB inflated
    header = struct.pack("<QQQI", 0, 0, 2 * GIB, 0) + struct.pack("<I", 4) + b"zstd"
    record = header + struct.pack("<Q", len(bomb)) + bomb
    crafted = (
        data[: body - 9] + b"\x06" + struct.pack("<Q", len(record)) + record + data[body + length :]
    )
    path.write_bytes(crafted)
    assert len(crafted) < 2_000_000
    for args in (
        ["log", "info", str(path)],
        ["log", "recover", str(path), str(tmp_path / "r.mcap")],
    ):
        stderr, peak_mb = _peak_rss_mb(*args)
        assert "Traceback" not in stderr
        assert peak_mb < 600, (args, peak_mb)  # 4.2 GB before
    stderr, peak_mb = _peak_rss_mb("replay", str(path))
    assert "Traceback" not in stderr
    assert peak_mb < 1200, peak_mb  # the models' own memory; the bomb's 2 GiB never


def test_an_lz4_chunk_that_inflates_past_what_it_declares_is_not_read(tmp_path: Path) -> None:
    import lz4.frame

    path = tmp_path / "lz4.mcap"
    _log(path, "lz4")
    data = path.read_bytes()
    body, length = _chunks(data)[-1]
    bomb = lz4.frame.compress(b"\0" * (64 << 20))  # 64 MiB inflated, declared 1 KiB
    header = struct.pack("<QQQI", 0, 0, 1024, 0) + struct.pack("<I", 3) + b"lz4"
    record = header + struct.pack("<Q", len(bomb)) + bomb
    crafted = (
        data[: body - 9] + b"\x06" + struct.pack("<Q", len(record)) + record + data[body + length :]
    )
    path.write_bytes(crafted)
    summary = read_summary(str(path))
    assert summary.truncated is not None
    assert "inflates past the 1,024 bytes it declares" in summary.truncated
    assert summary.messages > 0


@pytest.mark.parametrize("size", [300 << 20])
def test_a_record_larger_than_the_limit_ends_the_reading(tmp_path: Path, size: int) -> None:
    path = tmp_path / "record.mcap"
    _log(path, "zstd")
    data = bytearray(path.read_bytes())
    body, _ = _chunks(bytes(data))[-1]
    struct.pack_into("<Q", data, body - 8, size)  # the record's length
    path.write_bytes(bytes(data))
    summary = read_summary(str(path))
    assert summary.truncated is not None
    assert summary.messages > 0


def test_a_zstd_chunk_that_inflates_past_what_it_declares_is_not_read(tmp_path: Path) -> None:
    path = tmp_path / "zstd.mcap"
    _log(path, "zstd")
    data = path.read_bytes()
    body, length = _chunks(data)[-1]
    compressor = zstandard.ZstdCompressor(level=19, write_content_size=False)
    bomb = compressor.compress(b"\0" * (64 << 20))  # 64 MiB inflated, declared 1 KiB
    header = struct.pack("<QQQI", 0, 0, 1024, 0) + struct.pack("<I", 4) + b"zstd"
    record = header + struct.pack("<Q", len(bomb)) + bomb
    crafted = data[: body - 9] + b"\x06" + struct.pack("<Q", len(record)) + record
    path.write_bytes(crafted + data[body + length :])
    summary = read_summary(str(path))
    assert summary.truncated is not None
    assert summary.messages > 0
