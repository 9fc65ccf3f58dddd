"""The synthetic camera: exact boxes at nadir, clipping, oblique views, determinism."""

from __future__ import annotations

import math
import tracemalloc
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from numpy.typing import NDArray

from onboard.config import default_config
from onboard.core.geometry import quat_from_euler_deg
from onboard.core.gsd import ground_sample_distance
from onboard.sim.camera import SKY, SyntheticCamera
from onboard.sim.scene import GroundObject, Scene
from onboard.sim.world import Flight, TrueState

CAMERA = default_config().camera
FLIGHT = Flight(0)
SCENE = Scene(FLIGHT.terrain, 0)
RENDERER = SyntheticCamera(CAMERA, SCENE)
NADIR = quat_from_euler_deg(0, -90, 0)


def a_car(heading_rad: float) -> GroundObject:
    """A car heading (about) along heading_rad, on flat ground."""
    for thing in SCENE.objects:
        off_hill = (
            math.hypot(
                thing.north_m - FLIGHT.terrain.hill_north_m,
                thing.east_m - FLIGHT.terrain.hill_east_m,
            )
            > 250
        )
        along = abs(math.sin(thing.heading_rad - heading_rad)) < 1e-9
        if thing.category == "car" and off_hill and along:
            return thing
    raise AssertionError("the scene has no such car")


@pytest.mark.parametrize("altitude_m", [5.0, 10.0, 20.0, 35.0, 50.0, 80.0, 120.0])
@pytest.mark.parametrize("heading_rad", [0.0, math.pi / 2])
def test_at_nadir_a_cars_box_is_its_size_over_the_gsd(
    altitude_m: float, heading_rad: float
) -> None:
    car = a_car(heading_rad)
    ground_m = FLIGHT.terrain.height_m(car.north_m, car.east_m)
    frame = RENDERER.render((car.north_m, car.east_m, -(ground_m + altitude_m)), NADIR)
    index = frame.object_ids.index(car.object_id)
    x0, y0, x1, y1 = frame.boxes_xyxy[index]
    gsd = ground_sample_distance(CAMERA, altitude_m)
    along_north = abs(math.cos(car.heading_rad)) > 0.5
    height_m, width_m = (car.length_m, car.width_m) if along_north else (car.width_m, car.length_m)
    # Centred in the frame; a car longer than the frame is clipped to it.
    expected_w = min(width_m / gsd.x_m_per_px, CAMERA.image_width_px)
    expected_h = min(height_m / gsd.y_m_per_px, CAMERA.image_height_px)
    assert x1 - x0 == pytest.approx(expected_w, abs=1.0)
    assert y1 - y0 == pytest.approx(expected_h, abs=1.0)


def test_rendering_is_deterministic() -> None:
    state = FLIGHT.state(60.0)
    a, b = RENDERER.render_state(state), RENDERER.render_state(state)
    assert np.array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.boxes_xyxy, b.boxes_xyxy)
    other = SyntheticCamera(CAMERA, Scene(FLIGHT.terrain, 1)).render_state(state)
    assert not np.array_equal(a.image, other.image)


def test_a_camera_reusing_its_buffers_renders_what_a_fresh_one_does() -> None:
    """The frame-sized arrays are the camera's and written into every render: a render
    after others (nadir, oblique with sky, every effect) is the fresh camera's to the bit,
    also when threads share the camera, and the frame handed out is never one of them."""

    def effects(camera: SyntheticCamera, state: TrueState) -> NDArray[np.uint8]:
        rendered = camera.render_state(
            state, noise_sigma=2.0, optics_sigma_px=0.8, exposure=0.9, motion_blur_px=3
        )
        assert not any(np.shares_memory(rendered.image, b) for b in camera._buffers.values())
        return rendered.image

    states = [FLIGHT.state(t) for t in (40.0, 125.0, 260.0)]
    used = SyntheticCamera(CAMERA, SCENE)
    for state in states:
        used.render_state(state)
        effects(used, state)
    for state in reversed(states):
        assert np.array_equal(effects(SyntheticCamera(CAMERA, SCENE), state), effects(used, state))
    with ThreadPoolExecutor(max_workers=3) as pool:
        shared = list(pool.map(lambda state: effects(used, state), states * 2))
    alone = [effects(SyntheticCamera(CAMERA, SCENE), state) for state in states]
    for index, image in enumerate(shared):
        assert np.array_equal(image, alone[index % len(states)])


def test_after_the_first_a_render_allocates_little_more_than_its_frame() -> None:
    """The camera's own arrays are reused, at nadir and with the sky in view (painting
    the sky by a mask index made two int64 index arrays of 7 MB each a frame)."""
    camera = SyntheticCamera(CAMERA, SCENE)
    frame_bytes = CAMERA.image_width_px * CAMERA.image_height_px * 3
    views = {
        "nadir": ((0.0, 0.0, -40.0), NADIR),
        "the horizon": ((60.0, 20.0, -60.0), quat_from_euler_deg(0, -12, 60)),
        "mostly sky": ((0.0, 0.0, -30.0), quat_from_euler_deg(0, 20, 0)),
    }
    for name, (position, attitude) in views.items():
        camera.render(position, attitude, noise_sigma=2.0)  # the camera's arrays made
        tracemalloc.start()
        try:
            rendered = camera.render(position, attitude, noise_sigma=2.0)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        if name == "mostly sky":
            top = rendered.image[: CAMERA.image_height_px // 2].reshape(-1, 3).mean(axis=0)
            assert np.abs(top - SKY).max() < 2.0  # the upper half is sky (and noise)
        assert peak < frame_bytes + 1_000_000, name


def test_boxes_are_clipped_and_half_hidden_objects_dropped() -> None:
    car = a_car(0.0)
    # The car's centre on the frame's left edge: half of it is out of view.
    gsd = ground_sample_distance(CAMERA, 20.0).x_m_per_px
    shift_m = (CAMERA.image_width_px / 2) * gsd
    frame = RENDERER.render((car.north_m, car.east_m + shift_m, -20.0), NADIR)
    assert (frame.boxes_xyxy[:, [0, 2]] >= 0).all()
    assert (frame.boxes_xyxy[:, [0, 2]] <= CAMERA.image_width_px).all()
    assert (frame.boxes_xyxy[:, [1, 3]] <= CAMERA.image_height_px).all()
    # Exactly half visible passes the 50 % rule; a little further it does not.
    further = RENDERER.render((car.north_m, car.east_m + shift_m + 0.3, -20.0), NADIR)
    assert car.object_id not in further.object_ids


def test_an_oblique_view_shows_the_horizon_and_many_objects() -> None:
    frame = RENDERER.render((60.0, 20.0, -60.0), quat_from_euler_deg(0, -12, 60))
    top = frame.image[:40].reshape(-1, 3).mean(axis=0)
    assert top[0] > top[1] > 100  # pale blue sky (BGR) above the horizon
    assert len(frame.boxes_xyxy) > 50
    widths = frame.boxes_xyxy[:, 2] - frame.boxes_xyxy[:, 0]
    assert (widths > 0).all()


def test_effects_change_the_image_not_the_truth() -> None:
    state = FLIGHT.state(60.0)
    clean = RENDERER.render_state(state)
    noisy = RENDERER.render_state(
        state, noise_sigma=4.0, motion_blur_px=5, exposure=0.8, jpeg_quality=60
    )
    assert not np.array_equal(clean.image, noisy.image)
    assert noisy.image.mean() < clean.image.mean()
    np.testing.assert_array_equal(clean.boxes_xyxy, noisy.boxes_xyxy)


def test_a_downscaled_camera_gives_scaled_boxes() -> None:
    car = a_car(0.0)
    small = SyntheticCamera(CAMERA, SCENE, frame_wh=(640, 360))
    pose = ((car.north_m, car.east_m, -30.0), NADIR)
    full = RENDERER.render(*pose)
    half = small.render(*pose)
    i, j = full.object_ids.index(car.object_id), half.object_ids.index(car.object_id)
    np.testing.assert_allclose(half.boxes_xyxy[j], full.boxes_xyxy[i] / 2, atol=0.5)
    assert half.image.shape == (360, 640, 3)
    assert replace(CAMERA).image_wh == (1280, 720)


def test_the_lens_blur_softens_edges_and_keeps_the_truth() -> None:
    import cv2

    state = FLIGHT.state(60.0)
    sharp = RENDERER.render_state(state)
    soft = RENDERER.render_state(state, optics_sigma_px=1.0)

    def edges(image: np.ndarray) -> float:
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
        return float(np.abs(cv2.Laplacian(grey, cv2.CV_32F)).mean())

    assert edges(soft.image) < 0.7 * edges(sharp.image)
    # The blur moves no light: the frame's brightness stays, and so do the boxes.
    assert abs(float(soft.image.mean()) - float(sharp.image.mean())) < 1.0
    np.testing.assert_array_equal(sharp.boxes_xyxy, soft.boxes_xyxy)


def test_solid_vehicles_show_their_height_in_perspective() -> None:
    """A car seen 45° off nadir: as a body its box holds its side and roof, taller than its
    footprint's; straight above its centre, body and footprint are one box (the roof is
    the footprint, nearer: a little larger)."""
    solid = SyntheticCamera(CAMERA, SCENE, solid=True)
    car = a_car(0.0)
    ground_m = FLIGHT.terrain.height_m(car.north_m, car.east_m)
    # 30 m up and 30 m south of it, looking north and 45° down: the car at the centre.
    oblique = quat_from_euler_deg(0.0, -45.0, 0.0)
    pose = (car.north_m - 30.0, car.east_m, -(ground_m + 30.0))
    flat_frame = RENDERER.render(pose, oblique)
    solid_frame = solid.render(pose, oblique)
    flat_box = flat_frame.boxes_xyxy[flat_frame.object_ids.index(car.object_id)]
    solid_box = solid_frame.boxes_xyxy[solid_frame.object_ids.index(car.object_id)]
    flat_h, solid_h = flat_box[3] - flat_box[1], solid_box[3] - solid_box[1]
    # Its roof 1.5 m up at 42 m's range adds about 1.5 · sin 45° / 42 · fy px to its height.
    fy = CAMERA.focal_length_mm / CAMERA.sensor_height_mm * CAMERA.image_height_px
    lean_px = 1.5 * math.sin(math.radians(45)) / 42.4 * fy
    assert solid_h - flat_h == pytest.approx(lean_px, rel=0.35)
    assert solid_box[0] <= flat_box[0] + 1
    assert solid_box[2] >= flat_box[2] - 1
    # The sides are drawn: pixels inside the body's box that the footprint did not cover.
    assert not np.array_equal(solid_frame.image, flat_frame.image)
    above = solid.render((car.north_m, car.east_m, -(ground_m + 40.0)), NADIR)
    flat_above = RENDERER.render((car.north_m, car.east_m, -(ground_m + 40.0)), NADIR)
    a = above.boxes_xyxy[above.object_ids.index(car.object_id)]
    b = flat_above.boxes_xyxy[flat_above.object_ids.index(car.object_id)]
    np.testing.assert_allclose(a, b, atol=0.06 * (b[2] - b[0]) + 1.0)
