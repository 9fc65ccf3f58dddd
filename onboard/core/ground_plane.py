"""Ground-plane resizing: an oblique frame seen from straight above, at the BEV expert's GSD.

The paper resizes a nadir frame to one ground sample distance so that a small
detector sees every vehicle at one size. An oblique frame has no one GSD — it
coarsens with range — but with the altitude and the camera's attitude known at
the exposure, the ground plane maps to the frame by a homography (an inverse
perspective mapping). Warping the frame through it gives a *raster*: the ground
seen from straight above at one GSD, where the BEV expert finds vehicles as it
does at nadir. Its boxes map back through the same homography to frame pixels,
and each raster pixel is a ground point already.

The raster is bounded where the BEV expert can use it: to a maximum ground
range, to where the frame's own GSD is not coarser than ``max_stretch`` times
the raster's (beyond that the warp only enlarges blur), and to a pixel budget
(the far side goes first). A frame with the horizon in view keeps the ground
below the limits; one with no ground within them has no view (the caller keeps
the frame's other path).

Coordinates: the ground is flat at ``altitude_agl_m`` below the camera; ground
points are (north, east) metres from the point straight below it. The raster's
rows run from far (top) to near (bottom) along the camera's horizontal look
direction, its columns left to right across it. Pixel coordinates are
OpenCV's (a pixel's centre at integer coordinates), so ``cv2.warpPerspective``
with ``WARP_INVERSE_MAP`` and :attr:`GroundView.source_from_raster` draws the
raster.

Pure: numpy in, numpy out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.core.camera_model import Intrinsics, pixel_rays, rotation_matrix
from onboard.core.geometry import Quaternion, off_nadir_deg
from onboard.types import SizeWH

FloatArray = NDArray[np.float64]

#: Frame pixels sampled along each axis to find the part of the ground in view.
SAMPLES_PER_AXIS = 49


@dataclass(frozen=True, eq=False)
class GroundView:
    """One frame's ground plane as a raster at one GSD, and the maps between them."""

    #: The raster's size in pixels.
    raster_wh: SizeWH
    gsd_m_per_px: float
    #: 3×3: raster pixel (x, y, 1) → frame pixel (homogeneous).
    frame_from_raster: FloatArray
    #: 3×3: raster pixel (x, y, 1) → ground (north, east, 1) in metres.
    ground_from_raster: FloatArray
    #: The frame is shrunk by this first (≤ 1, INTER_AREA: no aliasing where the frame is
    #: finer than the raster), then warped.
    prescale: float
    #: The frame's size once shrunk (``prescale`` rounded to whole pixels).
    prescaled_wh: SizeWH
    #: 3×3: raster pixel → pixel of the frame shrunk to ``prescaled_wh`` (what the warp
    #: reads).
    source_from_raster: FloatArray
    #: Ground range covered along the look direction, near and far edge (m).
    near_m: float
    far_m: float
    #: What bounded the far edge: "frame", "range", "stretch", "horizon" or "pixels".
    far_limit: str
    off_nadir_deg: float


def ground_to_frame_homography(
    intrinsics: Intrinsics, camera_to_ned: Quaternion, altitude_agl_m: float
) -> FloatArray:
    """3×3: ground (north, east, 1) metres from the point below the camera → frame pixel.

    A ground point d = (n, e, A) from the camera is at R^T d in camera coordinates
    (x on the optical axis), and at (cx·x + fx·y, cy·x + fy·z, x) in homogeneous pixels.
    """
    pixel_from_camera = np.array(
        [
            [intrinsics.cx_px, intrinsics.fx_px, 0.0],
            [intrinsics.cy_px, 0.0, intrinsics.fy_px],
            [1.0, 0.0, 0.0],
        ]
    )
    lift = np.diag([1.0, 1.0, float(altitude_agl_m)])
    result: FloatArray = pixel_from_camera @ rotation_matrix(camera_to_ned).T @ lift
    return result


def apply(homography: FloatArray, points: FloatArray) -> FloatArray:
    """Points (N, 2) through a 3×3 homography; NaN where they map to infinity or behind."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    lifted = np.concatenate([points, np.ones((len(points), 1))], axis=1) @ homography.T
    w = lifted[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        out: FloatArray = np.where(w > 1e-12, lifted[:, :2] / w, np.nan)
    return out


def _look_axes(camera_to_ned: Quaternion) -> Tuple[FloatArray, FloatArray]:
    """Unit (north, east) vectors: the camera's horizontal look direction and its right.

    Near nadir the optical axis has no horizontal part; the image's up direction stands
    in for it, so the raster keeps the frame's orientation.
    """
    rotation = rotation_matrix(camera_to_ned)
    forward = rotation[:2, 0]
    if float(np.hypot(*forward)) < 0.05:
        forward = -rotation[:2, 2]  # the camera's −z: up in the image
    forward = forward / float(np.hypot(*forward))
    right = np.array([-forward[1], forward[0]])
    return forward, right


def plan_ground_view(
    intrinsics: Intrinsics,
    camera_to_ned: Quaternion,
    altitude_agl_m: float,
    gsd_m_per_px: float,
    max_range_m: float,
    max_stretch: float,
    max_raster_px: int,
    max_raster_wh: SizeWH,
) -> Tuple[Optional[GroundView], str]:
    """The raster of the ground in view at ``gsd_m_per_px``, or None and why not.

    Kept: frame pixels whose rays meet the ground within ``max_range_m`` (horizontal
    distance) where the frame's own GSD, along both pixel axes, is at most
    ``max_stretch`` × ``gsd_m_per_px``; the raster is their bounding rectangle in the
    look direction's axes, its far edge pulled in until it holds at most
    ``max_raster_px`` pixels and fits ``max_raster_wh`` (the detector's largest input for
    frames of this camera: the raster is its input at scale 1, in a shape the detector
    was warmed up with).
    """
    if not (math.isfinite(altitude_agl_m) and altitude_agl_m > 0):
        return None, f"altitude above ground {altitude_agl_m:g} m is not above the ground"
    if not (math.isfinite(gsd_m_per_px) and gsd_m_per_px > 0):
        raise ValueError(f"gsd_m_per_px must be > 0, got {gsd_m_per_px!r}")
    width, height = intrinsics.width_px, intrinsics.height_px
    u, v = np.meshgrid(
        np.linspace(0.0, width - 1.0, SAMPLES_PER_AXIS),
        np.linspace(0.0, height - 1.0, SAMPLES_PER_AXIS),
    )
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    ground_from_frame = np.linalg.inv(
        ground_to_frame_homography(intrinsics, camera_to_ned, altitude_agl_m)
    )
    rays = pixel_rays(uv, camera_to_ned, intrinsics)
    below = rays[:, 2] > 1e-9  # rays above the horizon never meet the ground
    ground = apply(ground_from_frame, uv)
    # The frame's GSD at each sample: ground metres per frame pixel along u and along v.
    step_u = apply(ground_from_frame, uv + np.array([1.0, 0.0])) - ground
    step_v = apply(ground_from_frame, uv + np.array([0.0, 1.0])) - ground
    with np.errstate(invalid="ignore"):
        native = np.maximum(np.hypot(*step_u.T), np.hypot(*step_v.T))
        keep = (
            below
            & np.isfinite(native)
            & (np.hypot(*ground.T) <= max_range_m)
            & (native <= max_stretch * gsd_m_per_px)
        )
    if not keep.any():
        return None, (
            f"no ground in view within {max_range_m:g} m at a GSD finer than "
            f"{max_stretch * gsd_m_per_px:.2f} m/px"
        )
    forward, right = _look_axes(camera_to_ned)
    along = ground[keep] @ forward
    across = ground[keep] @ right
    near_m, far_m = float(along.min()), float(along.max())
    left_m = float(across.min())
    # What bounds the far edge: the frame's own edge, unless the ground went on beyond the
    # kept samples (cut by the range or by the stretch).
    cut = below & ~keep
    far_limit = "frame"
    if cut.any() and np.nanmax(np.where(cut, ground @ forward, np.nan)) > far_m:
        in_range = cut & (np.hypot(*ground.T) <= max_range_m)
        far_limit = "stretch" if in_range.any() else "range"
    elif not below.all():
        far_limit = "horizon"

    def size(far: float) -> Tuple[int, int]:
        within = along <= far
        lo, hi = float(across[within].min()), float(across[within].max())
        return (
            math.floor((hi - lo) / gsd_m_per_px) + 1,
            math.floor((far - near_m) / gsd_m_per_px) + 1,
        )

    def fits(wh: Tuple[int, int]) -> bool:
        return (
            wh[0] * wh[1] <= max_raster_px
            and wh[0] <= max_raster_wh[0]
            and wh[1] <= max_raster_wh[1]
        )

    raster_w, raster_h = size(far_m)
    if not fits((raster_w, raster_h)):
        low, high = near_m, far_m
        for _ in range(40):
            middle = (low + high) / 2
            low, high = (middle, high) if fits(size(middle)) else (low, middle)
        far_m, far_limit = low, "pixels"
        within = along <= far_m
        left_m = float(across[within].min())
        raster_w, raster_h = size(far_m)
    g = gsd_m_per_px
    # Raster (x, y): across = left + x·g, along = far − y·g; ground = along·f + across·r.
    ground_from_raster = np.array(
        [
            [right[0] * g, -forward[0] * g, far_m * forward[0] + left_m * right[0]],
            [right[1] * g, -forward[1] * g, far_m * forward[1] + left_m * right[1]],
            [0.0, 0.0, 1.0],
        ]
    )
    frame_from_raster = (
        ground_to_frame_homography(intrinsics, camera_to_ned, altitude_agl_m) @ ground_from_raster
    )
    finest = float(native[keep].min())
    prescale = min(1.0, finest / g)
    prescaled_wh = (max(1, round(width * prescale)), max(1, round(height * prescale)))
    sx, sy = prescaled_wh[0] / width, prescaled_wh[1] / height
    # cv2.resize's pixel centres: x_small = (x + 0.5)·s − 0.5.
    shrink = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    view = GroundView(
        raster_wh=(raster_w, raster_h),
        gsd_m_per_px=g,
        frame_from_raster=frame_from_raster,
        ground_from_raster=ground_from_raster,
        prescale=prescale,
        prescaled_wh=prescaled_wh,
        source_from_raster=shrink @ frame_from_raster,
        near_m=near_m,
        far_m=far_m,
        far_limit=far_limit,
        off_nadir_deg=off_nadir_deg(camera_to_ned),
    )
    return view, "ok"


def _corners(boxes_xyxy: FloatArray) -> FloatArray:
    """(N, 4, 2): each box's corners, clockwise from the top left."""
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    xs = b[:, [0, 2, 2, 0]]
    ys = b[:, [1, 1, 3, 3]]
    return np.stack([xs, ys], axis=2)


def raster_boxes_to_frame(view: GroundView, boxes_xyxy: FloatArray, frame_wh: SizeWH) -> FloatArray:
    """Raster boxes (N, 4) as frame boxes: each the bounds of its four corners mapped to the
    frame, clipped to the frame."""
    corners = _corners(boxes_xyxy)
    mapped = apply(view.frame_from_raster, corners.reshape(-1, 2)).reshape(-1, 4, 2)
    out: FloatArray = np.concatenate([mapped.min(axis=1), mapped.max(axis=1)], axis=1)
    width, height = frame_wh
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0.0, width)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0.0, height)
    return out


def frame_boxes_to_raster(view: GroundView, boxes_xyxy: FloatArray) -> FloatArray:
    """Frame boxes (N, 4) as raster boxes (the bounds of their corners); NaN for a box with
    a corner above the horizon."""
    corners = _corners(boxes_xyxy)
    mapped = apply(np.linalg.inv(view.frame_from_raster), corners.reshape(-1, 2)).reshape(-1, 4, 2)
    out: FloatArray = np.concatenate([mapped.min(axis=1), mapped.max(axis=1)], axis=1)
    return out


def raster_to_ground(view: GroundView, points_xy: FloatArray) -> FloatArray:
    """Raster points (N, 2) as ground points (N, 2): (north, east) metres from the point
    below the camera."""
    return apply(view.ground_from_raster, points_xy)


def ground_to_raster(view: GroundView, ground_ne: FloatArray) -> FloatArray:
    """Ground points (north, east) (N, 2) as raster points (N, 2)."""
    return apply(np.linalg.inv(view.ground_from_raster), ground_ne)
