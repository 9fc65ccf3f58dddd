"""One table: MAVLink message type → the observations it carries.

Each handler reads a decoded message (any object with the MAVLink field
names as attributes: a pymavlink message, or MAVSDK's JSON fields wrapped
the same way) and returns observations in SI units with the message's own
autopilot time when it has one. No I/O, no pymavlink import: the table is
pure and tested with plain objects.

What each autopilot sends (the field has learnt it):
- ``GLOBAL_POSITION_INT.relative_alt`` is above *home*, not above the ground;
- ``ALTITUDE`` is PX4's (ArduPilot never sends it); its ``altitude_terrain``
  and ``bottom_clearance`` are NaN without terrain data;
- ``DISTANCE_SENSOR`` counts only with orientation PITCH_270 (down), and only
  between its ``min_distance`` and ``max_distance``;
- ArduPilot's own ``RANGEFINDER`` (173: ``distance`` in metres, ``voltage``)
  is its first rangefinder, which ArduPilot mounts looking down; it has no time,
  no orientation and no range (on the ground it reads the sensor's height, about
  0.12 m), so it stands in only where no ``DISTANCE_SENSOR`` is heard;
- on the ground: ``EXTENDED_SYS_STATE.landed_state`` (PX4, ArduCopter; ON_GROUND
  against IN_AIR, TAKEOFF, LANDING), a HEARTBEAT without MAV_MODE_FLAG_SAFETY_ARMED,
  and ArduPilot's "Land complete" STATUSTEXT (ArduPlane sends no EXTENDED_SYS_STATE),
  which holds until a HEARTBEAT says armed;
- ``GIMBAL_DEVICE_ATTITUDE_STATUS`` (gimbal protocol v2) has horizon-relative
  roll and pitch; its flags say whether yaw is the vehicle's or north's;
  older ArduPilot sends ``MOUNT_ORIENTATION`` (degrees) or ``MOUNT_STATUS``
  (centidegrees: a = pitch, b = roll, c = yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Tuple

from onboard.core.geometry import quat_from_euler_deg, quat_normalize

MAV_SENSOR_ROTATION_PITCH_270 = 25
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME = 64
GIMBAL_DEVICE_FLAGS_YAW_LOCK = 16
#: MAV_MODE_FLAG_SAFETY_ARMED.
SAFETY_ARMED = 128

#: Channels an observation can feed.
CHANNELS = (
    "attitude",  # quaternion body → NED
    "position",  # (lat_deg, lon_deg)
    "altitude_amsl",  # (m,) fused AMSL
    "altitude_relative",  # (m,) above home
    "altitude_gps",  # (m,) GPS MSL
    "rangefinder",  # (distance_m, min_m, max_m)
    "rangefinder_ardupilot",  # (distance_m, 0, UNKNOWN_MAX_M): RANGEFINDER (173)
    "landed",  # (1 on the ground, 0 in the air,): EXTENDED_SYS_STATE.landed_state
    "land_complete",  # (1,): ArduPilot's "Land complete" text
    "armed",  # (1 armed, 0 disarmed,): HEARTBEAT base_mode
    "terrain",  # (height above terrain m,)
    "ground_amsl",  # (terrain height AMSL m,) under the vehicle
    "pressure",  # (hPa,)
    "home",  # (lat_deg, lon_deg, altitude_amsl_m)
    "gimbal",  # quaternion, with its frame
)


@dataclass(frozen=True)
class Observation:
    """One value a message carried."""

    channel: str
    value: Tuple[float, ...]
    #: The message's own autopilot time (ns since boot), or None if it has none.
    remote_ns: Optional[int] = None
    #: Gimbal observations: "yaw_vehicle" or "yaw_earth".
    frame: Optional[str] = None
    #: Where on the ground the value is of (lat_deg, lon_deg), for a value of a place
    #: (TERRAIN_REPORT answers a ground station's TERRAIN_CHECK of any place too).
    where: Optional[Tuple[float, float]] = None
    #: Why the message's fields cannot be a value of this channel (then ``value`` is
    #: empty): the plausibility gates count it as a rejection.
    problem: Optional[str] = None


Handler = Callable[[Any], List[Observation]]


def _boot_ns(msg: Any) -> Optional[int]:
    ms = getattr(msg, "time_boot_ms", None)
    return int(ms) * 1_000_000 if ms else None


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


#: Euler angles beyond this (rad) are no attitude: MAVLink's range is ±π, and a
#: quaternion made of 1e30 rad would be a unit one, any one.
EULER_LIMIT_RAD = 2.0 * math.pi


def _attitude(msg: Any) -> List[Observation]:
    roll, pitch, yaw = float(msg.roll), float(msg.pitch), float(msg.yaw)
    if not _finite(roll, pitch, yaw):
        return [Observation("attitude", (), _boot_ns(msg), problem="not finite")]
    if max(abs(roll), abs(pitch), abs(yaw)) > EULER_LIMIT_RAD:
        return [Observation("attitude", (), _boot_ns(msg), problem="angles beyond ±2π")]
    q = quat_from_euler_deg(math.degrees(roll), math.degrees(pitch), math.degrees(yaw))
    return [Observation("attitude", q, _boot_ns(msg))]


def _attitude_quaternion(msg: Any) -> List[Observation]:
    # Unnormalised: the plausibility gate tells a unit quaternion from garbage.
    q = (float(msg.q1), float(msg.q2), float(msg.q3), float(msg.q4))
    return [Observation("attitude", q, _boot_ns(msg))]


def _global_position_int(msg: Any) -> List[Observation]:
    t = _boot_ns(msg)
    return [
        Observation("position", (msg.lat / 1e7, msg.lon / 1e7), t),
        Observation("altitude_amsl", (msg.alt / 1000.0,), t),
        Observation("altitude_relative", (msg.relative_alt / 1000.0,), t),
    ]


def _gps_raw_int(msg: Any) -> List[Observation]:
    # fix_type 3 and up is a 3D fix; below it the altitude means nothing.
    if int(msg.fix_type) < 3:
        return []
    # time_usec may be UNIX or boot time depending on the autopilot: not used.
    return [Observation("altitude_gps", (msg.alt / 1000.0,))]


def _scaled_pressure(msg: Any) -> List[Observation]:
    pressure_hpa = float(msg.press_abs)
    if not (_finite(pressure_hpa) and pressure_hpa > 0.0):
        return []
    return [Observation("pressure", (pressure_hpa,), _boot_ns(msg))]


def _distance_sensor(msg: Any) -> List[Observation]:
    if int(msg.orientation) != MAV_SENSOR_ROTATION_PITCH_270:
        return []
    return [
        Observation(
            "rangefinder",
            (msg.current_distance / 100.0, msg.min_distance / 100.0, msg.max_distance / 100.0),
            _boot_ns(msg),
        )
    ]


#: RANGEFINDER says no maximum: one beyond any rangefinder, so that [telemetry]
#: rangefinder_max_m and the envelope decide.
UNKNOWN_MAX_M = 10_000.0


def _rangefinder(msg: Any) -> List[Observation]:
    return [Observation("rangefinder_ardupilot", (float(msg.distance), 0.0, UNKNOWN_MAX_M))]


#: MAV_LANDED_STATE: 1 on the ground; 2 in the air, 3 taking off, 4 landing (0: undefined).
ON_GROUND = 1
IN_AIR_STATES = (2, 3, 4)
#: ArduPilot's text when a landing has ended (it sends no EXTENDED_SYS_STATE on planes).
LAND_COMPLETE = "Land complete"


def _extended_sys_state(msg: Any) -> List[Observation]:
    state = int(msg.landed_state)
    if state == ON_GROUND:
        return [Observation("landed", (1.0,))]
    if state in IN_AIR_STATES:
        return [Observation("landed", (0.0,))]
    return []  # undefined: the autopilot does not know


def _statustext(msg: Any) -> List[Observation]:
    text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii", "replace")
    return [Observation("land_complete", (1.0,))] if text.startswith(LAND_COMPLETE) else []


def _heartbeat(msg: Any) -> List[Observation]:
    armed = bool(int(msg.base_mode) & SAFETY_ARMED)
    return [Observation("armed", (1.0 if armed else 0.0,))]


def _terrain_report(msg: Any) -> List[Observation]:
    # pending > 0: tiles still loading; current_height is then unreliable.
    height = float(msg.current_height)
    ground = float(msg.terrain_height)
    if int(msg.pending) or not _finite(height, ground):
        return []
    # TERRAIN_REPORT has no time of its own; the ground's height changes slowly, so
    # the telemetry composes it with the timestamped relative altitude. Where the
    # report was taken goes with the ground's height (the ground at home).
    where = (float(msg.lat) / 1e7, float(msg.lon) / 1e7)
    return [
        Observation("terrain", (height,), where=where),
        Observation("ground_amsl", (ground, *where), where=where),
    ]


def _altitude(msg: Any) -> List[Observation]:
    usec = int(msg.time_usec)
    t = usec * 1000 if usec else None
    found = []
    if _finite(float(msg.altitude_amsl)):
        found.append(Observation("altitude_amsl", (float(msg.altitude_amsl),), t))
    # Above home, as GLOBAL_POSITION_INT.relative_alt (PX4 sends both; a DJI import whose
    # subtitles have no sea-level altitude, only this).
    if _finite(float(msg.altitude_relative)):
        found.append(Observation("altitude_relative", (float(msg.altitude_relative),), t))
    # bottom_clearance is the distance to the ground below; altitude_terrain
    # the same from the terrain database. NaN or negative: not known.
    for field in ("bottom_clearance", "altitude_terrain"):
        value = float(getattr(msg, field))
        if _finite(value) and value >= 0.0:
            found.append(Observation("terrain", (value,), t))
            break
    return found


def _home_position(msg: Any) -> List[Observation]:
    return [Observation("home", (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0))]


def _gimbal_device_attitude_status(msg: Any) -> List[Observation]:
    q = tuple(float(c) for c in msg.q)
    if len(q) != 4 or not _finite(*q) or sum(c * c for c in q) < 0.5:
        return []
    flags = int(msg.flags)
    earth = bool(flags & GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME) or (
        not flags & GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        and bool(flags & GIMBAL_DEVICE_FLAGS_YAW_LOCK)
    )
    return [
        Observation(
            "gimbal",
            quat_normalize((q[0], q[1], q[2], q[3])),
            _boot_ns(msg),
            "yaw_earth" if earth else "yaw_vehicle",
        )
    ]


def _mount_orientation(msg: Any) -> List[Observation]:
    q = quat_from_euler_deg(float(msg.roll), float(msg.pitch), float(msg.yaw))
    return [Observation("gimbal", q, _boot_ns(msg), "yaw_vehicle")]


def _mount_status(msg: Any) -> List[Observation]:
    q = quat_from_euler_deg(msg.pointing_b / 100.0, msg.pointing_a / 100.0, msg.pointing_c / 100.0)
    return [Observation("gimbal", q, None, "yaw_vehicle")]


#: The table. A message type absent here carries nothing the state needs.
HANDLERS: Dict[str, Handler] = {
    "ATTITUDE": _attitude,
    "ATTITUDE_QUATERNION": _attitude_quaternion,
    "GLOBAL_POSITION_INT": _global_position_int,
    "GPS_RAW_INT": _gps_raw_int,
    "SCALED_PRESSURE": _scaled_pressure,
    "DISTANCE_SENSOR": _distance_sensor,
    "RANGEFINDER": _rangefinder,
    "EXTENDED_SYS_STATE": _extended_sys_state,
    "STATUSTEXT": _statustext,
    "HEARTBEAT": _heartbeat,
    "TERRAIN_REPORT": _terrain_report,
    "ALTITUDE": _altitude,
    "HOME_POSITION": _home_position,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": _gimbal_device_attitude_status,
    "MOUNT_ORIENTATION": _mount_orientation,
    "MOUNT_STATUS": _mount_status,
}


def observations(msg_type: str, msg: Any) -> List[Observation]:
    """What a message carries; [] for a type the table does not know or a malformed one."""
    handler = HANDLERS.get(msg_type)
    if handler is None:
        return []
    try:
        return handler(msg)
    except (AttributeError, TypeError, ValueError):
        # A message missing a field (an old dialect) or with garbage in it
        # carries nothing usable; the caller counts it.
        return []


#: Message ids to request with MAV_CMD_SET_MESSAGE_INTERVAL, and the rate (Hz).
STREAMS_HZ: Dict[str, Tuple[int, float]] = {
    "ATTITUDE": (30, 20.0),
    "ATTITUDE_QUATERNION": (31, 20.0),
    "GLOBAL_POSITION_INT": (33, 10.0),
    "GPS_RAW_INT": (24, 5.0),
    "SCALED_PRESSURE": (29, 10.0),
    "DISTANCE_SENSOR": (132, 10.0),
    # 5 Hz, not ArduPilot's default 2: at 2 Hz every report outlives the
    # 300 ms extrapolation limit and the terrain source would flap to stale.
    "TERRAIN_REPORT": (136, 5.0),
    "ALTITUDE": (141, 10.0),
    "HOME_POSITION": (242, 0.5),
    "SYSTEM_TIME": (2, 1.0),
    "GIMBAL_DEVICE_ATTITUDE_STATUS": (285, 10.0),
    "MOUNT_ORIENTATION": (265, 10.0),
    "MOUNT_STATUS": (158, 10.0),
}
