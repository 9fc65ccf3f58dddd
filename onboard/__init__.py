"""onboard-detector: altitude-aware object detection on a drone's companion computer."""

from __future__ import annotations

from onboard.images import limit_pixels

__version__ = "0.1.0"

# Before anything imports cv2: OpenCV reads its decoding limit once, when it loads.
limit_pixels()
