"""What the service tells the autopilot and the ground station over MAVLink about its tracks.

Two things, both decided here from the ``tracks`` messages (their JSON records,
so that a replayed log decides the same) and sent by the link:

- **Announcements**: a STATUSTEXT when a confirmed track of a watched class
  first appears — "onboard: person #12 at 48.53412, 9.05871" — at most one per
  ``announce_interval_s`` (a ground station shows every STATUSTEXT, and a crowd
  must not bury the operator's other messages). Those waiting go in order,
  at most ``ANNOUNCE_BACKLOG``; a track that ends before its turn, or one past
  the backlog, is counted as suppressed, never sent late.
- **The target**: the track a ground station selected (a JSON put on
  ``onboard/<vehicle>/target``, :func:`parse_selection`) while it lives, else
  one chosen by the configured rule (the newest confirmed track of the target
  classes, or the one with the best score), as
  CAMERA_TRACKING_GEO_STATUS (where it is on the ground, its velocity and
  accuracy) and, when it was seen in the frame, CAMERA_TRACKING_IMAGE_STATUS
  (its box, normalised to the frame), at ``target_hz``; when the target
  ends, one last message of each with the status IDLE.

Each message is a :class:`MavlinkOut`: the MAVLink message's name and its
field values, ready for pymavlink's ``<name>_encode``. Pure: time is an
argument; the state is a value.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from onboard.core.georef import meters_per_degree
from onboard.sections import TargetsConfig

#: At most this many announcements wait for their turn.
ANNOUNCE_BACKLOG = 20
#: MAVLink's STATUSTEXT carries 50 bytes of text.
STATUSTEXT_BYTES = 50
#: MAV_SEVERITY by name.
SEVERITY = {"warning": 4, "notice": 5, "info": 6}
#: CAMERA_TRACKING_STATUS_FLAGS, CAMERA_TRACKING_MODE, CAMERA_TRACKING_TARGET_DATA.
TRACKING_IDLE, TRACKING_ACTIVE = 0, 1
MODE_RECTANGLE = 2
TARGET_DATA_IN_STATUS = 4
NAN = float("nan")


@dataclass(frozen=True)
class MavlinkOut:
    """One MAVLink message to send: its name (``statustext``) and field values."""

    name: str
    fields: Tuple[Tuple[str, Any], ...]

    def as_kwargs(self) -> Dict[str, Any]:
        return dict(self.fields)


@dataclass(frozen=True)
class FrameContext:
    """What a ``detections`` message says of the frame the tracks come from: its size and
    the camera's position (for the target's distance and the ground's altitude)."""

    frame_index: int
    width_px: int
    height_px: int
    lat_deg: Optional[float] = None
    lon_deg: Optional[float] = None
    altitude_amsl_m: Optional[float] = None
    altitude_agl_m: Optional[float] = None

    @classmethod
    def of(cls, detections: Mapping[str, Any]) -> FrameContext:
        frame, vehicle = detections["frame"], detections["vehicle"]
        return cls(
            int(frame["index"]),
            int(frame["width_px"]),
            int(frame["height_px"]),
            vehicle.get("lat_deg"),
            vehicle.get("lon_deg"),
            vehicle.get("altitude_amsl_m"),
            vehicle.get("altitude_agl_m"),
        )


@dataclass(frozen=True)
class TargetsState:
    """Which tracks were announced, which wait, the target, and when each was last sent."""

    announced: Tuple[int, ...] = ()  # live tracks announced or waiting, the newest last
    pending: Tuple[int, ...] = ()
    last_text_ns: Optional[int] = None
    target_id: Optional[int] = None
    last_target_ns: Optional[int] = None
    texts_sent: int = 0
    suppressed: int = 0
    target_messages: int = 0
    #: The track a ground station selected (None: the rule chooses).
    selected: Optional[int] = None
    #: The tracking messages' period a ground station asked for (None: ``target_hz``),
    #: and those it turned off ("geo", "image"): MAV_CMD_SET_MESSAGE_INTERVAL to the
    #: camera (onboard.core.camera_protocol).
    period_ns: Optional[int] = None
    off: Tuple[str, ...] = ()


def parse_selection(payload: bytes) -> Tuple[Optional[int], Optional[str]]:
    """A ground station's target selection: ``{"track_id": 12}`` selects a track,
    ``{"track_id": null}`` gives the choice back to the rule. Returns (track id, None),
    or (None, why it is refused): whatever arrives is checked, never trusted."""
    if len(payload) > 1024:
        return None, f"{len(payload)} bytes (at most 1024)"
    try:
        message = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return None, "not JSON"
    if not isinstance(message, dict) or "track_id" not in message:
        return None, 'not an object with "track_id"'
    track_id = message["track_id"]
    if track_id is None:
        return None, None
    if isinstance(track_id, bool) or not isinstance(track_id, int) or track_id < 1:
        return None, f"track_id must be a positive integer or null, got {track_id!r}"
    return track_id, None


def select(state: TargetsState, track_id: Optional[int]) -> TargetsState:
    """The state with a ground station's selection (None: back to the rule)."""
    return replace(state, selected=track_id)


def set_interval(state: TargetsState, which: str, interval_us: float) -> TargetsState:
    """The state after a ground station set a tracking message's interval: -1 turns
    ``which`` ("geo" or "image") off, 0 gives it the configured rate again, a positive
    interval (checked by the caller) is the period of both messages, which go together."""
    off = tuple(sorted(set(state.off) - {which}))
    if interval_us < 0:
        return replace(state, off=tuple(sorted({*state.off, which})))
    period_ns = None if interval_us == 0 else round(interval_us * 1e3)
    return replace(state, off=off, period_ns=period_ns)


def announcement(record: Mapping[str, Any]) -> str:
    """The STATUSTEXT of a new track, within MAVLink's 50 bytes."""
    name = f"onboard: {record['class']} #{record['track_id']}"
    lat, lon = record["lat_deg"], record["lon_deg"]
    text = f"{name} at {lat:.5f}, {lon:.5f}" if lat is not None and lon is not None else name
    return text.encode("utf-8")[:STATUSTEXT_BYTES].decode("utf-8", "ignore")


def choose_target(records: Sequence[Mapping[str, Any]], config: TargetsConfig) -> Optional[int]:
    """The target by the configured rule among the confirmed tracks, or None."""
    if config.target == "none":
        return None
    candidates = [r for r in records if r["class"] in config.target_classes]
    if not candidates:
        return None
    if config.target == "best":
        chosen = max(candidates, key=lambda r: (r["best_score"], -r["track_id"]))
    else:  # newest
        chosen = max(candidates, key=lambda r: (r["first_seen_local_ns"], r["track_id"]))
    return int(chosen["track_id"])


def _geo_status(
    record: Optional[Mapping[str, Any]], context: Optional[FrameContext], camera_device_id: int
) -> MavlinkOut:
    if record is None or record["lat_deg"] is None or record["lon_deg"] is None:
        fields: Dict[str, Any] = {
            "tracking_status": TRACKING_IDLE if record is None else TRACKING_ACTIVE,
            "lat": 0,
            "lon": 0,
            "alt": NAN,
            "h_acc": NAN,
            "v_acc": NAN,
            "vel_n": NAN,
            "vel_e": NAN,
            "vel_d": NAN,
            "vel_acc": NAN,
            "dist": NAN,
            "hdg": NAN,
            "hdg_acc": NAN,
        }
    else:
        lat, lon = float(record["lat_deg"]), float(record["lon_deg"])
        ground_amsl = NAN
        distance = NAN
        if context is not None and context.altitude_agl_m is not None:
            if context.altitude_amsl_m is not None:
                ground_amsl = context.altitude_amsl_m - context.altitude_agl_m
            if context.lat_deg is not None and context.lon_deg is not None:
                per_north, per_east = meters_per_degree(lat)
                horizontal = math.hypot(
                    (lat - context.lat_deg) * per_north, (lon - context.lon_deg) * per_east
                )
                distance = math.hypot(horizontal, context.altitude_agl_m)
        course = record["course_deg"]
        fields = {
            "tracking_status": TRACKING_ACTIVE,
            "lat": round(lat * 1e7),
            "lon": round(lon * 1e7),
            "alt": ground_amsl,
            "h_acc": NAN if record["sigma_m"] is None else float(record["sigma_m"]),
            "v_acc": NAN,
            "vel_n": _or_nan(record["velocity_north_mps"]),
            "vel_e": _or_nan(record["velocity_east_mps"]),
            "vel_d": NAN,
            "vel_acc": NAN,
            "dist": distance,
            "hdg": NAN if course is None else math.radians(float(course)),
            "hdg_acc": NAN,
        }
    fields["camera_device_id"] = camera_device_id
    return MavlinkOut("camera_tracking_geo_status", tuple(fields.items()))


def _image_status(
    record: Optional[Mapping[str, Any]], context: FrameContext, camera_device_id: int
) -> MavlinkOut:
    box = None if record is None else record["box_xyxy"]
    if box is None:
        values = (NAN,) * 7
        status = TRACKING_IDLE
    else:
        w, h = float(context.width_px), float(context.height_px)
        # Normalised to the frame, 0..1 as the message defines (a box may overhang it).
        x0, x1 = (min(max(float(v) / w, 0.0), 1.0) for v in (box[0], box[2]))
        y0, y1 = (min(max(float(v) / h, 0.0), 1.0) for v in (box[1], box[3]))
        values = ((x0 + x1) / 2, (y0 + y1) / 2, NAN, x0, y0, x1, y1)
        status = TRACKING_ACTIVE
    names = ("point_x", "point_y", "radius", "rec_top_x", "rec_top_y", "rec_bottom_x")
    fields = (
        ("tracking_status", status),
        ("tracking_mode", MODE_RECTANGLE),
        ("target_data", TARGET_DATA_IN_STATUS),
        *zip((*names, "rec_bottom_y"), values),
        ("camera_device_id", camera_device_id),
    )
    return MavlinkOut("camera_tracking_image_status", tuple(fields))


def _or_nan(value: Optional[float]) -> float:
    return NAN if value is None else float(value)


def on_tracks(
    state: TargetsState,
    message: Mapping[str, Any],
    context: Optional[FrameContext],
    config: TargetsConfig,
) -> Tuple[TargetsState, List[MavlinkOut]]:
    """The MAVLink messages one ``tracks`` message calls for, and the state after it.

    ``context`` is the same frame's (from its ``detections`` message): without it no
    image status is sent, and the geo status has no altitude or distance."""
    t_ns = int(message["t_exposure_local_ns"])
    records = {int(r["track_id"]): r for r in message["tracks"]}
    out: List[MavlinkOut] = []

    # Announcements: the new watched tracks join the queue; one is sent when due.
    seen = set(state.announced) | set(state.pending)
    fresh = [
        i for i, r in sorted(records.items()) if i not in seen and r["class"] in config.announce
    ]
    pending = [i for i in state.pending if i in records]
    suppressed = state.suppressed + len(state.pending) - len(pending)
    pending += fresh
    if len(pending) > ANNOUNCE_BACKLOG:
        suppressed += len(pending) - ANNOUNCE_BACKLOG
        pending = pending[:ANNOUNCE_BACKLOG]
    # A confirmed track missing from the message has ended (identities are never reused).
    announced = [*(i for i in state.announced if i in records), *fresh]
    last_text_ns, texts_sent = state.last_text_ns, state.texts_sent
    interval_ns = round(config.announce_interval_s * 1e9)
    if pending and (last_text_ns is None or t_ns - last_text_ns >= interval_ns):
        text = announcement(records[pending.pop(0)])
        severity = SEVERITY[config.announce_severity]
        out.append(MavlinkOut("statustext", (("severity", severity), ("text", text.encode()))))
        last_text_ns, texts_sent = t_ns, texts_sent + 1

    # The target: the selected track while it lives (then the rule again), else chosen
    # anew each frame by the rule; sent at target_hz, and once more when it ends.
    selected = state.selected if state.selected in records else None
    target = selected if selected is not None else choose_target(list(records.values()), config)
    last_target_ns, target_messages = state.last_target_ns, state.target_messages
    device = config.camera_device_id
    geo, image = "geo" not in state.off, "image" not in state.off
    if state.target_id is not None and target != state.target_id and target is None:
        if geo:
            out.append(_geo_status(None, context, device))
        if context is not None and image:
            out.append(_image_status(None, context, device))
        target_messages += 1
        last_target_ns = None
    period_ns = state.period_ns or round(1e9 / config.target_hz)
    due = last_target_ns is None or t_ns - last_target_ns >= period_ns
    if target is not None and (due or target != state.target_id):
        record = records[target]
        if geo:
            out.append(_geo_status(record, context, device))
        if image and context is not None and record["seen"] and record["box_xyxy"] is not None:
            out.append(_image_status(record, context, device))
        last_target_ns, target_messages = t_ns, target_messages + 1
    after = replace(
        state,
        announced=tuple(announced),
        pending=tuple(pending),
        last_text_ns=last_text_ns,
        target_id=target,
        last_target_ns=last_target_ns,
        texts_sent=texts_sent,
        suppressed=suppressed,
        target_messages=target_messages,
        selected=selected,
    )
    return after, out
