"""Georeferencing: pixels to latitude/longitude on the plane the altitude implies."""

from __future__ import annotations

import math
from typing import List

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.camera_model import Intrinsics, project
from onboard.core.geometry import quat_from_euler_deg, quat_multiply
from onboard.core.georef import (
    GroundPoints,
    box_pixels,
    georeference,
    meters_per_degree,
    of_boxes,
)
from onboard.core.gsd import ground_sample_distance

CAMERA = default_config().camera
INTRINSICS = Intrinsics.from_camera(CAMERA)


def camera_attitude(pitch_deg: float, yaw_deg: float = 0.0) -> tuple:
    return quat_multiply(
        quat_from_euler_deg(0.0, 0.0, yaw_deg), quat_from_euler_deg(0.0, pitch_deg, 0.0)
    )


def test_meters_per_degree_are_wgs84s() -> None:
    north, east = meters_per_degree(0.0)
    assert north == pytest.approx(110574.3, abs=0.1)
    assert east == pytest.approx(111319.5, abs=0.1)
    assert meters_per_degree(60.0)[1] == pytest.approx(55800.0, rel=2e-3)


def test_the_image_centre_at_nadir_is_below_the_vehicle() -> None:
    centre = np.array([[INTRINSICS.cx_px, INTRINSICS.cy_px]])
    ground = georeference(
        centre, camera_attitude(-90.0), INTRINSICS, 48.5, 9.05, 50.0, attitude_sigma_deg=1.0
    )
    assert ground.hits.tolist() == [True]
    assert ground.lat_deg[0] == pytest.approx(48.5, abs=1e-9)
    assert ground.lon_deg[0] == pytest.approx(9.05, abs=1e-9)
    assert ground.sigma_m[0] == pytest.approx(50.0 * math.radians(1.0), rel=1e-6)


def test_a_nadir_pixel_step_is_one_gsd() -> None:
    gsd = ground_sample_distance(CAMERA, 40.0).x_m_per_px
    uv = np.array(
        [[INTRINSICS.cx_px, INTRINSICS.cy_px], [INTRINSICS.cx_px + 100, INTRINSICS.cy_px]]
    )
    ground = georeference(uv, camera_attitude(-90.0), INTRINSICS, 0.0, 0.0, 40.0)
    step = math.hypot(ground.north_m[1] - ground.north_m[0], ground.east_m[1] - ground.east_m[0])
    assert step == pytest.approx(100 * gsd, rel=1e-6)


def test_a_boxs_ground_size_is_its_diagonal_in_gsds_at_nadir() -> None:
    """of_boxes: the centres as georeference places them, and each box's corner-to-corner
    distance on the ground (NaN where a corner misses it), from one call."""
    gsd = ground_sample_distance(CAMERA, 40.0).x_m_per_px
    cx, cy = INTRINSICS.cx_px, INTRINSICS.cy_px
    boxes = np.array([[cx - 30, cy - 40, cx + 30, cy + 40], [100.0, 200.0, 140.0, 220.0]])
    ground = of_boxes(
        georeference(box_pixels(boxes), camera_attitude(-90.0), INTRINSICS, 48.5, 9.05, 40.0)
    )
    centres = georeference(
        (boxes[:, :2] + boxes[:, 2:]) / 2.0, camera_attitude(-90.0), INTRINSICS, 48.5, 9.05, 40.0
    )
    assert ground.lat_deg.tolist() == centres.lat_deg.tolist()
    assert ground.extent_m is not None
    assert ground.extent_m[0] == pytest.approx(100 * gsd, rel=1e-3)  # 60 × 80 px
    assert ground.extent_m[1] > 0.0
    # Oblique: a box reaching above the horizon has no size on the ground.
    tall = np.array([[cx - 10, 0.0, cx + 10, cy + 20]])
    sky = of_boxes(georeference(box_pixels(tall), camera_attitude(-5.0), INTRINSICS, 0, 0, 40))
    assert sky.extent_m is not None
    assert math.isnan(sky.extent_m[0])


@given(
    st.floats(-89.0, -35.0),
    st.floats(-180.0, 180.0),
    st.floats(5.0, 150.0),
    st.floats(0.0, 1279.0),
    st.floats(0.0, 719.0),
)
def test_ground_points_project_back_to_their_pixels(
    pitch: float, yaw: float, altitude: float, u: float, v: float
) -> None:
    attitude = camera_attitude(pitch, yaw)
    ground = georeference(np.array([[u, v]]), attitude, INTRINSICS, 10.0, 20.0, altitude)
    if not ground.hits[0]:
        return  # above the horizon: nothing on the ground
    point = np.array([[ground.north_m[0], ground.east_m[0], altitude]])  # camera at 0, 0, 0
    pixels, in_front = project(point, np.zeros(3), attitude, INTRINSICS)
    assert in_front[0]
    np.testing.assert_allclose(pixels[0], [u, v], atol=1e-6)


def test_uncertainty_grows_away_from_nadir_and_misses_are_nan() -> None:
    uv = np.array([[640.0, 360.0], [640.0, 0.0]])
    level = georeference(uv, camera_attitude(-90.0), INTRINSICS, 0.0, 0.0, 50.0, 1.0, 0.5, 2.0)
    oblique = georeference(uv, camera_attitude(-40.0), INTRINSICS, 0.0, 0.0, 50.0, 1.0, 0.5, 2.0)
    assert level.sigma_m[1] > level.sigma_m[0] >= 2.0
    assert oblique.sigma_m[0] > level.sigma_m[0]
    horizon = georeference(uv, camera_attitude(0.0), INTRINSICS, 0.0, 0.0, 50.0)
    assert not horizon.hits[1]
    assert math.isnan(horizon.lat_deg[1])


def test_no_point_outside_wgs84_is_ever_given() -> None:
    corners = np.array([[0.0, 0.0], [CAMERA.image_width_px, CAMERA.image_height_px]])
    # East across the antimeridian: longitude wraps to the other side, within ±180°.
    east = georeference(corners, camera_attitude(-60.0, 90.0), INTRINSICS, 10.0, 179.9999, 100.0)
    assert east.hits.all()
    assert ((east.lon_deg >= -180.0) & (east.lon_deg < 180.0)).all()
    assert (east.lon_deg < 0).any()  # crossed
    # North from a metre below the pole along a grazing ray: past the pole is no point.
    grazing = georeference(
        np.array([[INTRINSICS.cx_px, 0.0]]),
        camera_attitude(-20.0),
        INTRINSICS,
        89.99999,
        0.0,
        100.0,
    )
    assert grazing.hits.tolist() == [False]
    assert np.isnan(grazing.lat_deg).all()
    assert np.isnan(grazing.lon_deg).all()


def test_points_beyond_the_range_or_too_uncertain_are_withheld() -> None:
    # The gimbal at the horizon: the ray just below the centre lands kilometres away with
    # a huge σ (issue 34: 33 km, σ 384 km); with the service's bounds it gets no position.
    georef = default_config().georef

    def ground(uv: List[float], pitch_deg: float, *bounds: float) -> GroundPoints:
        sigmas = (2.0, 1.0, 1.5)  # altitude, attitude, position
        attitude = camera_attitude(pitch_deg)
        return georeference(
            np.array([uv]), attitude, INTRINSICS, 48.5, 9.05, 100.0, *sigmas, *bounds
        )

    just_below = [INTRINSICS.cx_px, INTRINSICS.cy_px + 2.0]
    unbounded = ground(just_below, 0.0)
    assert unbounded.hits.tolist() == [True]
    assert math.hypot(unbounded.north_m[0], unbounded.east_m[0]) > 10_000
    bounded = ground(just_below, 0.0, georef.max_ground_range_m, georef.max_sigma_m)
    assert bounded.hits.tolist() == [False]
    assert math.isnan(bounded.lat_deg[0])
    # Within both bounds nothing changes: a nadir frame's corner from 100 m; σ alone: a
    # point within range but more uncertain than max_sigma_m is withheld.
    corner = [0.0, 0.0]
    assert ground(corner, -90.0, georef.max_ground_range_m, georef.max_sigma_m).hits.tolist() == [
        True
    ]
    assert ground(corner, -90.0, georef.max_ground_range_m, 1.0).hits.tolist() == [False]
