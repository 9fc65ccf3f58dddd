"""The frame's path: the altitude's plan for a dynamic model, a letterbox for a fixed one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from onboard.adapters.detector import OnnxDetector
from onboard.config import default_config
from onboard.core.resize import bucket_shapes, plan_for_altitude
from onboard.pipeline import Experts, detect_frame, detection_records, open_expert, warm_up
from tests.adapters.onnx_models import constant_detector, onboard_metadata, yolov8_candidates

CONFIG = default_config()
IMAGE = np.zeros((720, 1280, 3), np.uint8)


def test_dynamic_models_follow_the_altitude(tmp_path: Path) -> None:
    candidates = yolov8_candidates([[40, 30, 20, 10]], [[0.8]])
    path = constant_detector(
        tmp_path / "m.onnx", candidates, metadata=onboard_metadata("yolov8", ["car"])
    )
    detector = OnnxDetector(path, CONFIG.detector)
    low = detect_frame(detector, IMAGE, 20.0, CONFIG)
    high = detect_frame(detector, IMAGE, 80.0, CONFIG)
    assert low.plan == plan_for_altitude((1280, 720), 20.0, CONFIG.camera, CONFIG.adaptive)
    # The same model-input box is a larger native box at low altitude.
    low_width = low.detections.boxes_xyxy[0, 2] - low.detections.boxes_xyxy[0, 0]
    high_width = high.detections.boxes_xyxy[0, 2] - high.detections.boxes_xyxy[0, 0]
    assert low_width > 3 * high_width
    assert detection_records(detector, low.detections)[0]["class"] == "car"


def test_fixed_models_are_letterboxed(tmp_path: Path) -> None:
    candidates = yolov8_candidates([[40, 30, 20, 10]], [[0.8]])
    path = constant_detector(
        tmp_path / "f.onnx",
        candidates,
        input_hw=(320, 320),
        metadata=onboard_metadata("yolov8", ["car"]),
    )
    frame = detect_frame(OnnxDetector(path, CONFIG.detector), IMAGE, 50.0, CONFIG)
    assert frame.plan.input_wh == (320, 320)
    assert frame.plan.resized_wh == (320, 180)


def test_both_bundled_experts_and_the_choice_between_them() -> None:
    experts = Experts(CONFIG)
    assert experts.detectors["bev"].spec.fixed_input_wh is None
    assert experts.detectors["baseline"].spec.fixed_input_wh is not None
    # The choice keeps its state across frames: hysteresis at the 15° threshold.
    chosen = [experts.choose(angle, True).expert for angle in (5.0, 17.0, 19.0, 16.0)]
    assert chosen == ["bev", "bev", "baseline", "baseline"]
    assert experts.choose(2.0, False).reason == "altitude unknown or stale"


def test_warm_up_covers_every_bucket_of_the_adaptive_expert() -> None:
    bev = open_expert("bev", CONFIG)
    shapes = bucket_shapes((1280, 720), bev.policy(CONFIG.adaptive))
    assert warm_up(bev, CONFIG) == len(shapes)
    assert warm_up(open_expert("baseline", CONFIG), CONFIG) == 1
