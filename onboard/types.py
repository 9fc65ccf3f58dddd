"""Frozen value types shared by the core, the configuration and the adapters: sizes,
attitudes, the resize plan, the vehicle state at an instant, a camera frame.

Units live in the names (``_m``, ``_mm``, ``_px``, ``_px2``, ``_deg``,
``_m_per_px``); times, where they appear, are integer nanoseconds. Every type
here is a plain immutable value: no I/O, no behaviour beyond derived
properties. The configuration's sections are :mod:`onboard.sections`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Tuple

#: Image or input size as (width, height) in pixels.
SizeWH = Tuple[int, int]

#: Unit quaternion (w, x, y, z).
Quaternion = Tuple[float, float, float, float]


@dataclass(frozen=True)
class GroundSampleDistance:
    """Ground size of one pixel along each image axis, at the image centre."""

    x_m_per_px: float
    y_m_per_px: float

    @property
    def mean_m_per_px(self) -> float:
        """Side of a square of the same ground area as one pixel (geometric mean)."""
        return math.sqrt(self.x_m_per_px * self.y_m_per_px)


#: Clamps a resize plan can hit, in the order of precedence (last wins); GSD tiles have
#: max_upscale and max_tiles.
CLAMPS = ("max_upscale", "min_side", "max_side", "max_tiles")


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
    #: "area" when shrinking, "linear" when enlarging, "none" when unchanged (and
    #: "area-exact", OpenCV's INTER_AREA, which no plan chooses: the reference that
    #: ``bench resize`` compares the shrink with).
    interpolation: str
    #: GSD tiles (a fixed-input model): the top-left corner of each ``input_wh`` tile in
    #: resized pixels, row by row; () for one input holding the whole resized frame.
    tiles: Tuple[Tuple[int, int], ...] = ()
    #: Where the resized frame's top-left corner sits in the model input: (0, 0) for
    #: padding on the right and bottom; the middle for a model that wants it centred.
    offset_xy: Tuple[int, int] = (0, 0)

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
        """Padding right and below the resized frame in one input (0 where GSD tiles cut
        a frame larger than the input)."""
        return (
            max(0, self.input_wh[0] - self.resized_wh[0]),
            max(0, self.input_wh[1] - self.resized_wh[1]),
        )

    @property
    def padding_fraction(self) -> float:
        """Share of the model input pixels (all tiles') that is padding, 0 to 1."""
        tile_w, tile_h = self.input_wh
        if not self.tiles:
            return 1.0 - self.resized_wh[0] * self.resized_wh[1] / (tile_w * tile_h)
        width, height = self.resized_wh
        inside = sum(
            max(0, min(x + tile_w, width) - x) * max(0, min(y + tile_h, height) - y)
            for x, y in self.tiles
        )
        return 1.0 - inside / (len(self.tiles) * tile_w * tile_h)

    @property
    def model_runs(self) -> int:
        """How many model inputs the frame makes: its tiles, or one."""
        return max(1, len(self.tiles))


@dataclass(frozen=True)
class StageTimes:
    """Nanoseconds spent in each stage of one frame's detection."""

    resize_ns: int
    inference_ns: int
    decode_ns: int

    @property
    def total_ns(self) -> int:
        return self.resize_ns + self.inference_ns + self.decode_ns


@dataclass(frozen=True)
class Sourced:
    """A value with where it came from and how old it was at the instant asked."""

    value: float
    source: str
    age_ns: int


@dataclass(frozen=True)
class VehicleState:
    """What the vehicle was doing at one local instant (``t_local_ns``, CLOCK_MONOTONIC).

    Every part is None when no fresh enough data supports it; ``stale`` names
    the parts that had data, but too old.
    """

    t_local_ns: int
    #: The autopilot's own time of this instant, if the clock is synchronised.
    t_boot_ns: Optional[int]
    altitude_agl: Optional[Sourced]
    #: Every altitude-above-ground candidate, in priority order, fresh or not.
    altitude_candidates: Tuple[Sourced, ...]
    altitude_relative_m: Optional[float]
    altitude_amsl_m: Optional[float]
    altitude_gps_m: Optional[float]
    lat_deg: Optional[float]
    lon_deg: Optional[float]
    attitude: Optional[Quaternion]
    attitude_age_ns: Optional[int]
    #: The camera's attitude as reported (gimbal) or configured (fixed mount).
    gimbal: Optional[Quaternion]
    #: "yaw_vehicle", "yaw_earth" (gimbal) or "body" (fixed mount).
    gimbal_frame: Optional[str]
    gimbal_age_ns: Optional[int]
    camera_to_ned: Optional[Quaternion]
    off_nadir_deg: Optional[float]
    stale: Tuple[str, ...]
    #: Why ``altitude_agl`` is None: "none received" (no source has sent a value the
    #: gates let through), "stale" (every source's newest value is too old, or out of its
    #: sensor's range), "implausible" (the freshest is beyond [telemetry] max_agl_m),
    #: "unsynchronised" (the clock's drift beyond ±500 ppm: nothing is known); None when
    #: there is one.
    altitude_null_reason: Optional[str] = None

    @property
    def altitude_agl_m(self) -> Optional[float]:
        return None if self.altitude_agl is None else self.altitude_agl.value

    @property
    def altitude_source(self) -> Optional[str]:
        return None if self.altitude_agl is None else self.altitude_agl.source


@dataclass(frozen=True)
class Frame:
    """One camera frame, numbered and stamped at capture.

    ``t_local_ns`` is CLOCK_MONOTONIC at the exposure: the capture time less
    the configured exposure-to-readout latency. ``image`` is H × W × 3 BGR
    (uint8) and is not copied or changed after capture.
    """

    index: int
    t_local_ns: int
    image: Any
    source: str
    #: CLOCK_MONOTONIC when the frame was read (``t_local_ns`` + the exposure latency).
    t_capture_ns: int = 0
    #: The image as the source delivered it, JPEG or PNG (a folder of stills, a replayed
    #: log), else None: the flight recorder logs these bytes as they came, with no
    #: encoding of its own.
    encoded: Optional[bytes] = None

    @property
    def size_wh(self) -> SizeWH:
        return (int(self.image.shape[1]), int(self.image.shape[0]))

    @property
    def t_read_ns(self) -> int:
        """When the frame was read: ``t_capture_ns``, or its exposure where the source did
        not say."""
        return self.t_capture_ns or self.t_local_ns
