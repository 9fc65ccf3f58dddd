"""Every message that leaves the process, built here from typed values: the Zenoh messages
(``detections``, ``tracks``, ``telemetry``, ``status``, ``info``), the flight log's own
(``frame_state``, its ``onboard`` metadata) and the command line's ``--json`` records.

One builder per value, shared by every output that carries it, so that a field has one
name and one unit everywhere. The shapes are declared as TypedDicts, one per schema
(``onboard/schemas/<topic>.schema.json``; a test holds the two to the same keys); the
builders take the values they describe (a :class:`~onboard.types.VehicleState`, a
:class:`~onboard.core.link_health.LinkHealth`, :class:`FrameTimes`,
:class:`ServiceSnapshot`, ...), never a half-built dict. The service, the pipeline and
the wiring only call them. :func:`encoded` makes a message's bytes, once for every sink.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Protocol, Sequence, Tuple, TypedDict, cast

import numpy as np

from onboard.core.boxes import Detections
from onboard.core.clock import ClockEstimate
from onboard.core.decode import Decoder, ModelSpec
from onboard.core.experts import ExpertChoice
from onboard.core.geometry import quat_to_euler_deg
from onboard.core.ground_plane import GroundView
from onboard.core.link_health import LinkHealth
from onboard.core.service_stats import Percentiles, WindowSummary, service_health
from onboard.core.tracker import TrackerState
from onboard.sections import CameraConfig, ExpertsConfig, TelemetryConfig, ZenohConfig
from onboard.types import Frame, Quaternion, ResizePlan, StageTimes, VehicleState

#: Schema names and versions of the messages on Zenoh (and in the flight log);
#: their JSON Schema files are ``onboard/schemas/<topic>.schema.json``.
SCHEMAS = {
    "detections": "onboard.detections/1",
    "status": "onboard.status/1",
    "info": "onboard.info/1",
    "tracks": "onboard.tracks/1",
    "telemetry": "onboard.telemetry/1",
}
#: The flight log's record of the state each frame used (no Zenoh topic).
FRAME_STATE = "onboard.frame_state/1"
#: What ``onboard gcs --json`` prints when a vehicle comes or goes (its liveliness token).
PRESENCE = "onboard.presence/1"
#: A processed frame as JPEG on Zenoh (``[zenoh] image_hz``), for a ground station's
#: Foxglove; not in the flight log (which holds its own images).
IMAGE = "onboard.image/1"


# -- encoding ------------------------------------------------------------------------------


def encoded(message: Mapping[str, Any]) -> bytes:
    """A message's bytes on the wire and in the log: compact JSON, UTF-8, always valid
    JSON — a NaN or an infinity the records let through is written as null (Python's
    ``NaN`` is no JSON: a ground station in another language cannot read it). The service
    encodes each message once and hands the same bytes to every sink."""
    try:
        return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
    except ValueError:
        return json.dumps(_finite(message), separators=(",", ":"), allow_nan=False).encode()


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float in it replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _finite_or_none(value: float) -> Optional[float]:
    return None if value != value else float(value)  # NaN → null: JSON has no NaN


def _ms(age_ns: Optional[int]) -> Optional[float]:
    return None if age_ns is None else age_ns / 1e6


# -- records of values ---------------------------------------------------------------------


class PlanRecord(TypedDict):
    """A resize plan; sizes are ``[width, height]`` in pixels."""

    native_wh: List[int]
    gsd_native_m_per_px: Optional[float]
    gsd_target_m_per_px: Optional[float]
    gsd_model_m_per_px: Optional[float]
    ideal_scale: Optional[float]
    scale: float
    clamped: bool
    clamp: Optional[str]
    resized_wh: List[int]
    input_wh: List[int]
    bucket_px: Optional[int]
    pad_wh: List[int]
    padding_fraction: float
    interpolation: str
    tiles: List[List[int]]
    offset_xy: List[int]
    model_runs: int


def resize_plan_record(plan: ResizePlan) -> PlanRecord:
    """A resize plan as a JSON-ready dict; sizes are ``[width, height]`` in pixels."""
    return {
        "native_wh": list(plan.native_wh),
        # NaN where the plan has no altitude (the baseline expert): null, as JSON has no NaN.
        "gsd_native_m_per_px": _finite_or_none(plan.gsd_native_m_per_px),
        "gsd_target_m_per_px": _finite_or_none(plan.gsd_target_m_per_px),
        "gsd_model_m_per_px": _finite_or_none(plan.gsd_model_m_per_px),
        "ideal_scale": _finite_or_none(plan.ideal_scale),
        "scale": plan.scale,
        "clamped": plan.clamped,
        "clamp": plan.clamp,
        "resized_wh": list(plan.resized_wh),
        "input_wh": list(plan.input_wh),
        "bucket_px": plan.bucket_px,
        "pad_wh": list(plan.pad_wh),
        "padding_fraction": plan.padding_fraction,
        "interpolation": plan.interpolation,
        "tiles": [list(origin) for origin in plan.tiles],
        "offset_xy": list(plan.offset_xy),
        "model_runs": plan.model_runs,
    }


class AltitudeCandidateRecord(TypedDict):
    source: str
    altitude_m: float
    age_ms: Optional[float]


class VehicleRecord(TypedDict):
    """A vehicle state; angles in degrees, ages in milliseconds."""

    t_local_ns: int
    t_boot_ns: Optional[int]
    altitude_agl_m: Optional[float]
    altitude_source: Optional[str]
    altitude_age_ms: Optional[float]
    altitude_candidates: List[AltitudeCandidateRecord]
    altitude_relative_m: Optional[float]
    altitude_amsl_m: Optional[float]
    altitude_gps_m: Optional[float]
    lat_deg: Optional[float]
    lon_deg: Optional[float]
    roll_deg: Optional[float]
    pitch_deg: Optional[float]
    yaw_deg: Optional[float]
    attitude_age_ms: Optional[float]
    gimbal_frame: Optional[str]
    gimbal_roll_deg: Optional[float]
    gimbal_pitch_deg: Optional[float]
    gimbal_yaw_deg: Optional[float]
    gimbal_age_ms: Optional[float]
    off_nadir_deg: Optional[float]
    stale: List[str]


def _euler(q: Optional[Quaternion]) -> Tuple[Optional[float], Optional[float], Optional[float]]:
    if q is None:
        return None, None, None
    roll, pitch, yaw = quat_to_euler_deg(q)
    return roll, pitch, yaw


def vehicle_state_record(state: VehicleState) -> VehicleRecord:
    """A vehicle state as a JSON-ready dict; angles in degrees, ages in milliseconds."""
    agl = state.altitude_agl
    roll, pitch, yaw = _euler(state.attitude)
    gimbal_roll, gimbal_pitch, gimbal_yaw = _euler(state.gimbal)
    return {
        "t_local_ns": state.t_local_ns,
        "t_boot_ns": state.t_boot_ns,
        "altitude_agl_m": None if agl is None else agl.value,
        "altitude_source": None if agl is None else agl.source,
        "altitude_age_ms": None if agl is None else _ms(agl.age_ns),
        "altitude_candidates": [
            {"source": c.source, "altitude_m": c.value, "age_ms": _ms(c.age_ns)}
            for c in state.altitude_candidates
        ],
        "altitude_relative_m": state.altitude_relative_m,
        "altitude_amsl_m": state.altitude_amsl_m,
        "altitude_gps_m": state.altitude_gps_m,
        "lat_deg": state.lat_deg,
        "lon_deg": state.lon_deg,
        "roll_deg": roll,
        "pitch_deg": pitch,
        "yaw_deg": yaw,
        "attitude_age_ms": _ms(state.attitude_age_ns),
        "gimbal_frame": state.gimbal_frame,
        "gimbal_roll_deg": gimbal_roll,
        "gimbal_pitch_deg": gimbal_pitch,
        "gimbal_yaw_deg": gimbal_yaw,
        "gimbal_age_ms": _ms(state.gimbal_age_ns),
        "off_nadir_deg": state.off_nadir_deg,
        "stale": list(state.stale),
    }


class LinkRecord(TypedDict):
    """The autopilot link's health."""

    state: str
    system_id: Optional[int]
    messages: int
    rates_hz: List[List[Any]]
    bad_frames: int
    unknown_ids: int
    other_systems: int
    lost_packets: int
    loss_fraction: float
    reboots: int
    link_losses: int
    last_message_age_ms: Optional[float]
    queue_drops: int
    refused: Dict[str, int]
    signed_unverified: int
    time_travel: int
    kernel_drops: Optional[int]
    receive_buffer_bytes: int


def link_health_record(health: LinkHealth) -> LinkRecord:
    """Link health as a JSON-ready dict."""
    return {
        "state": health.state,
        "system_id": health.system_id,
        "messages": health.messages,
        "rates_hz": [[name, rate] for name, rate in health.rates_hz],
        "bad_frames": health.bad_frames,
        "unknown_ids": health.unknown_ids,
        "other_systems": health.other_systems,
        "lost_packets": health.lost_packets,
        "loss_fraction": health.loss_fraction,
        "reboots": health.reboots,
        "link_losses": health.link_losses,
        "last_message_age_ms": health.last_message_age_ms,
        "queue_drops": health.queue_drops,
        "refused": dict(health.refused),
        "signed_unverified": health.signed_unverified,
        "time_travel": health.time_travel,
        "kernel_drops": health.kernel_drops,
        "receive_buffer_bytes": health.receive_buffer_bytes,
    }


class ClockRecord(TypedDict):
    """The autopilot clock's sync."""

    source: str
    offset_ns: int
    drift_ppm: float
    best_rtt_ms: float
    samples: int
    reboots: int


def clock_record(estimate: Optional[ClockEstimate]) -> Optional[ClockRecord]:
    """The autopilot clock's sync as a JSON-ready dict (None: not synchronised yet)."""
    if estimate is None:
        return None
    return {
        "source": estimate.source,
        "offset_ns": estimate.offset_ns,
        "drift_ppm": estimate.drift * 1e6,
        "best_rtt_ms": estimate.best_rtt_ns / 1e6,
        "samples": estimate.samples,
        "reboots": estimate.reboots,
    }


# -- detections: one processed frame -----------------------------------------------------


class FrameRecord(TypedDict):
    """Which frame, its size and its times (local CLOCK_MONOTONIC, and the autopilot's)."""

    index: int
    source: str
    width_px: int
    height_px: int
    t_exposure_local_ns: int
    t_capture_local_ns: int
    t_exposure_boot_ns: Optional[int]


def frame_record(frame: Frame, t_exposure_boot_ns: Optional[int]) -> FrameRecord:
    """A frame's number, source, size and times; its read time is its exposure where the
    source did not say."""
    width, height = frame.size_wh
    return {
        "index": frame.index,
        "source": frame.source,
        "width_px": width,
        "height_px": height,
        "t_exposure_local_ns": frame.t_local_ns,
        "t_capture_local_ns": frame.t_read_ns,
        "t_exposure_boot_ns": t_exposure_boot_ns,
    }


class GroundRecord(TypedDict):
    """The ground plane an oblique frame was seen on (:mod:`onboard.core.ground_plane`)."""

    raster_wh: List[int]
    gsd_m_per_px: float
    near_m: float
    far_m: float
    far_limit: str
    prescale: float


class ExpertRecord(TypedDict):
    """Which expert saw the frame, how (the frame or its ground plane), why, and what the
    choice came from."""

    name: str
    view: str
    reason: str
    model: str
    off_nadir_deg: Optional[float]
    altitude_agl_m: Optional[float]
    camera_q_wxyz: Optional[List[float]]
    ground: Optional[GroundRecord]


def expert_record(
    choice: ExpertChoice,
    model_name: str,
    off_nadir_deg: Optional[float],
    altitude_agl_m: Optional[float],
    camera_to_ned: Optional[Quaternion] = None,
    ground: Optional[GroundView] = None,
) -> ExpertRecord:
    """The expert chosen (and its model), how it saw the frame, its reason, and the plan
    inputs it came from (a replay plans from them again)."""
    return {
        "name": choice.expert,
        "view": choice.view,
        "reason": choice.reason,
        "model": model_name,
        "off_nadir_deg": off_nadir_deg,
        "altitude_agl_m": altitude_agl_m,
        "camera_q_wxyz": None if camera_to_ned is None else [float(q) for q in camera_to_ned],
        "ground": None
        if ground is None
        else {
            "raster_wh": [int(ground.raster_wh[0]), int(ground.raster_wh[1])],
            "gsd_m_per_px": float(ground.gsd_m_per_px),
            "near_m": float(ground.near_m),
            "far_m": float(ground.far_m),
            "far_limit": ground.far_limit,
            "prescale": float(ground.prescale),
        },
    }


@dataclass(frozen=True)
class FrameTimes:
    """When one frame passed each point of its way (CLOCK_MONOTONIC ns), and what each
    detection stage cost."""

    #: Read from the camera (its exposure where the source did not say).
    capture_ns: int
    #: Taken from the latest-frame slot by the detector.
    taken_ns: int
    #: Inference (and decoding) done.
    inferred_ns: int
    #: The state at the exposure in hand (telemetry had reached it, or the wait ended).
    ready_ns: int
    #: Georeferenced and tracked: the message made.
    done_ns: int
    stages: StageTimes


class LatencyRecord(TypedDict):
    """Milliseconds of each part of a frame's way, and from its read to its message."""

    slot_wait: float
    telemetry_wait: float
    resize: float
    inference: float
    decode: float
    georeference: float
    total: float


def latency_record(times: FrameTimes) -> LatencyRecord:
    """A frame's latencies in milliseconds (``georeference`` includes tracking)."""
    return {
        "slot_wait": (times.taken_ns - times.capture_ns) / 1e6,
        "telemetry_wait": (times.ready_ns - times.inferred_ns) / 1e6,
        "resize": times.stages.resize_ns / 1e6,
        "inference": times.stages.inference_ns / 1e6,
        "decode": times.stages.decode_ns / 1e6,
        "georeference": (times.done_ns - times.ready_ns) / 1e6,  # and tracking
        "total": (times.done_ns - times.capture_ns) / 1e6,
    }


#: One detection: the service's class, the model's, score, native-pixel box, its centre
#: on the ground and the confirmed track it belongs to ("class" is a keyword: this form).
BoxRecord = TypedDict(
    "BoxRecord",
    {
        "class": str,
        "model_class": str,
        "score": float,
        "box_xyxy": List[float],
        "lat_deg": Optional[float],
        "lon_deg": Optional[float],
        "sigma_m": Optional[float],
        "track_id": Optional[int],
    },
)


def box_records(
    boxes_xyxy: Sequence[Sequence[float]],
    scores: Sequence[float],
    class_names: Sequence[str],
    model_classes: Sequence[str],
    lat_deg: Sequence[float],
    lon_deg: Sequence[float],
    sigma_m: Sequence[float],
    track_ids: Optional[Sequence[Optional[int]]] = None,
) -> List[BoxRecord]:
    """One record per detection: class (the service's), the model's class, score,
    native-pixel box, its centre on the ground, and the confirmed track it belongs to
    (``track_id``, null for none yet)."""
    tracks = track_ids if track_ids is not None else [None] * len(boxes_xyxy)
    return [
        {
            "class": name,
            "model_class": model_class,
            "score": float(score),
            "box_xyxy": [float(v) for v in box],
            "lat_deg": _finite_or_none(lat),
            "lon_deg": _finite_or_none(lon),
            "sigma_m": _finite_or_none(sigma),
            "track_id": track,
        }
        for box, score, name, model_class, lat, lon, sigma, track in zip(
            boxes_xyxy, scores, class_names, model_classes, lat_deg, lon_deg, sigma_m, tracks
        )
    ]


class DetectionsMessage(TypedDict):
    """``onboard.detections/1``: one processed frame, also when nothing was found."""

    schema: str
    vehicle_id: str
    frame: FrameRecord
    vehicle: VehicleRecord
    expert: ExpertRecord
    plan: Optional[PlanRecord]
    latency_ms: LatencyRecord
    georeference: str
    detections: List[BoxRecord]


def detection_message(
    vehicle_id: str,
    frame: FrameRecord,
    state: VehicleState,
    expert: ExpertRecord,
    plan: Optional[ResizePlan],
    latency_ms: LatencyRecord,
    georeference: str,
    boxes: List[BoxRecord],
) -> DetectionsMessage:
    """The ``detections`` message of one processed frame (also when nothing was found).

    ``georeference`` is "ok", or why the boxes have no latitude and longitude.
    """
    return {
        "schema": SCHEMAS["detections"],
        "vehicle_id": vehicle_id,
        "frame": frame,
        "vehicle": vehicle_state_record(state),
        "expert": expert,
        "plan": None if plan is None else resize_plan_record(plan),
        "latency_ms": latency_ms,
        "georeference": georeference,
        "detections": boxes,
    }


#: What ``onboard detect --json`` prints of one detection (no ground: a still has none).
DetectionRecord = TypedDict(
    "DetectionRecord", {"class": str, "model_class": str, "score": float, "box_xyxy": List[float]}
)


def detection_records(decoder: Decoder, found: Detections) -> List[DetectionRecord]:
    """Detections as JSON-ready records: class, score, box_xyxy in native pixels."""
    return [
        {
            "class": decoder.mapped_name(int(index)),
            "model_class": decoder.class_name(int(index)),
            "score": float(score),
            "box_xyxy": [float(v) for v in box],
        }
        for box, score, index in zip(found.boxes_xyxy, found.scores, found.classes)
    ]


# -- tracks --------------------------------------------------------------------------------


#: One confirmed track ("class" is a keyword: this form).
TrackRecord = TypedDict(
    "TrackRecord",
    {
        "track_id": int,
        "class": str,
        "space": str,
        "seen": bool,
        "lat_deg": Optional[float],
        "lon_deg": Optional[float],
        "sigma_m": Optional[float],
        "velocity_north_mps": Optional[float],
        "velocity_east_mps": Optional[float],
        "speed_mps": Optional[float],
        "course_deg": Optional[float],
        "age_s": float,
        "unseen_s": float,
        "first_seen_local_ns": int,
        "last_seen_local_ns": int,
        "frames_seen": int,
        "best_score": float,
        "box_xyxy": Optional[List[float]],
    },
)


def track_records(tracks: TrackerState, t_ns: int) -> List[TrackRecord]:
    """The confirmed tracks at ``t_ns`` (the frame's exposure), oldest first: identity,
    class, where and how sure (1-σ: the larger semi-axis of the filter's position
    covariance, with georeferencing's error common to the last frame that saw it added),
    the velocity, and when and how often each was seen. Worked out for all tracks at
    once from the state's arrays (a hundred tracks a frame at 10 Hz)."""
    rows = np.flatnonzero(tracks.published)
    if not rows.size:
        return []
    x, p = tracks.x[rows], tracks.p[rows]
    ground = np.isfinite(x).all(axis=1)
    lat, lon = tracks.positions_deg(rows)
    a, b, d = p[:, 0, 0], p[:, 0, 1], p[:, 1, 1]
    largest = (a + d) / 2.0 + np.sqrt(((a - d) / 2.0) ** 2 + b**2)
    # The filter's, and georeferencing's error common to the frame (which it leaves out).
    common = np.nan_to_num(tracks.georef_sigma_m[rows], nan=0.0)
    sigma = np.sqrt(np.maximum(largest, 0.0) + common**2)
    speed = np.hypot(x[:, 2], x[:, 3])
    # One at a time with the C library's atan2, a pure function of its inputs: numpy's
    # vectorised arctan2 gave courses that differed in the last bit between two replays
    # of one log, from velocities that were the same to the bit.
    course = [math.degrees(math.atan2(e, n)) % 360.0 for n, e in x[:, 2:4].tolist()]
    classes = tracks.class_index()[rows]
    names = [tracks.vocabulary[c] for c in classes.tolist()]
    boxes = tracks.boxes[rows]
    boxed = np.isfinite(boxes).all(axis=1).tolist()
    first, last = tracks.first_seen_ns[rows].tolist(), tracks.last_seen_ns[rows].tolist()
    on = ground.tolist()
    moving = (ground & (speed > 0.0)).tolist()
    columns = zip(
        tracks.ids[rows].tolist(),
        names,
        tracks.in_image[rows].tolist(),
        lat.tolist(),
        lon.tolist(),
        sigma.tolist(),
        x[:, 2].tolist(),
        x[:, 3].tolist(),
        speed.tolist(),
        course,
        first,
        last,
        tracks.frames_seen[rows].tolist(),
        tracks.best_score[rows].tolist(),
        boxes.tolist(),
    )
    return [
        {
            "track_id": track_id,
            "class": name,
            "space": "image" if image else "ground",
            "seen": seen_ns == t_ns,
            "lat_deg": _finite_or_none(lat_deg),
            "lon_deg": _finite_or_none(lon_deg),
            "sigma_m": sigma_m if on[k] else None,
            "velocity_north_mps": north if on[k] else None,
            "velocity_east_mps": east if on[k] else None,
            "speed_mps": speed_mps if on[k] else None,
            "course_deg": course_deg if moving[k] else None,
            "age_s": (t_ns - first_ns) / 1e9,
            "unseen_s": (t_ns - seen_ns) / 1e9,
            "first_seen_local_ns": first_ns,
            "last_seen_local_ns": seen_ns,
            "frames_seen": frames,
            "best_score": best,
            "box_xyxy": box if boxed[k] else None,
        }
        for k, (
            track_id,
            name,
            image,
            lat_deg,
            lon_deg,
            sigma_m,
            north,
            east,
            speed_mps,
            course_deg,
            first_ns,
            seen_ns,
            frames,
            best,
            box,
        ) in enumerate(columns)
    ]


class TracksMessage(TypedDict):
    """``onboard.tracks/1``: the confirmed tracks after one frame (or, from a source
    without frames, at a status instant: ``frame_index`` and ``expert`` None)."""

    schema: str
    vehicle_id: str
    frame_index: Optional[int]
    t_exposure_local_ns: int
    expert: Optional[str]
    tentative: int
    ended: int
    remembered: int
    tracks: List[TrackRecord]


def tracks_message(
    vehicle_id: str,
    frame_index: Optional[int],
    t_ns: int,
    expert: Optional[str],
    tracks: TrackerState,
) -> TracksMessage:
    """The ``tracks`` message after one frame: every confirmed track (seen in the frame
    or coasting), the tentative ones counted. Without a frame (``frame_index`` and
    ``expert`` None: a source that has none), the tracks held at ``t_ns``."""
    records = track_records(tracks, t_ns)
    return {
        "schema": SCHEMAS["tracks"],
        "vehicle_id": vehicle_id,
        "frame_index": frame_index,
        "t_exposure_local_ns": t_ns,
        "expert": expert,
        "tentative": int((~tracks.is_confirmed).sum()),
        "ended": tracks.ended,
        "remembered": int(tracks.remembered.sum()),
        "tracks": records,
    }


# -- telemetry, and the state each frame used ------------------------------------------------


class TelemetryMessage(TypedDict):
    """``onboard.telemetry/1``: the vehicle state held, the clock's sync, the link."""

    schema: str
    vehicle_id: str
    t_local_ns: int
    vehicle: VehicleRecord
    clock: Optional[ClockRecord]
    link: LinkRecord


def telemetry_message(
    vehicle_id: str,
    t_local_ns: int,
    state: VehicleState,
    clock: Optional[ClockEstimate],
    health: LinkHealth,
) -> TelemetryMessage:
    """The ``telemetry`` message: the vehicle state the service holds at ``t_local_ns``
    (altitude above ground with its source, relative and AMSL altitude, attitude, gimbal,
    position), the autopilot clock's sync and the link's health — decoded, for plots and
    ground stations, beside the raw MAVLink in the log."""
    return {
        "schema": SCHEMAS["telemetry"],
        "vehicle_id": vehicle_id,
        "t_local_ns": t_local_ns,
        "vehicle": vehicle_state_record(state),
        "clock": clock_record(clock),
        "link": link_health_record(health),
    }


class FrameStateMessage(TypedDict):
    """``onboard.frame_state/1`` (the flight log only): the state a frame used."""

    frame_index: int
    vehicle: VehicleRecord


def frame_state_message(frame_index: int, state: VehicleState) -> FrameStateMessage:
    """The vehicle state a frame used, interpolated at its exposure."""
    return {"frame_index": frame_index, "vehicle": vehicle_state_record(state)}


class TelemetryViewRecord(VehicleRecord):
    """What ``onboard telemetry --json`` prints a tick: the state, the clock, the link."""

    clock_offset_ns: Optional[int]
    clock_source: str
    clock_drift_ppm: Optional[float]
    clock_best_rtt_ms: Optional[float]
    link_ok: bool
    link: LinkRecord


def telemetry_view_record(
    state: VehicleState, estimate: Optional[ClockEstimate], health: LinkHealth, now_ns: int
) -> TelemetryViewRecord:
    """The live view's record at ``now_ns``: the state then, the clock's offset, the link."""
    return {
        **vehicle_state_record(state),
        "clock_offset_ns": None if estimate is None else estimate.offset_at(now_ns),
        "clock_source": "none" if estimate is None else estimate.source,
        "clock_drift_ppm": None if estimate is None else estimate.drift * 1e6,
        "clock_best_rtt_ms": None if estimate is None else estimate.best_rtt_ns / 1e6,
        "link_ok": health.ok,
        "link": link_health_record(health),
    }


class TargetSelection(TypedDict):
    """What a ground station puts on ``onboard/<vehicle>/target``: the confirmed track the
    vehicle shall report as its target (:func:`onboard.core.targets.parse_selection` reads
    it there); null gives the choice back to the vehicle's rule."""

    track_id: Optional[int]


def target_selection(track_id: Optional[int]) -> TargetSelection:
    """A ground station's choice of the vehicle's target (None: the rule's)."""
    return {"track_id": track_id}


class PresenceRecord(TypedDict):
    """``onboard gcs --json``'s line when a vehicle's liveliness token comes or goes."""

    schema: str
    vehicle_id: str
    alive: bool


def presence_record(vehicle_id: str, alive: bool) -> PresenceRecord:
    """A vehicle came (``alive``) or went."""
    return {"schema": PRESENCE, "vehicle_id": vehicle_id, "alive": alive}


# -- status ----------------------------------------------------------------------------------


class CameraReport(Protocol):
    """What the status says of the camera (a capture's status,
    :class:`~onboard.ports.CaptureState`, is one)."""

    frames: int
    connected: bool
    finished: bool
    opens: int
    open_failures: int
    read_failures: int
    reopens: int
    last_error: str


@dataclass(frozen=True)
class ServiceSnapshot:
    """Everything the ``status`` message says, as the parts report it at one instant."""

    vehicle_id: str
    #: The message's time and the run's start on the same clock: the service's live, the
    #: log's in a replay (Sources.stamp_ns).
    now_ns: int
    started_ns: int
    stopping: bool
    #: How long the detector has been on its frame (None: between frames).
    busy_s: Optional[float]
    link: LinkHealth
    #: The camera's source (``[capture] source``) and what it reports.
    camera_source: str
    camera: CameraReport
    #: The vehicle state at ``now_ns``.
    state: VehicleState
    window: WindowSummary
    frames_dropped: int
    frames_failed: int
    #: Telemetry values the gates refused, by reason.
    rejected: Mapping[str, int]
    publish_queued: int
    publish_dropped: int
    results_dropped: int
    last_error: str
    events: Sequence[str]
    #: Each sink's own part, under its name (recorder, mavlink_out, cot, systemd, zenoh).
    sinks: Mapping[str, Dict[str, Any]]


class FramesRecord(TypedDict):
    captured: int
    processed: int
    dropped: int
    failed: int
    by_expert: Dict[str, int]
    detections: int


class AltitudeRecord(TypedDict):
    source: Optional[str]
    altitude_agl_m: Optional[float]
    age_ms: Optional[float]
    null_reason: Optional[str]


class RejectedRecord(TypedDict):
    rejected: Dict[str, int]


class CameraRecord(TypedDict):
    source: str
    connected: bool
    finished: bool
    opens: int
    open_failures: int
    read_failures: int
    reopens: int
    last_error: str


class PublishRecord(TypedDict):
    queued: int
    dropped: int


class DetectorRecord(TypedDict):
    busy_s: Optional[float]


class StatusMessage(TypedDict):
    """``onboard.status/1``: the service's health and figures, with each sink's part under
    its name (``recorder``, ``mavlink_out``, ``cot``, ``video_out``, ``systemd``, ``zenoh``:
    those present, a dict each, after these keys)."""

    schema: str
    vehicle_id: str
    t_local_ns: int
    uptime_s: float
    state: str
    health: str
    problems: List[str]
    fps: float
    window_s: float
    latency_ms: Percentiles
    inference_ms: Percentiles
    expert_share: Dict[str, float]
    frames: FramesRecord
    altitude: AltitudeRecord
    telemetry: RejectedRecord
    link: LinkRecord
    camera: CameraRecord
    publish: PublishRecord
    detector: DetectorRecord
    last_error: str
    events: List[str]


def status_message(snapshot: ServiceSnapshot) -> StatusMessage:
    """The ``status`` message: health (:func:`~onboard.core.service_stats.service_health`)
    and its problems, the window's figures, frames, altitude, link, camera, queues."""
    now = snapshot.now_ns
    state = snapshot.state
    health = snapshot.link
    camera = snapshot.camera
    window = snapshot.window
    drops = [
        ("messages to publishers", snapshot.publish_dropped),
        ("detector results", snapshot.results_dropped),
        ("MAVLink messages (reader queue full)", health.queue_drops),
    ]
    verdict, problems = service_health(
        health.state,
        camera.connected,
        camera.finished,
        state.altitude_source,
        drops,
        snapshot.frames_failed,
        snapshot.sinks.get("recorder"),
    )
    agl = state.altitude_agl
    message: StatusMessage = {
        "schema": SCHEMAS["status"],
        "vehicle_id": snapshot.vehicle_id,
        "t_local_ns": now,
        "uptime_s": (now - snapshot.started_ns) / 1e9,
        "state": "stopping" if snapshot.stopping else "running",
        "health": verdict,
        "problems": problems,
        "fps": window["fps"],
        "window_s": window["window_s"],
        "latency_ms": window["latency_ms"],
        "inference_ms": window["inference_ms"],
        "expert_share": window["expert_share"],
        "frames": {
            "captured": camera.frames,
            "processed": sum(window["frames_by_expert"].values()),
            "dropped": snapshot.frames_dropped,
            "failed": snapshot.frames_failed,
            "by_expert": window["frames_by_expert"],
            "detections": window["detections"],
        },
        "altitude": {
            "source": None if agl is None else agl.source,
            "altitude_agl_m": None if agl is None else agl.value,
            "age_ms": None if agl is None else agl.age_ns / 1e6,
            "null_reason": state.altitude_null_reason,
        },
        "telemetry": {"rejected": dict(snapshot.rejected)},
        "link": link_health_record(health),
        "camera": {
            "source": snapshot.camera_source,
            "connected": camera.connected,
            "finished": camera.finished,
            "opens": camera.opens,
            "open_failures": camera.open_failures,
            "read_failures": camera.read_failures,
            "reopens": camera.reopens,
            "last_error": camera.last_error,
        },
        "publish": {"queued": snapshot.publish_queued, "dropped": snapshot.publish_dropped},
        "detector": {"busy_s": snapshot.busy_s},
        "last_error": snapshot.last_error,
        "events": list(snapshot.events),
    }
    # The sinks' parts are theirs (each sink's status()): keys the TypedDict leaves open.
    return cast(StatusMessage, {**message, **snapshot.sinks})


# -- info, and the flight log's metadata -------------------------------------------------


class ModelRecord(TypedDict):
    """One expert's model as the ``info`` message names it."""

    name: str
    path: str
    layout: str
    classes: List[str]
    providers: List[str]
    fixed_input_wh: Optional[List[int]]


def model_record(spec: ModelSpec, providers: Sequence[str]) -> ModelRecord:
    """A model's name, file, layout, classes, the providers that run it, its fixed input."""
    fixed = spec.fixed_input_wh
    return {
        "name": spec.name,
        "path": spec.path,
        "layout": spec.layout,
        "classes": list(spec.classes),
        "providers": list(providers),
        "fixed_input_wh": None if fixed is None else list(fixed),
    }


class InfoMessage(TypedDict):
    """``onboard.info/1``: versions, models, the configuration that matters, the sources."""

    schema: str
    vehicle_id: str
    versions: Dict[str, str]
    models: Dict[str, ModelRecord]
    config: Dict[str, Any]


def info_message(
    zenoh: ZenohConfig,
    versions: Mapping[str, str],
    models: Mapping[str, ModelRecord],
    camera: CameraConfig,
    capture_source: str,
    telemetry: TelemetryConfig,
    experts: ExpertsConfig,
    sources: Mapping[str, str],
) -> InfoMessage:
    """The ``info`` message: versions, models, the configuration that matters (the camera,
    the autopilot link, the experts' choice, Zenoh), the sources."""
    return {
        "schema": SCHEMAS["info"],
        "vehicle_id": zenoh.vehicle_id,
        "versions": dict(versions),
        "models": dict(models),
        "config": {
            "camera": {
                "image_wh": [camera.image_width_px, camera.image_height_px],
                "sensor_mm": [camera.sensor_width_mm, camera.sensor_height_mm],
                "focal_length_mm": camera.focal_length_mm,
                "mount": camera.mount,
            },
            "capture_source": capture_source,
            "telemetry": {
                "backend": telemetry.backend,
                "connection": telemetry.connection,
                "altitude_priority": list(telemetry.altitude_priority),
            },
            "experts": {
                "bev_max_off_nadir_deg": experts.bev_max_off_nadir_deg,
                "hysteresis_deg": experts.hysteresis_deg,
            },
            "zenoh": {
                "mode": zenoh.mode,
                "listen": list(zenoh.listen),
                "connect": list(zenoh.connect),
                "tls": bool(zenoh.tls_root_ca),
            },
            "sources": dict(sources),
        },
    }


def flight_metadata(
    config: Mapping[str, Mapping[str, Any]],
    versions: Mapping[str, str],
    models: Mapping[str, ModelRecord],
    sha256: Mapping[str, str],
    sources: Mapping[str, str],
) -> Dict[str, str]:
    """The flight log's ``onboard`` metadata record, each value JSON: versions, the whole
    configuration (``config``: its sections as dicts, key by key; its secrets written as
    ``***``), the models (name, file, SHA-256, providers), the camera, the sources."""
    as_dict = {name: dict(section) for name, section in config.items()}
    # Secrets never reach a log: a flight log is shared far more widely than the vehicle.
    as_dict["zenoh"]["password"] = "***" if as_dict["zenoh"]["password"] else ""
    as_dict["telemetry"]["signing_key"] = "***" if as_dict["telemetry"]["signing_key"] else ""
    described = {
        name: {
            "name": record["name"],
            "path": record["path"],
            "sha256": sha256[name],
            "providers": record["providers"],
        }
        for name, record in models.items()
    }
    return {
        "versions": json.dumps(dict(versions)),
        "config": json.dumps(as_dict),
        "models": json.dumps(described),
        "camera": json.dumps(as_dict["camera"]),
        "sources": json.dumps(dict(sources)),
    }


def image_message(
    vehicle_id: str,
    frame_index: int,
    t_exposure_local_ns: int,
    data: bytes,
    scale: float,
    size_wh: Tuple[int, int],
) -> Dict[str, Any]:
    """``onboard.image/1``: a processed frame's JPEG (base64), its number and exposure (the
    detections message of the same frame has the same), the shrink from its native
    pixels (``scale``: a box's native pixels times it are the image's) and the JPEG's size."""
    return {
        "schema": IMAGE,
        "vehicle_id": vehicle_id,
        "frame_index": int(frame_index),
        "t_exposure_local_ns": int(t_exposure_local_ns),
        "format": "jpeg",
        "scale": float(scale),
        "width_px": int(size_wh[0]),
        "height_px": int(size_wh[1]),
        "data": base64.b64encode(data).decode("ascii"),
    }
