"""Frozen value types shared by the core, the configuration and the adapters.

Units live in the names (``_m``, ``_mm``, ``_px``, ``_px2``, ``_deg``,
``_m_per_px``); times, where they appear, are integer nanoseconds. Every type
here is a plain immutable value: no I/O, no behaviour beyond derived
properties.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

#: Image or input size as (width, height) in pixels.
SizeWH = Tuple[int, int]

MOUNT_KINDS = ("gimbal", "fixed")


@dataclass(frozen=True)
class Camera:
    """A pinhole camera and how it is mounted (the ``[camera]`` section).

    The sensor dimensions are those of the sensor area the image covers: for a
    16:9 video mode of a 4:3 sensor, the cropped height, not the full one.
    """

    sensor_width_mm: float
    sensor_height_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int
    #: Principal point (cx, cy) in native pixels; None means the image centre.
    principal_point_px: Optional[Tuple[float, float]]
    #: OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]); () means none.
    distortion: Tuple[float, ...]
    #: "gimbal": the attitude comes from the autopilot; "fixed": the angles below.
    mount: str
    #: Fixed mount's optical-axis angles relative to the vehicle body (FRD).
    #: Pitch -90 is straight down (nadir), 0 is forward along the nose.
    fixed_pitch_deg: float
    fixed_roll_deg: float
    fixed_yaw_deg: float

    @property
    def image_wh(self) -> SizeWH:
        return (self.image_width_px, self.image_height_px)


@dataclass(frozen=True)
class AdaptiveConfig:
    """The Adaptive Resizer's policy (the ``[adaptive]`` section).

    The reference object (e.g. a car, ``reference_length_m`` ×
    ``reference_width_m``) shall cover ``reference_area_px2`` model pixels
    after resizing; the sizes of the model input are bounded and quantised.
    Defaults live in one place, the configuration schema (``onboard.config``).
    """

    reference_class: str
    reference_length_m: float
    reference_width_m: float
    reference_area_px2: float
    stride_px: int
    min_input_side_px: int
    max_input_side_px: int
    max_upscale: float
    #: Allowed lengths of the model input's longer side; () means stride rounding only.
    buckets_px: Tuple[int, ...]


@dataclass(frozen=True)
class GroundSampleDistance:
    """Ground size of one pixel along each image axis, at the image centre."""

    x_m_per_px: float
    y_m_per_px: float

    @property
    def mean_m_per_px(self) -> float:
        """Side of a square of the same ground area as one pixel (geometric mean)."""
        return math.sqrt(self.x_m_per_px * self.y_m_per_px)


#: Clamps a resize plan can hit, in the order of precedence (last wins).
CLAMPS = ("max_upscale", "min_side", "max_side")


@dataclass(frozen=True)
class ResizePlan:
    """How one frame becomes the model input.

    The frame is resized by ``resized_wh / native_wh`` (one scale, aspect kept
    up to rounding to whole pixels), placed at the top-left corner of an
    ``input_wh`` canvas and padded on the right and bottom.
    """

    native_wh: SizeWH
    #: Native ground sample distance; for a plan from a dataset scale (method 2)
    #: it is the one implied by that scale.
    gsd_native_m_per_px: float
    gsd_target_m_per_px: float
    #: Scale that would bring the frame exactly to the target GSD.
    ideal_scale: float
    #: Scale after the clamps; equals ``ideal_scale`` when no clamp applied.
    scale: float
    #: The clamp that set ``scale`` (one of CLAMPS), or None.
    clamp: Optional[str]
    resized_wh: SizeWH
    input_wh: SizeWH
    #: The size bucket of the input's longer side, or None without buckets.
    bucket_px: Optional[int]
    #: "area" when shrinking, "linear" when enlarging, "none" when unchanged.
    interpolation: str

    @property
    def clamped(self) -> bool:
        return self.clamp is not None

    @property
    def scale_xy(self) -> Tuple[float, float]:
        """The exact per-axis factors native → model, after rounding to whole pixels."""
        return (
            self.resized_wh[0] / self.native_wh[0],
            self.resized_wh[1] / self.native_wh[1],
        )

    @property
    def gsd_model_m_per_px(self) -> float:
        """Ground sample distance of the model input."""
        return self.gsd_native_m_per_px / self.scale

    @property
    def pad_wh(self) -> SizeWH:
        return (
            self.input_wh[0] - self.resized_wh[0],
            self.input_wh[1] - self.resized_wh[1],
        )

    @property
    def padding_fraction(self) -> float:
        """Share of the input canvas that is padding, 0 to 1."""
        used = self.resized_wh[0] * self.resized_wh[1]
        return 1.0 - used / (self.input_wh[0] * self.input_wh[1])
