"""Cursor-on-Target: the confirmed tracks as CoT events, the XML that ATAK, WinTAK and
iTAK consume.

One ``<event>`` per track (MITRE CoT 2.0): ``uid`` stable per vehicle and
track, ``type`` from the class (an unknown-affiliation ground vehicle or
person: the service says what it saw, not whose it is), ``time``/``start``
the frame's time in UTC and ``stale`` ``stale_s`` later (a TAK client greys
out, then drops, a track that stops coming), ``how="m-p"`` (machine,
predicted). The point's ``ce`` is the 90 % circular error in metres, from the
track's 1-σ (the tracks message's ``sigma_m``: 2.146 σ holds 90 % of a circular
Gaussian); the height above the ellipsoid is unknown, so ``hae`` and
``le`` are CoT's 9999999.0. ``<track>`` gives course and speed,
``<contact callsign>`` the label a map shows, ``<remarks>`` the rest.

Pure: the UTC time is an argument; :func:`due` decides which tracks are sent
now (each at most ``rate_hz``).
"""

from __future__ import annotations

import datetime
from typing import Any, Dict, List, Optional, Sequence, Tuple
from xml.sax.saxutils import quoteattr

#: CoT's "unknown" for hae, ce and le.
UNKNOWN = 9999999.0
#: The radius of a circular Gaussian's 90 % circle, in σ: √(−2 ln 0.1).
CE90_PER_SIGMA = 2.1460
#: CoT types by the service's class (MIL-STD-2525 via CoT: a-u = atom, unknown).
TYPES = {
    "car": "a-u-G-E-V-C",  # ground, equipment, vehicle, civilian
    "van": "a-u-G-E-V-C",
    "truck": "a-u-G-E-V-C",
    "person": "a-u-G",  # ground; whose, and armed or not, a detector cannot tell
}
DEFAULT_TYPE = "a-u-G"


def cot_time(utc_ns: int) -> str:
    """CoT's time: ISO 8601 in UTC with milliseconds and a Z."""
    moment = datetime.datetime.fromtimestamp(utc_ns / 1e9, tz=datetime.timezone.utc)
    return moment.strftime("%Y-%m-%dT%H:%M:%S.") + f"{moment.microsecond // 1000:03d}Z"


def uid(vehicle_id: str, track_id: int) -> str:
    return f"onboard-{vehicle_id}-track-{track_id}"


def event(record: Dict[str, Any], vehicle_id: str, utc_ns: int, stale_s: float) -> bytes:
    """One track's CoT event (UTF-8 XML); the record needs a ground position."""
    sigma = record["sigma_m"]
    ce = UNKNOWN if sigma is None else round(CE90_PER_SIGMA * float(sigma), 2)
    name = f"{record['class']} #{record['track_id']}"
    course = record["course_deg"]
    speed = record["speed_mps"]
    remarks = (
        f"onboard {vehicle_id}: {record['class']}, best score {record['best_score']:.2f}, "
        f"seen in {record['frames_seen']} frames, {record['space']}"
    )
    when = cot_time(utc_ns)
    stale = cot_time(utc_ns + round(stale_s * 1e9))
    kind = TYPES.get(record["class"], DEFAULT_TYPE)
    return (
        '<?xml version="1.0" encoding="UTF-8" standalone="yes"?>'
        f'<event version="2.0" uid={quoteattr(uid(vehicle_id, record["track_id"]))} '
        f'type={quoteattr(kind)} time="{when}" start="{when}" stale="{stale}" how="m-p">'
        f'<point lat="{float(record["lat_deg"]):.7f}" lon="{float(record["lon_deg"]):.7f}" '
        f'hae="{UNKNOWN}" ce="{ce}" le="{UNKNOWN}"/>'
        f"<detail><contact callsign={quoteattr(name)}/>"
        f'<track course="{0.0 if course is None else float(course):.1f}" '
        f'speed="{0.0 if speed is None else float(speed):.2f}"/>'
        f"<remarks>{_text(remarks)}</remarks></detail></event>"
    ).encode()


def _text(value: str) -> str:
    return value.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def due(
    records: Sequence[Dict[str, Any]],
    last_sent: Dict[int, int],
    t_ns: int,
    rate_hz: float,
) -> Tuple[List[Dict[str, Any]], Dict[int, int]]:
    """The tracks to send at ``t_ns`` (with a ground position, not sent within
    1/``rate_hz``) and the send times after it (ended tracks forgotten)."""
    period_ns = round(1e9 / rate_hz)
    live = {int(r["track_id"]) for r in records}
    kept = {i: t for i, t in last_sent.items() if i in live}
    send: List[Dict[str, Any]] = []
    for record in records:
        track_id = int(record["track_id"])
        if record["lat_deg"] is None or record["lon_deg"] is None:
            continue
        last: Optional[int] = kept.get(track_id)
        if last is None or t_ns - last >= period_ns:
            send.append(record)
            kept[track_id] = t_ns
    return send, kept
