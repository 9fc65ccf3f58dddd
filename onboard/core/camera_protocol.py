"""The MAVLink camera protocol, answered for the service's own camera component.

A ground station finds a MAVLink camera by its HEARTBEAT (MAV_TYPE_CAMERA with
MAV_AUTOPILOT_INVALID, or a component id 100-105), then asks for what it is and
what it can do. This follows QGroundControl's source (v4.4 to v5.0:
``src/Camera/QGCCameraManager.cc``, ``VehicleCameraControl.cc``): it asks for
CAMERA_INFORMATION, CAMERA_SETTINGS, CAMERA_CAPTURE_STATUS, STORAGE_INFORMATION
and, where the information says the camera has video, VIDEO_STREAM_INFORMATION
and VIDEO_STREAM_STATUS, each by MAV_CMD_REQUEST_MESSAGE and, on every other
retry, by the older command of its own (MAV_CMD_REQUEST_CAMERA_INFORMATION and
the like, which QGroundControl 4.0-4.2 and Mission Planner still send). Where the
information carries CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE or _POINT it lets the
operator draw a rectangle or tap a point on the video (MAV_CMD_CAMERA_TRACK_RECTANGLE,
MAV_CMD_CAMERA_TRACK_POINT; MAV_CMD_CAMERA_STOP_TRACKING), asks for
CAMERA_TRACKING_IMAGE_STATUS with MAV_CMD_SET_MESSAGE_INTERVAL, and draws its
rectangle while tracking.

:func:`answer` turns one COMMAND_LONG addressed to the camera into its COMMAND_ACK
and the messages it asks for, and a track command into the confirmed track the
operator meant (:func:`track_at`: the tracks of the last frame, never a guess
elsewhere). Pure: the time since start is an argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from onboard.core.targets import FrameContext, MavlinkOut
from onboard.sections import CameraConfig, MavlinkCameraConfig, VideoOutConfig

# MAV_CMD, MAV_RESULT, message ids and flags of common.xml (pymavlink's values; the
# core does not import pymavlink).
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_CAMERA_INFORMATION = 521
MAV_CMD_REQUEST_CAMERA_SETTINGS = 522
MAV_CMD_REQUEST_STORAGE_INFORMATION = 525
MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS = 527
MAV_CMD_VIDEO_START_STREAMING = 2502
MAV_CMD_VIDEO_STOP_STREAMING = 2503
MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION = 2504
MAV_CMD_REQUEST_VIDEO_STREAM_STATUS = 2505
MAV_CMD_CAMERA_TRACK_POINT = 2004
MAV_CMD_CAMERA_TRACK_RECTANGLE = 2005
MAV_CMD_CAMERA_STOP_TRACKING = 2010

ACCEPTED, DENIED, UNSUPPORTED, FAILED = 0, 2, 3, 4

CAMERA_INFORMATION = 259
CAMERA_SETTINGS = 260
STORAGE_INFORMATION = 261
CAMERA_CAPTURE_STATUS = 262
VIDEO_STREAM_INFORMATION = 269
VIDEO_STREAM_STATUS = 270
CAMERA_TRACKING_IMAGE_STATUS = 275
CAMERA_TRACKING_GEO_STATUS = 276

MAV_TYPE_CAMERA = 30
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM = 256
CAMERA_CAP_FLAGS_HAS_TRACKING_POINT = 512
CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE = 1024
CAMERA_MODE_VIDEO = 1
STORAGE_STATUS_NOT_SUPPORTED = 3
VIDEO_STREAM_STATUS_FLAGS_RUNNING = 1

#: VIDEO_STREAM_TYPE by the configuration's name.
STREAM_TYPES = {"rtsp": 0, "rtp-udp": 1, "tcp-mpeg": 2, "mpegts-udp": 3}
#: VIDEO_STREAM_ENCODING by the configuration's name.
STREAM_ENCODINGS = {"h264": 1, "h265": 2}
#: Which tracking message each interval applies to, by message id.
TRACKING_MESSAGES = {CAMERA_TRACKING_IMAGE_STATUS: "image", CAMERA_TRACKING_GEO_STATUS: "geo"}
#: A requested interval of a tracking message is kept within these (20 ms to 10 s).
INTERVAL_BOUNDS_US = (20_000.0, 10_000_000.0)


@dataclass(frozen=True)
class VideoStream:
    """The video stream the camera announces: where a ground station finds it."""

    kind: str  # a key of STREAM_TYPES
    #: RTSP and TCP: the URL; RTP and MPEG-TS over UDP: the port the ground station
    #: listens on (QGroundControl 4.0-4.2 read only a port there).
    uri: str
    encoding: str
    framerate_hz: float
    width_px: int
    height_px: int
    hfov_deg: float
    #: The encoder's bit rate where the service encodes the stream itself (0: not known).
    bitrate_bps: int = 0


@dataclass(frozen=True)
class CameraIdentity:
    """What CAMERA_INFORMATION says of the camera."""

    vendor: str
    model: str
    firmware_version: int
    focal_length_mm: float
    sensor_width_mm: float
    sensor_height_mm: float
    width_px: int
    height_px: int
    stream: Optional[VideoStream]

    @property
    def flags(self) -> int:
        flags = CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE | CAMERA_CAP_FLAGS_HAS_TRACKING_POINT
        return flags | (CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM if self.stream is not None else 0)


def identity_of(
    config: MavlinkCameraConfig,
    camera: CameraConfig,
    version: str,
    video_out: Optional[VideoOutConfig] = None,
) -> Optional[CameraIdentity]:
    """The camera as the configuration describes it; None where there is no camera
    component (``component_id = 0``). ``version``: the package's, "MAJOR.MINOR.PATCH".
    With the annotated video on (``video_out`` enabled) the stream is that video: its size
    and rate, and, where ``stream`` is "none", announced as "rtp-udp" on its port — the
    one a ground station must listen on."""
    if config.component_id == 0:
        return None
    parts = [int(p) if p.isdigit() else 0 for p in ([*version.split("."), "0", "0"])[:3]]
    # As QGroundControl reads it: major, minor and build in bytes 3, 2 and 1-0.
    firmware = (parts[0] & 0xFF) << 24 | (parts[1] & 0xFF) << 16 | (parts[2] & 0xFFFF)
    kind, uri, encoding = config.stream, config.stream_uri, config.stream_encoding
    rate_hz, size_wh = config.stream_rate_hz, (camera.image_width_px, camera.image_height_px)
    bitrate_bps = 0
    if video_out is not None and video_out.enabled:
        if kind == "none":
            port = video_out.url.rpartition(":")[2]
            kind, uri, encoding = "rtp-udp", port, "h264"
            bitrate_bps = video_out.bitrate_kbps * 1000
        rate_hz, size_wh = video_out.rate_hz, (video_out.width_px, video_out.height_px)
    stream = None
    if kind != "none":
        hfov = 2 * math.degrees(math.atan(camera.sensor_width_mm / (2 * camera.focal_length_mm)))
        stream = VideoStream(
            kind, uri, encoding, rate_hz, size_wh[0], size_wh[1], hfov, bitrate_bps
        )
    return CameraIdentity(
        config.vendor,
        config.model,
        firmware,
        camera.focal_length_mm,
        camera.sensor_width_mm,
        camera.sensor_height_mm,
        camera.image_width_px,
        camera.image_height_px,
        stream,
    )


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG addressed to the camera: who sent it, the command, its params."""

    source_system: int
    source_component: int
    command: int
    params: Tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class Answer:
    """What one command calls for: the messages to send (its COMMAND_ACK first), and what
    it changes — a selection of the target (``(track_id,)``, ``(None,)`` for the rule
    again) and an interval of a tracking message (``(which, interval_us)``: -1 off, 0
    the configured rate)."""

    result: int
    messages: Tuple[MavlinkOut, ...]
    selection: Optional[Tuple[Optional[int]]] = None
    interval: Optional[Tuple[str, float]] = None


#: What answers a command: the messages to send (a link's ``serve_component``).
CommandHandler = Callable[[Command], Sequence[MavlinkOut]]


def heartbeat() -> MavlinkOut:
    """The camera component's HEARTBEAT: what makes a ground station look at it."""
    return MavlinkOut(
        "heartbeat",
        (
            ("type", MAV_TYPE_CAMERA),
            ("autopilot", MAV_AUTOPILOT_INVALID),
            ("base_mode", 0),
            ("custom_mode", 0),
            ("system_status", MAV_STATE_ACTIVE),
        ),
    )


def _text(value: str, size: int) -> List[int]:
    """A fixed-size uint8 array of MAVLink (vendor_name, model_name): zero-padded."""
    raw = value.encode("utf-8")[:size]
    return list(raw) + [0] * (size - len(raw))


def _message(message_id: int, param: float, camera: CameraIdentity, boot_ms: int) -> Any:
    """The message a request asks for, or None where the camera has none such; ``param``
    is the request's second parameter (a stream's or a storage's id, 0 for all)."""
    stream = camera.stream
    if message_id == CAMERA_INFORMATION:
        return MavlinkOut(
            "camera_information",
            (
                ("time_boot_ms", boot_ms),
                ("vendor_name", _text(camera.vendor, 32)),
                ("model_name", _text(camera.model, 32)),
                ("firmware_version", camera.firmware_version),
                ("focal_length", camera.focal_length_mm),
                ("sensor_size_h", camera.sensor_width_mm),
                ("sensor_size_v", camera.sensor_height_mm),
                ("resolution_h", camera.width_px),
                ("resolution_v", camera.height_px),
                ("lens_id", 0),
                ("flags", camera.flags),
                ("cam_definition_version", 0),
                ("cam_definition_uri", b""),
            ),
        )
    if message_id == CAMERA_SETTINGS:
        fields = (("time_boot_ms", boot_ms), ("mode_id", CAMERA_MODE_VIDEO))
        return MavlinkOut(
            "camera_settings", (*fields, ("zoomLevel", math.nan), ("focusLevel", math.nan))
        )
    if message_id == CAMERA_CAPTURE_STATUS:
        # Idle: the service takes no photos and records no video of its own.
        return MavlinkOut(
            "camera_capture_status",
            (
                ("time_boot_ms", boot_ms),
                ("image_status", 0),
                ("video_status", 0),
                ("image_interval", 0.0),
                ("recording_time_ms", 0),
                ("available_capacity", math.nan),
            ),
        )
    if message_id == STORAGE_INFORMATION:
        # The flight log is the service's, not a camera's storage to browse or format.
        return MavlinkOut(
            "storage_information",
            (
                ("time_boot_ms", boot_ms),
                ("storage_id", 0),
                ("storage_count", 0),
                ("status", STORAGE_STATUS_NOT_SUPPORTED),
                ("total_capacity", 0.0),
                ("used_capacity", 0.0),
                ("available_capacity", 0.0),
                ("read_speed", 0.0),
                ("write_speed", 0.0),
            ),
        )
    if message_id in (VIDEO_STREAM_INFORMATION, VIDEO_STREAM_STATUS):
        if stream is None or param not in (0.0, 1.0):
            return None
        common = (
            ("stream_id", 1),
            ("flags", VIDEO_STREAM_STATUS_FLAGS_RUNNING),
            ("framerate", stream.framerate_hz),
            ("resolution_h", stream.width_px),
            ("resolution_v", stream.height_px),
            ("bitrate", stream.bitrate_bps),
            ("rotation", 0),
            ("hfov", round(stream.hfov_deg)),
        )
        if message_id == VIDEO_STREAM_STATUS:
            return MavlinkOut("video_stream_status", common)
        return MavlinkOut(
            "video_stream_information",
            (
                *common[:1],
                ("count", 1),
                ("type", STREAM_TYPES[stream.kind]),
                *common[1:],
                ("name", b"onboard"),
                ("uri", stream.uri.encode("utf-8")),
                ("encoding", STREAM_ENCODINGS[stream.encoding]),
            ),
        )
    return None


#: The older requests, each for one message, by command (QGroundControl alternates):
#: (message id, the parameter naming a stream or storage, the "1: do request" one).
_LEGACY_REQUESTS: Dict[int, Tuple[int, Optional[int], Optional[int]]] = {
    MAV_CMD_REQUEST_CAMERA_INFORMATION: (CAMERA_INFORMATION, None, 0),
    MAV_CMD_REQUEST_CAMERA_SETTINGS: (CAMERA_SETTINGS, None, 0),
    MAV_CMD_REQUEST_STORAGE_INFORMATION: (STORAGE_INFORMATION, 0, 1),
    MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: (CAMERA_CAPTURE_STATUS, None, 0),
    MAV_CMD_REQUEST_VIDEO_STREAM_INFORMATION: (VIDEO_STREAM_INFORMATION, 0, None),
    MAV_CMD_REQUEST_VIDEO_STREAM_STATUS: (VIDEO_STREAM_STATUS, 0, None),
}
#: What the camera answers with a message.
_ANSWERED = (
    CAMERA_INFORMATION,
    CAMERA_SETTINGS,
    STORAGE_INFORMATION,
    CAMERA_CAPTURE_STATUS,
    VIDEO_STREAM_INFORMATION,
    VIDEO_STREAM_STATUS,
)


def ack(command: Command, result: int) -> MavlinkOut:
    """The COMMAND_ACK of ``command``, addressed to whoever sent it."""
    return MavlinkOut(
        "command_ack",
        (
            ("command", command.command),
            ("result", result),
            ("progress", 0),
            ("result_param2", 0),
            ("target_system", command.source_system),
            ("target_component", command.source_component),
        ),
    )


def _box_area(box: Sequence[float]) -> float:
    return max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1])


def _iou(a: Sequence[float], b: Sequence[float]) -> float:
    inter = _box_area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))
    union = _box_area(a) + _box_area(b) - inter
    return inter / union if union > 0 else 0.0


def track_at(
    records: Sequence[Mapping[str, Any]],
    context: Optional[FrameContext],
    area: Tuple[float, float, float, float],
    point: bool,
) -> Optional[int]:
    """The confirmed track the operator meant, among those seen in the last frame.

    ``area`` is normalised to the frame (0..1, as the video shows it). A rectangle
    (``point`` false) means the track whose box centre lies inside it and overlaps it
    most (intersection over union); a point (``area`` its radius around it) the track
    whose box contains it, the nearest centre first, else the nearest centre within the
    radius. None where no track is there: the command fails rather than track another."""
    if context is None or context.width_px <= 0 or context.height_px <= 0:
        return None
    w, h = float(context.width_px), float(context.height_px)
    boxes: Dict[int, Tuple[float, float, float, float]] = {}
    for record in records:
        box = record.get("box_xyxy")
        if record.get("seen") and box is not None:
            x0, y0, x1, y1 = (float(v) for v in box)
            boxes[int(record["track_id"])] = (x0 / w, y0 / h, x1 / w, y1 / h)
    if not boxes:
        return None

    def centre(box: Tuple[float, float, float, float]) -> Tuple[float, float]:
        return (box[0] + box[2]) / 2, (box[1] + box[3]) / 2

    if not point:
        inside = {
            i: _iou(b, area)
            for i, b in boxes.items()
            if area[0] <= centre(b)[0] <= area[2] and area[1] <= centre(b)[1] <= area[3]
        }
        return max(sorted(inside), key=lambda i: inside[i]) if inside else None
    x, y = (area[0] + area[2]) / 2, (area[1] + area[3]) / 2
    radius = (area[2] - area[0]) / 2
    distance = {i: math.hypot(centre(b)[0] - x, centre(b)[1] - y) for i, b in boxes.items()}
    hit = [i for i, b in boxes.items() if b[0] <= x <= b[2] and b[1] <= y <= b[3]]
    near = hit or [i for i in boxes if distance[i] <= radius]
    return min(sorted(near), key=lambda i: distance[i]) if near else None


def _track_area(command: Command) -> Optional[Tuple[Tuple[float, float, float, float], bool]]:
    """The area a track command names, normalised, and whether it is a point; None where
    its parameters are not one (outside 0..1, not finite, an empty rectangle)."""
    p = command.params
    if command.command == MAV_CMD_CAMERA_TRACK_POINT:
        x, y, radius = p[0], p[1], p[2]
        if not all(math.isfinite(v) for v in (x, y)) or not (0 <= x <= 1 and 0 <= y <= 1):
            return None
        # QGroundControl sends its radius setting; NaN or none: 5 % of the frame.
        radius = radius if math.isfinite(radius) and 0 < radius <= 1 else 0.05
        return (x - radius, y - radius, x + radius, y + radius), True
    x0, y0, x1, y1 = p[0], p[1], p[2], p[3]
    values = (x0, y0, x1, y1)
    if not all(math.isfinite(v) and 0 <= v <= 1 for v in values) or x1 <= x0 or y1 <= y0:
        return None
    return (x0, y0, x1, y1), False


def answer(
    command: Command,
    camera: CameraIdentity,
    boot_ms: int,
    records: Sequence[Mapping[str, Any]] = (),
    context: Optional[FrameContext] = None,
) -> Answer:
    """The camera's answer to one command: ACCEPTED and the message for a request it
    can meet; DENIED for a request of what it has not (no video stream) or parameters
    out of their range; FAILED for a track command where no confirmed track is;
    UNSUPPORTED for any other command. ``records`` and ``context``: the last frame's
    tracks (its ``tracks`` message) and its size."""
    number = command.command
    p = command.params
    if number == MAV_CMD_REQUEST_MESSAGE or number in _LEGACY_REQUESTS:
        # REQUEST_MESSAGE: param1 the message, param2 its stream or storage (0: all).
        message_id, id_param, flag_param = _LEGACY_REQUESTS.get(number, (_whole(p[0]), 1, None))
        if message_id not in _ANSWERED:
            return _only(command, UNSUPPORTED)
        if flag_param is not None and p[flag_param] == 0:
            return _only(command, ACCEPTED)  # "stop sending": nothing streams unasked
        param = p[id_param] if id_param is not None else 0.0
        reply = _message(message_id, param if math.isfinite(param) else -1.0, camera, boot_ms)
        if reply is None:
            return _only(command, DENIED)
        return Answer(ACCEPTED, (ack(command, ACCEPTED), reply))
    if number in (MAV_CMD_CAMERA_TRACK_POINT, MAV_CMD_CAMERA_TRACK_RECTANGLE):
        named = _track_area(command)
        if named is None:
            return _only(command, DENIED)
        track_id = track_at(records, context, named[0], named[1])
        if track_id is None:
            return _only(command, FAILED)
        return Answer(ACCEPTED, (ack(command, ACCEPTED),), selection=(track_id,))
    if number == MAV_CMD_CAMERA_STOP_TRACKING:
        return Answer(ACCEPTED, (ack(command, ACCEPTED),), selection=(None,))
    if number == MAV_CMD_SET_MESSAGE_INTERVAL:
        which = TRACKING_MESSAGES.get(_whole(p[0]))
        interval_us = p[1]
        if which is None:
            return _only(command, UNSUPPORTED)
        low, high = INTERVAL_BOUNDS_US
        if not (interval_us in (-1.0, 0.0) or low <= interval_us <= high):
            return _only(command, DENIED)
        return Answer(ACCEPTED, (ack(command, ACCEPTED),), interval=(which, interval_us))
    if number in (MAV_CMD_VIDEO_START_STREAMING, MAV_CMD_VIDEO_STOP_STREAMING):
        # The stream runs for every receiver; a ground station's start or stop changes
        # nothing, which is what the camera manager does for a multicast stream.
        result = ACCEPTED if camera.stream is not None and p[0] in (0.0, 1.0) else DENIED
        return _only(command, result)
    return _only(command, UNSUPPORTED)


def _whole(value: float) -> int:
    """A parameter that names an id (a float on the wire): the id, or -1 if it is none."""
    return int(value) if math.isfinite(value) and value == int(value) else -1


def _only(command: Command, result: int) -> Answer:
    return Answer(result, (ack(command, result),))
