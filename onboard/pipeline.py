"""The one path a frame takes: choose expert → plan → resize → infer → decode, in native pixels.

``onboard detect`` and ``onboard bench`` run frames through it; the service
adds the steps before (stamp, align with telemetry) and after (georeference,
publish, log) around the same functions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import numpy as np
from numpy.typing import NDArray

from onboard.adapters.detector import OnnxDetector
from onboard.config import Config
from onboard.core.boxes import Detections
from onboard.core.experts import EXPERTS, ExpertChoice, choose_expert
from onboard.core.resize import bucket_shapes, plan_for_altitude
from onboard.models import model_path
from onboard.types import ResizePlan, SizeWH


@dataclass(frozen=True)
class StageTimes:
    """Nanoseconds spent in each stage of one frame."""

    resize_ns: int
    inference_ns: int
    decode_ns: int

    @property
    def total_ns(self) -> int:
        return self.resize_ns + self.inference_ns + self.decode_ns


@dataclass(frozen=True)
class FrameDetections:
    """A frame's plan, what was found in it, and what each stage cost."""

    plan: ResizePlan
    detections: Detections
    times: StageTimes


def frame_plan(
    detector: OnnxDetector, native_wh: SizeWH, altitude_agl_m: Optional[float], config: Config
) -> ResizePlan:
    """The adaptive plan for a dynamic model (at the model's reference), else its letterbox."""
    adaptive = None
    if detector.spec.fixed_input_wh is None:
        if altitude_agl_m is None:
            raise ValueError(f"{detector.path}: an adaptive model needs the altitude")
        adaptive = plan_for_altitude(
            native_wh, altitude_agl_m, config.camera, detector.policy(config.adaptive)
        )
    return detector.plan(adaptive, native_wh)


def detect_frame(
    detector: OnnxDetector,
    image_bgr: NDArray[np.uint8],
    altitude_agl_m: Optional[float],
    config: Config,
) -> FrameDetections:
    """Plan for the altitude (or letterbox into a fixed-size model), then detect, timed."""
    native_wh = (int(image_bgr.shape[1]), int(image_bgr.shape[0]))
    started = time.perf_counter_ns()
    plan = frame_plan(detector, native_wh, altitude_agl_m, config)
    tensor = detector.prepare(image_bgr, plan)
    resized = time.perf_counter_ns()
    outputs = detector.infer(tensor)
    inferred = time.perf_counter_ns()
    found = detector.decode(outputs, plan)
    decoded = time.perf_counter_ns()
    times = StageTimes(resized - started, inferred - resized, decoded - inferred)
    return FrameDetections(plan, found, times)


def open_expert(expert: str, config: Config, model: Optional[str] = None,
                layout: Optional[str] = None) -> OnnxDetector:  # fmt: skip
    """One expert's session: ``model`` (bring your own), else the configured or bundled file."""
    configured = config.experts.bev_model if expert == "bev" else config.experts.baseline_model
    path = model or str(model_path(expert, configured))
    return OnnxDetector(path, config.detector, layout=layout)


def warm_up(detector: OnnxDetector, config: Config) -> int:
    """Run every input shape the detector can meet, so none is first seen in flight."""
    native_wh = (config.camera.image_width_px, config.camera.image_height_px)
    shapes = bucket_shapes(native_wh, detector.policy(config.adaptive))
    return len(detector.warm_up(shapes))


class Experts:
    """Both experts, and the choice between them frame by frame (with its hysteresis)."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self.detectors: Dict[str, OnnxDetector] = {e: open_expert(e, config) for e in EXPERTS}
        self.previous: Optional[str] = None

    def choose(self, off_nadir_deg: Optional[float], altitude_fresh: bool) -> ExpertChoice:
        choice = choose_expert(off_nadir_deg, altitude_fresh, self.previous, self.config.experts)
        self.previous = choice.expert
        return choice


def detection_records(detector: OnnxDetector, found: Detections) -> List[Dict[str, Any]]:
    """Detections as JSON-ready records: class, score, box_xyxy in native pixels."""
    return [
        {"class": detector.class_name(int(index)), "score": float(score),
         "box_xyxy": [float(v) for v in box]}
        for box, score, index in zip(found.boxes_xyxy, found.scores, found.classes)
    ]  # fmt: skip
