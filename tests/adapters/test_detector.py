"""The detector whole (the onnxruntime session and its decoder) on real (small) ONNX models:
providers, plans, decoding, NMS."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from onboard.config import default_config
from onboard.core.decode import efficientdet_anchors
from onboard.core.resize import bucket_shapes, plan_for_altitude
from onboard.errors import DetectorError
from onboard.pipeline import frame_plan, open_detector
from tests.adapters.onnx_models import constant_detector, onboard_metadata, yolov8_candidates

DEFAULTS = default_config()
IMAGE = np.full((720, 1280, 3), 90, dtype=np.uint8)


def adaptive_model(tmp_path: Path) -> Path:
    # Two overlapping cars, a person, and a weak car; in model-input pixels.
    candidates = yolov8_candidates(
        [[100, 50, 30, 12], [102, 51, 30, 12], [300, 200, 4, 4], [500, 300, 30, 12]],
        [[0.9, 0.0], [0.8, 0.0], [0.0, 0.7], [0.1, 0.0]],
    )
    return constant_detector(
        tmp_path / "bev.onnx", candidates, metadata=onboard_metadata("yolov8", ["car", "person"])
    )


def test_a_dynamic_model_takes_the_adaptive_plan(tmp_path: Path) -> None:
    detector = open_detector(adaptive_model(tmp_path), DEFAULTS.detector)
    assert detector.spec.fixed_input_wh is None
    assert detector.spec.classes == ("car", "person")
    assert detector.model.providers[-1] == "CPUExecutionProvider"
    adaptive = plan_for_altitude((1280, 720), 50.0, DEFAULTS.camera, DEFAULTS.adaptive)
    plan = frame_plan(detector, (1280, 720), 50.0, DEFAULTS)
    assert plan == adaptive
    found = detector.detect(IMAGE, plan)
    # NMS merged the two cars; the score threshold dropped the weak one.
    assert [detector.decoder.class_name(c) for c in found.classes] == ["car", "person"]
    scale_x, scale_y = plan.scale_xy
    expected = [85 / scale_x, 44 / scale_y, 115 / scale_x, 56 / scale_y]
    np.testing.assert_allclose(found.boxes_xyxy[0], expected)
    assert found.scores.tolist() == pytest.approx([0.9, 0.7])


def test_missing_providers_fall_back_with_a_reason(tmp_path: Path) -> None:
    detector = open_detector(adaptive_model(tmp_path), DEFAULTS.detector)
    import onnxruntime

    if "TensorrtExecutionProvider" not in onnxruntime.get_available_providers():
        assert any("TensorrtExecutionProvider" in n for n in detector.model.provider_notes)
    assert "CPUExecutionProvider" in detector.model.providers


def test_warm_up_runs_every_bucket(tmp_path: Path) -> None:
    detector = open_detector(adaptive_model(tmp_path), DEFAULTS.detector)
    shapes = bucket_shapes((1280, 720), DEFAULTS.adaptive)
    assert detector.warm_up(shapes) == shapes


def test_a_fixed_model_is_letterboxed(tmp_path: Path) -> None:
    candidates = yolov8_candidates([[320, 100, 64, 32]], [[0.95]])
    path = constant_detector(
        tmp_path / "fixed.onnx", candidates, input_hw=(640, 640), metadata={"names": "{0: 'car'}"}
    )  # an Ultralytics-style export
    detector = open_detector(path, DEFAULTS.detector, layout="yolov8")
    assert detector.spec.fixed_input_wh == (640, 640)
    assert detector.spec.classes == ("car",)
    plan = frame_plan(detector, (1280, 720), None, DEFAULTS)
    assert plan.resized_wh == (640, 360)
    found = detector.detect(IMAGE, plan)
    np.testing.assert_allclose(found.boxes_xyxy[0], [576, 168, 704, 232])  # × 2 back to native
    assert detector.warm_up([]) == [(640, 640)]


def test_a_model_without_a_layout_is_refused(tmp_path: Path) -> None:
    path = constant_detector(tmp_path / "mystery.onnx", yolov8_candidates([[1, 1, 1, 1]], [[1]]))
    with pytest.raises(DetectorError, match="not recognised from its outputs"):
        open_detector(path, DEFAULTS.detector)


def test_files_that_are_not_models(tmp_path: Path) -> None:
    with pytest.raises(DetectorError, match="no such model file"):
        open_detector(tmp_path / "none.onnx", DEFAULTS.detector)
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(DetectorError, match="onnxruntime cannot load it"):
        open_detector(tmp_path / "junk.onnx", DEFAULTS.detector)


def onboard_layout_model(tmp_path: Path, **extra: str) -> Path:
    """A constant one-level ``onboard`` map: one car cell, one person cell, 40 × 40 cells."""
    level = np.zeros((1, 6, 40, 40))
    level[0, 4:] = -20.0
    level[0, :, 2, 3] = [0.0, 0.0, np.log(30 / 8), np.log(12 / 8), 2.0, -20.0]  # car, 0.88
    level[0, :, 10, 10] = [0.0, 0.0, 0.0, 0.0, -20.0, -0.5]  # person, 0.38
    metadata = {**onboard_metadata("onboard", ["car", "person"]), "onboard.strides": "[8]", **extra}
    return constant_detector(tmp_path / "ours.onnx", level, metadata=metadata)


def test_our_layout_takes_its_strides_and_reference_from_the_model(tmp_path: Path) -> None:
    reference = '{"class": "car", "length_m": 4.5, "width_m": 1.8, "area_px2": 300}'
    detector = open_detector(
        onboard_layout_model(tmp_path, **{"onboard.reference": reference}), DEFAULTS.detector
    )
    assert detector.spec.strides == (8,)
    policy = detector.policy(DEFAULTS.adaptive)
    assert policy.reference_area_px2 == 300.0
    assert policy.buckets_px == DEFAULTS.adaptive.buckets_px  # the deployment's, kept
    plan = plan_for_altitude((1280, 720), 60.0, DEFAULTS.camera, policy)
    found = detector.detect(IMAGE, plan)
    assert [detector.decoder.class_name(int(c)) for c in found.classes] == ["car", "person"]
    centre_x = (found.boxes_xyxy[0, 0] + found.boxes_xyxy[0, 2]) / 2
    # Cell 3's centre, back in native pixels through the resized width.
    assert centre_x == pytest.approx(3.5 * 8 * 1280 / plan.resized_wh[0])


def test_per_class_thresholds_replace_the_common_one(tmp_path: Path) -> None:
    config = replace(
        DEFAULTS.detector, score_threshold=0.3, class_score_thresholds=(("person", 0.5),)
    )
    detector = open_detector(onboard_layout_model(tmp_path), config)
    assert detector.decoder.thresholds == [0.3, 0.5]
    plan = plan_for_altitude((1280, 720), 60.0, DEFAULTS.camera, DEFAULTS.adaptive)
    assert [detector.decoder.class_name(int(c)) for c in detector.detect(IMAGE, plan).classes] == [
        "car"
    ]


def test_our_layout_needs_its_strides(tmp_path: Path) -> None:
    path = onboard_layout_model(tmp_path, **{"onboard.strides": "[8, 16]"})
    with pytest.raises(DetectorError, match=r"1 outputs but onboard.strides has 2"):
        open_detector(path, DEFAULTS.detector)
    broken = onboard_layout_model(tmp_path, **{"onboard.reference": "{car"})
    with pytest.raises(DetectorError, match=r"metadata 'onboard.reference' is not JSON"):
        open_detector(broken, DEFAULTS.detector)


def test_an_efficientdet_export_with_imagenet_normalisation(tmp_path: Path) -> None:
    anchors = efficientdet_anchors((512, 512))
    regression = np.zeros((1, len(anchors), 4))
    classification = np.zeros((1, len(anchors), 3))
    classification[0, 100, 2] = 0.8
    path = constant_detector(
        tmp_path / "d0.onnx",
        {"classification": classification, "regression": regression},
        input_hw=(512, 512),
        metadata={"onboard.classes": '["a", "b", "c"]'},
    )
    detector = open_detector(path, DEFAULTS.detector, layout="efficientdet")
    assert detector.spec.mean == (0.485, 0.456, 0.406)
    plan = frame_plan(detector, (1280, 720), None, DEFAULTS)
    tensor = detector.prepare(np.zeros((720, 1280, 3), np.uint8), plan)
    assert tensor[0, 0, 0, 0] == pytest.approx(-0.485 / 0.229)  # black, normalised
    found = detector.detect(IMAGE, plan)
    assert [detector.decoder.class_name(int(c)) for c in found.classes] == ["c"]
    np.testing.assert_allclose(found.boxes_xyxy[0], np.clip(anchors[100], 0, None) * 2.5)


def test_the_pool_threads_spin_or_sleep_as_configured(tmp_path: Path) -> None:
    """[detector] spin_wait reaches onnxruntime's session: its pool threads spin between
    runs (its default) or sleep (less CPU on a shared companion computer)."""
    model = adaptive_model(tmp_path)
    for spin, entry in ((True, "1"), (False, "0")):
        detector = open_detector(model, replace(DEFAULTS.detector, spin_wait=spin))
        options = detector.model.session.get_session_options()
        assert options.get_session_config_entry("session.intra_op.allow_spinning") == entry
        assert options.get_session_config_entry("session.inter_op.allow_spinning") == entry
        found = detector.detect(IMAGE, frame_plan(detector, (1280, 720), 50.0, DEFAULTS))
        assert len(found.scores) == 2  # and it detects as before
