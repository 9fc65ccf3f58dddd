"""Pixels to the ground: latitude and longitude of a detection, with its uncertainty.

The ground is taken as the horizontal plane ``altitude_agl_m`` below the
camera — the plane the altitude source implies (the rangefinder's or the
terrain's ground under the vehicle). A pixel's ray (pinhole model, camera
attitude in NED) meets that plane at a north/east offset from the vehicle;
the offset becomes latitude and longitude on the WGS-84 ellipsoid's local
tangent plane (exact to centimetres over the few hundred metres a camera
sees).

The uncertainty is one standard deviation, horizontal, in metres, from three
independent terms: the altitude's error (it scales the offset: the farther
from nadir, the more), the attitude's (a ray tilted by δ moves its ground
point by h·δ / cos²θ), and the vehicle's own position error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.core.camera_model import Intrinsics, pixel_rays
from onboard.core.geometry import Quaternion

FloatArray = NDArray[np.float64]

#: WGS-84 semi-major axis and first eccentricity squared.
WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


@dataclass(frozen=True)
class GroundPoints:
    """Ground positions of N pixels (NaN where a ray misses the ground)."""

    north_m: FloatArray  # offsets from the vehicle
    east_m: FloatArray
    lat_deg: FloatArray
    lon_deg: FloatArray
    sigma_m: FloatArray  # 1-σ horizontal uncertainty
    hits: NDArray[np.bool_]
    #: For boxes (:func:`of_boxes`): the ground distance between each box's
    #: opposite corners (NaN where one misses the ground); None for points.
    extent_m: Optional[FloatArray] = None


def meters_per_degree(lat_deg: float) -> Tuple[float, float]:
    """(north, east) metres per degree of latitude and longitude at a latitude (WGS-84)."""
    phi = math.radians(lat_deg)
    w = 1.0 - WGS84_E2 * math.sin(phi) ** 2
    meridian_m = WGS84_A_M * (1.0 - WGS84_E2) / w**1.5
    prime_vertical_m = WGS84_A_M / math.sqrt(w)
    return math.radians(1.0) * meridian_m, math.radians(1.0) * prime_vertical_m * math.cos(phi)


def georeference(
    uv: FloatArray,
    camera_to_ned: Quaternion,
    intrinsics: Intrinsics,
    lat_deg: float,
    lon_deg: float,
    altitude_agl_m: float,
    altitude_sigma_m: float = 0.0,
    attitude_sigma_deg: float = 0.0,
    position_sigma_m: float = 0.0,
    max_range_m: float = math.inf,
    max_sigma_m: float = math.inf,
) -> GroundPoints:
    """Where pixels (N × 2, native) lie on the ground below a camera at (lat, lon). A point
    further than ``max_range_m`` from the point below the camera, or whose 1-σ exceeds
    ``max_sigma_m``, is withheld (no hit): a ray near the horizon lands kilometres away
    with an uncertainty of hundreds (33 km, σ 384 km, with the gimbal at the horizon)."""
    rays = pixel_rays(np.asarray(uv, dtype=np.float64).reshape(-1, 2), camera_to_ned, intrinsics)
    down = rays[:, 2]
    hits = down > 1e-6
    safe_down = np.where(hits, down, 1.0)
    distance = altitude_agl_m / safe_down
    north = np.where(hits, distance * rays[:, 0], np.nan)
    east = np.where(hits, distance * rays[:, 1], np.nan)
    per_deg_north, per_deg_east = meters_per_degree(lat_deg)
    horizontal_m = np.hypot(north, east)
    # tan θ of the ray from the vertical: the offset per metre of altitude.
    tan_theta = horizontal_m / max(altitude_agl_m, 1e-9)
    sigma_altitude = altitude_sigma_m * tan_theta
    sigma_attitude = altitude_agl_m * math.radians(attitude_sigma_deg) * (1.0 + tan_theta**2)
    sigma = np.sqrt(sigma_altitude**2 + sigma_attitude**2 + position_sigma_m**2)
    lat = lat_deg + north / per_deg_north
    # Across the antimeridian longitude wraps; a latitude past a pole is no point on
    # WGS-84 (a ray grazing the horizon): neither is ever published.
    lon = np.mod(lon_deg + east / per_deg_east + 180.0, 360.0) - 180.0
    hits = hits & (np.abs(lat) <= 90.0) & (horizontal_m <= max_range_m) & (sigma <= max_sigma_m)
    return GroundPoints(
        north_m=np.where(hits, north, np.nan),
        east_m=np.where(hits, east, np.nan),
        lat_deg=np.where(hits, lat, np.nan),
        lon_deg=np.where(hits, lon, np.nan),
        sigma_m=np.where(hits, sigma, np.nan),
        hits=hits,
    )


def box_pixels(boxes_xyxy: FloatArray) -> FloatArray:
    """The pixels to georeference for boxes (N × 4, native x1 y1 x2 y2), in one call:
    their centres, then their first corners, then their opposite ones (3N × 2)."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    pixels: FloatArray = np.concatenate(
        [(boxes[:, :2] + boxes[:, 2:]) / 2.0, boxes[:, :2], boxes[:, 2:]]
    )
    return pixels


def of_boxes(points: GroundPoints) -> GroundPoints:
    """The boxes' ground points from the georeference of their :func:`box_pixels`: the
    centres', with each box's size on the ground (``extent_m``: corner to corner; NaN
    where a corner misses the ground)."""
    count = len(points.hits) // 3
    centre, first, second = (slice(k * count, (k + 1) * count) for k in range(3))
    extent: FloatArray = np.hypot(
        points.north_m[second] - points.north_m[first],
        points.east_m[second] - points.east_m[first],
    )
    return GroundPoints(
        north_m=points.north_m[centre],
        east_m=points.east_m[centre],
        lat_deg=points.lat_deg[centre],
        lon_deg=points.lon_deg[centre],
        sigma_m=points.sigma_m[centre],
        hits=points.hits[centre],
        extent_m=extent,
    )
