"""Frozen value types shared by the core, the configuration and the adapters.

Units live in the names (``_m``, ``_mm``, ``_px``, ``_px2``, ``_deg``,
``_m_per_px``); times, where they appear, are integer nanoseconds. Every type
here is a plain immutable value: no I/O, no behaviour beyond derived
properties.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Tuple

#: Image or input size as (width, height) in pixels.
SizeWH = Tuple[int, int]

#: Unit quaternion (w, x, y, z).
Quaternion = Tuple[float, float, float, float]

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


#: Sources of the altitude above ground, as the configuration names them.
ALTITUDE_SOURCES = ("rangefinder", "terrain", "relative", "barometric")
BACKENDS = ("pymavlink", "mavsdk")


@dataclass(frozen=True)
class TelemetryConfig:
    """The link to the autopilot and how its telemetry becomes a vehicle state
    (the ``[telemetry]`` section)."""

    backend: str
    #: pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT,
    #: or a serial device with its baud rate, /dev/ttyTHS0,921600.
    connection: str
    #: 0: lock onto the first autopilot heard; else only this system id.
    system_id: int
    #: Our own identity on the link (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    source_system: int
    source_component: int
    heartbeat_hz: float
    timesync_hz: float
    #: Ask the autopilot for the streams needed (MAV_CMD_SET_MESSAGE_INTERVAL).
    request_streams: bool
    altitude_priority: Tuple[str, ...]
    #: Rangefinder readings above this (m) are not trusted, whatever the sensor says.
    rangefinder_max_m: float
    max_age_ms: float
    max_extrapolation_ms: float
    #: Pressure samples averaged as the ground reference of barometric altitude.
    ground_pressure_samples: int
    #: No message for this long: the link is down.
    link_timeout_ms: float
    history_s: float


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

    @property
    def altitude_agl_m(self) -> Optional[float]:
        return None if self.altitude_agl is None else self.altitude_agl.value

    @property
    def altitude_source(self) -> Optional[str]:
        return None if self.altitude_agl is None else self.altitude_agl.source


@dataclass(frozen=True)
class DetectorConfig:
    """How the ONNX models run (the ``[detector]`` section)."""

    #: Execution providers in order of preference; unavailable ones are skipped
    #: with a logged reason, and the CPU provider is always the last resort.
    providers: Tuple[str, ...]
    tensorrt_fp16: bool
    #: TensorRT engine cache; engines are built once per input shape and kept here.
    engine_cache_dir: str
    #: 0: onnxruntime's default.
    intra_op_threads: int
    inter_op_threads: int
    score_threshold: float
    #: (class name, threshold) pairs overriding score_threshold per class.
    class_score_thresholds: Tuple[Tuple[str, float], ...]
    iou_threshold: float


@dataclass(frozen=True)
class ExpertsConfig:
    """Which model sees which frame (the ``[experts]`` section)."""

    #: ONNX files; "" means the model bundled with the package.
    bev_model: str
    baseline_model: str
    #: The BEV adaptive expert takes frames whose camera axis is within this of nadir.
    bev_max_off_nadir_deg: float
    #: Once on the BEV expert, a frame leaves it only beyond max + hysteresis.
    hysteresis_deg: float


ZENOH_MODES = ("peer", "client")


@dataclass(frozen=True)
class ZenohConfig:
    """The Zenoh session that publishes to ground stations (the ``[zenoh]`` section)."""

    #: Key expressions are ``onboard/<vehicle_id>/...``.
    vehicle_id: str
    mode: str
    listen: Tuple[str, ...]
    connect: Tuple[str, ...]
    multicast_scouting: bool
    #: TLS files ("" for none): the CA that signs the peers, and our own certificate and key.
    tls_root_ca: str
    tls_certificate: str
    tls_private_key: str
    #: User/password authentication ("" for none).
    username: str
    password: str


@dataclass(frozen=True)
class CaptureConfig:
    """Where frames come from and how they are stamped (the ``[capture]`` section)."""

    #: "sim" (the synthetic camera of ``onboard sim``), a device index, a V4L2 path,
    #: an RTSP/HTTP URL, a video file, a GStreamer pipeline, or ``folder:DIR``.
    source: str
    #: The synthetic camera's frame rate; other sources deliver at their own.
    rate_hz: float
    exposure_latency_ms: float
    reopen_initial_s: float
    reopen_max_s: float


@dataclass(frozen=True)
class GeorefConfig:
    """The 1-σ errors behind each detection's ground uncertainty (the ``[georef]`` section)."""

    attitude_sigma_deg: float
    position_sigma_m: float
    rangefinder_sigma_m: float
    terrain_sigma_m: float
    relative_sigma_m: float
    barometric_sigma_m: float

    def altitude_sigma_m(self, source: str) -> float:
        """The altitude error of one source (one of ALTITUDE_SOURCES)."""
        sigma: float = getattr(self, f"{source}_sigma_m")
        return sigma


@dataclass(frozen=True)
class ServiceConfig:
    """The service's own rhythm and queues (the ``[service]`` section)."""

    status_hz: float
    #: Messages waiting for the publishers; full: the oldest is dropped and counted.
    publish_queue: int
    #: A frame waits at most this long for telemetry newer than its exposure.
    telemetry_wait_ms: float


RECORDER_COMPRESSIONS = ("zstd", "lz4", "none")
IMAGE_FORMATS = ("jpeg", "png")


@dataclass(frozen=True)
class RecorderConfig:
    """The flight recorder: everything to MCAP (the ``[recorder]`` section)."""

    enabled: bool
    #: Where logs go; relative paths are from the working directory.
    directory: str
    compression: str
    #: The chunk in progress is written (and flushed) at least this often: after a
    #: crash at most this much is lost.
    flush_s: float
    #: "jpeg" (small) or "png" (lossless: a replay then sees exactly the flight's pixels).
    image_format: str
    jpeg_quality: int
    #: Log every n-th processed frame's image (1: all); detections are always logged.
    frame_every: int
    #: Longer side of the logged images in pixels; 0: as captured.
    image_max_side_px: int
    #: Records waiting for the writer thread; when full, new ones are dropped and counted.
    queue: int
    #: A new file after this many megabytes, or this many seconds (0: never).
    rotate_mb: float
    rotate_s: float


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

    @property
    def size_wh(self) -> SizeWH:
        return (int(self.image.shape[1]), int(self.image.shape[0]))
