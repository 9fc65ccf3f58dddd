"""Ground-plane resizing: the homography both ways (boxes and ground points), and its bounds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.config import default_config
from onboard.core.camera_model import Intrinsics, intersect_ground, pixel_rays, project
from onboard.core.geometry import quat_from_euler_deg, quat_multiply
from onboard.core.ground_plane import (
    GroundView,
    apply,
    frame_boxes_to_raster,
    ground_to_frame_homography,
    ground_to_raster,
    plan_ground_view,
    raster_boxes_to_frame,
    raster_to_ground,
)

CAMERA = default_config().camera
INTRINSICS = Intrinsics.from_camera(CAMERA)  # 1280 × 720, square pixels
GSD = 0.19  # about the bundled BEV expert's target


def attitude(pitch_deg: float, yaw_deg: float = 0.0, roll_deg: float = 0.0) -> tuple:
    return quat_multiply(
        quat_from_euler_deg(0.0, 0.0, yaw_deg), quat_from_euler_deg(roll_deg, pitch_deg, 0.0)
    )


def view(
    pitch_deg: float, altitude_m: float = 60.0, yaw_deg: float = 0.0, **limits: float
) -> GroundView:
    bounds = {"max_range_m": 400.0, "max_stretch": 2.0, "max_px": 4e6, "max_w": 4096, "max_h": 4096}
    bounds.update(limits)
    found, why = plan_ground_view(
        INTRINSICS,
        attitude(pitch_deg, yaw_deg),
        altitude_m,
        GSD,
        bounds["max_range_m"],
        bounds["max_stretch"],
        int(bounds["max_px"]),
        (int(bounds["max_w"]), int(bounds["max_h"])),
    )
    assert found is not None, why
    return found


def flat(north: np.ndarray, east: np.ndarray) -> np.ndarray:
    return np.zeros_like(north)


@settings(max_examples=40, deadline=None)
@given(
    pitch=st.floats(-89.0, -25.0),
    yaw=st.floats(-180.0, 180.0),
    roll=st.floats(-5.0, 5.0),
    altitude=st.floats(5.0, 150.0),
)
def test_the_homography_is_the_pinhole_camera_on_flat_ground(
    pitch: float, yaw: float, roll: float, altitude: float
) -> None:
    camera = attitude(pitch, yaw, roll)
    rng = np.random.default_rng(0)
    ground = rng.uniform(-altitude, altitude, size=(20, 2))
    points = np.concatenate([ground, np.full((20, 1), 0.0)], axis=1)
    pixels, in_front = project(points, np.array([0.0, 0.0, -altitude]), camera, INTRINSICS)
    mapped = apply(ground_to_frame_homography(INTRINSICS, camera, altitude), ground)
    np.testing.assert_allclose(mapped[in_front], pixels[in_front], rtol=1e-9, atol=1e-6)
    # And back: the ray through each pixel meets the ground where the inverse says.
    inverse = np.linalg.inv(ground_to_frame_homography(INTRINSICS, camera, altitude))
    rays = pixel_rays(pixels[in_front], camera, INTRINSICS)
    hits, ok = intersect_ground(np.array([0.0, 0.0, -altitude]), rays, flat)
    np.testing.assert_allclose(apply(inverse, pixels[in_front])[ok], hits[ok, :2], atol=1e-6)


@pytest.mark.parametrize("pitch", [-70.0, -50.0, -35.0])
def test_raster_points_frame_pixels_and_ground_points_agree(pitch: float) -> None:
    found = view(pitch, yaw_deg=30.0)
    width, height = found.raster_wh
    raster = np.array([[0.0, 0.0], [width - 1.0, height - 1.0], [width / 2, height / 3]])
    ground = raster_to_ground(found, raster)
    np.testing.assert_allclose(ground_to_raster(found, ground), raster, atol=1e-6)
    # A raster point lands on the frame pixel that sees its ground point.
    pixels, _ = project(
        np.concatenate([ground, np.zeros((3, 1))], axis=1),
        np.array([0.0, 0.0, -60.0]),
        attitude(pitch, 30.0),
        INTRINSICS,
    )
    np.testing.assert_allclose(apply(found.frame_from_raster, raster), pixels, atol=1e-6)
    # Neighbouring raster pixels are one GSD apart on the ground, across and along.
    steps = raster_to_ground(found, raster[2] + np.array([[1.0, 0.0], [0.0, 1.0]])) - ground[2]
    np.testing.assert_allclose(np.hypot(*steps.T), [GSD, GSD], rtol=1e-9)
    # Rows run from far (top) to near (bottom).
    top, bottom = raster_to_ground(found, np.array([[width / 2, 0.0], [width / 2, height - 1.0]]))
    assert np.hypot(*top) > np.hypot(*bottom)


def test_boxes_go_both_ways() -> None:
    # At nadir, image top to the north: the raster is the frame scaled and a box stays a box.
    nadir = view(-90.0, altitude_m=50.0)
    boxes = np.array([[100.0, 200.0, 180.0, 240.0], [600.0, 300.0, 640.0, 380.0]])
    there = frame_boxes_to_raster(nadir, boxes)
    np.testing.assert_allclose(raster_boxes_to_frame(nadir, there, (1280, 720)), boxes, atol=1e-6)
    # Oblique: the bounds of the mapped corners hold the original box, and come back to it
    # no smaller (a box's corners are its extremes in both views only at nadir).
    oblique = view(-45.0)
    there = frame_boxes_to_raster(oblique, boxes)
    assert np.all(there[:, 2] > there[:, 0])
    assert np.all(there[:, 3] > there[:, 1])
    back = raster_boxes_to_frame(oblique, there, (1280, 720))
    assert np.all(back[:, :2] <= boxes[:, :2] + 1e-6)
    assert np.all(back[:, 2:] >= boxes[:, 2:] - 1e-6)
    # Boxes mapped back are clipped to the frame.
    whole = np.array([[0.0, 0.0, *oblique.raster_wh]], dtype=np.float64)
    clipped = raster_boxes_to_frame(oblique, whole, (1280, 720))[0]
    assert 0.0 <= clipped[0] <= clipped[2] <= 1280.0
    assert 0.0 <= clipped[1] <= clipped[3] <= 720.0


def _far_pixel_gsd(found: GroundView, pitch_deg: float, altitude_m: float) -> float:
    """The frame's own GSD (ground metres per frame pixel, down the image) at the middle of
    the raster's far edge."""
    pixel = apply(found.frame_from_raster, np.array([[found.raster_wh[0] / 2, 0.0]]))[0]
    to_ground = np.linalg.inv(
        ground_to_frame_homography(INTRINSICS, attitude(pitch_deg), altitude_m)
    )
    a, b = apply(to_ground, np.array([pixel, pixel + np.array([0.0, 1.0])]))
    return float(np.hypot(*(a - b)))


def test_the_raster_is_bounded_by_range_stretch_and_pixels() -> None:
    # Near the horizon: the ground goes on for kilometres, the raster stops where the frame's
    # own GSD passes twice the raster's (a sample of 49 rows: within a row's step).
    shallow = view(-20.0, altitude_m=60.0)
    assert shallow.far_limit in ("stretch", "range")
    assert _far_pixel_gsd(shallow, -20.0, 60.0) <= 2.0 * GSD * 1.15
    ranged = view(-20.0, altitude_m=60.0, max_range_m=100.0, max_stretch=100.0)
    assert ranged.far_limit == "range"
    assert ranged.far_m <= 100.0
    small = view(-45.0, max_px=200_000, max_w=600, max_h=300)
    width, height = small.raster_wh
    assert small.far_limit == "pixels"
    assert width * height <= 200_000
    assert width <= 600
    assert height <= 300
    # The frame finer than the raster everywhere in it is shrunk first (no aliasing).
    assert 0.0 < small.prescale < 1.0


def test_no_ground_no_raster() -> None:
    found, why = plan_ground_view(
        INTRINSICS, attitude(20.0), 60.0, GSD, 400.0, 2.0, 10**6, (2048, 2048)
    )
    assert found is None
    assert "no ground in view" in why
    found, why = plan_ground_view(
        INTRINSICS, attitude(-45.0), 0.0, GSD, 400.0, 2.0, 10**6, (2048, 2048)
    )
    assert found is None
    assert "not above the ground" in why


def test_prescale_and_the_warp_read_the_same_pixels() -> None:
    found = view(-60.0, altitude_m=30.0)
    scale = np.array(found.prescaled_wh) / np.array([1280.0, 720.0])
    raster = np.array([[10.0, 10.0], [found.raster_wh[0] - 5.0, found.raster_wh[1] - 5.0]])
    frame = apply(found.frame_from_raster, raster)
    small = apply(found.source_from_raster, raster)
    np.testing.assert_allclose(small, (frame + 0.5) * scale - 0.5, rtol=1e-6)
