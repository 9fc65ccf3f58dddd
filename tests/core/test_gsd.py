"""Ground sample distance (eq. 1), target GSD (method 1) and dataset scale (method 2)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import List

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.gsd import (
    altitude_agl_m_for_gsd,
    ground_sample_distance,
    reference_box_px,
    scale_from_box_areas,
    target_gsd_m_per_px,
)
from onboard.sections import CameraConfig

CAMERA = default_config().camera

# A DJI Phantom 4 Pro: 1-inch sensor 13.2 × 8.8 mm behind an 8.8 mm lens,
# 5472 × 3648 px. DJI states 2.74 cm/px at 100 m; by hand, eq. (1) gives
# 13.2 / 8.8 · 100 / 5472 = 1.5 · 0.0182749 = 0.0274123 m/px.
PHANTOM_4_PRO = replace(
    CAMERA,
    sensor_width_mm=13.2,
    sensor_height_mm=8.8,
    focal_length_mm=8.8,
    image_width_px=5472,
    image_height_px=3648,
)

altitudes_m = st.floats(min_value=0.1, max_value=5000.0)
cameras = st.builds(
    lambda width_mm, focal_mm, width_px, aspect: replace(
        CAMERA,
        sensor_width_mm=width_mm,
        sensor_height_mm=width_mm / aspect,
        focal_length_mm=focal_mm,
        image_width_px=width_px,
        image_height_px=max(1, round(width_px / aspect)),
    ),
    st.floats(min_value=1.0, max_value=50.0),
    st.floats(min_value=1.0, max_value=200.0),
    st.integers(min_value=64, max_value=12000),
    st.sampled_from([1.0, 4 / 3, 3 / 2, 16 / 9]),
)


def test_gsd_matches_a_published_camera_figure() -> None:
    gsd = ground_sample_distance(PHANTOM_4_PRO, 100.0)
    assert gsd.x_m_per_px == pytest.approx(0.0274123, rel=1e-5)
    assert gsd.y_m_per_px == pytest.approx(0.0274123, rel=1e-5)
    assert round(100 * gsd.mean_m_per_px, 2) == 2.74


def test_gsd_is_per_axis() -> None:
    # A 2:1 anamorphic pixel: the two axes differ, the mean is their geometric mean.
    camera = replace(
        CAMERA,
        sensor_width_mm=8.0,
        sensor_height_mm=2.0,
        image_width_px=1000,
        image_height_px=500,
        focal_length_mm=4.0,
    )
    gsd = ground_sample_distance(camera, 10.0)
    assert gsd.x_m_per_px == pytest.approx(8.0 / 4.0 * 10.0 / 1000)
    assert gsd.y_m_per_px == pytest.approx(2.0 / 4.0 * 10.0 / 500)
    assert gsd.mean_m_per_px == pytest.approx(math.sqrt(0.02 * 0.01))


@given(cameras, altitudes_m, st.floats(min_value=1.01, max_value=100.0))
def test_gsd_is_linear_in_altitude(camera: CameraConfig, altitude_m: float, factor: float) -> None:
    low = ground_sample_distance(camera, altitude_m)
    high = ground_sample_distance(camera, altitude_m * factor)
    assert high.x_m_per_px == pytest.approx(low.x_m_per_px * factor, rel=1e-12)
    assert high.y_m_per_px == pytest.approx(low.y_m_per_px * factor, rel=1e-12)


@given(cameras, altitudes_m, st.integers(min_value=2, max_value=8))
def test_a_downscaled_stream_sees_more_ground_per_pixel(
    camera: CameraConfig, altitude_m: float, divisor: int
) -> None:
    full = ground_sample_distance(camera, altitude_m)
    small_wh = (camera.image_width_px // divisor or 1, camera.image_height_px // divisor or 1)
    small = ground_sample_distance(camera, altitude_m, small_wh)
    assert small.x_m_per_px == pytest.approx(
        full.x_m_per_px * camera.image_width_px / small_wh[0], rel=1e-12
    )


@given(cameras, altitudes_m)
def test_altitude_for_gsd_inverts_eq_1(camera: CameraConfig, altitude_m: float) -> None:
    gsd = ground_sample_distance(camera, altitude_m).mean_m_per_px
    assert altitude_agl_m_for_gsd(camera, gsd) == pytest.approx(altitude_m, rel=1e-12)


@pytest.mark.parametrize("altitude_m", [0.0, -5.0, math.nan, math.inf])
def test_no_gsd_at_or_below_the_ground(altitude_m: float) -> None:
    with pytest.raises(ValueError, match="altitude above ground must be > 0 m"):
        ground_sample_distance(CAMERA, altitude_m)


def test_method_1_the_papers_example() -> None:
    # Paper, section Method: a 4 m × 2 m car at 32 × 32 px is about
    # 45.25 × 22.63 px, so the target GSD is 4 / 45.25 m/px.
    length_px, width_px = reference_box_px(4.0, 2.0, 32.0 * 32.0)
    assert round(length_px, 2) == 45.25
    assert round(width_px, 2) == 22.63
    assert length_px * width_px == pytest.approx(1024.0)
    assert length_px / width_px == pytest.approx(2.0)
    assert target_gsd_m_per_px(4.0, 2.0, 1024.0) == pytest.approx(4.0 / 45.2548, rel=1e-5)


@given(
    st.floats(min_value=0.1, max_value=30.0),
    st.floats(min_value=0.1, max_value=30.0),
    st.floats(min_value=16.0, max_value=1e5),
)
def test_method_1_reference_box_keeps_area_and_aspect(
    length_m: float, width_m: float, area_px2: float
) -> None:
    length_px, width_px = reference_box_px(length_m, width_m, area_px2)
    assert length_px * width_px == pytest.approx(area_px2, rel=1e-12)
    assert length_px / width_px == pytest.approx(length_m / width_m, rel=1e-12)
    gsd = target_gsd_m_per_px(length_m, width_m, area_px2)
    assert width_m / gsd == pytest.approx(width_px, rel=1e-12)


def test_method_2_scales_side_lengths_by_the_root_of_the_area_ratio() -> None:
    # Mean area M = 4096 px² (64 × 64), R = 1024 px² (32 × 32): the sides halve.
    # Equation (2) read literally (R / M on the side) would quarter them.
    assert scale_from_box_areas([4000.0, 4192.0], 1024.0) == pytest.approx(0.5)


def test_method_2_gives_no_scale_without_reference_boxes() -> None:
    assert scale_from_box_areas([], 1024.0) is None
    # Degenerate annotations are no evidence of scale either.
    assert scale_from_box_areas([0.0, -3.0], 1024.0) is None
    assert scale_from_box_areas([0.0, 256.0], 1024.0) == pytest.approx(2.0)


@given(
    st.lists(st.floats(min_value=1.0, max_value=1e6), min_size=1, max_size=50),
    st.floats(min_value=16.0, max_value=1e5),
)
def test_method_2_brings_the_mean_area_to_the_reference(
    areas_px2: List[float], reference_px2: float
) -> None:
    scale = scale_from_box_areas(areas_px2, reference_px2)
    assert scale is not None
    scaled = [area * scale * scale for area in areas_px2]
    assert math.fsum(scaled) / len(scaled) == pytest.approx(reference_px2, rel=1e-9)


@given(cameras, altitudes_m)
def test_methods_1_and_2_agree_on_a_true_size_object(
    camera: CameraConfig, altitude_m: float
) -> None:
    # A car of exactly the reference size, seen at this GSD, gives method 2 the
    # same scale that method 1 derives from the altitude.
    config = default_config().adaptive
    gsd = ground_sample_distance(camera, altitude_m).mean_m_per_px
    car_area_px2 = (config.reference_length_m / gsd) * (config.reference_width_m / gsd)
    target = target_gsd_m_per_px(
        config.reference_length_m, config.reference_width_m, config.reference_area_px2
    )
    method_2 = scale_from_box_areas([car_area_px2], config.reference_area_px2)
    assert method_2 == pytest.approx(gsd / target, rel=1e-9)
