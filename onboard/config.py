"""The configuration: one TOML file → frozen dataclasses, validated.

Every key is declared once, in the schema below, with its type, unit, default,
limits and documentation; the loader, the error messages and the documented
example (``onboard config example`` → ``deploy/onboard.example.toml``) all come
from that one table. Errors are one line that names the file, the key and what
is wrong, e.g. ``onboard.toml: camera.focal_length_mm must be > 0, got -4``.
Unknown keys are errors too, with a "did you mean" when a known key is close.
"""

from __future__ import annotations

import difflib
import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Type, Union

from onboard.errors import OnboardError
from onboard.types import (
    ALTITUDE_SOURCES,
    BACKENDS,
    IMAGE_FORMATS,
    MOUNT_KINDS,
    RECORDER_COMPRESSIONS,
    ZENOH_MODES,
    AdaptiveConfig,
    Camera,
    CaptureConfig,
    DetectorConfig,
    ExpertsConfig,
    GeorefConfig,
    RecorderConfig,
    ServiceConfig,
    TelemetryConfig,
    ZenohConfig,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on the Python 3.8 run
    import tomli as tomllib

#: OpenCV accepts these numbers of distortion coefficients.
DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)

#: Two pixel pitches this far apart mean the sensor size does not match the image.
PIXEL_ASPECT_TOLERANCE = 0.03


class ConfigError(OnboardError):
    """A configuration that cannot be used; its message is the one line to print."""


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    camera: Camera
    adaptive: AdaptiveConfig
    telemetry: TelemetryConfig
    detector: DetectorConfig
    experts: ExpertsConfig
    zenoh: ZenohConfig
    capture: CaptureConfig
    georef: GeorefConfig
    service: ServiceConfig
    recorder: RecorderConfig


# ---------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------

#: A check returns None when a value is acceptable, else what it must be.
Check = Callable[[Any], Optional[str]]


def _greater_than(limit: float) -> Check:
    return lambda value: None if value > limit else f"must be > {limit:g}"


def _at_least(limit: float) -> Check:
    return lambda value: None if value >= limit else f"must be >= {limit:g}"


def _within(low: float, high: float) -> Check:
    return lambda value: None if low <= value <= high else f"must be within [{low:g}, {high:g}]"


def _one_of(choices: Sequence[str]) -> Check:
    quoted = ", ".join(f'"{c}"' for c in choices)
    return lambda value: None if value in choices else f"must be one of {quoted}"


def _length_in(lengths: Sequence[int]) -> Check:
    allowed = ", ".join(str(n) for n in lengths)
    return lambda value: None if len(value) in lengths else f"must have {allowed} values"


def _each(check: Check) -> Check:
    def check_each(values: Sequence[Any]) -> Optional[str]:
        for value in values:
            problem = check(value)
            if problem is not None:
                return f"values {problem}"
        return None

    return check_each


def _each_value(check: Check) -> Check:
    def checked(pairs: Sequence[Tuple[str, float]]) -> Optional[str]:
        for name, value in pairs:
            problem = check(value)
            if problem is not None:
                return f"{name} {problem}"
        return None

    return checked


def _zenoh_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    if bool(values["tls_certificate"]) != bool(values["tls_private_key"]):
        return ("tls_private_key", "and tls_certificate must be given together")
    if bool(values["username"]) != bool(values["password"]):
        return ("password", "and username must be given together")
    return None


def _capture_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    if values["reopen_max_s"] < values["reopen_initial_s"]:
        return "reopen_max_s", (
            f"must be >= reopen_initial_s ({values['reopen_initial_s']:g}), "
            f"got {values['reopen_max_s']:g}"
        )
    return None


def _zenoh_chunk(value: str) -> Optional[str]:
    ok = bool(value) and all(c.isalnum() or c in "-_" for c in value)
    return None if ok else "must be letters, digits, '-' or '_'"


def _strictly_increasing(values: Sequence[float]) -> Optional[str]:
    ok = all(a < b for a, b in zip(values, values[1:]))
    return None if ok else "must be strictly increasing"


#: Type names as the errors and the example say them.
KINDS = (
    "number",
    "integer",
    "string",
    "boolean",
    "number list",
    "integer list",
    "string list",
    "number table",
)


@dataclass(frozen=True)
class Key:
    """One configuration key."""

    name: str
    kind: str  # one of KINDS
    unit: str  # "" for none
    doc: str
    #: The default; None means optional and unset (the doc says what that means).
    default: Any
    checks: Tuple[Check, ...] = ()
    #: For an optional key, a value to show (commented out) in the example.
    example: Any = None


@dataclass(frozen=True)
class Section:
    """One TOML table, loaded into one dataclass whose fields are its keys."""

    name: str
    doc: str
    type: Type[Any]
    keys: Tuple[Key, ...]
    #: Checks across keys: return (key, message) for the first problem.
    cross_checks: Tuple[Callable[[Mapping[str, Any]], Optional[Tuple[str, str]]], ...] = ()


def _camera_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    width_px, height_px = values["image_width_px"], values["image_height_px"]
    pitch_x_um = 1000.0 * values["sensor_width_mm"] / width_px
    pitch_y_um = 1000.0 * values["sensor_height_mm"] / height_px
    if abs(pitch_x_um - pitch_y_um) > PIXEL_ASPECT_TOLERANCE * max(pitch_x_um, pitch_y_um):
        return (
            "sensor_height_mm",
            f"gives {pitch_y_um:.3g} µm pixels vertically but sensor_width_mm gives "
            f"{pitch_x_um:.3g} µm horizontally: the sensor size must be that of the area "
            f"the {width_px}×{height_px} image covers (a 16:9 mode crops a 4:3 sensor), "
            f"got {_toml(values['sensor_height_mm'])}",
        )
    principal = values["principal_point_px"]
    if principal is not None and not (
        0.0 <= principal[0] <= width_px and 0.0 <= principal[1] <= height_px
    ):
        return (
            "principal_point_px",
            f"must lie inside the {width_px}×{height_px} image, got {_toml(principal)}",
        )
    return None


def _adaptive_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    stride = values["stride_px"]
    low, high = values["min_input_side_px"], values["max_input_side_px"]
    for key in ("min_input_side_px", "max_input_side_px"):
        if values[key] % stride:
            return key, f"must be a multiple of stride_px ({stride}), got {values[key]}"
    if low > high:
        return "min_input_side_px", f"must be <= max_input_side_px ({high}), got {low}"
    buckets = values["buckets_px"]
    if buckets:
        odd = [b for b in buckets if b % stride]
        if odd:
            return "buckets_px", f"must be multiples of stride_px ({stride}), got {odd[0]}"
        if buckets[0] < low:
            return "buckets_px", f"must be >= min_input_side_px ({low}), got {buckets[0]}"
        if buckets[-1] != high:
            # Every frame must fit a bucket, and none may exceed the maximum side.
            return (
                "buckets_px",
                f"must end at max_input_side_px ({high}), got {_toml(list(buckets))}",
            )
    return None


# A table reads best as a table: the formatter leaves it alone.
# fmt: off
SCHEMA: Tuple[Section, ...] = (
    Section(
        name="camera",
        doc="The camera: a pinhole model and its mount. The defaults describe the simulated "
        "camera (a 1/2.3-inch sensor cropped to 16:9 behind a 4.5 mm lens); a real vehicle "
        "must set its own.",
        type=Camera,
        keys=(
            Key("sensor_width_mm", "number", "mm",
                "Width of the sensor area that the image covers.", 6.17,
                (_greater_than(0),)),
            Key("sensor_height_mm", "number", "mm",
                "Height of the sensor area that the image covers (cropped, for a 16:9 mode "
                "of a 4:3 sensor).", 3.47, (_greater_than(0),)),
            Key("focal_length_mm", "number", "mm",
                "Focal length of the lens (the real one, not the 35 mm equivalent).", 4.5,
                (_greater_than(0),)),
            Key("image_width_px", "integer", "px", "Width of the frames as captured.", 1280,
                (_greater_than(0),)),
            Key("image_height_px", "integer", "px", "Height of the frames as captured.", 720,
                (_greater_than(0),)),
            Key("principal_point_px", "number list", "px",
                "Principal point [cx, cy] in native pixels. Unset: the image centre.", None,
                (_length_in((2,)),), example=[640.0, 360.0]),
            Key("distortion", "number list", "",
                "OpenCV distortion coefficients [k1, k2, p1, p2(, k3, ...)]; empty: none.", [],
                (_length_in(DISTORTION_LENGTHS),)),
            Key("mount", "string", "",
                '"gimbal": the camera attitude comes from the autopilot\'s gimbal messages; '
                '"fixed": the camera is fixed to the airframe at the angles below.', "gimbal",
                (_one_of(MOUNT_KINDS),)),
            Key("fixed_pitch_deg", "number", "deg",
                "Fixed mount: optical-axis pitch relative to the airframe; -90 is straight "
                "down (nadir), 0 along the nose.", -90.0, (_within(-90, 90),)),
            Key("fixed_roll_deg", "number", "deg", "Fixed mount: roll about the optical axis.",
                0.0, (_within(-180, 180),)),
            Key("fixed_yaw_deg", "number", "deg",
                "Fixed mount: yaw relative to the nose, positive to the right.", 0.0,
                (_within(-180, 180),)),
        ),
        cross_checks=(_camera_cross_checks,),
    ),
    Section(
        name="adaptive",
        doc="The Adaptive Resizer: every nadir frame is resized so that the reference object "
        "covers the reference area in the model input, whatever the altitude.",
        type=AdaptiveConfig,
        keys=(
            Key("reference_class", "string", "",
                "Class whose typical size fixes the target ground sample distance.", "car",
                (lambda v: None if v.strip() else "must not be empty",)),
            Key("reference_length_m", "number", "m", "Typical length of the reference object.",
                4.5, (_greater_than(0),)),
            Key("reference_width_m", "number", "m", "Typical width of the reference object.",
                1.8, (_greater_than(0),)),
            Key("reference_area_px2", "number", "px²",
                "Area the reference object shall cover in the model input. A model that "
                "carries its own reference (onboard.reference, as the bundled BEV expert "
                "does) runs at that one instead; 450 is the bundled model's.",
                450.0, (_greater_than(0),)),
            Key("stride_px", "integer", "px",
                "Model stride: every input side is a multiple of it.", 8, (_greater_than(0),)),
            Key("min_input_side_px", "integer", "px",
                "Smallest shorter side of the model input (a multiple of stride_px).", 64,
                (_greater_than(0),)),
            Key("max_input_side_px", "integer", "px",
                "Largest longer side of the model input (a multiple of stride_px).", 1536,
                (_greater_than(0),)),
            Key("max_upscale", "number", "",
                "Largest enlargement of a frame; above it the objects stay smaller than the "
                "reference area.", 2.0, (_at_least(1),)),
            Key("buckets_px", "integer list", "px",
                "Allowed lengths of the model input's longer side, increasing, multiples of "
                "stride_px, the last equal to max_input_side_px; each is one TensorRT engine "
                "shape, warmed up at start. Empty: stride rounding only.",
                [128, 192, 256, 320, 384, 512, 640, 768, 896, 1024, 1280, 1536],
                (_each(_greater_than(0)), _strictly_increasing)),
        ),
        cross_checks=(_adaptive_cross_checks,),
    ),
    Section(
        name="telemetry",
        doc="The link to the autopilot, and how its telemetry becomes the vehicle state at "
        "each frame's exposure. Defaults listen on loopback UDP for a simulated or "
        "forwarded autopilot.",
        type=TelemetryConfig,
        keys=(
            Key("backend", "string", "",
                '"pymavlink" (complete: timesync, every altitude source, link health) or '
                '"mavsdk" (the MAVSDK library; see the README for what it cannot give).',
                "pymavlink", (_one_of(BACKENDS),)),
            Key("connection", "string", "",
                "pymavlink connection string: udpin:HOST:PORT, udpout:HOST:PORT, "
                "tcp:HOST:PORT, or a serial port with its baud rate such as "
                "/dev/ttyTHS0,921600.", "udpin:127.0.0.1:14550",
                (lambda v: None if v.strip() else "must not be empty",)),
            Key("system_id", "integer", "",
                "Autopilot system id to lock onto; 0: the first autopilot heard.", 0,
                (_within(0, 255),)),
            Key("source_system", "integer", "",
                "Our own system id (the vehicle's, usually 1).", 1, (_within(1, 255),)),
            Key("source_component", "integer", "",
                "Our component id; 191 is MAV_COMP_ID_ONBOARD_COMPUTER.", 191,
                (_within(1, 255),)),
            Key("heartbeat_hz", "number", "Hz", "Rate of our HEARTBEAT.", 1.0,
                (_greater_than(0),)),
            Key("timesync_hz", "number", "Hz",
                "Rate of our TIMESYNC requests; more exchanges, a better best round trip.", 10.0,
                (_greater_than(0),)),
            Key("request_streams", "boolean", "",
                "Ask the autopilot for the streams needed (MAV_CMD_SET_MESSAGE_INTERVAL), "
                "at lock and again after a reboot or a lost link.", True),
            Key("altitude_priority", "string list", "",
                "Sources of the altitude above ground, best first; the first fresh one "
                "is used: rangefinder (down, within range), terrain (terrain database or "
                "bottom clearance), relative (above home), barometric (above the ground "
                "pressure at start).", ["rangefinder", "terrain", "relative", "barometric"],
                (_each(_one_of(ALTITUDE_SOURCES)),
                 lambda v: None if len(set(v)) == len(v) and v else "must list each source "
                 "at most once, and at least one")),
            Key("rangefinder_max_m", "number", "m",
                "Rangefinder readings beyond this are not used, whatever the sensor's own "
                "maximum.", 40.0, (_greater_than(0),)),
            Key("max_age_ms", "number", "ms",
                "A value older than this at a frame's exposure is stale and not used.",
                500.0, (_greater_than(0),)),
            Key("max_extrapolation_ms", "number", "ms",
                "A value is extrapolated past its newest sample by at most this (300 ms "
                "rides out two lost packets of a 10 Hz stream).", 300.0,
                (_at_least(0),)),
            Key("ground_pressure_samples", "integer", "",
                "Pressure samples averaged at start as the ground reference of "
                "barometric altitude (start the service on the ground).", 10,
                (_greater_than(0),)),
            Key("link_timeout_ms", "number", "ms",
                "No message from the autopilot for this long: the link is lost.", 3000.0,
                (_greater_than(0),)),
            Key("history_s", "number", "s", "Telemetry kept for interpolation.", 20.0,
                (_greater_than(0),)),
        ),
    ),
    Section(
        name="detector",
        doc="How the ONNX models run. On a Jetson: TensorRT (FP16, engines cached per input "
        "shape), then CUDA, then CPU; elsewhere the CPU provider.",
        type=DetectorConfig,
        keys=(
            Key("providers", "string list", "",
                "onnxruntime execution providers, best first; unavailable ones are skipped "
                "with a logged reason.",
                ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"],
                (lambda v: None if v else "must name at least one provider",)),
            Key("tensorrt_fp16", "boolean", "", "Let TensorRT run in half precision.", True),
            Key("engine_cache_dir", "string", "",
                "Where TensorRT keeps the engines it builds (one per input shape).",
                "/var/cache/onboard/trt"),
            Key("intra_op_threads", "integer", "",
                "Threads within an operator; 0: onnxruntime's default.", 0, (_at_least(0),)),
            Key("inter_op_threads", "integer", "",
                "Threads across operators; 0: onnxruntime's default.", 0, (_at_least(0),)),
            Key("score_threshold", "number", "", "Detections scoring below this are dropped.",
                0.3, (_within(0, 1),)),
            Key("class_score_thresholds", "number table", "",
                "Per-class score thresholds, by class name, in place of score_threshold "
                "(an inline table such as { person = 0.2, car = 0.4 }).",
                {}, (_each_value(_within(0, 1)),)),
            Key("iou_threshold", "number", "",
                "Per-class NMS: a box overlapping a better one by more than this is dropped.",
                0.5, (_within(0, 1),)),
        ),
    ),
    Section(
        name="experts",
        doc="The two detectors: the BEV adaptive expert for frames looking straight down, "
        "the baseline expert (fixed input size) for oblique ones or when the altitude is "
        "unknown. Empty paths mean the models bundled with the package.",
        type=ExpertsConfig,
        keys=(
            Key("bev_model", "string", "",
                "ONNX file of the BEV adaptive expert; empty: the bundled one.", ""),
            Key("baseline_model", "string", "",
                "ONNX file of the baseline expert; empty: the bundled one.", ""),
            Key("bev_max_off_nadir_deg", "number", "deg",
                "Frames whose camera axis is within this angle of straight down go to the "
                "BEV expert.", 15.0, (_within(0, 90),)),
            Key("hysteresis_deg", "number", "deg",
                "A frame leaves the BEV expert only beyond bev_max_off_nadir_deg plus this, "
                "so that a gimbal at the threshold does not flip experts every frame.",
                3.0, (_within(0, 30),)),
        ),
    ),
    Section(
        name="zenoh",
        doc="Detections and status to ground stations over Eclipse Zenoh. The default is a "
        "peer listening on loopback with multicast scouting off: nothing leaves the machine "
        "until endpoints are configured.",
        type=ZenohConfig,
        cross_checks=(_zenoh_cross_checks,),
        keys=(
            Key("vehicle_id", "string", "",
                "This vehicle's name in the key expressions onboard/<vehicle_id>/...; "
                "letters, digits, '-' and '_'.", "1", (_zenoh_chunk,)),
            Key("mode", "string", "", "Zenoh mode: peer, or client of a router.", "peer",
                (_one_of(ZENOH_MODES),)),
            Key("listen", "string list", "",
                "Endpoints to listen on, such as tcp/0.0.0.0:7447 or tls/...; empty: none.",
                ["tcp/127.0.0.1:7447"]),
            Key("connect", "string list", "",
                "Endpoints (routers or peers) to connect to, such as tcp/192.168.1.10:7447.",
                []),
            Key("multicast_scouting", "boolean", "",
                "Find peers by UDP multicast on the local network.", False),
            Key("tls_root_ca", "string", "",
                "TLS: the CA certificate (PEM) that signs the peers; empty: no TLS files.", ""),
            Key("tls_certificate", "string", "", "TLS: this node's certificate (PEM).", ""),
            Key("tls_private_key", "string", "", "TLS: this node's private key (PEM).", ""),
            Key("username", "string", "", "User/password authentication: the user.", ""),
            Key("password", "string", "", "User/password authentication: the password.", ""),
        ),
    ),
    Section(
        name="capture",
        doc="The camera. Frames are stamped at read time (CLOCK_MONOTONIC) less the exposure "
        "latency, numbered, and reopened with back-off when the source fails.",
        type=CaptureConfig,
        cross_checks=(_capture_cross_checks,),
        keys=(
            Key("source", "string", "",
                '"sim" (the synthetic camera, only inside onboard sim), a device index such '
                'as "0", a V4L2 path, an RTSP/HTTP URL, a video file, a GStreamer pipeline '
                '(needs an OpenCV built with GStreamer, as JetPack\'s is), or folder:DIR.',
                "sim", (lambda v: None if v.strip() else "must not be empty",)),
            Key("rate_hz", "number", "Hz",
                "Frame rate of the synthetic camera; other sources deliver at their own rate.",
                5.0, (_greater_than(0),)),
            Key("exposure_latency_ms", "number", "ms",
                "How long before the frame is read its exposure happened (sensor readout, "
                "ISP, driver queue); measure it once per camera.", 0.0, (_at_least(0),)),
            Key("reopen_initial_s", "number", "s",
                "First wait before reopening a failed source; doubled on each failure.", 0.5,
                (_greater_than(0),)),
            Key("reopen_max_s", "number", "s", "Longest wait between reopening attempts.", 8.0,
                (_greater_than(0),)),
        ),
    ),
    Section(
        name="georef",
        doc="The 1-sigma errors behind the ground uncertainty of each detection's "
        "latitude and longitude: attitude, the vehicle's position, and the altitude of each "
        "source.",
        type=GeorefConfig,
        keys=(
            Key("attitude_sigma_deg", "number", "deg",
                "Camera-axis attitude error (vehicle attitude and gimbal together).", 1.0,
                (_at_least(0),)),
            Key("position_sigma_m", "number", "m", "Horizontal error of the vehicle's GPS fix.",
                1.5, (_at_least(0),)),
            Key("rangefinder_sigma_m", "number", "m", "Altitude error of the rangefinder.", 0.1,
                (_at_least(0),)),
            Key("terrain_sigma_m", "number", "m",
                "Altitude error of terrain clearance (the terrain database's).", 3.0,
                (_at_least(0),)),
            Key("relative_sigma_m", "number", "m",
                "Altitude error of height above home (flat ground assumed).", 2.0,
                (_at_least(0),)),
            Key("barometric_sigma_m", "number", "m",
                "Altitude error of barometric height over the start's ground pressure.", 1.5,
                (_at_least(0),)),
        ),
    ),
    Section(
        name="service",
        doc="The service's rhythm and its queues.",
        type=ServiceConfig,
        keys=(
            Key("status_hz", "number", "Hz", "Rate of the status message.", 1.0,
                (_greater_than(0),)),
            Key("publish_queue", "integer", "",
                "Messages waiting for the publishers (Zenoh, the recorder); when full the "
                "oldest is dropped, counted in status.", 64, (_within(1, 100_000),)),
            Key("telemetry_wait_ms", "number", "ms",
                "After inference, the georeferencing waits at most this long for telemetry "
                "newer than the frame's exposure, so that the attitude is interpolated "
                "rather than extrapolated.", 30.0,
                (_within(0, 1000),)),
        ),
    ),
    Section(
        name="recorder",
        doc="The flight recorder: raw MAVLink, the state of each frame, frames as JPEG, "
        "detections, annotations, positions, status and timings, to MCAP files that "
        "Foxglove opens and onboard replay reads.",
        type=RecorderConfig,
        keys=(
            Key("enabled", "boolean", "", "Record onboard run and onboard sim.", True),
            Key("directory", "string", "", "Where the logs go (created if missing).", "runs",
                (lambda v: None if v.strip() else "must not be empty",)),
            Key("compression", "string", "", "Chunk compression: zstd, lz4 or none.", "zstd",
                (_one_of(RECORDER_COMPRESSIONS),)),
            Key("flush_s", "number", "s",
                "The chunk in progress is written at least this often: what a crash can lose.",
                0.5, (_within(0.05, 10),)),
            Key("image_format", "string", "",
                "Logged frames as jpeg (small), or png (lossless: a replay sees exactly the "
                "flight's pixels and gives its detections; about 4 times the bytes and CPU).",
                "jpeg", (_one_of(IMAGE_FORMATS),)),
            Key("jpeg_quality", "integer", "", "JPEG quality of the logged frames.", 80,
                (_within(1, 100),)),
            Key("frame_every", "integer", "",
                "Log the image of every n-th processed frame (detections: all).", 1,
                (_within(1, 10_000),)),
            Key("image_max_side_px", "integer", "px",
                "Logged images are shrunk to this longer side; 0: as captured.", 1280,
                (_within(0, 100_000),)),
            Key("queue", "integer", "",
                "Records waiting for the writer thread; beyond it new records are dropped "
                "(counted, in status): logging never slows detection.", 512,
                (_within(1, 1_000_000),)),
            Key("rotate_mb", "number", "MB", "Start a new file after this size; 0: never.",
                1024.0, (_at_least(0),)),
            Key("rotate_s", "number", "s", "Start a new file after this long; 0: never.", 0.0,
                (_at_least(0),)),
        ),
    ),
)
# fmt: on


# ---------------------------------------------------------------------------
# Values and their errors
# ---------------------------------------------------------------------------


def _toml(value: Any) -> str:
    """A value as it would be written in TOML, for error messages and the example."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
            if value
            else "{}"
        )
    return str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _describe(value: Any) -> str:
    names = {bool: "a boolean", str: "a string", list: "a list", dict: "a table"}
    kind = next((n for t, n in names.items() if isinstance(value, t)), type(value).__name__)
    return f"{_toml(value)} ({kind})"


def _convert(key: Key, value: Any) -> Tuple[Any, Optional[str]]:
    """The value in its Python form, or the problem with it."""
    if key.kind == "number":
        if not _is_number(value):
            return None, f"must be a number, got {_describe(value)}"
        if not math.isfinite(value):
            return None, f"must be a finite number, got {_toml(value)}"
        return float(value), None
    if key.kind == "integer":
        if not _is_integer(value):
            return None, f"must be an integer, got {_describe(value)}"
        return value, None
    if key.kind == "string":
        if not isinstance(value, str):
            return None, f"must be a string, got {_describe(value)}"
        return value, None
    if key.kind == "boolean":
        if not isinstance(value, bool):
            return None, f"must be true or false, got {_describe(value)}"
        return value, None
    if key.kind == "number table":
        if not isinstance(value, dict) or not all(
            _is_number(v) and math.isfinite(v) for v in value.values()
        ):
            return None, f"must be a table of finite numbers, got {_describe(value)}"
        return tuple((str(k), float(v)) for k, v in value.items()), None
    if key.kind == "string list":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            return None, f"must be a list of strings, got {_describe(value)}"
        return tuple(value), None
    element_ok, element = (
        (_is_integer, "integers") if key.kind == "integer list" else (_is_number, "numbers")
    )
    if not isinstance(value, list) or not all(element_ok(v) for v in value):
        return None, f"must be a list of {element}, got {_describe(value)}"
    if not all(math.isfinite(v) for v in value):
        return None, f"must be a list of finite numbers, got {_toml(value)}"
    if key.kind == "number list":
        return tuple(float(v) for v in value), None
    return tuple(value), None


def _suggestion(name: str, known: Sequence[str], prefix: str = "") -> str:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    return f" (did you mean {prefix}{close[0]}?)" if close else ""


def _load_section(section: Section, table: Any, source: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {section.name} must be a table, got {_describe(table)}")
    known = [key.name for key in section.keys]
    for name in table:
        if name not in known:
            raise ConfigError(
                f"{source}: unknown key {section.name}.{name}"
                f"{_suggestion(name, known, section.name + '.')}"
            )
    values: Dict[str, Any] = {}
    for key in section.keys:
        where = f"{source}: {section.name}.{key.name}"
        if key.name not in table:
            # Defaults take the same conversion as the file's values (a list
            # becomes a tuple, an integer default of a number key a float).
            values[key.name] = None if key.default is None else _convert(key, key.default)[0]
            continue
        raw = table[key.name]
        value, problem = _convert(key, raw)
        if problem is None:
            problem = next((p for p in (c(value) for c in key.checks) if p is not None), None)
            if problem is not None:
                problem = f"{problem}, got {_toml(raw)}"
        if problem is not None:
            raise ConfigError(f"{where} {problem}")
        values[key.name] = value
    for cross_check in section.cross_checks:
        found = cross_check(values)
        if found is not None:
            key_name, problem = found
            raise ConfigError(f"{source}: {section.name}.{key_name} {problem}")
    return section.type(**values)


def config_from_mapping(data: Mapping[str, Any], source: str = "<defaults>") -> Config:
    """Validate parsed TOML; ``source`` names the file in the errors."""
    sections = {section.name: section for section in SCHEMA}
    for name in data:
        if name not in sections:
            raise ConfigError(
                f"{source}: unknown section [{name}]{_suggestion(name, list(sections))}"
            )
    loaded = {
        section.name: _load_section(section, data.get(section.name, {}), source)
        for section in SCHEMA
    }
    return Config(**loaded)


def default_config() -> Config:
    """The configuration of an empty file: every default of the schema."""
    return config_from_mapping({})


def load_config(path: Union[str, Path]) -> Config:
    """Read, parse and validate one TOML file; every failure is a ConfigError."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{source}: is a directory, not a configuration file") from None
    except PermissionError:
        raise ConfigError(f"{source}: permission denied") from None
    except OSError as error:
        raise ConfigError(f"{source}: cannot read: {error.strerror or error}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(f"{source}: not UTF-8 text (byte {error.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: TOML syntax error: {error}") from None
    return config_from_mapping(data, source)


# ---------------------------------------------------------------------------
# The documented example
# ---------------------------------------------------------------------------


def _wrap(text: str, width: int = 78) -> List[str]:
    lines: List[str] = []
    line = "#"
    for word in text.split():
        if len(line) + 1 + len(word) > width:
            lines.append(line)
            line = "#"
        line += " " + word
    lines.append(line)
    return lines


def render_example() -> str:
    """A TOML file with every key at its default, each with its unit and meaning."""
    out = [
        "# onboard-detector configuration: every key, its unit and its default.",
        "#",
        "# Generated by `onboard config example` from the schema in onboard/config.py;",
        "# a test keeps this file and the schema equal. Every key may be left out, and",
        "# then takes the default shown here. Unknown keys are errors.",
    ]
    for section in SCHEMA:
        out += ["", *_wrap(section.doc), f"[{section.name}]"]
        for key in section.keys:
            unit = f"[{key.unit}] " if key.unit else ""
            default = "unset" if key.default is None else _toml(key.default)
            out += _wrap(f"{unit}{key.doc} Default: {default}.")
            if key.default is None:
                out.append(f"# {key.name} = {_toml(key.example)}")
            else:
                out.append(f"{key.name} = {_toml(key.default)}")
    return "\n".join(out) + "\n"


def _check_schema_matches_types() -> None:
    # The dataclasses and the schema must name the same keys; a field added to
    # one and not the other fails at import, not in flight.
    for section in SCHEMA:
        declared = [key.name for key in section.keys]
        expected = [f.name for f in fields(section.type)]
        if declared != expected:
            raise AssertionError(f"schema [{section.name}] {declared} != {expected}")


_check_schema_matches_types()
