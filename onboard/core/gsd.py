"""Ground sample distance (GSD): the paper's equation (1) and the target GSD.

Equation (1) of Messmer, Kiefer and Zell, *Adaptive Resizing*::

    GSD = S / L · A / I

with S the sensor's side (mm), L the focal length (mm), A the altitude above
the ground (m) and I the image's side (px), per axis. The model is a nadir
pinhole camera over flat ground, at the image centre; lens distortion and
perspective are neglected, as in the paper.

Pure functions: numbers in, numbers out.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Iterable, Optional, Tuple

from onboard.sections import CameraConfig
from onboard.types import GroundSampleDistance, SizeWH


def _frame_wh(camera: CameraConfig, image_wh: Optional[SizeWH]) -> SizeWH:
    return camera.image_wh if image_wh is None else image_wh


def ground_sample_distance(
    camera: CameraConfig, altitude_agl_m: float, image_wh: Optional[SizeWH] = None
) -> GroundSampleDistance:
    """GSD of a nadir frame taken ``altitude_agl_m`` above the ground (eq. 1, per axis).

    ``image_wh`` is the frame's size when it differs from the camera's
    configured one (a downscaled stream covers the same sensor area with fewer
    pixels, so each pixel sees more ground). Raises ValueError for an altitude
    that is not a positive finite number: there is no GSD at or below the ground.
    """
    if not (math.isfinite(altitude_agl_m) and altitude_agl_m > 0.0):
        raise ValueError(f"altitude above ground must be > 0 m, got {altitude_agl_m!r}")
    width_px, height_px = _frame_wh(camera, image_wh)
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"image size must be positive, got {width_px}×{height_px}")
    # S/L is dimensionless (mm/mm); A/I is metres per pixel.
    return GroundSampleDistance(
        x_m_per_px=camera.sensor_width_mm / camera.focal_length_mm * altitude_agl_m / width_px,
        y_m_per_px=camera.sensor_height_mm / camera.focal_length_mm * altitude_agl_m / height_px,
    )


def camera_for_image(
    camera: CameraConfig,
    image_wh: SizeWH,
    sensor_width_mm: Optional[float] = None,
    focal_length_mm: Optional[float] = None,
) -> CameraConfig:
    """``camera`` (or the one a photo names: its sensor's width and focal length) taking an
    image of ``image_wh`` with square pixels: the sensor's height is its width × H / W, so
    that a 1024 × 808 image gets one GSD across and down, whatever the configured camera's
    aspect. The principal point is the image's centre."""
    width_px, height_px = image_wh
    sensor_width = camera.sensor_width_mm if sensor_width_mm is None else sensor_width_mm
    return dataclasses.replace(
        camera,
        sensor_width_mm=sensor_width,
        sensor_height_mm=sensor_width * height_px / width_px,
        focal_length_mm=camera.focal_length_mm if focal_length_mm is None else focal_length_mm,
        image_width_px=int(width_px),
        image_height_px=int(height_px),
        principal_point_px=None,
        distortion=(),
    )


def altitude_agl_m_for_gsd(
    camera: CameraConfig, gsd_m_per_px: float, image_wh: Optional[SizeWH] = None
) -> float:
    """The altitude at which a nadir frame has ``gsd_m_per_px`` (eq. 1 solved for A).

    The inverse of :func:`ground_sample_distance` for its mean GSD; a dataset
    image whose scale came from its boxes (method 2) gets its pseudo-altitude
    from this.
    """
    if not (math.isfinite(gsd_m_per_px) and gsd_m_per_px > 0.0):
        raise ValueError(f"GSD must be > 0 m/px, got {gsd_m_per_px!r}")
    # GSD is linear in A, so the GSD at 1 m scales to any altitude.
    gsd_at_one_metre = ground_sample_distance(camera, 1.0, image_wh).mean_m_per_px
    return gsd_m_per_px / gsd_at_one_metre


def reference_box_px(
    reference_length_m: float, reference_width_m: float, reference_area_px2: float
) -> Tuple[float, float]:
    """The reference area R reshaped to the reference object's aspect ratio.

    Method 1 of the paper: a 4 m × 2 m car at R = 32 × 32 px gives a box of
    about 45.25 × 22.63 px (length, width).
    """
    aspect = reference_length_m / reference_width_m
    return (math.sqrt(reference_area_px2 * aspect), math.sqrt(reference_area_px2 / aspect))


def target_gsd_m_per_px(
    reference_length_m: float, reference_width_m: float, reference_area_px2: float
) -> float:
    """The GSD at which the reference object covers exactly the reference area.

    Method 1 of the paper: ``length / box_length``, e.g. 4 / 45.25 m/px; this is
    ``sqrt(length · width / R)``, the object's ground area spread over R pixels.
    """
    length_px, _ = reference_box_px(reference_length_m, reference_width_m, reference_area_px2)
    return reference_length_m / length_px


def scale_from_box_areas(
    box_areas_px2: Iterable[float], reference_area_px2: float
) -> Optional[float]:
    """Method 2 of the paper: the side-length scale that brings the mean box area M to R.

    Equation (2) relates areas, so side lengths scale by ``sqrt(R / M)``. Boxes
    of zero or negative area (degenerate annotations) are not counted. Returns
    None when no box of the reference class is left: such an image has no
    scale, and none is invented for it.
    """
    areas = [area for area in box_areas_px2 if area > 0.0]
    if not areas:
        return None
    mean_area_px2 = math.fsum(areas) / len(areas)
    return math.sqrt(reference_area_px2 / mean_area_px2)
