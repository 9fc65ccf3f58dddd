"""Quaternions, Euler angles, slerp and the off-nadir angle."""

from __future__ import annotations

import math
from typing import Tuple

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.core.geometry import (
    camera_to_ned,
    off_nadir_deg,
    quat_angle_between,
    quat_from_euler,
    quat_from_euler_deg,
    quat_multiply,
    quat_rotate,
    quat_to_euler,
    slerp,
)

angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))


@given(angles)
def test_euler_round_trip(rpy: Tuple[float, float, float]) -> None:
    back = quat_to_euler(quat_from_euler(*rpy))
    for a, b in zip(rpy, back):
        assert math.isclose(a, b, abs_tol=1e-9)


def test_a_positive_pitch_lifts_the_nose() -> None:
    nose = quat_rotate(quat_from_euler_deg(0.0, 30.0, 0.0), (1.0, 0.0, 0.0))
    assert nose[2] == pytest.approx(-0.5)  # down is +z: the nose points up


def test_yaw_turns_the_nose_east() -> None:
    nose = quat_rotate(quat_from_euler_deg(0.0, 0.0, 90.0), (1.0, 0.0, 0.0))
    assert nose == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)


@given(angles, angles, st.floats(0.0, 1.0))
def test_slerp_moves_at_constant_angular_rate(
    a_rpy: Tuple[float, float, float], b_rpy: Tuple[float, float, float], fraction: float
) -> None:
    a, b = quat_from_euler(*a_rpy), quat_from_euler(*b_rpy)
    total = quat_angle_between(a, b)
    mid = slerp(a, b, fraction)
    assert quat_angle_between(a, mid) == pytest.approx(fraction * total, abs=1e-6)
    assert quat_angle_between(mid, b) == pytest.approx((1 - fraction) * total, abs=1e-6)


def test_slerp_ends() -> None:
    a, b = quat_from_euler_deg(0, 0, 10), quat_from_euler_deg(0, 20, 100)
    assert quat_angle_between(slerp(a, b, 0.0), a) < 1e-9
    assert quat_angle_between(slerp(a, b, 1.0), b) < 1e-9


def test_stabilised_gimbal_ignores_the_vehicles_tilt() -> None:
    tilted = quat_from_euler_deg(8.0, -12.0, 45.0)
    nadir = quat_from_euler_deg(0.0, -90.0, 0.0)
    assert off_nadir_deg(camera_to_ned(tilted, nadir, "yaw_vehicle")) == pytest.approx(
        0.0, abs=1e-6
    )
    oblique = quat_from_euler_deg(0.0, -45.0, 0.0)
    assert off_nadir_deg(camera_to_ned(tilted, oblique, "yaw_vehicle")) == pytest.approx(45.0)
    assert off_nadir_deg(camera_to_ned(tilted, oblique, "yaw_earth")) == pytest.approx(45.0)


def test_fixed_mount_tilts_with_the_vehicle() -> None:
    nadir_mount = quat_from_euler_deg(0.0, -90.0, 0.0)
    nose_down = quat_from_euler_deg(0.0, -10.0, 30.0)
    assert off_nadir_deg(camera_to_ned(nose_down, nadir_mount, "body")) == pytest.approx(10.0)
    rolled = quat_from_euler_deg(15.0, 0.0, 0.0)
    assert off_nadir_deg(camera_to_ned(rolled, nadir_mount, "body")) == pytest.approx(15.0)


def test_yaw_vehicle_frame_adds_the_heading() -> None:
    heading = quat_from_euler_deg(0.0, 0.0, 90.0)
    forward_camera = quat_from_euler_deg(0.0, 0.0, 0.0)
    axis = quat_rotate(camera_to_ned(heading, forward_camera, "yaw_vehicle"), (1.0, 0.0, 0.0))
    assert axis == pytest.approx((0.0, 1.0, 0.0), abs=1e-12)
    earth = quat_rotate(camera_to_ned(heading, forward_camera, "yaw_earth"), (1.0, 0.0, 0.0))
    assert earth == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_unknown_frame_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown gimbal frame"):
        camera_to_ned((1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), "sideways")


def test_multiply_composes_rotations() -> None:
    yaw, pitch = quat_from_euler_deg(0, 0, 90), quat_from_euler_deg(0, 45, 0)
    composed = quat_multiply(yaw, pitch)
    assert quat_angle_between(composed, quat_from_euler_deg(0, 45, 90)) < 1e-9
