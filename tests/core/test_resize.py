"""Resize plans: clamps, stride and buckets, and boxes both ways."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace
from typing import Optional, Tuple

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.gsd import (
    altitude_agl_m_for_gsd,
    ground_sample_distance,
    reference_box_px,
    scale_from_box_areas,
)
from onboard.core.resize import (
    boxes_input_to_native,
    boxes_native_to_input,
    bucket_shapes,
    plan_for_altitude,
    plan_for_scale,
    policy_target_gsd_m_per_px,
    reference_length_px,
)
from onboard.sections import AdaptiveConfig, CameraConfig
from onboard.types import CLAMPS, ResizePlan

DEFAULTS = default_config()
CAMERA = DEFAULTS.camera
# The worked examples below are for a car covering 1024 px² (32 × 32), the
# paper's usual choice, not the bundled model's 450 px².
POLICY = dataclasses.replace(DEFAULTS.adaptive, reference_area_px2=1024.0)


@st.composite
def policies(draw: st.DrawFn, with_buckets: Optional[bool] = None) -> AdaptiveConfig:
    """Valid policies: bounds that are multiples of the stride, buckets ending at the maximum."""
    stride = draw(st.sampled_from([1, 4, 8, 16, 32]))
    # A network needs some pixels: the smallest minimum side is 16.
    low = stride * draw(st.integers(min_value=-(-16 // stride), max_value=max(1, 256 // stride)))
    high = stride * draw(st.integers(min_value=-(-low // stride), max_value=4096 // stride))
    buckets: Tuple[int, ...] = ()
    use_buckets = draw(st.booleans()) if with_buckets is None else with_buckets
    if use_buckets:
        inner = draw(
            st.lists(
                st.integers(min_value=low // stride, max_value=high // stride),
                max_size=12,
                unique=True,
            )
        )
        buckets = tuple(sorted({stride * b for b in inner if stride * b < high} | {high}))
    return replace(
        POLICY,
        reference_length_m=draw(st.floats(min_value=0.3, max_value=20.0)),
        reference_width_m=draw(st.floats(min_value=0.3, max_value=10.0)),
        reference_area_px2=draw(st.floats(min_value=64.0, max_value=16384.0)),
        stride_px=stride,
        min_input_side_px=low,
        max_input_side_px=high,
        max_upscale=draw(st.floats(min_value=1.0, max_value=8.0)),
        buckets_px=buckets,
    )


@st.composite
def cameras(draw: st.DrawFn) -> CameraConfig:
    width_px = draw(st.integers(min_value=16, max_value=8192))
    # Any frame a plan takes: no more elongated than MAX_ASPECT (24:1).
    height_px = draw(
        st.integers(min_value=max(16, -(-width_px // 24)), max_value=min(8192, width_px * 24))
    )
    pitch_um = draw(st.floats(min_value=0.8, max_value=10.0))
    return replace(
        CAMERA,
        sensor_width_mm=width_px * pitch_um / 1000,
        sensor_height_mm=height_px * pitch_um / 1000,
        focal_length_mm=draw(st.floats(min_value=1.0, max_value=200.0)),
        image_width_px=width_px,
        image_height_px=height_px,
    )


altitudes_m = st.floats(min_value=0.5, max_value=2000.0)


def check_plan_invariants(plan: ResizePlan, policy: AdaptiveConfig) -> None:
    native_w, native_h = plan.native_wh
    resized_w, resized_h = plan.resized_wh
    input_w, input_h = plan.input_wh
    # Padding, never cropping or stretching.
    assert input_w >= resized_w >= 1
    assert input_h >= resized_h >= 1
    assert input_w % policy.stride_px == 0
    assert input_h % policy.stride_px == 0
    # One scale for both axes: each side is the rounded product (at least 1 px).
    assert abs(resized_w - native_w * plan.scale) <= 0.5 + 1e-6 or resized_w == 1
    assert abs(resized_h - native_h * plan.scale) <= 0.5 + 1e-6 or resized_h == 1
    assert max(resized_w, resized_h) <= policy.max_input_side_px
    assert max(input_w, input_h) <= policy.max_input_side_px
    if plan.clamp != "max_side":
        assert min(resized_w, resized_h) >= policy.min_input_side_px
    if plan.clamp is None:
        assert plan.scale == plan.ideal_scale
        assert plan.scale <= policy.max_upscale
    else:
        assert plan.clamp in CLAMPS
        assert plan.scale != plan.ideal_scale
    # Each clamp sets the scale by its own equation.
    short_px, long_px = sorted(plan.native_wh)
    if plan.clamp == "max_upscale":
        assert plan.scale == policy.max_upscale < plan.ideal_scale
    if plan.clamp == "min_side":
        assert plan.scale == policy.min_input_side_px / short_px
    # Only the network's minimum side may enlarge beyond the maximum upscale.
    assert plan.scale <= max(policy.max_upscale, policy.min_input_side_px / short_px)
    if plan.clamp == "max_side":
        assert plan.scale == policy.max_input_side_px / long_px
    if policy.buckets_px:
        assert plan.bucket_px in policy.buckets_px
        assert max(plan.input_wh) == plan.bucket_px
        assert plan.input_wh in bucket_shapes(plan.native_wh, policy)
        # The smallest bucket that holds the frame: the one below would not.
        index = policy.buckets_px.index(plan.bucket_px)
        if index > 0:
            stride_long = -(-max(plan.resized_wh) // policy.stride_px) * policy.stride_px
            assert policy.buckets_px[index - 1] < stride_long
    else:
        assert plan.bucket_px is None
        assert input_w - resized_w < policy.stride_px
        assert input_h - resized_h < policy.stride_px


@given(cameras(), altitudes_m, policies())
def test_every_plan_keeps_its_promises(
    camera: CameraConfig, altitude_m: float, policy: AdaptiveConfig
) -> None:
    plan = plan_for_altitude(camera.image_wh, altitude_m, camera, policy)
    check_plan_invariants(plan, policy)
    gsd = ground_sample_distance(camera, altitude_m).mean_m_per_px
    assert plan.gsd_native_m_per_px == pytest.approx(gsd, rel=1e-12)
    assert plan.gsd_target_m_per_px == pytest.approx(policy_target_gsd_m_per_px(policy))


@given(cameras(), policies(), st.floats(min_value=0.01, max_value=0.99))
def test_unclamped_plans_bring_the_reference_object_to_the_reference_box(
    camera: CameraConfig, policy: AdaptiveConfig, where: float
) -> None:
    # An altitude whose ideal scale lies inside the clamps.
    short_px, long_px = sorted(camera.image_wh)
    lowest = policy.min_input_side_px / short_px
    highest = min(policy.max_upscale, policy.max_input_side_px / long_px)
    # A margin, so that the round trip through the altitude stays inside.
    assume(highest > lowest * 1.001)
    scale = lowest + where * (highest - lowest)
    target = policy_target_gsd_m_per_px(policy)
    altitude_m = altitude_agl_m_for_gsd(camera, scale * target)
    plan = plan_for_altitude(camera.image_wh, altitude_m, camera, policy)
    assert plan.clamp is None
    expected_length_px, _ = reference_box_px(
        policy.reference_length_m, policy.reference_width_m, policy.reference_area_px2
    )
    assert reference_length_px(plan, policy.reference_length_m) == pytest.approx(
        expected_length_px, rel=1e-9
    )
    assert plan.gsd_model_m_per_px == pytest.approx(plan.gsd_target_m_per_px, rel=1e-12)


@given(cameras(), policies(with_buckets=True))
def test_buckets_give_a_finite_set_of_shapes_over_all_altitudes(
    camera: CameraConfig, policy: AdaptiveConfig
) -> None:
    shapes = bucket_shapes(camera.image_wh, policy)
    assert len(shapes) == len(policy.buckets_px)
    seen = {
        plan_for_altitude(camera.image_wh, a, camera, policy).input_wh
        for a in np.geomspace(0.5, 2000.0, 60)
    }
    assert seen <= set(shapes)


@given(cameras(), altitudes_m, policies(), st.data())
def test_boxes_round_trip_to_float_precision(
    camera: CameraConfig, altitude_m: float, policy: AdaptiveConfig, data: st.DataObject
) -> None:
    plan = plan_for_altitude(camera.image_wh, altitude_m, camera, policy)
    width_px, height_px = camera.image_wh
    count = data.draw(st.integers(min_value=1, max_value=20))
    xs = np.array(
        data.draw(st.lists(st.floats(0, width_px), min_size=2 * count, max_size=2 * count))
    ).reshape(count, 2)
    ys = np.array(
        data.draw(st.lists(st.floats(0, height_px), min_size=2 * count, max_size=2 * count))
    ).reshape(count, 2)
    boxes = np.stack([xs.min(1), ys.min(1), xs.max(1), ys.max(1)], axis=1)
    there = boxes_native_to_input(boxes, plan)
    # Inside the resized image, hence inside the input (the rest is padding).
    assert np.all(there[:, [0, 2]] <= plan.resized_wh[0] + 1e-9)
    assert np.all(there[:, [1, 3]] <= plan.resized_wh[1] + 1e-9)
    back = boxes_input_to_native(there, plan)
    np.testing.assert_allclose(back, boxes, rtol=1e-12, atol=1e-9)
    forth = boxes_native_to_input(back, plan)
    np.testing.assert_allclose(forth, there, rtol=1e-12, atol=1e-9)


def test_the_default_camera_at_50_m_by_hand() -> None:
    # GSD_x = 6.17/4.5 · 50/1280 = 0.0535590 m/px, GSD_y = 3.47/4.5 · 50/720
    # = 0.0535494 m/px, mean 0.0535542. Target: sqrt(4.5 · 1.8 / 1024) =
    # 0.0889391 m/px. Scale 0.602145: 1280 → 770.75 → 771, 720 → 433.54 → 434;
    # stride 8 → 776 × 440; the smallest bucket ≥ 776 is 896, whose 16:9
    # shorter side is 504.
    plan = plan_for_altitude((1280, 720), 50.0, CAMERA, POLICY)
    assert plan.gsd_native_m_per_px == pytest.approx(0.0535542, rel=1e-5)
    assert plan.gsd_target_m_per_px == pytest.approx(0.0889391, rel=1e-5)
    assert plan.scale == pytest.approx(0.602145, rel=1e-5)
    assert plan.resized_wh == (771, 434)
    assert plan.input_wh == (896, 504)
    assert plan.bucket_px == 896
    assert plan.clamp is None
    assert plan.interpolation == "area"
    assert plan.pad_wh == (125, 70)


def test_scale_one_where_the_native_gsd_is_the_target() -> None:
    target = policy_target_gsd_m_per_px(POLICY)
    gsd_at_1_m = ground_sample_distance(CAMERA, 1.0).mean_m_per_px
    plan = plan_for_altitude((1280, 720), target / gsd_at_1_m, CAMERA, POLICY)
    assert plan.scale == pytest.approx(1.0, rel=1e-12)
    assert plan.resized_wh == (1280, 720)
    assert plan.interpolation == "none"


def test_low_altitude_hits_the_minimum_side() -> None:
    plan = plan_for_altitude((1280, 720), 2.0, CAMERA, POLICY)
    assert plan.clamp == "min_side"
    assert plan.clamped
    assert min(plan.resized_wh) == POLICY.min_input_side_px
    # The car is then larger than the reference box, and the plan says so.
    assert reference_length_px(plan, POLICY.reference_length_m) > 50.6


def test_high_altitude_hits_the_maximum_side() -> None:
    plan = plan_for_altitude((1280, 720), 400.0, CAMERA, POLICY)
    assert plan.clamp == "max_side"
    assert plan.resized_wh == (1536, 864)
    assert plan.input_wh == (1536, 864)


def test_maximum_upscale() -> None:
    policy = replace(POLICY, max_upscale=1.1)
    plan = plan_for_altitude((1280, 720), 100.0, CAMERA, policy)
    assert plan.ideal_scale > 1.1
    assert plan.clamp == "max_upscale"
    assert plan.scale == 1.1
    assert plan.interpolation == "linear"


def test_a_panorama_beyond_the_input_bounds_ratio_is_refused() -> None:
    # 1536 / 64 = 24: a 30:1 strip cannot meet both bounds, and is not planned below one.
    with pytest.raises(ValueError, match="more elongated than 24:1"):
        plan_for_scale((3000, 100), 0.1, POLICY)
    plan = plan_for_scale((2400, 100), 0.1, POLICY)  # 24:1 meets both
    assert max(plan.resized_wh) <= POLICY.max_input_side_px


def test_portrait_frames_bucket_their_longer_side() -> None:
    plan = plan_for_altitude(
        (720, 1280),
        50.0,
        replace(
            CAMERA,
            sensor_width_mm=3.47,
            sensor_height_mm=6.17,
            image_width_px=720,
            image_height_px=1280,
        ),
        POLICY,
    )
    assert plan.resized_wh == (434, 771)
    assert plan.input_wh == (504, 896)


def test_without_buckets_only_the_stride_rounds() -> None:
    policy = replace(POLICY, buckets_px=())
    plan = plan_for_altitude((1280, 720), 50.0, CAMERA, policy)
    assert plan.input_wh == (776, 440)
    assert plan.bucket_px is None
    assert bucket_shapes((1280, 720), policy) == []


def test_method_2_plan_from_dataset_boxes() -> None:
    # Cars of 64 × 32 px (2048 px²) and R = 1024 px²: scale 1/sqrt(2).
    scale = scale_from_box_areas([64.0 * 32.0] * 3, POLICY.reference_area_px2)
    assert scale is not None
    plan = plan_for_scale((1920, 1080), scale, POLICY)
    assert plan.scale == pytest.approx(1 / math.sqrt(2))
    assert plan.resized_wh == (1358, 764)
    assert plan.gsd_native_m_per_px == pytest.approx(plan.gsd_target_m_per_px / math.sqrt(2))


def test_boxes_in_the_padding_are_clipped_to_the_frame() -> None:
    plan = plan_for_altitude((1280, 720), 50.0, CAMERA, POLICY)
    reaching = np.array([[700.0, 400.0, 890.0, 500.0]])  # past the 771 × 434 image
    native = boxes_input_to_native(reaching, plan)
    assert native[0, 2] == 1280.0
    assert native[0, 3] == 720.0
    unclipped = boxes_input_to_native(reaching, plan, clip=False)
    assert unclipped[0, 2] > 1280.0


@pytest.mark.parametrize(
    ("native_wh", "scale", "message"),
    [
        ((0, 720), 1.0, "frame size must be positive"),
        ((1280, 720), 0.0, "scale must be > 0"),
        ((1280, 720), math.nan, "scale must be > 0"),
    ],
)
def test_bad_plan_inputs_are_refused(
    native_wh: Tuple[int, int], scale: float, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        plan_for_scale(native_wh, scale, POLICY)


def test_boxes_must_have_four_coordinates() -> None:
    plan = plan_for_altitude((1280, 720), 50.0, CAMERA, POLICY)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 4\)"):
        boxes_native_to_input(np.zeros((3, 5)), plan)


def test_a_strip_more_elongated_than_any_camera_is_refused_not_planned_below_the_minimum() -> None:
    from onboard.core.resize import MAX_ASPECT, frame_problem

    # A 1 × 100,000 image became an 8 × 1536 input, below min_input_side_px (issue 34).
    assert "more elongated than 24:1" in str(frame_problem((100_000, 1)))
    assert frame_problem((1764, 430)) is None  # a KIT AIS strip, 4.1:1
    assert frame_problem((int(MAX_ASPECT * 100), 100)) is None
    assert frame_problem((0, 720)) == "frame size must be positive, got 0×720"
