"""The pinhole model: projection and rays invert each other; the ground is met exactly."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.camera_model import Intrinsics, intersect_ground, pixel_rays, project
from onboard.core.geometry import quat_from_euler_deg

CAMERA = default_config().camera
INTRINSICS = Intrinsics.from_camera(CAMERA)


def flat(north: np.ndarray, east: np.ndarray) -> np.ndarray:
    return np.zeros_like(north)


def test_nadir_image_top_is_north_and_right_is_east() -> None:
    nadir = quat_from_euler_deg(0, -90, 0)
    points = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    uv, front = project(points, np.array([0.0, 0.0, -50.0]), nadir, INTRINSICS)
    assert front.all()
    assert uv[0, 1] < INTRINSICS.cy_px  # north is up
    assert uv[1, 0] > INTRINSICS.cx_px  # east is right


@given(
    st.floats(-60, 60),
    st.floats(-89, -20),
    st.floats(-180, 180),
    st.floats(0, 1279),
    st.floats(0, 719),
    st.floats(5, 300),
)
def test_a_pixel_ray_meets_the_ground_where_the_ground_projects_back(
    roll: float, pitch: float, yaw: float, u: float, v: float, altitude: float
) -> None:
    attitude = quat_from_euler_deg(roll, pitch, yaw)
    position = np.array([3.0, -7.0, -altitude])
    ray = pixel_rays(np.array([[u, v]]), attitude, INTRINSICS)
    ground, hit = intersect_ground(position, ray, flat)
    if not hit[0]:
        return  # above the horizon
    assert ground[0, 2] == pytest.approx(0.0, abs=1e-9)
    uv, front = project(ground, position, attitude, INTRINSICS)
    assert front[0]
    assert uv[0] == pytest.approx([u, v], abs=1e-6)


def test_hills_are_met_on_their_slope() -> None:
    def hill(north: np.ndarray, east: np.ndarray) -> np.ndarray:
        return 20.0 * np.exp(-(north**2 + east**2) / (2 * 40.0**2))

    attitude = quat_from_euler_deg(0, -60, 0)
    rays = pixel_rays(np.array([[640.0, 360.0], [100.0, 600.0]]), attitude, INTRINSICS)
    points, hits = intersect_ground(np.array([-80.0, 0.0, -60.0]), rays, hill)
    assert hits.all()
    np.testing.assert_allclose(-points[:, 2], hill(points[:, 0], points[:, 1]), atol=1e-3)


def test_a_smaller_frame_scales_the_intrinsics() -> None:
    half = Intrinsics.from_camera(CAMERA, (640, 360))
    assert half.fx_px == pytest.approx(INTRINSICS.fx_px / 2)
    assert half.cx_px == 320.0
