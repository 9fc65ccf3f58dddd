"""The frame's path: the altitude's plan for a dynamic model, a letterbox for a fixed one."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from onboard.config import default_config
from onboard.core.geometry import quat_from_euler_deg
from onboard.core.messages import detection_records
from onboard.core.resize import bucket_shapes, plan_for_altitude
from onboard.pipeline import (
    Experts,
    Georeferencer,
    detect_frame,
    frame_plan,
    ground_plan,
    ground_view,
    open_detector,
    open_expert,
    process,
    warm_up,
)
from onboard.ports import PlanInputs
from onboard.preprocess import prepare_input
from onboard.types import Frame, Sourced, VehicleState
from tests.adapters.onnx_models import constant_detector, onboard_metadata, yolov8_candidates

CONFIG = default_config()
IMAGE = np.zeros((720, 1280, 3), np.uint8)


def test_dynamic_models_follow_the_altitude(tmp_path: Path) -> None:
    candidates = yolov8_candidates([[40, 30, 20, 10]], [[0.8]])
    path = constant_detector(
        tmp_path / "m.onnx", candidates, metadata=onboard_metadata("yolov8", ["car"])
    )
    detector = open_detector(path, CONFIG.detector)
    low = detect_frame(detector, IMAGE, 20.0, CONFIG)
    high = detect_frame(detector, IMAGE, 80.0, CONFIG)
    assert low.plan == plan_for_altitude((1280, 720), 20.0, CONFIG.camera, CONFIG.adaptive)
    # The same model-input box is a larger native box at low altitude.
    low_width = low.detections.boxes_xyxy[0, 2] - low.detections.boxes_xyxy[0, 0]
    high_width = high.detections.boxes_xyxy[0, 2] - high.detections.boxes_xyxy[0, 0]
    assert low_width > 3 * high_width
    assert detection_records(detector.decoder, low.detections)[0]["class"] == "car"


def test_fixed_models_are_letterboxed(tmp_path: Path) -> None:
    candidates = yolov8_candidates([[40, 30, 20, 10]], [[0.8]])
    path = constant_detector(
        tmp_path / "f.onnx",
        candidates,
        input_hw=(320, 320),
        metadata=onboard_metadata("yolov8", ["car"]),
    )
    frame = detect_frame(open_detector(path, CONFIG.detector), IMAGE, 50.0, CONFIG)
    assert frame.plan.input_wh == (320, 320)
    assert frame.plan.resized_wh == (320, 180)


def test_both_bundled_experts_and_the_choice_between_them() -> None:
    experts = Experts(CONFIG)
    assert experts.detectors["bev"].spec.fixed_input_wh is None
    assert experts.detectors["baseline"].spec.fixed_input_wh is not None
    # The choice keeps its state across frames: hysteresis at the 15° threshold; oblique
    # frames go to the ground plane, and beyond 65° (+3° hysteresis) to the baseline.
    angles = (5.0, 17.0, 19.0, 16.0, 67.0, 69.0, 66.0)
    chosen = [experts.choose(angle, 50.0).route for angle in angles]
    assert chosen == ["bev", "bev", "ground", "ground", "ground", "baseline", "baseline"]
    assert experts.choose(2.0, None).reason == "altitude unknown or stale"


def test_warm_up_covers_every_bucket_of_the_adaptive_expert() -> None:
    bev = open_expert("bev", CONFIG)
    shapes = bucket_shapes((1280, 720), bev.policy(CONFIG.adaptive))
    assert warm_up(bev, CONFIG) == len(shapes)
    assert warm_up(open_expert("baseline", CONFIG), CONFIG) == 1


def test_after_the_warm_up_every_frame_reuses_the_detectors_input_memory() -> None:
    # An input tensor a frame (11 MB of float32 for the baseline's 1280 x 736) kept the
    # allocator's heap growing after READY=1; the warm-up grows one buffer to the
    # largest input instead, and each frame's tensor is written into it.
    image = np.random.default_rng(3).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    for expert in ("bev", "baseline"):
        detector = open_expert(expert, CONFIG)
        warm_up(detector, CONFIG)
        tensors = [
            detector.prepare(image, frame_plan(detector, (1280, 720), altitude_m, CONFIG))
            for altitude_m in (3.0, 12.0, 40.0, 100.0, 120.0)
        ]
        assert (len({t.shape for t in tensors}) > 1) == (expert == "bev")  # its buckets
        first = tensors[0]
        assert all(np.shares_memory(t, first) for t in tensors)
        # The last frame's input is what the model gets: the buffer holds it, unchanged.
        spec = detector.spec
        plan = frame_plan(detector, (1280, 720), 120.0, CONFIG)
        expected = prepare_input(
            image, plan, spec.channels, spec.input_scale, spec.pad_value, spec.mean, spec.std
        )
        np.testing.assert_array_equal(tensors[-1], expected)


def _state(altitude_agl_m: float) -> VehicleState:
    nadir = quat_from_euler_deg(0.0, -90.0, 0.0)
    return VehicleState(
        t_local_ns=1,
        t_boot_ns=1,
        altitude_agl=Sourced(altitude_agl_m, "terrain", 0),
        altitude_candidates=(Sourced(altitude_agl_m, "terrain", 0),),
        altitude_relative_m=altitude_agl_m,
        altitude_amsl_m=400.0,
        altitude_gps_m=None,
        lat_deg=48.52,
        lon_deg=9.06,
        attitude=(1.0, 0.0, 0.0, 0.0),
        attitude_age_ns=0,
        gimbal=nadir,
        gimbal_frame="yaw_vehicle",
        gimbal_age_ns=0,
        camera_to_ned=nadir,
        off_nadir_deg=0.0,
        stale=(),
    )


def test_a_vehicle_on_the_ground_is_served_by_the_baseline_and_not_placed() -> None:
    # Touchdown: the terrain clearance reads -0.03 m. The frame must not fail (it did:
    # "altitude above ground must be > 0 m" from touchdown on): it goes to the baseline
    # and its boxes get no latitude and longitude.
    experts = Experts(CONFIG)
    georeferencer = Georeferencer(CONFIG)
    frame = Frame(index=0, t_local_ns=1, image=IMAGE, source="test", t_capture_ns=1)
    for altitude_m in (-0.03, 0.0):
        state = _state(altitude_m)
        done = process(
            frame,
            PlanInputs(0.0, altitude_m),
            functools.partial(_state, altitude_m),
            experts,
            georeferencer,
        )
        assert done.choice.expert == "baseline"
        assert "below the BEV expert's" in done.choice.reason
        assert done.message["expert"]["name"] == "baseline"
        assert (
            done.message["georeference"]
            == f"on the ground (altitude above ground {altitude_m:.2f} m)"
        )
        ground, _ = georeferencer.ground_of(
            state, np.array([[600.0, 300.0, 680.0, 420.0]]), (1280, 720)
        )
        assert ground is None
    # In the air the same box is placed.
    ground, reason = georeferencer.ground_of(
        _state(50.0), np.array([[600.0, 300.0, 680.0, 420.0]]), (1280, 720)
    )
    assert reason == "ok"
    assert ground is not None
    assert np.isfinite(ground.lat_deg).all()


def test_every_ground_plane_is_a_shape_the_expert_was_warmed_up_with() -> None:
    """TensorRT builds an engine a shape before flight; an oblique frame must not bring a
    new one: its raster is padded into one of the frame's own input shapes."""
    bev = open_expert("bev", CONFIG)
    policy = bev.policy(CONFIG.adaptive)
    shapes = bucket_shapes((1280, 720), policy)
    intrinsics = Georeferencer(CONFIG).intrinsics((1280, 720))
    for pitch in (-74.0, -60.0, -45.0, -35.0, -26.0):
        for altitude in (4.0, 20.0, 60.0, 120.0):
            view, why = ground_view(
                bev, intrinsics, quat_from_euler_deg(0.0, pitch, 0.0), altitude, CONFIG
            )
            assert view is not None, why
            plan = ground_plan(view, (1280, 720), policy)
            assert plan.input_wh in shapes, (pitch, altitude, view.raster_wh)
            # At the target GSD; a raster smaller than the least input (a few metres up)
            # is enlarged to it, as a nadir frame is.
            assert plan.scale == 1.0 or plan.clamp == "min_side"
            if plan.scale == 1.0:
                assert plan.resized_wh == view.raster_wh


def test_an_oblique_frame_goes_to_the_ground_plane_or_says_why_not() -> None:
    experts = Experts(CONFIG)
    georeferencer = Georeferencer(CONFIG)
    frame = Frame(index=0, t_local_ns=1, image=IMAGE, source="test", t_capture_ns=1)
    oblique = quat_from_euler_deg(0.0, -45.0, 0.0)
    done = process(
        frame, PlanInputs(45.0, 60.0, oblique), lambda: _state(60.0), experts, georeferencer
    )
    assert (done.choice.expert, done.choice.view) == ("bev", "ground")
    assert done.result.ground_view is not None
    expert = done.message["expert"]
    assert expert["view"] == "ground"
    assert expert["camera_q_wxyz"] == list(oblique)
    assert expert["ground"] is not None
    assert expert["ground"]["raster_wh"] == list(done.result.ground_view.raster_wh)
    # Without the camera's attitude there is no ground plane: the baseline, and the reason.
    experts = Experts(CONFIG)
    done = process(
        frame, PlanInputs(45.0, 60.0, None), lambda: _state(60.0), experts, georeferencer
    )
    assert done.choice.expert == "baseline"
    assert done.choice.reason.endswith("the ground plane, but camera attitude unknown")
    assert done.message["expert"]["ground"] is None
