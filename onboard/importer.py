"""``onboard log import``: a flight recorded the usual way, as a log ``onboard replay`` takes.

Sources, told apart by their first bytes (not their names):

- a MAVLink telemetry log (``.tlog``: each packet after the 8-byte time it was received,
  as MAVProxy, QGroundControl and Mission Planner write them), read by pymavlink;
- an ArduPilot DataFlash log (``.bin``), read by pymavlink's DFReader;
- a PX4 ULog (``.ulg``), read by pyulog (the ``ulog`` extra);

and, optionally, the photographs the flight took (``--images``: a folder of JPEG or PNG
files, each at its capture time by its EXIF or its name) or a video of the flight (any
file OpenCV opens) with its start on the log's timeline: ``auto`` (the first camera
record — CAMERA_FEEDBACK or CAMERA_IMAGE_CAPTURED in a tlog, CAM or TRIG in DataFlash,
camera_capture or camera_trigger in a ULog — else the video's own creation time, on the
log's UTC), a UTC time (ISO 8601), or ``+SECONDS`` after the log's first record.

What it writes, in the layout of the service's own logs (:mod:`onboard.adapters.recorder`):

- ``/mavlink/in``: the autopilot's MAVLink. From a tlog its own packets (the autopilot's
  system only: a ground station's packets and the TIMESYNC exchange, whose times are the
  ground station's, are left out); from DataFlash and ULog, MAVLink 2 packets made from
  the log's records (ATT → ATTITUDE, POS → GLOBAL_POSITION_INT, RFND → DISTANCE_SENSOR,
  vehicle_attitude → ATTITUDE_QUATERNION, ...), so that replay's one MAVLink route reads
  every source alike;
- ``/onboard/telemetry``: the vehicle state the service's telemetry makes of it, at 10 Hz
  (Foxglove plots it);
- ``/camera/image``: the video's frames as JPEG at their exposures, at most
  ``frame_rate_hz`` a second.

The timeline (``publish_time``) is the log's own clock: a tlog's receive times (UTC); a
DataFlash or ULog log's time since boot. ``log_time`` is UTC where the log tells it
(GPS), else the same.
"""

from __future__ import annotations

import bisect
import datetime
import json
import math
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import cv2
from mcap.writer import CompressionType, Writer

from onboard.adapters.log_link import LogFeed
from onboard.adapters.protocols import McapWriter
from onboard.adapters.pymavlink_import import DFReader, mavutil
from onboard.adapters.recorder import MAVLINK_ENCODING, ChannelBook
from onboard.config import default_config
from onboard.core.dji_srt import SrtError, parse_srt
from onboard.core.foxglove import compressed_image
from onboard.core.geometry import quat_from_euler_deg
from onboard.core.log_clock import autopilot_timeline
from onboard.core.mavlink_map import LAND_COMPLETE, SAFETY_ARMED
from onboard.core.mavlink_out import attitude
from onboard.core.messages import encoded, telemetry_message
from onboard.core.photo_meta import photo_metadata, time_from_name
from onboard.core.targets import MavlinkOut
from onboard.core.telemetry import Telemetry, lookahead_ns
from onboard.errors import OnboardError
from onboard.files import FileRefused, check_file, open_stream, read_bounded, read_text_bounded
from onboard.images import ImageRefused, decode_image
from onboard.logs import kind_of

TELEMETRY_HZ = 10.0
NAN = float("nan")
#: ULog topics published together (vehicle_global_position, vehicle_local_position)
#: are logged microseconds apart: associated by the nearest timestamp within this
#: (half a 10 Hz logging period), else not at all.
ULOG_ASSOCIATION_US = 50_000
#: ArduPilot's DataFlash EV ids (LogEvent): arming, disarming, a landing complete.
EV_ARMED, EV_DISARMED, EV_LAND_COMPLETE = 10, 11, 18
#: A state made a stream (see Packer.hold): once a second, as autopilots send them.
HELD_PERIOD_NS = 1_000_000_000
#: MAV_SENSOR_ROTATION_PITCH_270: a rangefinder looking down.
DOWN = 25


@dataclass
class Imported:
    """What was read: the autopilot's packets on the log's timeline, the camera records'
    times, and the offset from that timeline to UTC (None: the log does not tell)."""

    kind: str
    packets: List[Tuple[int, bytes]] = field(default_factory=list)
    camera_ns: List[int] = field(default_factory=list)
    utc_offset_ns: Optional[int] = None
    system_id: Optional[int] = None
    records: int = 0
    #: Messages not made from records, by name (see Packer.add).
    left_out: Dict[str, int] = field(default_factory=dict)
    #: Where a log cut short stops (a crash, a full card), as a sentence; None when whole.
    cut_short: Optional[str] = None


# -- MAVLink 2 packets made from records -------------------------------------------------


class Packer:
    """MAVLink 2 packets as an autopilot (system 1, component 1) would send them."""

    def __init__(self) -> None:
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.packets: List[Tuple[int, bytes]] = []
        self._heartbeat_ns: Optional[int] = None
        #: Messages not made, by name: an integer field the log does not hold (NaN).
        self.left_out: Dict[str, int] = {}
        self._held: Dict[str, List[Tuple[int, Tuple[Any, ...]]]] = {}
        #: What the HEARTBEATs say: armed, as DataFlash and ULog logs begin at arming by
        #: default (LOG_DISARMED 0, SDLOG_MODE 0); a DataFlash log's arming events set it.
        self.armed = True

    def add(self, t_ns: int, name: str, *fields: Any) -> None:
        """The message ``name`` of these fields (in the message's order) at ``t_ns``; none,
        counted in ``left_out``, where a field is None (see :func:`_int`): MAVLink's
        integers have no "unknown", and 0 would be a value the log never held."""
        if any(value is None for value in fields):
            self.left_out[name] = self.left_out.get(name, 0) + 1
            return
        self._heartbeat(t_ns)
        self._pack(t_ns, getattr(self.mav, f"{name}_encode")(*fields))

    def hold(self, t_ns: int, name: str, *fields: Any) -> None:
        """A state the log records on change (a ULog's vehicle_land_detected) that an
        autopilot streams: made at ``t_ns`` and, by :meth:`repeat_held`, each
        HELD_PERIOD_NS after until the next change."""
        self._held.setdefault(name, []).append((t_ns, fields))

    def repeat_held(self, end_ns: int) -> None:
        """Every held state, streamed to ``end_ns`` (the log's last record)."""
        for name, changes in self._held.items():
            changes.sort(key=lambda change: change[0])
            for k, (t_ns, fields) in enumerate(changes):
                until_ns = changes[k + 1][0] if k + 1 < len(changes) else end_ns + 1
                while t_ns < until_ns:
                    self.add(t_ns, name, *fields)
                    t_ns += HELD_PERIOD_NS
        self._held.clear()

    def send(self, t_ns: int, message: MavlinkOut) -> None:
        """A message an encoder of :mod:`onboard.core.mavlink_out` made, at ``t_ns``."""
        self._heartbeat(t_ns)
        self._pack(t_ns, getattr(self.mav, f"{message.name}_encode")(**message.as_kwargs()))

    def _heartbeat(self, t_ns: int) -> None:
        if self._heartbeat_ns is None or t_ns - self._heartbeat_ns >= 1_000_000_000:
            self._heartbeat_ns = t_ns
            # MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_GENERIC: the replay's link sees an autopilot.
            base_mode = SAFETY_ARMED if self.armed else 0
            self._pack(t_ns, self.mav.heartbeat_encode(2, 0, base_mode, 0, 4))

    def _pack(self, t_ns: int, message: Any) -> None:
        self.packets.append((t_ns, message.pack(self.mav)))


def _int(value: float, scale: float = 1.0) -> Optional[int]:
    """An integer field of ``value`` × ``scale``; None (no message) where it is not finite."""
    scaled = float(value) * scale
    return round(scaled) if math.isfinite(scaled) else None


def nearest_within(times: List[int], t: int, tolerance: int) -> Optional[int]:
    """The element of the sorted ``times`` nearest ``t``, if within ``tolerance``."""
    index = bisect.bisect_left(times, t)
    near = [times[i] for i in (index - 1, index) if 0 <= i < len(times)]
    best = min(near, key=lambda x: abs(x - t), default=None)
    return best if best is not None and abs(best - t) <= tolerance else None


def _position(
    packer: Packer, t_ns: int, lat_deg: float, lon_deg: float, amsl_m: float, relative_m: float
) -> None:
    """GLOBAL_POSITION_INT (degrees × 1e7, millimetres; no velocity, no heading)."""
    lat, lon = _int(lat_deg, 1e7), _int(lon_deg, 1e7)
    packer.add(
        t_ns, "global_position_int", t_ns // 1_000_000, lat, lon,
        _int(amsl_m, 1e3), _int(relative_m, 1e3), 0, 0, 0, 65535,
    )  # fmt: skip


def _rangefinder(packer: Packer, t_ns: int, min_m: float, max_m: float, distance_m: float) -> None:
    """DISTANCE_SENSOR looking down (centimetres)."""
    packer.add(
        t_ns, "distance_sensor", t_ns // 1_000_000, _int(min_m, 100), _int(max_m, 100),
        _int(distance_m, 100), 0, 0, DOWN, 0,
    )  # fmt: skip


# -- the sources ---------------------------------------------------------------------------


def _records(reader: Any, out: Imported) -> Iterator[Any]:
    """Every record a pymavlink reader (``recv_msg``: a tlog's connection, DataFlash's
    DFReader) gives, counted in ``out.records``, to its end."""
    while True:
        msg = reader.recv_msg()
        if msg is None:
            return
        out.records += 1
        yield msg


def read_tlog(path: str) -> Imported:
    out = Imported("tlog")
    boot_ns: List[Optional[int]] = []  # each packet's time_boot_ms, in ns
    cameras: List[int] = []  # the camera records' packets
    connection = mavutil.mavlink_connection(path, robust_parsing=True)
    try:
        for msg in _records(connection, out):
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            t_ns = int(msg._timestamp * 1e9)
            source = msg.get_srcSystem()
            if out.system_id is None:
                # The autopilot: the first HEARTBEAT of a vehicle (not MAV_TYPE_GCS, 6).
                if kind == "HEARTBEAT" and msg.type != 6 and msg.autopilot != 8:
                    out.system_id = source
                else:
                    continue
            if source != out.system_id or kind == "TIMESYNC":
                continue
            if kind in ("CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED"):
                cameras.append(len(out.packets))
            boot_ms = getattr(msg, "time_boot_ms", None)
            boot_ns.append(boot_ms * 1_000_000 if isinstance(boot_ms, int) and boot_ms else None)
            out.packets.append((t_ns, bytes(msg.get_msgbuf())))
    finally:
        connection.close()
    out.utc_offset_ns = 0  # a tlog's times are UTC already (the receiver's clock)
    if not out.packets:
        raise OnboardError(f"{path}: no autopilot's MAVLink in it (no vehicle HEARTBEAT)")
    # On the autopilot's clock, not the receive times of a buffering link (log_clock).
    times = autopilot_timeline([t for t, _ in out.packets], boot_ns)
    out.camera_ns = sorted(times[i] for i in cameras)
    out.packets = [(t, data) for t, (_, data) in zip(times, out.packets)]
    return out


def read_dataflash(path: str) -> Imported:
    out = Imported("dataflash")
    packer = Packer()
    log = DFReader.DFReader_binary(path, zero_time_base=False)
    offsets: List[float] = []
    last_us: Optional[int] = None
    for msg in _records(log, out):
        kind = msg.get_type()
        time_us = getattr(msg, "TimeUS", None)
        if time_us is None:
            continue
        t_ns = int(time_us) * 1000
        boot_ms = int(time_us) // 1000
        last_us = max(last_us or 0, int(time_us))
        if kind == "GPS" and getattr(msg, "Status", 0) >= 3 and getattr(msg, "GWk", 0):
            # GPS week and milliseconds: UTC (leap seconds of today: 18).
            utc_s = 315_964_800 + msg.GWk * 604_800 + msg.GMS / 1000.0 - 18
            offsets.append(utc_s - time_us / 1e6)
            packer.add(
                t_ns,
                "gps_raw_int",
                int(time_us),
                3,
                _int(msg.Lat, 1e7),
                _int(msg.Lng, 1e7),
                _int(msg.Alt, 1e3),
                65535,
                65535,
                65535,
                65535,
                getattr(msg, "NSats", 255),
            )
        elif kind == "ATT":
            packer.send(t_ns, attitude(boot_ms, msg.Roll, msg.Pitch, msg.Yaw))
        elif kind == "POS":
            relative = getattr(msg, "RelHomeAlt", float("nan"))
            _position(packer, t_ns, msg.Lat, msg.Lng, msg.Alt, relative)
        elif kind == "RFND" and getattr(msg, "Orient", DOWN) == DOWN:
            distance_m = float(getattr(msg, "Dist", float("nan")))
            if math.isfinite(distance_m) and getattr(msg, "Stat", 4) == 4:  # 4: good
                # DataFlash keeps no range: the sensor's widest (the telemetry has its own).
                _rangefinder(packer, t_ns, 0.1, 655.0, distance_m)
        elif kind == "TERR" and math.isfinite(getattr(msg, "CHeight", float("nan"))):
            packer.add(
                t_ns,
                "terrain_report",
                _int(getattr(msg, "Lat", NAN), 1e7),
                _int(getattr(msg, "Lng", NAN), 1e7),
                0,
                float(getattr(msg, "TerrH", NAN)),
                float(msg.CHeight),
                0,
                0,
            )
        elif kind == "BARO" and getattr(msg, "I", 0) == 0:
            packer.add(t_ns, "scaled_pressure", boot_ms, msg.Press / 100.0, 0.0, 0)
        elif kind == "MNT" and hasattr(msg, "Pitch"):
            packer.add(
                t_ns,
                "mount_orientation",
                boot_ms,
                float(msg.Roll),
                float(msg.Pitch),
                float(msg.Yaw),
                float("nan"),
            )
        elif kind in ("CAM", "TRIG"):
            out.camera_ns.append(t_ns)
        elif kind == "ARM" and hasattr(msg, "ArmState"):
            packer.armed = bool(msg.ArmState)
        elif kind == "EV" and hasattr(msg, "Id"):
            if msg.Id in (EV_ARMED, EV_DISARMED):
                packer.armed = msg.Id == EV_ARMED
            elif msg.Id == EV_LAND_COMPLETE:
                # What ArduPilot says over MAVLink when it logs this event.
                packer.add(t_ns, "statustext", 6, LAND_COMPLETE.encode())
    remaining = int(log.data_len) - int(log.offset)
    if remaining > 0:
        # DFReader stops at a record that does not fit: the log was cut mid-record.
        last_s = (last_us or 0) / 1e6
        out.cut_short = (
            f"cut short: its last {remaining} bytes (from byte {log.offset}) are not a whole "
            f"record; imported what is whole, to {last_s:.3f} s after boot"
        )
    if not packer.packets:
        raise OnboardError(
            f"{path}: no records the service uses in it (ATT, POS, GPS, RFND, TERR, BARO, MNT)"
        )
    out.packets = packer.packets
    out.left_out = packer.left_out
    if offsets:
        out.utc_offset_ns = int(sorted(offsets)[len(offsets) // 2] * 1e9)
    return out


def read_ulog(path: str) -> Imported:
    try:
        # Lazy: pyulog is an optional dependency (the ulog extra); tlog and DataFlash need none.
        from pyulog import ULog
    except ImportError:
        raise OnboardError(
            "reading a ULog needs pyulog: pip install 'onboard-detector[ulog]'"
        ) from None
    out = Imported("ulog")
    try:
        log = ULog(path)
    except Exception as error:
        raise OnboardError(f"{path}: not a readable ULog ({type(error).__name__})") from None
    packer = Packer()
    topics: Dict[str, Any] = {}
    for dataset in log.data_list:
        topics.setdefault(dataset.name, dataset.data)
        out.records += len(dataset.data.get("timestamp", ()))

    def rows(name: str) -> Iterator[Dict[str, float]]:
        data = topics.get(name)
        if data is None:
            return
        keys = list(data)
        for k in range(len(data["timestamp"])):
            yield {key: data[key][k] for key in keys}

    for row in rows("vehicle_attitude"):
        t_us = int(row["timestamp"])
        q = (row["q[0]"], row["q[1]"], row["q[2]"], row["q[3]"])
        packer.add(t_us * 1000, "attitude_quaternion", t_us // 1000, *q, 0.0, 0.0, 0.0)
    local = {int(r["timestamp"]): r for r in rows("vehicle_local_position")}
    local_times = sorted(local)
    homes = sorted((int(r["timestamp"]), float(r["z"])) for r in rows("home_position"))

    def above_home(t_us: int, z: float) -> float:
        """As PX4 sends relative_alt: above the home in effect at ``t_us`` (set at arming,
        at take-off; before the first, the first); above the local origin without one."""
        if not homes:
            return -z
        index = bisect.bisect_right(homes, (t_us, math.inf))
        return homes[max(index - 1, 0)][1] - z

    for row in rows("vehicle_global_position"):
        t_us = int(row["timestamp"])
        # The two topics are published apart (by 4-19 us in a real log): the nearest.
        nearest = nearest_within(local_times, t_us, ULOG_ASSOCIATION_US)
        relative = NAN if nearest is None else above_home(nearest, float(local[nearest]["z"]))
        _position(packer, t_us * 1000, row["lat"], row["lon"], row["alt"], relative)
    for row in rows("vehicle_land_detected"):
        # Logged on change only; EXTENDED_SYS_STATE is a stream: sent again each second
        # until the next change, as PX4 streams it.
        t_us = int(row["timestamp"])
        packer.hold(t_us * 1000, "extended_sys_state", 0, 1 if row["landed"] else 2)
    for t_us, row in local.items():
        valid = bool(row.get("dist_bottom_valid", 0))
        nan = float("nan")
        packer.add(
            t_us * 1000,
            "altitude",
            t_us,
            nan,
            nan,
            -float(row["z"]),
            above_home(t_us, float(row["z"])),
            nan,
            float(row["dist_bottom"]) if valid else nan,
        )
    for row in rows("distance_sensor"):
        if int(row.get("orientation", DOWN)) != DOWN:
            continue
        t_ns = int(row["timestamp"]) * 1000
        _rangefinder(
            packer, t_ns, row["min_distance"], row["max_distance"], row["current_distance"]
        )
    for row in rows("gimbal_device_attitude_status"):
        t_us = int(row["timestamp"])
        quaternion = [row[f"q[{i}]"] for i in range(4)]
        flags = int(row.get("device_flags", 0))
        nan = float("nan")
        packer.add(
            t_us * 1000,
            "gimbal_device_attitude_status",
            0,
            0,
            t_us // 1000,
            flags,
            quaternion,
            nan,
            nan,
            nan,
            0,
        )
    for row in rows("vehicle_air_data"):
        t_us = int(row["timestamp"])
        packer.add(
            t_us * 1000, "scaled_pressure", t_us // 1000, row["baro_pressure_pa"] / 100.0, 0.0, 0
        )
    for name in ("camera_capture", "camera_trigger"):
        out.camera_ns += [int(r["timestamp"]) * 1000 for r in rows(name)]
    offsets = [
        r["time_utc_usec"] / 1e6 - r["timestamp"] / 1e6
        for r in rows("vehicle_gps_position")
        if r.get("time_utc_usec", 0) > 0
    ]
    if offsets:
        out.utc_offset_ns = int(sorted(offsets)[len(offsets) // 2] * 1e9)
    if packer.packets:
        packer.repeat_held(max(t for t, _ in packer.packets))
    if not packer.packets:
        raise OnboardError(
            f"{path}: no topics the service uses in it (vehicle_attitude, "
            "vehicle_global_position, vehicle_local_position, distance_sensor)"
        )
    packer.packets.sort(key=lambda p: p[0])
    out.packets = packer.packets
    out.left_out = packer.left_out
    out.camera_ns.sort()
    return out


#: GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME: DJI's gimbal yaw is a heading.
YAW_IN_EARTH_FRAME = 64
#: A DJI import's time since boot at the video's first frame (MAVLink times of 0 are
#: "none").
SRT_BOOT_MS = 1000


def read_srt(path: str) -> Imported:
    """A DJI drone's subtitle telemetry (:mod:`onboard.core.dji_srt`) as an autopilot's
    MAVLink, on the video's clock: each cue at its start after the first frame, made
    GLOBAL_POSITION_INT (where the cue has a position and both heights), ALTITUDE (its
    height above the take-off otherwise) and GIMBAL_DEVICE_ATTITUDE_STATUS (where the
    firmware writes the gimbal's angles); the first frame is the camera record that
    places the video; UTC is the drone's clock read as UTC."""
    out = Imported("dji-srt")
    try:
        cues = parse_srt(read_text_bounded(path, "subtitles", "log"))
    except FileRefused as error:
        raise OnboardError(str(error)) from None
    except SrtError as error:
        raise OnboardError(f"{path}: {error}") from None
    packer = Packer()
    for cue in cues:
        boot_ms = SRT_BOOT_MS + cue.start_ms
        t_ns = boot_ms * 1_000_000
        out.records += 1
        whole = None not in (cue.lat_deg, cue.amsl_m, cue.relative_m)
        if whole:
            _position(packer, t_ns, cue.lat_deg, cue.lon_deg, cue.amsl_m, cue.relative_m)  # type: ignore[arg-type]
        elif cue.relative_m is not None:
            packer.add(t_ns, "altitude", boot_ms * 1000, NAN, NAN, NAN, cue.relative_m, NAN, NAN)
        if cue.gimbal_deg is not None:
            q = quat_from_euler_deg(*cue.gimbal_deg)
            packer.add(
                t_ns, "gimbal_device_attitude_status", 0, 0, boot_ms, YAW_IN_EARTH_FRAME,
                list(q), NAN, NAN, NAN, 0,
            )  # fmt: skip
        if out.utc_offset_ns is None and cue.clock_s is not None:
            out.utc_offset_ns = int(cue.clock_s * 1e9) - t_ns
    if not packer.packets:
        raise OnboardError(f"{path}: no cue with a height or a position in it")
    out.packets = packer.packets
    out.left_out = packer.left_out
    out.camera_ns = [SRT_BOOT_MS * 1_000_000]  # the video's first frame
    return out


READERS: Dict[str, Callable[[str], Imported]] = {
    "tlog": read_tlog,
    "dataflash": read_dataflash,
    "ulog": read_ulog,
    "dji-srt": read_srt,
}


def read_flight(source: str) -> Imported:
    """The flight log at ``source``, of any kind READERS knows (told by its bytes), its
    packets in time order; a one-line error for anything else or a damaged file."""
    check_file(source, "log", "log")  # a FIFO or a device is refused, never read
    kind = kind_of(source)
    if kind == "mcap":
        raise OnboardError(f"{source}: an MCAP log already; replay it as it is")
    if kind is None:
        raise OnboardError(
            f"{source}: not a flight log this reads (a MAVLink .tlog, an ArduPilot DataFlash "
            ".bin, a PX4 .ulg or a DJI .SRT, told by their first bytes)"
        )
    try:
        imported = READERS[kind](source)
    except OnboardError:
        raise
    except Exception as error:  # a damaged file: the readers' own errors, in one line
        raise OnboardError(
            f"{source}: damaged {kind} log ({type(error).__name__}: {error})"[:300]
        ) from None
    imported.packets.sort(key=lambda p: p[0])
    return imported


# -- the video -------------------------------------------------------------------------------


def mp4_creation_utc_s(path: str) -> Optional[float]:
    """The creation time an MP4/MOV file's movie header (``mvhd``) states, as UNIX
    seconds; None when there is none (or it says 0, as many cameras write)."""
    try:
        with open_stream(path, "log", "video") as stream:
            head = stream.read(8 * 1024 * 1024)
    except (FileRefused, OSError):
        return None
    at = head.find(b"mvhd")
    if at < 0 or len(head) < at + 16:
        return None
    version = head[at + 4]
    if version == 1:
        (created,) = struct.unpack(">Q", head[at + 8 : at + 16])
    else:
        (created,) = struct.unpack(">I", head[at + 8 : at + 12])
    if created == 0:
        return None
    return float(created) - 2_082_844_800  # seconds from 1904 to 1970


def parse_video_start(spec: str) -> Tuple[str, float]:
    """``("auto", 0)``, ``("offset", seconds)`` or ``("utc", UNIX seconds)`` of a
    ``--video-start``; a one-line error for anything else."""
    wrong = f"--video-start {spec!r}: +SECONDS, a UTC time (2026-12-20T10:15:00Z) or auto"
    if spec == "auto":
        return "auto", 0.0
    if spec.startswith("+"):
        try:
            seconds = float(spec[1:])
        except ValueError:
            raise OnboardError(wrong) from None
        if not math.isfinite(seconds):
            raise OnboardError(wrong)
        return "offset", seconds
    try:
        moment = datetime.datetime.fromisoformat(spec.replace("Z", "+00:00"))
    except ValueError:
        raise OnboardError(wrong) from None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=datetime.timezone.utc)
    return "utc", moment.timestamp()


def video_start_ns(spec: str, imported: Imported, video: str) -> Tuple[int, str]:
    """The video's first frame on the log's timeline, and how it was found."""
    how, value = parse_video_start(spec)
    if how == "offset":
        return imported.packets[0][0] + int(value * 1e9), f"{value:g} s after the log's start"
    if how == "utc":
        return _from_utc(value, imported, "--video-start"), "given"
    if imported.camera_ns:
        return imported.camera_ns[0], "the first camera record"
    created = mp4_creation_utc_s(video)
    if created is not None:
        return _from_utc(created, imported, "the video's creation time"), "its creation time"
    raise OnboardError(
        f"{video}: no camera record in the log and no creation time in the video; give "
        "--video-start (+SECONDS after the log's start, or a UTC time)"
    )


def _from_utc(utc_s: float, imported: Imported, what: str) -> int:
    if imported.utc_offset_ns is None:
        raise OnboardError(
            f"{what} is a UTC time, and this {imported.kind} log has no GPS time to place it; "
            "give --video-start +SECONDS after the log's start"
        )
    return int(utc_s * 1e9) - imported.utc_offset_ns


def video_frames(
    path: str, start_ns: int, frame_rate_hz: float
) -> Iterator[Tuple[int, bytes, int, int, str]]:
    """(exposure on the log's timeline, JPEG bytes, frame number, frames in the file,
    "jpeg") of the video, at most ``frame_rate_hz`` a second."""
    capture = cv2.VideoCapture(path)
    if not capture.isOpened():
        raise OnboardError(f"{path}: not a video OpenCV can open")
    total = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    fps = capture.get(cv2.CAP_PROP_FPS) or 0.0
    period_ns = int(1e9 / frame_rate_hz)
    last: Optional[int] = None
    number = 0
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                break
            position_ms = capture.get(cv2.CAP_PROP_POS_MSEC)
            offset_ns = (
                int(position_ms * 1e6) if position_ms > 0 or not fps else int(number / fps * 1e9)
            )
            t_ns = start_ns + offset_ns
            number += 1
            if last is not None and t_ns - last < period_ns:
                continue
            last = t_ns
            encoded_ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
            if encoded_ok:
                yield t_ns, jpeg.tobytes(), number, total, "jpeg"
    finally:
        capture.release()


#: The photographs ``--images`` takes from a folder, by suffix (any case).
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")
#: Photographs further than this outside the log's span have no telemetry: left out, said.
PHOTO_MARGIN_NS = 1_000_000_000


@dataclass(frozen=True)
class Photo:
    """One photograph of a sequence: its capture time (UTC, the camera's offset applied),
    its file and how the time was found."""

    utc_s: float
    path: str
    how: str


def photos_of(folder: str, time_pattern: Optional[str], camera_offset_s: float) -> List[Photo]:
    """The photographs in ``folder`` (its JPEG and PNG files) with their capture times, in
    time order: by ``time_pattern`` in the file name where given, else the EXIF
    DateTimeOriginal (with SubSecTimeOriginal and OffsetTimeOriginal); plus
    ``camera_offset_s`` (a camera clock that is off). A one-line error for a photo whose
    time neither gives, and for a folder with none."""
    root = Path(folder)
    if not root.is_dir():
        raise OnboardError(f"--images {folder}: not a folder")
    found: List[Photo] = []
    for path in sorted(p for p in root.iterdir() if p.suffix.lower() in PHOTO_SUFFIXES):
        if time_pattern is not None:
            utc_s = time_from_name(path.stem, time_pattern)
            how = f"its name by {time_pattern}"
            if utc_s is None:
                raise OnboardError(f"{path}: its name has no time by --time-pattern {time_pattern}")
        else:
            try:
                meta = photo_metadata(read_bounded(str(path), "image", "--images"))
            except FileRefused as error:
                raise OnboardError(str(error)) from None
            utc_s = meta.taken_utc_s
            how = "EXIF DateTimeOriginal" + ("" if meta.taken_zone_known else " (read as UTC)")
            if utc_s is None:
                raise OnboardError(
                    f"{path}: no capture time in it (no EXIF DateTimeOriginal); give "
                    "--time-pattern for the times in the file names"
                )
        found.append(Photo(utc_s + camera_offset_s, str(path), how))
    if not found:
        raise OnboardError(f"--images {folder}: no photographs in it (.jpg, .jpeg, .png)")
    return sorted(found, key=lambda photo: photo.utc_s)


def photo_frames(
    photos: Sequence[Photo], imported: Imported, left_out: List[str]
) -> Iterator[Tuple[int, bytes, int, int, str]]:
    """(exposure on the log's timeline, the file's bytes as they are, number, count, its
    format) of each photograph inside the log's span; the others named in ``left_out``.
    Each is decoded once within the pixel limit: a file that is no image is a one-line
    error here, not in a replay."""
    first, last = imported.packets[0][0], imported.packets[-1][0]
    for number, photo in enumerate(photos, start=1):
        t_ns = _from_utc(photo.utc_s, imported, f"{photo.path}'s capture time")
        if not first - PHOTO_MARGIN_NS <= t_ns <= last + PHOTO_MARGIN_NS:
            left_out.append(photo.path)
            continue
        data = read_bounded(photo.path, "image", "--images")
        try:
            decode_image(data, photo.path)
        except ImageRefused as error:
            raise OnboardError(str(error)) from None
        kind = "png" if data[:8] == b"\x89PNG\r\n\x1a\n" else "jpeg"
        yield t_ns, data, number, len(photos), kind


# -- the whole import ----------------------------------------------------------------------


class Progress:
    """A progress bar on stderr when it is a terminal, redrawn at most twice a second."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out
        self.tty = out.isatty()
        self._last = 0.0

    def show(self, text: str, fraction: Optional[float] = None, final: bool = False) -> None:
        if not self.tty:
            return  # a pipe or a log gets the summary, not a bar
        now = time.monotonic()
        if not final and now - self._last < 0.5:
            return
        self._last = now
        bar = ""
        if fraction is not None:
            filled = int(30 * min(max(fraction, 0.0), 1.0))
            bar = f"[{'#' * filled}{'.' * (30 - filled)}] {100 * fraction:3.0f} % "
        print(f"\r{bar}{text}\033[K", end="\n" if final else "", file=self.out, flush=True)


def import_log(
    source: str,
    out_path: str,
    video: Optional[str] = None,
    video_start: str = "auto",
    frame_rate_hz: float = 10.0,
    progress: Optional[IO[str]] = None,
    photos: Sequence[Photo] = (),
) -> Dict[str, Any]:
    """``source`` (+ ``video``, or ``photos``: :func:`photos_of`) as an MCAP log at
    ``out_path``; returns what was written."""
    if video is not None:
        check_file(video, "log", "--video")
    parse_video_start(video_start)
    shown = Progress(progress or sys.stderr)
    shown.show(f"reading {source}")
    imported = read_flight(source)
    kind = imported.kind
    start = video_start_ns(video_start, imported, video) if video is not None else None
    outside: List[str] = []
    config = default_config()
    utc = imported.utc_offset_ns or 0
    written: Dict[str, Any] = {
        "kind": kind,
        "records": imported.records,
        "mavlink": 0,
        "telemetry": 0,
        "frames": 0,
        "left_out": dict(sorted(imported.left_out.items())),
        "cut_short": imported.cut_short,
    }
    with open(out_path, "wb") as stream:
        writer: McapWriter = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="onboard-detector (log import)")
        writer.add_metadata(
            "onboard",
            {
                "imported_from": str(source),
                "format": kind,
                "video": str(video or ""),
                "photos": str(len(photos)),
                "video_start": "" if start is None else f"{start[0]} ({start[1]})",
                "config": json.dumps({"camera": {}}),
            },
        )
        book = ChannelBook(writer)
        telemetry = Telemetry(config.telemetry, config.camera)
        feed = LogFeed(imported.packets, telemetry, [], config.telemetry.link_timeout_ms)
        frames: Optional[Iterator[Tuple[int, bytes, int, int, str]]] = None
        if video is not None and start:
            frames = video_frames(video, start[0], frame_rate_hz)
        elif photos:
            frames = photo_frames(photos, imported, outside)
        pending = next(frames, None) if frames is not None else None
        first, last = imported.packets[0][0], imported.packets[-1][0]
        step_ns = int(1e9 / TELEMETRY_HZ)
        t_ns = first
        at = 0
        # Time order: the MAVLink, the telemetry at its rate, the frames at their exposures.
        while t_ns <= last or pending is not None:
            while at < len(imported.packets) and imported.packets[at][0] <= t_ns:
                arrival, data = imported.packets[at]
                book.write("/mavlink/in", arrival, arrival + utc, data, encoding=MAVLINK_ENCODING)
                at += 1
                written["mavlink"] += 1
            feed.until(t_ns + lookahead_ns(config.telemetry))
            if t_ns <= last:
                message = telemetry_message(
                    "imported",
                    t_ns,
                    telemetry.state_at(t_ns),
                    telemetry.clock_estimate(t_ns),
                    feed.health(),
                )
                book.write(
                    "/onboard/telemetry", t_ns, t_ns + utc, encoded(message), "onboard.telemetry/1"
                )
                written["telemetry"] += 1
            while pending is not None and pending[0] <= t_ns:
                exposure, data, number, total, image_format = pending
                picture = compressed_image(exposure + utc, "camera", data, image_format)
                book.write(
                    "/camera/image",
                    exposure,
                    max(exposure, t_ns) + utc,
                    encoded(picture),
                    "foxglove.CompressedImage",
                )
                written["frames"] += 1
                if total:
                    shown.show(f"frame {number} of {total}", number / total)
                pending = next(frames, None) if frames is not None else None
            if frames is None:
                shown.show(
                    f"telemetry {(t_ns - first) / 1e9:.0f} s", (t_ns - first) / max(1, last - first)
                )
            t_ns += step_ns
        writer.finish()
    shown.show(
        f"wrote {out_path}: {written['mavlink']} MAVLink packets, {written['telemetry']} "
        f"telemetry messages, {written['frames']} frames",
        1.0,
        final=True,
    )
    written["video_start"] = None if start is None else start[1]
    written["photos_outside"] = outside
    if photos:
        written["photo_times"] = sorted({photo.how for photo in photos})
    return written
