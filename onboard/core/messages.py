"""Records: the plain-JSON forms of the values that leave the process.

One encoder per value, shared by every output that carries it (the command
line's ``--json`` now; Zenoh and MCAP messages later), so that a field has one
name and one unit everywhere.
"""

from __future__ import annotations

import json
import math
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from onboard.core.clock import ClockEstimate
from onboard.core.geometry import quat_to_euler_deg
from onboard.core.link_health import LinkHealth
from onboard.core.tracker import TrackerState
from onboard.types import Quaternion, ResizePlan, VehicleState


def resize_plan_record(plan: ResizePlan) -> Dict[str, Any]:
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


def _ms(age_ns: Optional[int]) -> Optional[float]:
    return None if age_ns is None else age_ns / 1e6


def _euler(q: Optional[Quaternion]) -> Dict[str, Optional[float]]:
    if q is None:
        return {"roll_deg": None, "pitch_deg": None, "yaw_deg": None}
    roll, pitch, yaw = quat_to_euler_deg(q)
    return {"roll_deg": roll, "pitch_deg": pitch, "yaw_deg": yaw}


def vehicle_state_record(state: VehicleState) -> Dict[str, Any]:
    """A vehicle state as a JSON-ready dict; angles in degrees, ages in milliseconds."""
    agl = state.altitude_agl
    gimbal = _euler(state.gimbal)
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
        **_euler(state.attitude),
        "attitude_age_ms": _ms(state.attitude_age_ns),
        "gimbal_frame": state.gimbal_frame,
        "gimbal_roll_deg": gimbal["roll_deg"],
        "gimbal_pitch_deg": gimbal["pitch_deg"],
        "gimbal_yaw_deg": gimbal["yaw_deg"],
        "gimbal_age_ms": _ms(state.gimbal_age_ns),
        "off_nadir_deg": state.off_nadir_deg,
        "stale": list(state.stale),
    }


def link_health_record(health: LinkHealth) -> Dict[str, Any]:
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
    }


def clock_record(estimate: Optional[ClockEstimate]) -> Optional[Dict[str, Any]]:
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


# -- the service's messages ---------------------------------------------------------


def encoded(message: Dict[str, Any]) -> bytes:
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


#: Schema names and versions of the messages on Zenoh (and in the flight log);
#: their JSON Schema files are ``onboard/schemas/<topic>.schema.json``.
SCHEMAS = {
    "detections": "onboard.detections/1",
    "status": "onboard.status/1",
    "info": "onboard.info/1",
    "tracks": "onboard.tracks/1",
    "telemetry": "onboard.telemetry/1",
}


def _finite_or_none(value: float) -> Optional[float]:
    return None if value != value else float(value)  # NaN → null: JSON has no NaN


def box_records(
    boxes_xyxy: Sequence[Sequence[float]],
    scores: Sequence[float],
    class_names: Sequence[str],
    model_classes: Sequence[str],
    lat_deg: Sequence[float],
    lon_deg: Sequence[float],
    sigma_m: Sequence[float],
    track_ids: Optional[Sequence[Optional[int]]] = None,
) -> List[Dict[str, Any]]:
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


def track_records(tracks: TrackerState, t_ns: int) -> List[Dict[str, Any]]:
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


def tracks_message(
    vehicle_id: str, frame_index: int, t_ns: int, expert: str, tracks: TrackerState
) -> Dict[str, Any]:
    """The ``tracks`` message after one frame: every confirmed track (seen in the frame
    or coasting), the tentative ones counted."""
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


def detection_message(
    vehicle_id: str,
    frame: Dict[str, Any],
    state: VehicleState,
    expert: Dict[str, Any],
    plan: Optional[ResizePlan],
    latency_ms: Dict[str, float],
    georeference: str,
    boxes: List[Dict[str, Any]],
) -> Dict[str, Any]:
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


def telemetry_message(
    vehicle_id: str,
    t_local_ns: int,
    state: VehicleState,
    clock: Optional[ClockEstimate],
    health: LinkHealth,
) -> Dict[str, Any]:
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
