"""The pinhole camera: world points to pixels, pixels to rays, rays to the ground.

The camera frame is FRD with x on the optical axis (see
:mod:`onboard.core.geometry`): a point at camera coordinates (x, y, z) lands
at ``u = cx + fx · y / x``, ``v = cy + fy · z / x``. Right in the image is the
camera's +y, down is its +z, so at nadir with yaw 0 the image's top is north
and its right is east. World points are local NED metres (north, east, down)
around home. Lens distortion is not modelled here (the simulated camera has
none; a real one is undistorted before this model applies).

Pure: numpy arrays in, numpy arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.core.geometry import Quaternion
from onboard.sections import CameraConfig
from onboard.types import SizeWH

FloatArray = NDArray[np.float64]


def rotation_matrix(q: Quaternion) -> FloatArray:
    """The 3×3 matrix of a unit quaternion (camera or body frame → NED)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


@dataclass(frozen=True)
class Intrinsics:
    """Focal lengths and principal point in pixels, for one frame size."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int

    @classmethod
    def from_camera(cls, camera: CameraConfig, frame_wh: Optional[SizeWH] = None) -> Intrinsics:
        """From the sensor and lens; a frame of another size scales everything with it."""
        width_px, height_px = camera.image_wh if frame_wh is None else frame_wh
        sx = width_px / camera.image_width_px
        sy = height_px / camera.image_height_px
        if camera.principal_point_px is None:
            cx, cy = width_px / 2.0, height_px / 2.0
        else:
            cx, cy = camera.principal_point_px[0] * sx, camera.principal_point_px[1] * sy
        return cls(
            fx_px=camera.focal_length_mm / camera.sensor_width_mm * width_px,
            fy_px=camera.focal_length_mm / camera.sensor_height_mm * height_px,
            cx_px=cx,
            cy_px=cy,
            width_px=width_px,
            height_px=height_px,
        )


def project(
    points_ned: FloatArray,
    position_ned: FloatArray,
    camera_to_ned: Quaternion,
    intrinsics: Intrinsics,
) -> Tuple[FloatArray, NDArray[np.bool_]]:
    """Pixels (N, 2) of world points (N, 3), and whether each is in front of the camera."""
    rotation = rotation_matrix(camera_to_ned)
    relative = np.asarray(points_ned, dtype=np.float64) - np.asarray(position_ned)
    camera = relative @ rotation  # rows: Rᵀ · d
    depth = camera[:, 0]
    in_front = depth > 1e-6
    safe = np.where(in_front, depth, 1.0)
    u = intrinsics.cx_px + intrinsics.fx_px * camera[:, 1] / safe
    v = intrinsics.cy_px + intrinsics.fy_px * camera[:, 2] / safe
    return np.stack([u, v], axis=1), in_front


def pixel_rays(uv: FloatArray, camera_to_ned: Quaternion, intrinsics: Intrinsics) -> FloatArray:
    """Unit ray directions in NED (N, 3) through pixels (N, 2)."""
    uv = np.asarray(uv, dtype=np.float64)
    camera = np.stack(
        [
            np.ones(len(uv)),
            (uv[:, 0] - intrinsics.cx_px) / intrinsics.fx_px,
            (uv[:, 1] - intrinsics.cy_px) / intrinsics.fy_px,
        ],
        axis=1,
    )
    rays = camera @ rotation_matrix(camera_to_ned).T
    result: FloatArray = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    return result


HeightField = Callable[[FloatArray, FloatArray], FloatArray]


def intersect_ground(
    position_ned: FloatArray,
    rays_ned: FloatArray,
    ground_height_m: HeightField,
    iterations: int = 6,
) -> Tuple[FloatArray, NDArray[np.bool_]]:
    """Where rays from the camera meet the ground (N, 3), and which rays do.

    ``ground_height_m(north, east)`` is the ground's height above home (up is
    positive; NED down is its negative). Fixed-point iteration on the height:
    exact over flat ground in one step, and converging over smooth terrain.
    Rays that point above the horizon, or meet the ground behind the camera,
    do not hit.
    """
    position = np.asarray(position_ned, dtype=np.float64)
    rays = np.asarray(rays_ned, dtype=np.float64)
    down = rays[:, 2]
    hits = down > 1e-6
    safe_down = np.where(hits, down, 1.0)
    north, east = np.full(len(rays), position[0]), np.full(len(rays), position[1])
    height = ground_height_m(north, east)
    for _ in range(iterations):
        distance = (-height - position[2]) / safe_down
        north = position[0] + distance * rays[:, 0]
        east = position[1] + distance * rays[:, 1]
        height = ground_height_m(north, east)
    distance = (-height - position[2]) / safe_down
    hits &= distance > 0
    points = position + distance[:, None] * rays
    return points, hits
