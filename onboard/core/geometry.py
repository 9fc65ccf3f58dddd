"""Rotations: unit quaternions, Euler angles, slerp, and the camera's off-nadir angle.

Conventions, as MAVLink's: quaternions are Hamilton (w, x, y, z) and rotate
a body frame into the local NED frame (north, east, down); Euler angles are
Tait-Bryan z-y-x (yaw, then pitch, then roll) in radians unless a name says
``_deg``. A camera frame is FRD with its x axis on the optical axis, so a
camera at pitch -90° looks straight down.
"""

from __future__ import annotations

import math
from typing import Tuple

Quaternion = Tuple[float, float, float, float]
Vector3 = Tuple[float, float, float]

IDENTITY: Quaternion = (1.0, 0.0, 0.0, 0.0)
DOWN_NED: Vector3 = (0.0, 0.0, 1.0)
OPTICAL_AXIS_CAMERA: Vector3 = (1.0, 0.0, 0.0)


def quat_normalize(q: Quaternion) -> Quaternion:
    """The unit quaternion of ``q``, with w >= 0 (q and -q are the same rotation)."""
    norm = math.sqrt(sum(c * c for c in q))
    if norm == 0.0 or not math.isfinite(norm):
        raise ValueError(f"not a rotation: quaternion {q!r}")
    sign = -1.0 if q[0] < 0.0 else 1.0
    w, x, y, z = q
    return (sign * w / norm, sign * x / norm, sign * y / norm, sign * z / norm)


def quat_multiply(a: Quaternion, b: Quaternion) -> Quaternion:
    """The rotation ``a ∘ b``: first b, then a."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_rotate(q: Quaternion, v: Vector3) -> Vector3:
    """The vector ``v`` rotated by the unit quaternion ``q``."""
    w, x, y, z = q
    vx, vy, vz = v
    # v' = v + 2w(u × v) + 2u × (u × v), with u = (x, y, z).
    cx = y * vz - z * vy
    cy = z * vx - x * vz
    cz = x * vy - y * vx
    return (
        vx + 2.0 * (w * cx + y * cz - z * cy),
        vy + 2.0 * (w * cy + z * cx - x * cz),
        vz + 2.0 * (w * cz + x * cy - y * cx),
    )


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quaternion:
    """z-y-x Tait-Bryan angles (radians) to a unit quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return quat_normalize(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
    )


def quat_from_euler_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> Quaternion:
    return quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))


def quat_to_euler(q: Quaternion) -> Tuple[float, float, float]:
    """A unit quaternion to z-y-x angles (roll, pitch, yaw) in radians, yaw in (-π, π]."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    # Clamp: rounding can push the sine a hair past ±1 at ±90° pitch.
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_to_euler_deg(q: Quaternion) -> Tuple[float, float, float]:
    roll, pitch, yaw = quat_to_euler(q)
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def quat_angle_between(a: Quaternion, b: Quaternion) -> float:
    """The angle (radians, 0 to π) of the rotation that takes ``a`` to ``b``."""
    dot = abs(sum(p * q for p, q in zip(a, b)))
    return 2.0 * math.acos(min(1.0, dot))


def slerp(a: Quaternion, b: Quaternion, fraction: float) -> Quaternion:
    """Spherical linear interpolation from ``a`` (0) to ``b`` (1) along the short arc.

    ``fraction`` outside [0, 1] extrapolates along the same great circle.
    """
    dot = sum(p * q for p, q in zip(a, b))
    if dot < 0.0:
        # q and -q are one rotation: take the short way round.
        b = (-b[0], -b[1], -b[2], -b[3])
        dot = -dot
    if dot > 0.9995:
        # Nearly equal: the linear blend is exact to rounding and avoids 0/0.
        blend = tuple(p + fraction * (q - p) for p, q in zip(a, b))
        return quat_normalize((blend[0], blend[1], blend[2], blend[3]))
    theta = math.acos(dot)
    sin_theta = math.sin(theta)
    wa = math.sin((1.0 - fraction) * theta) / sin_theta
    wb = math.sin(fraction * theta) / sin_theta
    return quat_normalize(
        (
            wa * a[0] + wb * b[0],
            wa * a[1] + wb * b[1],
            wa * a[2] + wb * b[2],
            wa * a[3] + wb * b[3],
        )
    )


def yaw_of(q: Quaternion) -> float:
    return quat_to_euler(q)[2]


def off_nadir_deg(camera_to_ned: Quaternion) -> float:
    """Angle between the camera's optical axis and straight down, 0 (nadir) to 180°."""
    axis = quat_rotate(camera_to_ned, OPTICAL_AXIS_CAMERA)
    down = sum(a * d for a, d in zip(axis, DOWN_NED))
    return math.degrees(math.acos(max(-1.0, min(1.0, down))))


#: How a gimbal attitude is expressed. MAVLink's gimbal protocol v2 gives roll
#: and pitch relative to the horizon always, and yaw relative to the vehicle's
#: heading or to north (GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME / _EARTH_FRAME).
GIMBAL_FRAMES = ("yaw_vehicle", "yaw_earth", "body")


def camera_to_ned(vehicle_to_ned: Quaternion, camera: Quaternion, frame: str) -> Quaternion:
    """The camera's attitude in NED from the vehicle's and the camera's own.

    ``frame`` says what ``camera`` is relative to: ``"yaw_vehicle"`` — a
    stabilised gimbal, horizon-relative roll and pitch, yaw relative to the
    vehicle's heading; ``"yaw_earth"`` — the same with yaw relative to north;
    ``"body"`` — a camera fixed to the airframe, the whole rotation relative
    to the vehicle body (vehicle attitude ∘ mount).
    """
    if frame == "body":
        return quat_normalize(quat_multiply(vehicle_to_ned, camera))
    if frame == "yaw_earth":
        return quat_normalize(camera)
    if frame == "yaw_vehicle":
        heading = quat_from_euler(0.0, 0.0, yaw_of(vehicle_to_ned))
        return quat_normalize(quat_multiply(heading, camera))
    raise ValueError(f"unknown gimbal frame {frame!r}; expected one of {GIMBAL_FRAMES}")
