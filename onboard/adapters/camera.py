"""Camera capture: a thread that reads frames, stamps and numbers them, into the latest-frame slot.

Sources:

- anything OpenCV's ``VideoCapture`` opens: a device index (``"0"``), a V4L2
  path (``/dev/video0``), an RTSP/HTTP URL, a video file, or a GStreamer
  pipeline string (passed through as it is: the pip wheel of OpenCV has no
  GStreamer, JetPack's has — a Jetson CSI camera needs it);
- ``folder:DIR`` — the images of a folder in name order, once through
  (for tests and bench work on stills);
- any reader an ``opener`` makes (the synthetic camera of ``onboard sim``):
  ``read() -> (ok, image)`` and ``release()``, as VideoCapture's; a reader
  that knows when its picture was taken says so in ``exposure_ns``.

Each frame is stamped with CLOCK_MONOTONIC at read, less the configured
exposure-to-readout latency, and numbered from 0 across reopenings. A source
that fails (a camera unplugged, a stream that stops) is reopened with
exponential back-off; every open, failure and reopening is counted in
:class:`CaptureStatus`, and the last error kept, for the service's status.
The end of a file or folder ends the capture (the slot is closed).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, List, Optional, Tuple

import cv2

from onboard.files import FileRefused, read_bounded
from onboard.images import ImageRefused, compressed_format, decode_image
from onboard.runtime import LatestFrameSlot
from onboard.sections import CaptureConfig
from onboard.types import Frame

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")


@dataclass
class CaptureStatus:
    """What the capture thread has done; read by the status task (plain ints and a string)."""

    opens: int = 0
    open_failures: int = 0
    read_failures: int = 0
    reopens: int = 0
    frames: int = 0
    connected: bool = False
    last_error: str = ""
    finished: bool = False
    #: CPU time of the capture thread (decoding, rendering), set when it ends.
    cpu_ns: int = 0
    history: List[str] = field(default_factory=list)

    def note(self, event: str) -> None:
        self.history = [*self.history, event][-20:]


def _folder_frames(folder: Path) -> Iterator[Tuple[Path, Any, Optional[bytes]]]:
    """(path, image or the reason it is none, the file's bytes where they are JPEG or PNG)
    for each image file, in name order."""
    for path in sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES):
        try:
            data = read_bounded(str(path), "image", "image")
            image = decode_image(data, str(path))
        except (ImageRefused, FileRefused) as refused:  # a FIFO among the images: skipped
            yield path, str(refused), None
            continue
        if image is None:
            yield path, f"{path}: not a readable image", None
            continue
        yield path, image, data if compressed_format(data) is not None else None


@dataclass(frozen=True)
class CaptureOptions:
    """How a source is stamped and retried."""

    #: Subtracted from the read time: the exposure happened this long before.
    exposure_latency_ns: int = 0
    #: First wait before reopening a failed source; doubled up to the maximum.
    reopen_initial_s: float = 0.5
    reopen_max_s: float = 8.0

    @classmethod
    def from_config(cls, capture: CaptureConfig) -> CaptureOptions:
        """The options ``[capture]`` sets."""
        return cls(
            int(capture.exposure_latency_ms * 1e6), capture.reopen_initial_s, capture.reopen_max_s
        )


class FrameReader:
    """What the capture thread reads from: VideoCapture's two methods, and an optional stamp."""

    #: CLOCK_MONOTONIC of the last frame's exposure, when the reader knows it.
    exposure_ns: Optional[int] = None
    #: True once a failed read means the end (a recording), not a lost camera.
    ended: bool = False

    def read(self) -> Tuple[bool, Any]:
        raise NotImplementedError

    def release(self) -> None:
        raise NotImplementedError


class CameraCapture:
    """Owns one capture source and its thread; ``async with`` starts and stops it."""

    def __init__(
        self,
        source: str,
        slot: LatestFrameSlot,
        options: Optional[CaptureOptions] = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        opener: Optional[Callable[[], Optional[Any]]] = None,
    ) -> None:
        self.source, self.slot, self.clock_ns = source, slot, clock_ns
        self._opener = opener
        self.options = options or CaptureOptions()
        self.status = CaptureStatus()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None

    async def __aenter__(self) -> CameraCapture:
        self._thread = threading.Thread(target=self._run, name="camera-capture", daemon=True)
        self._thread.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.slot.close()

    def _emit(
        self, image: Any, exposure_ns: Optional[int] = None, encoded: Optional[bytes] = None
    ) -> None:
        read_ns = self.clock_ns()
        stamp = read_ns - self.options.exposure_latency_ns if exposure_ns is None else exposure_ns
        self.slot.publish(Frame(self.status.frames, stamp, image, self.source, read_ns, encoded))
        self.status.frames += 1

    def _run(self) -> None:
        started = time.thread_time_ns()
        try:
            if self.source.startswith("folder:"):
                self._run_folder(Path(self.source[len("folder:") :]))
            else:
                self._run_video()
        finally:
            self.status.cpu_ns = time.thread_time_ns() - started
            self.status.finished = True
            self.status.connected = False
            self.slot.close()

    def _run_folder(self, folder: Path) -> None:
        if not folder.is_dir():
            self.status.open_failures += 1
            self.status.last_error = f"{folder}: no such folder"
            return
        self.status.opens += 1
        self.status.connected = True
        for _, image, encoded in _folder_frames(folder):
            if self._stop.is_set():
                return
            if isinstance(image, str):  # counted and said, never decoded
                self.status.read_failures += 1
                self.status.last_error = image
                self.status.note(image)
                continue
            self._emit(image, encoded=encoded)

    def _open(self) -> Optional[Any]:
        if self._opener is not None:
            return self._opener()
        index = int(self.source) if self.source.isdigit() else None
        capture = cv2.VideoCapture(index if index is not None else self.source)
        if capture.isOpened():
            return capture
        capture.release()
        return None

    def _run_video(self) -> None:
        delay = self.options.reopen_initial_s
        while not self._stop.is_set():
            capture = self._open()
            if capture is None:
                self.status.open_failures += 1
                self.status.last_error = f"{self.source}: cannot be opened"
                self.status.note(self.status.last_error)
                if self._stop.wait(delay):
                    return
                delay = min(self.options.reopen_max_s, delay * 2)
                continue
            if self.status.opens:
                self.status.reopens += 1
                self.status.note(f"{self.source}: reopened")
            self.status.opens += 1
            self.status.connected = True
            delay = self.options.reopen_initial_s
            is_file = self._opener is None and Path(self.source).is_file()
            try:
                while not self._stop.is_set():
                    ok, image = capture.read()
                    if not ok or image is None:
                        break
                    self._emit(image, getattr(capture, "exposure_ns", None))
            finally:
                capture.release()
                self.status.connected = False
            if (is_file or getattr(capture, "ended", False)) and not self._stop.is_set():
                return  # a file that ends has ended; a camera that stops is reopened
            self.status.read_failures += 1
            self.status.last_error = f"{self.source}: stopped delivering frames"
            self.status.note(self.status.last_error)
