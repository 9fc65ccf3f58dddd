"""Images from files and bytes, decoded only when their size is within the limit.

A 389 KB PNG can declare 20,000 × 20,000 pixels: decoded, 1.2 GB (2.4 GB of RSS in
``onboard detect``). OpenCV checks a header's size against ``OPENCV_IO_MAX_IMAGE_PIXELS``
before it allocates, and reads that variable once, when ``cv2`` is loaded: the package's
``__init__`` sets it (unless the environment already does) before anything imports
``cv2``. Here a refusal becomes a one-line reason.
"""

from __future__ import annotations

import os
import sys
from typing import Optional

import numpy as np
from numpy.typing import NDArray

from onboard.errors import OnboardError
from onboard.files import FileRefused, open_regular, read_bounded

#: The most pixels an image may declare (100 MP: an orthophoto tile of 10,000² px; a
#: camera frame is 2–20 MP). ``OPENCV_IO_MAX_IMAGE_PIXELS`` set by the user wins.
MAX_IMAGE_PIXELS = 100_000_000


#: OpenCV's own default, in force when cv2 was loaded before this package.
OPENCV_DEFAULT_PIXELS = 1 << 30
_SET_TOO_LATE = "cv2" in sys.modules and "OPENCV_IO_MAX_IMAGE_PIXELS" not in os.environ


def limit_pixels() -> int:
    """The limit in force: the environment's, else ours, set before cv2 loads (a program
    that imports cv2 before ``onboard`` keeps OpenCV's 2^30)."""
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
    if _SET_TOO_LATE:
        return OPENCV_DEFAULT_PIXELS
    return int(os.environ["OPENCV_IO_MAX_IMAGE_PIXELS"])


def read_image(path: str) -> Optional[NDArray[np.uint8]]:
    """The image at ``path`` (BGR uint8), None when it is no image OpenCV reads;
    :class:`ImageRefused` when its header declares more than the limit;
    :class:`onboard.files.FileRefused` when it is no regular file (a FIFO blocked
    ``cv2.imread`` for ever) or larger than an image file may be."""
    return decode_image(read_bounded(path, "image", "image"), path)


#: How much of a photo's start :func:`read_head` reads: its EXIF and XMP segments (a
#: JPEG's APP1 segments are at most 64 KiB each and come first).
HEAD_BYTES = 256 * 1024


def read_head(path: str, limit: int = HEAD_BYTES) -> bytes:
    """The first ``limit`` bytes of a regular file (its metadata), b"" for anything else: a
    FIFO or a device is never opened (it could block, or never end)."""
    try:
        with os.fdopen(open_regular(path, "image"), "rb") as handle:
            return handle.read(limit)
    except (FileRefused, OSError):
        return b""


def compressed_format(data: bytes) -> Optional[str]:
    """ "jpeg" or "png" for the bytes of such a file (by their signature), else None."""
    if data[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    return None


def decode_image(data: bytes, name: str) -> Optional[NDArray[np.uint8]]:
    """``data`` decoded (BGR uint8), None when it is no image OpenCV reads;
    :class:`ImageRefused` when its header declares more than the limit."""
    # Lazy: this module is imported by the package's own __init__, which sets OpenCV's
    # limit before cv2 loads and reads it once.
    import cv2

    try:
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as error:
        raise _refusal(name, error) from None
    return None if image is None else np.asarray(image, dtype=np.uint8)


class ImageRefused(OnboardError):
    """An image not decoded: its header declares more pixels than the limit, or OpenCV
    cannot decode it; the message names it."""


def _refusal(name: str, error: Exception) -> Exception:
    if "CV_IO_MAX_IMAGE_PIXELS" in str(error):
        return ImageRefused(
            f"{name}: declares more than {limit_pixels():,} pixels "
            "(OPENCV_IO_MAX_IMAGE_PIXELS); not decoded"
        )
    return ImageRefused(f"{name}: cannot be decoded ({str(error).strip().splitlines()[-1]})")
