"""A simulated ArduPilot or PX4 flight controller: real MAVLink bytes over UDP.

It flies :class:`onboard.sim.world.Flight` in real time and streams what a
flight controller streams (rates as the autopilots' defaults; a companion can
change them with MAV_CMD_SET_MESSAGE_INTERVAL, acknowledged with COMMAND_ACK),
answers TIMESYNC, and can misbehave on purpose: clock offset and drift,
latency jitter, packet loss, bursts of garbage bytes, a silence, a reboot.

Every randomness comes from the seed: the same seed, the same flight and the
same noise. Its clock is the local CLOCK_MONOTONIC, read through ``now_ns``
so that the autopilot's boot clock (``time_boot_ms``) can be offset and drift
against it as a real one does.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Set, Tuple

from onboard.adapters.pymavlink_import import DIALECT, mavutil
from onboard.core.isa import pressure_hpa_at
from onboard.core.mavlink_out import attitude
from onboard.sim.world import Flight, TrueState

PROFILES = ("ardupilot", "px4")
GIMBAL_MODES = ("v2", "legacy", "fixed")

#: What the autopilot streams on the radio port too: what a ground station shows of a
#: vehicle (QGroundControl's map, attitude and GPS widgets).
RADIO_STREAMS = ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT", "SYSTEM_TIME")
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_UNSUPPORTED = 3
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32


@dataclass(frozen=True)
class SimOptions:
    """How the simulated autopilot behaves; the defaults are a healthy vehicle."""

    connection: str = "udpout:127.0.0.1:14550"
    profile: str = "ardupilot"
    gimbal: str = "v2"
    seed: int = 0
    duration_s: Optional[float] = None
    system_id: int = 1
    mavlink1: bool = False
    #: How long the autopilot had been running when the flight starts.
    boot_age_s: float = 123.456
    #: Its crystal against ours: +20 runs 20 µs a second fast.
    clock_drift_ppm: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    #: A burst of random bytes (and a CRC-corrupted frame) this often; 0: never.
    garbage_every_s: float = 0.0
    reboot_at_s: Optional[float] = None
    silence_at_s: Optional[float] = None
    silence_s: float = 0.0
    rangefinder_max_m: float = 50.0
    baro_noise_hpa: float = 0.012  # ~0.1 m
    answer_timesync: bool = True
    #: Flight time when the process starts (start mid-mission).
    start_at_s: float = 0.0
    extra_rates_hz: Dict[str, float] = field(default_factory=dict)
    #: A second port, the telemetry radio to a ground station or a router (MAVProxy):
    #: the autopilot's HEARTBEAT, GLOBAL_POSITION_INT and what the companion broadcasts
    #: (its HEARTBEAT, STATUSTEXT, CAMERA_TRACKING_*: no target system) or addresses to
    #: a system heard on the radio (a COMMAND_ACK to the ground station), forwarded as
    #: ArduPilot and PX4 route between their links; and back, what the radio addresses to
    #: another component of this vehicle (a command to the companion's camera).
    radio_connection: Optional[str] = None


def default_rates_hz(profile: str, gimbal: str) -> Dict[str, float]:
    """What the autopilot streams after boot, before anyone asks."""
    rates = {
        "HEARTBEAT": 1.0,
        "SYSTEM_TIME": 1.0,
        "GLOBAL_POSITION_INT": 10.0,
        "GPS_RAW_INT": 5.0,
        "ATTITUDE": 20.0,
        # Sent when asked for (ArduPilot and PX4 both stream ATTITUDE by default).
        "ATTITUDE_QUATERNION": 0.0,
        "SCALED_PRESSURE": 10.0,
        "DISTANCE_SENSOR": 10.0,
        "TERRAIN_REPORT": 2.0,
        "HOME_POSITION": 0.5,
        "ALTITUDE": 10.0 if profile == "px4" else 0.0,
        "GIMBAL_DEVICE_ATTITUDE_STATUS": 10.0 if gimbal == "v2" else 0.0,
        "MOUNT_ORIENTATION": 10.0 if gimbal == "legacy" else 0.0,
        "MOUNT_STATUS": 10.0 if gimbal == "legacy" else 0.0,
    }
    if profile == "px4":
        # PX4 never implemented the terrain protocol's report.
        rates["TERRAIN_REPORT"] = 0.0
    return rates


class SimAutopilot:
    """The autopilot. ``run()`` blocks until the duration ends or ``stop()``."""

    def __init__(self, options: SimOptions, now_ns: Callable[[], int] = time.monotonic_ns) -> None:
        if options.profile not in PROFILES:
            raise ValueError(f"profile must be one of {PROFILES}, got {options.profile!r}")
        if options.gimbal not in GIMBAL_MODES:
            raise ValueError(f"gimbal must be one of {GIMBAL_MODES}, got {options.gimbal!r}")
        self.options = options
        self.flight = Flight(options.seed)
        self._now_ns = now_ns
        self._rng = random.Random(options.seed ^ 0x5EED)
        self._conn: Any = None
        self._radio: Any = None
        #: Messages of the companion forwarded to the radio, by type.
        self.forwarded: Dict[str, int] = {}
        #: Messages of the radio routed on to the companion, by type.
        self.routed: Dict[str, int] = {}
        #: Systems heard on the radio (ground stations): what is addressed to them goes there.
        self._radio_systems: Set[int] = set()
        self._stop = threading.Event()
        self._outbox: List[Tuple[int, int, bytes]] = []
        self._outbox_seq = 0
        self.start_local_ns = 0
        self._boot_local_ns = 0
        self._rates_hz: Dict[str, float] = {}
        self._next_due_ns: Dict[str, int] = {}
        self.sent: Dict[str, int] = {}
        self.dropped = 0
        self.timesync_answers = 0
        self.commands: List[Tuple[int, float, float]] = []
        self.reboots = 0
        self._rebooted = False
        self._down_until_ns = 0
        self._next_garbage_ns = 0
        self._muted = False

    # -- clocks ------------------------------------------------------------------

    def flight_time_s(self, local_ns: int) -> float:
        """Flight time of a local instant (the truth's time axis)."""
        return self.options.start_at_s + (local_ns - self.start_local_ns) / 1e9

    def truth(self, local_ns: int) -> TrueState:
        """The true state at a local instant: what tests compare estimates against."""
        return self.flight.state(self.flight_time_s(local_ns))

    def boot_ns(self, local_ns: int) -> int:
        """The autopilot's own clock (ns since its boot) at a local instant."""
        elapsed = local_ns - self._boot_local_ns
        return int(elapsed * (1.0 + self.options.clock_drift_ppm * 1e-6))

    # -- lifecycle ----------------------------------------------------------------

    def open(self) -> None:
        self._conn = mavutil.mavlink_connection(
            self.options.connection,
            source_system=self.options.system_id,
            source_component=1,
            dialect=DIALECT,
            autoreconnect=True,
        )
        if self.options.radio_connection is not None:
            self._radio = mavutil.mavlink_connection(
                self.options.radio_connection,
                source_system=self.options.system_id,
                source_component=1,
                dialect=DIALECT,
            )
        now = self._now_ns()
        self.start_local_ns = now
        self._boot(now, int(self.options.boot_age_s * 1e9))
        self._next_garbage_ns = now + int(self.options.garbage_every_s * 1e9)

    def _boot(self, now_ns: int, age_ns: int) -> None:
        self._boot_local_ns = now_ns - age_ns
        self._rates_hz = default_rates_hz(self.options.profile, self.options.gimbal)
        self._rates_hz.update(self.options.extra_rates_hz)
        self._next_due_ns = dict.fromkeys(self._rates_hz, now_ns)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._radio is not None:
            self._radio.close()
            self._radio = None

    def run(self) -> None:
        if self._conn is None:
            self.open()
        end_ns = (
            None
            if self.options.duration_s is None
            else self.start_local_ns + int(self.options.duration_s * 1e9)
        )
        try:
            while not self._stop.is_set():
                now = self._now_ns()
                if end_ns is not None and now >= end_ns:
                    break
                self.step(now)
                # Sleep until the next message is due, but wake at once for a
                # request: a TIMESYNC answered late would bias the clock sync.
                self._conn.select(max(0.0, min(0.002, (self._next_event_ns() - now) / 1e9)))
        finally:
            self.close()

    def _next_event_ns(self) -> int:
        due = [due for name, due in self._next_due_ns.items() if self._rates_hz.get(name, 0) > 0]
        if self._outbox:
            due.append(self._outbox[0][0])
        return min(due) if due else self._now_ns() + 2_000_000

    def adopt_clocks(self, start_local_ns: int, boot_local_ns: int) -> None:
        """Take another process's clocks, to compute its truth (``--announce``)."""
        self.start_local_ns = start_local_ns
        self._boot_local_ns = boot_local_ns

    def clocks(self) -> Dict[str, int]:
        return {"start_local_ns": self.start_local_ns, "boot_local_ns": self._boot_local_ns}

    # -- one tick -----------------------------------------------------------------

    def step(self, now_ns: int) -> None:
        """Receive, emit what is due, and flush what the jitter has held back."""
        options = self.options
        t_s = self.flight_time_s(now_ns)
        # A silence is the radio gone: nothing leaves, not even replies.
        self._muted = (
            options.silence_at_s is not None
            and options.silence_at_s <= t_s < options.silence_at_s + options.silence_s
        )
        self._receive(now_ns)
        if now_ns >= self._down_until_ns:
            self._receive_radio()
        if options.reboot_at_s is not None and not self._rebooted and t_s >= options.reboot_at_s:
            # Down for 2 s, then up with a fresh clock and the default streams.
            self._rebooted = True
            self.reboots += 1
            self._down_until_ns = now_ns + 2_000_000_000
            self._outbox.clear()
            self._boot(self._down_until_ns, 0)
        if now_ns >= self._down_until_ns and not self._muted:
            self._emit_due(now_ns)
            if options.garbage_every_s > 0 and now_ns >= self._next_garbage_ns:
                self._next_garbage_ns = now_ns + int(options.garbage_every_s * 1e9)
                self._send_garbage(now_ns)
        self._flush(now_ns)

    def _emit_due(self, now_ns: int) -> None:
        state: Optional[TrueState] = None
        for name, rate in self._rates_hz.items():
            if rate <= 0 or now_ns < self._next_due_ns[name]:
                continue
            period_ns = int(1e9 / rate)
            # Keep the schedule, but never try to catch up a backlog.
            self._next_due_ns[name] = max(self._next_due_ns[name] + period_ns, now_ns)
            if state is None:
                state = self.truth(now_ns)
            message = self._message(name, state, now_ns)
            if message is not None:
                self._queue(message, now_ns)
                if self._radio is not None and name in RADIO_STREAMS:
                    self._to_radio(message.pack(self._conn.mav))

    def _to_radio(self, buf: bytes) -> None:
        with contextlib.suppress(OSError):  # nobody on the radio's far end yet
            self._radio.write(buf)

    def _queue(self, message: Any, now_ns: int) -> None:
        if self._muted:
            return
        name = message.get_type()
        mav = self._conn.mav
        buf = message.pack(mav, force_mavlink1=self.options.mavlink1)
        mav.seq = (mav.seq + 1) % 256  # a lost packet still used its sequence number
        self.sent[name] = self.sent.get(name, 0) + 1
        if self._rng.random() < self.options.loss:
            self.dropped += 1
            return
        delay = int(self._rng.uniform(0.0, self.options.jitter_ms) * 1e6)
        self._outbox_seq += 1
        heapq.heappush(self._outbox, (now_ns + delay, self._outbox_seq, buf))

    def _flush(self, now_ns: int) -> None:
        while self._outbox and self._outbox[0][0] <= now_ns:
            _, _, buf = heapq.heappop(self._outbox)
            self._write(buf)

    def _write(self, buf: bytes) -> None:
        # Nobody listening yet (ICMP port unreachable): a radio link drops too.
        with contextlib.suppress(OSError):
            self._conn.write(buf)

    def _send_garbage(self, now_ns: int) -> None:
        noise = bytes(self._rng.getrandbits(8) for _ in range(self._rng.randint(8, 96)))
        self._write(noise)
        # And one frame whose CRC is wrong: a flipped bit on the wire.
        frame = bytearray(
            self._conn.mav.system_time_encode(0, self.boot_ns(now_ns) // 1_000_000).pack(
                self._conn.mav
            )
        )
        frame[-3] ^= 0x40
        self._write(bytes(frame))
        self.sent["GARBAGE"] = self.sent.get("GARBAGE", 0) + 1

    # -- input -------------------------------------------------------------------

    def _receive(self, now_ns: int) -> None:
        conn = self._conn
        while True:
            try:
                msg = conn.recv_msg()
            except OSError:
                return
            if msg is None:
                return
            if now_ns < self._down_until_ns:
                continue  # rebooting: deaf
            kind = msg.get_type()
            # A broadcast (no target system) is routed on to the radio, and what is
            # addressed to a system heard there.
            target = getattr(msg, "target_system", 0)
            broadcast = kind != "BAD_DATA" and (target == 0 or target in self._radio_systems)
            if self._radio is not None and broadcast:
                self._to_radio(msg.get_msgbuf())
                self.forwarded[kind] = self.forwarded.get(kind, 0) + 1
            if kind == "TIMESYNC" and msg.tc1 == 0 and self.options.answer_timesync:
                reply = conn.mav.timesync_encode(self.boot_ns(self._now_ns()), msg.ts1)
                self._queue(reply, now_ns)
                self.timesync_answers += 1
            elif kind == "COMMAND_LONG":
                self._command(msg, now_ns)

    def _receive_radio(self) -> None:
        """What the radio brings: a message addressed to another component of this
        vehicle (the companion's camera) is routed on to the companion, as an autopilot
        routes by target; the sender's system is remembered, for the way back."""
        while self._radio is not None:
            try:
                msg = self._radio.recv_msg()
            except OSError:
                return
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            self._radio_systems.add(msg.get_srcSystem())
            target = getattr(msg, "target_system", None)
            component = getattr(msg, "target_component", None)
            ours = target == self.options.system_id and component not in (None, 0, 1)
            if ours and not self._muted:
                self._write(msg.get_msgbuf())
                self.routed[kind] = self.routed.get(kind, 0) + 1

    def _command(self, msg: Any, now_ns: int) -> None:
        mav = self._conn.mav
        result = MAV_RESULT_UNSUPPORTED
        if msg.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _message_name(int(msg.param1))
            self.commands.append((int(msg.command), float(msg.param1), float(msg.param2)))
            if name is not None and self._supported(name):
                interval_us = float(msg.param2)
                if interval_us < 0:
                    self._rates_hz[name] = 0.0
                elif interval_us == 0:
                    defaults = default_rates_hz(self.options.profile, self.options.gimbal)
                    self._rates_hz[name] = defaults[name]
                else:
                    self._rates_hz[name] = 1e6 / interval_us
                self._next_due_ns[name] = now_ns
                result = MAV_RESULT_ACCEPTED
        elif msg.command == MAV_CMD_REQUEST_MESSAGE:
            name = _message_name(int(msg.param1))
            if name is not None and self._supported(name):
                message = self._message(name, self.truth(now_ns), now_ns)
                if message is not None:
                    self._queue(message, now_ns)
                    result = MAV_RESULT_ACCEPTED
        self._queue(mav.command_ack_encode(msg.command, result), now_ns)

    def _supported(self, name: str) -> bool:
        """Whether this profile and gimbal can send a message at all."""
        if name not in self._rates_hz:
            return False
        profile, gimbal = self.options.profile, self.options.gimbal
        if name == "ALTITUDE":
            return profile == "px4"
        if name == "TERRAIN_REPORT":
            return profile == "ardupilot"
        if name == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            return gimbal == "v2"
        if name in ("MOUNT_ORIENTATION", "MOUNT_STATUS"):
            return gimbal == "legacy"
        return True

    # -- messages ----------------------------------------------------------------

    def _message(self, name: str, state: TrueState, now_ns: int) -> Any:
        mav = self._conn.mav
        options = self.options
        boot_ms = self.boot_ns(now_ns) // 1_000_000
        lat_e7 = round(state.lat_deg * 1e7)
        lon_e7 = round(state.lon_deg * 1e7)
        vn, ve, vd = state.velocity_ned_m_s
        if name == "HEARTBEAT":
            autopilot = (
                mavutil.mavlink.MAV_AUTOPILOT_PX4
                if options.profile == "px4"
                else mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            )
            airborne = state.altitude_rel_m > 0.1
            return mav.heartbeat_encode(
                mavutil.mavlink.MAV_TYPE_QUADROTOR,
                autopilot,
                mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | (mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED if airborne else 0),
                3 if options.profile == "ardupilot" else 0,  # AUTO
                mavutil.mavlink.MAV_STATE_ACTIVE if airborne else mavutil.mavlink.MAV_STATE_STANDBY,
            )
        if name == "SYSTEM_TIME":
            return mav.system_time_encode(int(time.time() * 1e6), boot_ms)
        if name == "GLOBAL_POSITION_INT":
            return mav.global_position_int_encode(
                boot_ms,
                lat_e7,
                lon_e7,
                int(state.altitude_amsl_m * 1000),
                int(state.altitude_rel_m * 1000),
                int(vn * 100),
                int(ve * 100),
                int(vd * 100),
                int((state.yaw_deg % 360.0) * 100),
            )
        if name == "GPS_RAW_INT":
            noisy_alt_m = state.altitude_amsl_m + self._rng.gauss(0.0, 1.5)
            return mav.gps_raw_int_encode(
                self.boot_ns(now_ns) // 1000,
                3,
                lat_e7,
                lon_e7,
                int(noisy_alt_m * 1000),
                90,
                140,
                int(math.hypot(vn, ve) * 100),
                int((state.yaw_deg % 360.0) * 100),
                14,
            )
        if name == "ATTITUDE":
            angles = attitude(boot_ms, state.roll_deg, state.pitch_deg, state.yaw_deg)
            return mav.attitude_encode(**angles.as_kwargs())
        if name == "ATTITUDE_QUATERNION":
            w, x, y, z = state.attitude
            return mav.attitude_quaternion_encode(boot_ms, w, x, y, z, 0.0, 0.0, 0.0)
        if name == "SCALED_PRESSURE":
            pressure = pressure_hpa_at(state.altitude_amsl_m) + self._rng.gauss(
                0.0, options.baro_noise_hpa
            )
            return mav.scaled_pressure_encode(boot_ms, pressure, 0.0, 1500)
        if name == "DISTANCE_SENSOR":
            tilt = math.cos(math.radians(state.roll_deg)) * math.cos(math.radians(state.pitch_deg))
            slant_m = state.altitude_agl_m / max(tilt, 0.1)
            max_cm = int(options.rangefinder_max_m * 100)
            distance_cm = round(slant_m * 100) if slant_m * 100 < max_cm else max_cm + 1
            return mav.distance_sensor_encode(
                boot_ms,
                20,
                max_cm,
                max(0, distance_cm),
                mavutil.mavlink.MAV_DISTANCE_SENSOR_LASER,
                0,
                mavutil.mavlink.MAV_SENSOR_ROTATION_PITCH_270,
                255,
            )
        if name == "TERRAIN_REPORT":
            ground_amsl = state.altitude_amsl_m - state.altitude_agl_m
            return mav.terrain_report_encode(
                lat_e7, lon_e7, 100, ground_amsl, state.altitude_agl_m, 0, 504
            )
        if name == "HOME_POSITION":
            return mav.home_position_encode(
                round(self.flight.state(0.0).lat_deg * 1e7),
                round(self.flight.state(0.0).lon_deg * 1e7),
                int((state.altitude_amsl_m - state.altitude_rel_m) * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
            )
        if name == "ALTITUDE":
            tilt = math.cos(math.radians(state.roll_deg)) * math.cos(math.radians(state.pitch_deg))
            in_range = state.altitude_agl_m / max(tilt, 0.1) < options.rangefinder_max_m
            return mav.altitude_encode(
                self.boot_ns(now_ns) // 1000,
                state.altitude_amsl_m,
                state.altitude_amsl_m,
                state.altitude_rel_m,
                state.altitude_rel_m,
                float("nan"),  # PX4 has no terrain database
                state.altitude_agl_m if in_range else float("nan"),
            )
        if name == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            if options.mavlink1:
                return None  # id 285 does not fit a MAVLink 1 frame
            return mav.gimbal_device_attitude_status_encode(
                0,
                0,
                boot_ms,
                GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
                list(state.gimbal),
                0.0,
                0.0,
                0.0,
                0,
            )
        if name == "MOUNT_ORIENTATION":
            if options.mavlink1:
                return None
            return mav.mount_orientation_encode(
                boot_ms,
                state.gimbal_roll_deg,
                state.gimbal_pitch_deg,
                state.gimbal_yaw_deg,
                (state.yaw_deg + state.gimbal_yaw_deg) % 360.0,
            )
        if name == "MOUNT_STATUS":
            return mav.mount_status_encode(
                0,
                0,
                int(state.gimbal_pitch_deg * 100),
                int(state.gimbal_roll_deg * 100),
                int(state.gimbal_yaw_deg * 100),
            )
        return None


def _message_name(message_id: int) -> Optional[str]:
    entry = mavutil.mavlink.mavlink_map.get(message_id)
    return None if entry is None else entry.msgname


def run_in_thread(options: SimOptions) -> Tuple[SimAutopilot, threading.Thread]:
    """Start an autopilot on a daemon thread (tests and benchmarks); stop() ends it."""
    autopilot = SimAutopilot(options)
    autopilot.open()
    thread = threading.Thread(target=autopilot.run, name="sim-autopilot", daemon=True)
    thread.start()
    return autopilot, thread
