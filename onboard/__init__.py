"""onboard-detector: altitude-aware object detection on a drone's companion computer."""

from __future__ import annotations

__version__ = "0.1.0"
