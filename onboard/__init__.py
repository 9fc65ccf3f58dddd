"""onboard-detector: altitude-aware object detection on a drone's companion computer."""

from __future__ import annotations

from onboard.adapters import allocator

# Before any thread starts (numpy's, when onboard.images imports it): glibc's malloc set
# for a long flight (its arena limit holds only for threads not yet started).
allocator.tune()

from onboard.images import limit_pixels  # noqa: E402
from onboard.version import __version__  # noqa: E402

__all__ = ["__version__"]

# Before anything imports cv2: OpenCV reads its decoding limit once, when it loads.
limit_pixels()
