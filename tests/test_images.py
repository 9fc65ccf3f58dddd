"""An image that declares more pixels than the limit is refused before it is decoded."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from onboard.images import ImageRefused, decode_image, limit_pixels, read_image
from onboard.replay import LoggedFrame
from tests.adapters.test_camera import _capture
from tests.helpers import assert_one_line_error, run_onboard


def huge_png(width: int = 20_000, height: int = 20_000) -> bytes:
    """A PNG whose header declares ``width`` × ``height`` (1.2 GB decoded) in 67 bytes:
    the pixel data is one empty deflate block, never reached."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(b""))
        + chunk(b"IEND", b"")
    )


def test_the_limit_is_in_force_in_opencv() -> None:
    assert limit_pixels() == 100_000_000
    with pytest.raises(ImageRefused, match=r"frame 7: declares more than 100,000,000 pixels"):
        decode_image(huge_png(), "frame 7")
    # Below the limit the same header is decoded (and found broken: no pixel data), not
    # refused for its size.
    assert decode_image(huge_png(64, 48), "small") is None


def test_detect_refuses_it_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "bomb.png"
    path.write_bytes(huge_png())
    done = run_onboard("detect", str(path), "--expert", "baseline")
    assert_one_line_error(done, f"{path}: declares more than 100,000,000 pixels")


def test_a_folder_source_skips_it_and_says_so(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((20, 30, 3), np.uint8))
    (tmp_path / "b.png").write_bytes(huge_png())
    cv2.imwrite(str(tmp_path / "c.png"), np.zeros((20, 30, 3), np.uint8))
    frames, camera = _capture(f"folder:{tmp_path}")
    # Both good images were read; the slot keeps only the latest frame, so a consumer
    # slowed by a busy machine may be handed one of them, never the refused one.
    assert camera.status.frames == 2
    assert frames
    assert {f.size_wh for f in frames} == {(30, 20)}
    assert camera.status.read_failures == 1
    bomb = tmp_path / "b.png"
    said = "declares more than 100,000,000 pixels (OPENCV_IO_MAX_IMAGE_PIXELS); not decoded"
    assert camera.status.last_error == f"{bomb}: {said}"
    assert read_image(str(tmp_path / "a.png")) is not None


def test_a_logged_frame_that_declares_too_much_is_no_frame() -> None:
    assert LoggedFrame(exposure_ns=1, encoded=huge_png(), index=3).image() is None
