"""Camera capture from real sources: an image folder, a video file, one that appears late."""

from __future__ import annotations

import asyncio
import itertools
from pathlib import Path
from typing import List, Optional, Tuple

import cv2
import numpy as np

from onboard.adapters.camera import CameraCapture, CaptureOptions
from onboard.runtime import LatestFrameSlot
from onboard.types import Frame


def _write_video(path: Path, count: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (64, 48))
    assert writer.isOpened()
    for index in range(count):
        writer.write(np.full((48, 64, 3), index * 10, np.uint8))
    writer.release()


def _capture(
    source: str, options: Optional[CaptureOptions] = None, **clock: object
) -> Tuple[List[Frame], CameraCapture]:
    async def scenario() -> Tuple[List[Frame], CameraCapture]:
        slot = LatestFrameSlot(asyncio.get_running_loop())
        frames: List[Frame] = []
        async with CameraCapture(source, slot, options, **clock) as camera:  # type: ignore[arg-type]
            while True:
                frame = await asyncio.wait_for(slot.next_frame(), 10.0)
                if frame is None:
                    break
                frames.append(frame)
        return frames, camera

    return asyncio.run(scenario())


def test_an_image_folder_once_through(tmp_path: Path) -> None:
    for name in ("b.png", "a.png", "c.jpg"):
        cv2.imwrite(str(tmp_path / name), np.zeros((20, 30, 3), np.uint8))
    (tmp_path / "notes.txt").write_text("not an image")
    frames, camera = _capture(f"folder:{tmp_path}")
    assert camera.status.frames == 3
    assert camera.status.finished
    assert frames[-1].index == 2
    assert frames[-1].size_wh == (30, 20)


def test_a_video_file_is_stamped_at_exposure_and_numbered(tmp_path: Path) -> None:
    video = tmp_path / "flight.avi"
    _write_video(video, 12)
    ticks = itertools.count(1_000_000_000, 40_000_000)  # 25 fps of monotonic time
    frames, camera = _capture(
        str(video), CaptureOptions(exposure_latency_ns=15_000_000), clock_ns=lambda: next(ticks)
    )
    assert camera.status.frames == 12
    assert (camera.status.opens, camera.status.reopens) == (1, 0)
    for frame in frames:
        assert frame.t_local_ns == 1_000_000_000 + 40_000_000 * frame.index - 15_000_000
    assert [f.index for f in frames] == sorted({f.index for f in frames})


def test_a_source_that_appears_late_is_retried_with_back_off(tmp_path: Path) -> None:
    video = tmp_path / "late.avi"

    async def scenario() -> CameraCapture:
        slot = LatestFrameSlot(asyncio.get_running_loop())
        options = CaptureOptions(reopen_initial_s=0.02, reopen_max_s=0.05)
        async with CameraCapture(str(video), slot, options) as camera:
            await asyncio.sleep(0.3)
            assert camera.status.open_failures >= 3
            assert camera.status.last_error == f"{video}: cannot be opened"
            assert not camera.status.connected
            _write_video(video, 5)
            while await asyncio.wait_for(slot.next_frame(), 10.0) is not None:
                pass
        return camera

    camera = asyncio.run(scenario())
    assert camera.status.frames == 5
    assert camera.status.opens == 1
    assert camera.status.finished


def test_a_missing_folder_is_reported(tmp_path: Path) -> None:
    frames, camera = _capture(f"folder:{tmp_path / 'nowhere'}")
    assert frames == []
    assert camera.status.last_error == f"{tmp_path / 'nowhere'}: no such folder"
