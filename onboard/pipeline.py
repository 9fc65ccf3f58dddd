"""The one path a frame takes: plan → resize → infer → decode, back in native pixels.

``onboard detect`` runs single images through it now; the service (a later
issue) adds the steps before (stamp, align with telemetry, choose the expert)
and after (georeference, publish, log) around the same function.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List

import numpy as np
from numpy.typing import NDArray

from onboard.adapters.detector import OnnxDetector
from onboard.config import Config
from onboard.core.boxes import Detections
from onboard.core.resize import plan_for_altitude
from onboard.types import ResizePlan


@dataclass(frozen=True)
class FrameDetections:
    """A frame's plan and what was found in it."""

    plan: ResizePlan
    detections: Detections


def detect_frame(
    detector: OnnxDetector, image_bgr: NDArray[np.uint8], altitude_agl_m: float, config: Config
) -> FrameDetections:
    """Plan for the altitude (or letterbox into a fixed-size model), then detect."""
    native_wh = (int(image_bgr.shape[1]), int(image_bgr.shape[0]))
    adaptive = None
    if detector.spec.fixed_input_wh is None:
        adaptive = plan_for_altitude(native_wh, altitude_agl_m, config.camera, config.adaptive)
    plan = detector.plan(adaptive, native_wh)
    return FrameDetections(plan, detector.detect(image_bgr, plan))


def detection_records(detector: OnnxDetector, found: Detections) -> List[Dict[str, Any]]:
    """Detections as JSON-ready records: class, score, box_xyxy in native pixels."""
    return [
        {"class": detector.class_name(int(index)), "score": float(score),
         "box_xyxy": [float(v) for v in box]}
        for box, score, index in zip(found.boxes_xyxy, found.scores, found.classes)
    ]  # fmt: skip
