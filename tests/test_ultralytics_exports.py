"""Real exporter output: YOLOv8n and YOLO11n built from their YAML by the ultralytics package
and exported to ONNX by it (`python -m tools.ultralytics_exports`, which `tools/dev.py check`
runs in .venv-ultralytics). Random weights: these tests check what the runtime reads of a
real export — layout, names, stride, pre-processing — and the plans, tiles and round trips,
not accuracy."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from onboard.config import default_config
from onboard.pipeline import detect_frame, frame_plan, open_expert
from tests.helpers import run_onboard
from tools.fixed_input import fix_input_shape

EXPORTS = Path(os.environ.get("ONBOARD_ULTRALYTICS_EXPORTS", "/nonexistent"))
pytestmark = pytest.mark.skipif(
    not (EXPORTS / "exports.json").is_file(),
    reason="no ultralytics exports (python3 tools/dev.py check makes them)",
)
CONFIG = default_config()
FRAME = np.full((720, 1280, 3), 120, np.uint8)


@pytest.mark.parametrize("name", ["yolov8n-320.onnx", "yolo11n-320.onnx", "yolov8n-dynamic.onnx"])
def test_a_real_export_is_read_as_it_is(name: str) -> None:
    detector = open_expert("bev", CONFIG, str(EXPORTS / name))
    spec = detector.spec
    assert spec.layout == "yolov8"  # recognised from the export: no --layout, no onboard.*
    assert spec.classes_from == "metadata names"
    assert len(spec.classes) == 80  # from its YAML's head, named '0' … '79' without a dataset
    assert spec.stride_px == 32
    assert (spec.channels, spec.input_scale, spec.pad_value) == ("rgb", 1 / 255.0, 114.0)
    if name.endswith("-320.onnx"):
        assert spec.fixed_input_wh == (320, 320)
        assert not spec.dynamic_batch
    else:
        assert spec.fixed_input_wh is None
        assert spec.dynamic_batch


def test_gsd_tiles_of_a_fixed_export_cover_the_frame_and_map_back_inside_it() -> None:
    detector = open_expert("bev", CONFIG, str(EXPORTS / "yolov8n-320.onnx"))
    for altitude in (20.0, 60.0, 120.0):
        found = detect_frame(detector, FRAME, altitude, CONFIG, gsd_tiles=True)
        plan = found.plan
        assert plan.input_wh == (320, 320)
        assert plan.model_runs == max(1, len(plan.tiles))
        if altitude >= 60.0:
            assert plan.model_runs > 1
        boxes = found.detections.boxes_xyxy
        assert np.all(boxes[:, :2] >= 0)
        assert np.all(boxes[:, 2] <= 1280)
        assert np.all(boxes[:, 3] <= 720)


def test_a_dynamic_export_gets_the_adaptive_plan_at_its_stride() -> None:
    detector = open_expert("bev", CONFIG, str(EXPORTS / "yolov8n-dynamic.onnx"))
    for altitude in (15.0, 47.0, 100.0):
        plan = frame_plan(detector, (1280, 720), altitude, CONFIG, gsd_tiles=True)
        assert plan.tiles == ()
        assert plan.input_wh[0] % 32 == 0
        assert plan.input_wh[1] % 32 == 0
        detect_frame(detector, FRAME, altitude, CONFIG)  # runs at that shape


def test_tiles_in_one_batch_give_what_tiles_one_by_one_give(tmp_path: Path) -> None:
    # The same weights fixed at 320 × 320 with a dynamic batch: one run for all tiles.
    batched = fix_input_shape(EXPORTS / "yolov8n-dynamic.onnx", tmp_path / "b.onnx", 320, 320, 0)
    one_by_one = fix_input_shape(EXPORTS / "yolov8n-dynamic.onnx", tmp_path / "s.onnx", 320, 320, 1)
    image = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    low = open_expert("bev", CONFIG, str(one_by_one))
    high = open_expert("bev", CONFIG, str(batched))
    assert high.spec.dynamic_batch
    assert not low.spec.dynamic_batch
    tensor = high.prepare(image, frame_plan(high, (1280, 720), 120.0, CONFIG, gsd_tiles=True))
    assert len(tensor) > 1
    for a, b in zip(low.model.run(tensor), high.model.run(tensor)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-3)


def test_onboard_detect_and_plan_take_a_real_export(tmp_path: Path) -> None:
    image = tmp_path / "frame.png"
    import cv2

    cv2.imwrite(str(image), FRAME)
    model = str(EXPORTS / "yolov8n-320.onnx")
    done = run_onboard("detect", str(image), "--altitude-m", "90", "--model", model, "--json")
    assert done.returncode == 0, done.stderr
    assert isinstance(json.loads(done.stdout), list)
    plan = json.loads(run_onboard("plan", "--altitude-m", "90", "--model", model, "--json").stdout)
    assert plan["model_runs"] == len(plan["tiles"]) > 1
