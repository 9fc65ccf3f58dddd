"""The latest-frame slot between a capture thread and the detector.

Policy: keep the latest. A camera produces frames faster than the detector
may take them; a frame the detector has not taken when the next arrives is
replaced, and counted as dropped — the detector always works on the newest
picture of the world, and the count says how much it missed. The capture
side never blocks.

Policy for a recording (``lossless``): the capture side waits until the
frame before has been taken — a replay sees every frame, in order.
"""

from __future__ import annotations

import asyncio
import threading
from typing import Optional

from onboard.types import Frame


class LatestFrameSlot:
    """One frame, overwritten by ``publish`` (any thread), taken by ``next_frame`` (asyncio)
    or ``wait_frame`` (a thread)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, lossless: bool = False) -> None:
        self._loop = loop
        self.lossless = lossless
        self._lock = threading.Condition()
        self._frame: Optional[Frame] = None
        self._closed = False
        self._ready = asyncio.Event()
        self.published = 0
        self.dropped = 0
        self.taken = 0

    def publish(self, frame: Frame) -> None:
        """Put a frame in the slot, replacing (and counting) one not yet taken; ``lossless``:
        waiting until it is taken."""
        with self._lock:
            if self.lossless:
                self._lock.wait_for(lambda: self._frame is None or self._closed)
            if self._closed:
                return
            if self._frame is not None:
                self.dropped += 1
            self._frame = frame
            self.published += 1
            self._lock.notify_all()
        self._loop.call_soon_threadsafe(self._ready.set)

    def close(self, discard: bool = False) -> None:
        """No more frames: a waiting ``next_frame`` returns None once the slot is empty.

        ``discard``: the frame waiting in the slot is dropped (and counted) too — a
        stop, not the end of a source, whose last frame is still to be taken.
        """
        with self._lock:
            self._closed = True
            if discard and self._frame is not None:
                self._frame = None
                self.dropped += 1
            self._lock.notify_all()
        self._loop.call_soon_threadsafe(self._ready.set)

    def wait_frame(self, timeout_s: Optional[float] = None) -> Optional[Frame]:
        """The newest frame not taken yet, blocking this thread until there is one; None
        once closed and empty, or after ``timeout_s``."""
        with self._lock:
            self._lock.wait_for(lambda: self._frame is not None or self._closed, timeout_s)
            frame, self._frame = self._frame, None
            if frame is not None:
                self.taken += 1
                self._lock.notify_all()
            return frame

    def take_nowait(self) -> Optional[Frame]:
        """The newest frame not taken yet, or None at once when there is none."""
        with self._lock:
            frame, self._frame = self._frame, None
            if frame is not None:
                self.taken += 1
                self._lock.notify_all()
            return frame

    async def next_frame(self) -> Optional[Frame]:
        """The newest frame not taken yet, waiting for one; None once closed and empty."""
        while True:
            with self._lock:
                frame, self._frame = self._frame, None
                closed = self._closed
                if frame is not None:
                    self.taken += 1
                    self._lock.notify_all()
                    return frame
                if closed:
                    return None
                self._ready.clear()
            await self._ready.wait()
