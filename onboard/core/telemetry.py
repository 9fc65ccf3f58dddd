"""The vehicle state at any local instant, from the messages the autopilot sent.

:class:`Telemetry` takes decoded messages with their arrival times (through
the table in :mod:`onboard.core.mavlink_map`) and TIMESYNC exchanges (through
:class:`onboard.core.clock.ClockSync`), keeps one timeline per quantity in
local time, and answers :meth:`Telemetry.state_at` for a frame's exposure
instant.

Altitude above ground: the first fresh source in the configured priority —
a down rangefinder within its range (corrected for tilt), terrain clearance,
height above home, height above the ground pressure taken at start. Every
value carries its source and its age.

Pure: no sockets and no clock; the adapters pass every time in.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Optional, Tuple

from onboard.core.clock import ClockEstimate, ClockSync
from onboard.core.geometry import (
    camera_to_ned,
    off_nadir_deg,
    quat_from_euler_deg,
    quat_to_euler,
)
from onboard.core.georef import meters_per_degree
from onboard.core.isa import height_above_reference_m
from onboard.core.mavlink_map import Observation, observations
from onboard.core.plausibility import METRES_PER_DEGREE_AT_80, RATE_GATED, Envelope, Gates
from onboard.core.timeline import QuaternionTimeline, Reading, VectorTimeline
from onboard.sections import CameraConfig, TelemetryConfig
from onboard.types import Quaternion, Sourced, VehicleState

#: A TERRAIN_REPORT taken this close to home gives the ground's height at home.
HOME_RADIUS_M = 10.0
#: A TERRAIN_REPORT further than this from the vehicle's position is of another place (an
#: answer to a ground station's TERRAIN_CHECK): its height is not the vehicle's. The
#: vehicle's own reports lie within a metre, or the distance flown since the position.
PLACE_RADIUS_M = 10.0

#: The vehicle's ground state, read as held (not interpolated): see _landed_age_ns.
_STATE_CHANNELS = ("landed", "land_complete", "armed")
_SCALAR_CHANNELS = (
    *_STATE_CHANNELS,
    "position",
    "altitude_amsl",
    "altitude_relative",
    "altitude_gps",
    "rangefinder",
    "rangefinder_ardupilot",
    "terrain",
    "ground_amsl",
    "pressure",
)


#: A message without a time of its own that arrives within this of a timed one came in
#: the same group (ArduPilot sends TERRAIN_REPORT after SYSTEM_TIME and
#: GLOBAL_POSITION_INT): it was delayed as much. A link that delivers a second of
#: reports in one burst would otherwise stamp five heights within 20 ms, a slope of
#: 60 m/s that extrapolation carries on.
UNTIMED_GROUP_NS = 50_000_000
#: An EXTENDED_SYS_STATE or a disarmed HEARTBEAT is believed this long (autopilots send
#: them at 1-5 Hz): a stream that stopped must not hold a vehicle that took off at 0 m.
LANDED_MAX_AGE_NS = 3_000_000_000
#: A disarm while the rangefinder said more than this is a disarm in flight (a motor stop,
#: a crash): "disarmed" is then no evidence of being on the ground. Well above a
#: rangefinder's own height on the ground (0.1-0.4 m) and a landing gear's.
DISARMED_AIRBORNE_M = 3.0


def rangefinder_in_range(value: Tuple[float, ...], rangefinder_max_m: float) -> bool:
    """Whether a rangefinder sample (distance, min, max) is a distance: strictly inside the
    sensor's range and below ``rangefinder_max_m`` (a reading at the sensor's limit is
    "nothing in range", not a distance)."""
    distance_m, min_m, max_m = value
    return min_m < distance_m < min(max_m, rangefinder_max_m)


def lookahead_ns(config: TelemetryConfig) -> int:
    """How far past an instant a whole log's telemetry is read: ``max_age_ms``. A log read
    whole (imported, or replayed for a frame no service saw in flight) holds the samples
    after an instant too: between two its state is interpolated, where the service in
    flight could only extrapolate (at most ``max_extrapolation_ms``) — a 2 Hz link's log
    holds a height at every instant; that flight had none fresh for half of each second.
    No further: what the log learns later (home's terrain, taken when the vehicle comes
    back to it) would be applied to instants before it; twice as far made a real
    quadplane's height 2.0 m off before its landing."""
    return int(config.max_age_ms * 1e6)


class Telemetry:
    """Timelines of every quantity, and the vehicle state read from them."""

    def __init__(self, config: TelemetryConfig, camera: CameraConfig) -> None:
        self.config = config
        self.camera = camera
        self.clock = ClockSync()
        history = max(2, int(config.history_s * 50))
        extrapolation_ns = int(config.max_extrapolation_ms * 1e6)
        self._extrapolation_ns = extrapolation_ns
        self._max_age_ns = int(config.max_age_ms * 1e6)
        self.gates = Gates(Envelope.of(config))
        # Heights are extrapolated no faster than the vehicle can climb.
        rates = dict.fromkeys(RATE_GATED, config.max_climb_rate_mps)
        # A position no faster than the ground speed, in degrees of the narrowest longitude.
        rates["position"] = config.max_ground_speed_mps / METRES_PER_DEGREE_AT_80
        self._vectors: Dict[str, VectorTimeline] = {
            name: VectorTimeline(history, extrapolation_ns, rates.get(name))
            for name in _SCALAR_CHANNELS
        }
        self._attitude = QuaternionTimeline(history, extrapolation_ns)
        self._gimbal = QuaternionTimeline(history, extrapolation_ns)
        self._gimbal_frame: Optional[str] = None
        self._ground_pressures: List[float] = []
        self.ground_pressure_hpa: Optional[float] = None
        self.home: Optional[Tuple[float, ...]] = None
        #: The terrain's height at home (a TERRAIN_REPORT taken there), the datum that
        #: turns the relative altitude into height above the terrain.
        self.home_ground_amsl_m: Optional[float] = None
        self.counts: Dict[str, int] = {}
        #: (arrival, delay) of the newest timed message: see _untimed_local_ns.
        self._group: Optional[Tuple[int, int]] = None
        self._fixed_mount: Optional[Quaternion] = (
            quat_from_euler_deg(camera.fixed_roll_deg, camera.fixed_pitch_deg, camera.fixed_yaw_deg)
            if camera.mount == "fixed"
            else None
        )

    # -- input ---------------------------------------------------------------

    def clock_estimate(self, now_ns: Optional[int] = None) -> Optional[ClockEstimate]:
        return self.clock.estimate(now_ns)

    def to_local_ns(self, remote_ns: Optional[int], arrival_local_ns: int) -> int:
        """A message time in local time; its arrival when the clock is not known yet."""
        if remote_ns is None:
            return arrival_local_ns
        estimate = self.clock.estimate(arrival_local_ns)
        if estimate is None:
            return arrival_local_ns
        local = estimate.to_local_ns(remote_ns)
        # A message cannot have been sent after it arrived: an estimate not yet
        # settled must not stamp it in the future.
        return min(local, arrival_local_ns)

    def handle(self, msg_type: str, msg: Any, arrival_local_ns: int) -> int:
        """Take one decoded message; returns how many observations it gave."""
        self.counts[msg_type] = self.counts.get(msg_type, 0) + 1
        boot_ms = getattr(msg, "time_boot_ms", None)
        if isinstance(boot_ms, int) and boot_ms > 0:
            self.clock.add_message_time(boot_ms * 1_000_000, arrival_local_ns)
            self._note_delay(boot_ms * 1_000_000, arrival_local_ns)
        found = observations(msg_type, msg)
        for observation in found:
            if observation.remote_ns is None:
                t_local_ns = self._untimed_local_ns(arrival_local_ns)
            else:
                t_local_ns = self._note_delay(observation.remote_ns, arrival_local_ns)
            self._store(observation, t_local_ns)
        return len(found)

    def _note_delay(self, remote_ns: int, arrival_local_ns: int) -> int:
        """A timed message's local time; its delay is kept for the untimed ones after it."""
        t_local_ns = self.to_local_ns(remote_ns, arrival_local_ns)
        self._group = (arrival_local_ns, arrival_local_ns - t_local_ns)
        return t_local_ns

    def _untimed_local_ns(self, arrival_local_ns: int) -> int:
        """The local time of a message without its own (TERRAIN_REPORT, RANGEFINDER):
        where a timed message arrived within UNTIMED_GROUP_NS before it, the two were
        sent together and it was delayed as much; else its arrival."""
        if self._group is not None:
            group_arrival_ns, delay_ns = self._group
            if 0 <= arrival_local_ns - group_arrival_ns <= UNTIMED_GROUP_NS:
                return arrival_local_ns - delay_ns
        return arrival_local_ns

    def _store(self, observation: Observation, t_local_ns: int) -> None:
        channel = observation.channel
        if observation.where is not None and not self._below_vehicle(observation.where, t_local_ns):
            self.gates.count(f"{channel}: a report of another place")
            return
        if not self.gates.check(channel, observation.value, t_local_ns, observation.problem):
            return
        if self.gates.reanchored and channel in self._vectors:
            # A sustained jump was taken: the timeline starts at it, so that no frame is
            # stamped with a blend of the positions before and after it.
            self._vectors[channel].clear()
        if channel == "attitude":
            self._attitude.add(t_local_ns, _quaternion(observation.value))
        elif channel == "gimbal":
            self._gimbal.add(t_local_ns, _quaternion(observation.value))
            self._gimbal_frame = observation.frame
        elif channel == "home":
            self.home = observation.value
        elif channel == "ground_amsl" and self._at_home(observation.value[1:]):
            # The terrain database's height at home: the datum of the relative altitude.
            self.home_ground_amsl_m = observation.value[0]
            self._vectors[channel].add(t_local_ns, observation.value)
        else:
            if channel == "pressure" and self.ground_pressure_hpa is None:
                self._ground_pressures.append(observation.value[0])
                if len(self._ground_pressures) >= self.config.ground_pressure_samples:
                    count = len(self._ground_pressures)
                    self.ground_pressure_hpa = sum(self._ground_pressures) / count
            self._vectors[channel].add(t_local_ns, observation.value)

    def _below_vehicle(self, lat_lon: Tuple[float, float], t_ns: int) -> bool:
        """Whether a value of the place ``lat_lon`` is of the ground below the vehicle (its
        position at ``t_ns`` within PLACE_RADIUS_M; True before any position)."""
        known = self._vectors["position"].held(t_ns)
        if known is None:
            return True
        per_deg_north, per_deg_east = meters_per_degree(known[1][0])
        north = (lat_lon[0] - known[1][0]) * per_deg_north
        east = (lat_lon[1] - known[1][1]) * per_deg_east
        return math.hypot(north, east) <= PLACE_RADIUS_M

    def _at_home(self, lat_lon: Tuple[float, ...]) -> bool:
        if self.home is None or len(lat_lon) < 2:
            return False
        per_deg_north, per_deg_east = meters_per_degree(self.home[0])
        north = (lat_lon[0] - self.home[0]) * per_deg_north
        east = (lat_lon[1] - self.home[1]) * per_deg_east
        return math.hypot(north, east) <= HOME_RADIUS_M

    def add_timesync(self, sent_local_ns: int, remote_ns: int, received_local_ns: int) -> bool:
        return self.clock.add_timesync(sent_local_ns, remote_ns, received_local_ns)

    # -- output --------------------------------------------------------------

    def lags(self, t_local_ns: int) -> bool:
        """True while attitude is streaming but has not yet reached ``t_local_ns``: a short
        wait makes the state there interpolated. False once it has, and also when there is
        no attitude, or none recent enough that waiting could help."""
        latest = self._attitude.latest()
        if latest is None or latest[0] >= t_local_ns:
            return False
        return t_local_ns - latest[0] <= self._extrapolation_ns

    def _lookup(self, timeline: Any, t_ns: int) -> Tuple[Optional[Reading[Any]], bool]:
        """(reading, fresh): past the extrapolation limit, the newest sample held, not fresh."""
        reading = timeline.at(t_ns)
        if reading is None:
            latest = timeline.latest()
            if latest is None or latest[0] > t_ns:
                return None, False
            return Reading(latest[1], t_ns - latest[0], True), False
        return reading, reading.age_ns <= self._max_age_ns

    def _read(
        self, channel: str, t_ns: int, stale: List[str]
    ) -> Optional[Tuple[Tuple[float, ...], int]]:
        reading, fresh = self._lookup(self._vectors[channel], t_ns)
        if reading is None:
            return None
        if not fresh:
            stale.append(channel)
            return None
        return reading.value, reading.age_ns

    def _altitude_candidates(
        self, t_ns: int, attitude: Optional[Quaternion]
    ) -> List[Tuple[Sourced, bool]]:
        """(candidate, fresh and valid) for every configured source that has data."""
        found: List[Tuple[Sourced, bool]] = []
        for source in self.config.altitude_priority:
            reading, fresh = self._lookup(self._vectors[_SOURCE_CHANNEL[source]], t_ns)
            if source == "rangefinder" and self._vectors["rangefinder"].latest() is None:
                # ArduPilot's own RANGEFINDER, where no DISTANCE_SENSOR was ever heard.
                reading, fresh = self._lookup(self._vectors["rangefinder_ardupilot"], t_ns)
            if reading is None:
                continue
            value: float
            if source == "rangefinder":
                distance_m = reading.value[0]
                valid = rangefinder_in_range(reading.value, self.config.rangefinder_max_m)
                tilt = 1.0
                if attitude is not None:
                    roll, pitch, _ = quat_to_euler(attitude)
                    tilt = math.cos(roll) * math.cos(pitch)
                value = distance_m * tilt
                fresh = fresh and valid
            elif source == "terrain":
                value = reading.value[0]
                # As the autopilot computes it, and timestamped (the report is not): the
                # height above home less the rise of the ground since home. GPS AMSL
                # less the ground carries the GPS's metres of error (6.4 m after
                # landing, where the autopilot said 0).
                ground, ground_fresh = self._lookup(self._vectors["ground_amsl"], t_ns)
                relative, relative_fresh = self._lookup(self._vectors["altitude_relative"], t_ns)
                home_ground = self.home_ground_amsl_m
                if (
                    home_ground is not None
                    and ground is not None
                    and relative is not None
                    and ground_fresh
                    and relative_fresh
                ):
                    value = relative.value[0] - (ground.value[0] - home_ground)
                    reading = Reading(reading.value, max(ground.age_ns, relative.age_ns), False)
            elif source == "barometric":
                if self.ground_pressure_hpa is None:
                    continue
                value = height_above_reference_m(reading.value[0], self.ground_pressure_hpa)
            else:
                value = reading.value[0]
            # Composed or tilt-corrected heights are checked again: inputs within their
            # own envelopes can still compose to a height no vehicle flies at.
            plausible = abs(value) <= self.config.max_agl_m
            found.append((Sourced(value, source, reading.age_ns), fresh and plausible))
        return found

    def _landed_age_ns(self, t_ns: int) -> Optional[int]:
        """How long the vehicle has been said to be on the ground at ``t_ns``, or None
        where it is not. In this order: the newest EXTENDED_SYS_STATE of the last
        LANDED_MAX_AGE_NS; the newest HEARTBEAT of that time saying disarmed (no autopilot
        flies with its motors disarmed; 2016's ArduPlane sat disarmed on the runway for
        eight minutes) unless the disarm came in flight (:meth:`_disarmed_in_flight`);
        a "Land complete" with no armed HEARTBEAT after it."""
        report = self._vectors["landed"].held(t_ns)
        if report is not None and t_ns - report[0] <= LANDED_MAX_AGE_NS:
            return t_ns - report[0] if report[1][0] == 1.0 else None
        heartbeat = self._vectors["armed"].held(t_ns)
        fresh = heartbeat is not None and t_ns - heartbeat[0] <= LANDED_MAX_AGE_NS
        disarmed = heartbeat is not None and fresh and heartbeat[1][0] == 0.0
        if heartbeat is not None and disarmed and not self._disarmed_in_flight(t_ns):
            return t_ns - heartbeat[0]
        complete = self._vectors["land_complete"].held(t_ns)
        if complete is None:
            return None
        armed = self._vectors["armed"].between(complete[0], t_ns)
        return None if any(value[0] == 1.0 for value in armed) else t_ns - complete[0]

    def _disarmed_in_flight(self, t_ns: int) -> bool:
        """Whether the disarm held at ``t_ns`` came while the rangefinder said the vehicle
        was up: its distance at the disarm above DISARMED_AIRBORNE_M (in range, or at or
        past its maximum: nothing below within reach). Only the rangefinder measures the
        height: the height above home is metres off where the ground is not home's (5.6 m
        after a real landing), and a home reset after a landing jumps it. False where no
        armed HEARTBEAT precedes the disarmed ones held (the vehicle has not flown in this
        history) or no rangefinder sample is near the disarm. Autopilots that send
        EXTENDED_SYS_STATE say "in air" themselves, before this is asked."""
        disarmed_ns = self._vectors["armed"].run_start(t_ns)
        if disarmed_ns is None:
            return False
        for channel in ("rangefinder", "rangefinder_ardupilot"):
            reading = self._vectors[channel].at(disarmed_ns)
            if reading is not None and reading.age_ns <= self._max_age_ns:
                return reading.value[0] > DISARMED_AIRBORNE_M
        return False

    def state_at(self, t_local_ns: int) -> VehicleState:
        """The vehicle's state at a local instant, from the data that supports it; nothing
        at all while the clock is unsynchronised (its drift beyond ±500 ppm): every value
        was stamped by a broken fit."""
        estimate = self.clock.estimate(t_local_ns)
        if estimate is not None and self.clock.implausible_drift is not None:
            return _unsynchronised(t_local_ns)
        stale: List[str] = []
        attitude_reading, attitude_fresh = self._lookup(self._attitude, t_local_ns)
        attitude: Optional[Quaternion] = None
        attitude_age: Optional[int] = None
        if attitude_reading is not None:
            if attitude_fresh:
                attitude, attitude_age = attitude_reading.value, attitude_reading.age_ns
            else:
                stale.append("attitude")

        candidates = self._altitude_candidates(t_local_ns, attitude)
        landed_age_ns = self._landed_age_ns(t_local_ns)
        if landed_age_ns is not None:
            # On the ground the camera is at its mount's height: 0 m, whatever a
            # barometer's drift or the terrain database says (-2.6 m after a landing).
            candidates.insert(0, (Sourced(0.0, "landed", landed_age_ns), True))
        chosen = next((c for c, ok in candidates if ok), None)
        null_reason: Optional[str] = None
        if chosen is None:
            null_reason = "none received"
            if candidates:
                stale.append("altitude_agl")
                implausible = all(abs(c.value) > self.config.max_agl_m for c, _ in candidates)
                null_reason = "implausible" if implausible else "stale"

        def scalar(channel: str) -> Optional[float]:
            read = self._read(channel, t_local_ns, stale)
            return None if read is None else read[0][0]

        position = self._read("position", t_local_ns, stale)

        gimbal: Optional[Quaternion] = None
        gimbal_frame: Optional[str] = None
        gimbal_age: Optional[int] = None
        if self._fixed_mount is not None:
            gimbal, gimbal_frame, gimbal_age = self._fixed_mount, "body", 0
        else:
            gimbal_reading, gimbal_fresh = self._lookup(self._gimbal, t_local_ns)
            if gimbal_reading is not None:
                if gimbal_fresh:
                    gimbal, gimbal_age = gimbal_reading.value, gimbal_reading.age_ns
                    gimbal_frame = self._gimbal_frame
                else:
                    stale.append("gimbal")

        camera: Optional[Quaternion] = None
        if gimbal is not None and gimbal_frame is not None:
            if gimbal_frame == "yaw_earth":
                camera = camera_to_ned(attitude or (1.0, 0.0, 0.0, 0.0), gimbal, gimbal_frame)
            elif attitude is not None:
                camera = camera_to_ned(attitude, gimbal, gimbal_frame)

        return VehicleState(
            t_local_ns=t_local_ns,
            t_boot_ns=None if estimate is None else t_local_ns - estimate.offset_at(t_local_ns),
            altitude_agl=chosen,
            altitude_candidates=tuple(c for c, _ in candidates),
            altitude_relative_m=scalar("altitude_relative"),
            altitude_amsl_m=scalar("altitude_amsl"),
            altitude_gps_m=scalar("altitude_gps"),
            lat_deg=None if position is None else position[0][0],
            lon_deg=None if position is None else position[0][1],
            attitude=attitude,
            attitude_age_ns=attitude_age,
            gimbal=gimbal,
            gimbal_frame=gimbal_frame,
            gimbal_age_ns=gimbal_age,
            camera_to_ned=camera,
            off_nadir_deg=None if camera is None else off_nadir_deg(camera),
            stale=tuple(stale),
            altitude_null_reason=null_reason,
        )


_SOURCE_CHANNEL = {
    "rangefinder": "rangefinder",
    "terrain": "terrain",
    "relative": "altitude_relative",
    "barometric": "pressure",
}


def _unsynchronised(t_local_ns: int) -> VehicleState:
    return VehicleState(
        t_local_ns=t_local_ns,
        t_boot_ns=None,
        altitude_agl=None,
        altitude_candidates=(),
        altitude_relative_m=None,
        altitude_amsl_m=None,
        altitude_gps_m=None,
        lat_deg=None,
        lon_deg=None,
        attitude=None,
        attitude_age_ns=None,
        gimbal=None,
        gimbal_frame=None,
        gimbal_age_ns=None,
        camera_to_ned=None,
        off_nadir_deg=None,
        stale=("clock",),
        altitude_null_reason="unsynchronised",
    )


def _quaternion(value: Tuple[float, ...]) -> Quaternion:
    return (value[0], value[1], value[2], value[3])
