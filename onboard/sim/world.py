"""The simulated world's truth: terrain, the scripted mission, and the state at any time.

One model for everyone who needs the truth: the simulated autopilot turns it
into MAVLink, the synthetic camera (a later issue) renders the ground from it,
and tests and benchmarks compare estimates against it. Deterministic: the same
seed gives the same flight. Times are seconds of flight time (``t_s``) here,
since this is a model, not a clock.

The mission: on the ground for 5 s, a 5 m/s climb to 40 m, a lawn-mower survey
of five 300 m legs at 8 m/s at altitudes between 10 and 120 m over a hill that
the rangefinder sees, the gimbal sweeping from nadir to 45° oblique and back on
the third leg, then home and down. The attitude follows the motion as a
multicopter's does: tilted into acceleration and against drag, heading along
the track.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.core.geometry import (
    Quaternion,
    camera_to_ned,
    off_nadir_deg,
    quat_from_euler,
    quat_from_euler_deg,
)

#: Home: a field near Tübingen, where the paper was written.
HOME_LAT_DEG = 48.5216
HOME_LON_DEG = 9.0576
HOME_AMSL_M = 340.0
EARTH_RADIUS_M = 6_378_137.0
GRAVITY_M_S2 = 9.80665

CRUISE_SPEED_M_S = 8.0
CLIMB_SPEED_M_S = 5.0
DRAG_PER_S = 0.35  # horizontal drag acceleration per m/s of airspeed
TILT_SMOOTHING_S = 1.0


@dataclass(frozen=True)
class Terrain:
    """Ground height above home's ground level: flat, with one smooth hill."""

    hill_north_m: float
    hill_east_m: float
    hill_height_m: float = 22.0
    hill_sigma_m: float = 45.0

    def height_m(self, north_m: float, east_m: float) -> float:
        d2 = (north_m - self.hill_north_m) ** 2 + (east_m - self.hill_east_m) ** 2
        return self.hill_height_m * math.exp(-d2 / (2.0 * self.hill_sigma_m**2))

    def heights_m(
        self, north_m: NDArray[np.float64], east_m: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """:meth:`height_m` for arrays of points (the camera's rays)."""
        d2 = (north_m - self.hill_north_m) ** 2 + (east_m - self.hill_east_m) ** 2
        heights: NDArray[np.float64] = self.hill_height_m * np.exp(
            -d2 / (2.0 * self.hill_sigma_m**2)
        )
        return heights


@dataclass(frozen=True)
class Waypoint:
    t_s: float
    north_m: float
    east_m: float
    altitude_rel_m: float  # above home's ground


@dataclass(frozen=True)
class TrueState:
    """The truth at one instant of flight time."""

    t_s: float
    north_m: float
    east_m: float
    altitude_rel_m: float  # above home (what GLOBAL_POSITION_INT.relative_alt means)
    ground_rel_m: float  # terrain under the vehicle, above home's ground
    lat_deg: float
    lon_deg: float
    altitude_amsl_m: float
    velocity_ned_m_s: Tuple[float, float, float]
    attitude: Quaternion  # body → NED
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    #: Gimbal angles, roll and pitch relative to the horizon, yaw relative to the nose.
    gimbal_pitch_deg: float
    gimbal_roll_deg: float
    gimbal_yaw_deg: float

    @property
    def altitude_agl_m(self) -> float:
        return self.altitude_rel_m - self.ground_rel_m

    @property
    def gimbal(self) -> Quaternion:
        """Gimbal protocol v2's quaternion: horizon-relative, yaw in the vehicle frame."""
        return quat_from_euler_deg(self.gimbal_roll_deg, self.gimbal_pitch_deg, self.gimbal_yaw_deg)

    def camera_to_ned(self, fixed_mount: bool = False) -> Quaternion:
        """The camera's attitude: stabilised gimbal, or fixed nadir-looking mount."""
        if fixed_mount:
            return camera_to_ned(self.attitude, quat_from_euler_deg(0.0, -90.0, 0.0), "body")
        return camera_to_ned(self.attitude, self.gimbal, "yaw_vehicle")

    def off_nadir_deg(self, fixed_mount: bool = False) -> float:
        return off_nadir_deg(self.camera_to_ned(fixed_mount))


def lat_lon_of(north_m: float, east_m: float) -> Tuple[float, float]:
    """The simulated world's latitude and longitude of a point north/east of home."""
    lat = HOME_LAT_DEG + math.degrees(north_m / EARTH_RADIUS_M)
    lon = HOME_LON_DEG + math.degrees(
        east_m / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG)))
    )
    return lat, lon


def _mission(rng: random.Random) -> Tuple[List[Waypoint], Tuple[float, float]]:
    """Waypoints at constant speed between them, and the oblique leg's time span."""
    points = [Waypoint(0.0, 0.0, 0.0, 0.0), Waypoint(5.0, 0.0, 0.0, 0.0)]

    def go(north_m: float, east_m: float, altitude_m: float) -> None:
        last = points[-1]
        horizontal = math.hypot(north_m - last.north_m, east_m - last.east_m)
        vertical = abs(altitude_m - last.altitude_rel_m)
        duration = max(horizontal / CRUISE_SPEED_M_S, vertical / CLIMB_SPEED_M_S, 0.1)
        points.append(Waypoint(last.t_s + duration, north_m, east_m, altitude_m))

    go(0.0, 0.0, 40.0)  # take-off: a 5 m/s climb
    leg_altitudes_m = [40.0, 70.0, 100.0, 120.0, 12.0]
    leg_length_m = 300.0
    spacing_m = 60.0 + rng.uniform(-5.0, 5.0)
    oblique = (0.0, 0.0)
    for leg, altitude_m in enumerate(leg_altitudes_m):
        east_m = leg * spacing_m
        start_north = 0.0 if leg % 2 == 0 else leg_length_m
        go(start_north, east_m, altitude_m)  # cross over, climbing or descending
        start_t = points[-1].t_s
        go(leg_length_m - start_north, east_m, altitude_m)
        if leg == 2:
            oblique = (start_t, points[-1].t_s)
    go(0.0, 0.0, 30.0)  # home
    go(0.0, 0.0, 0.0)  # land
    return points, oblique


class Flight:
    """The scripted flight; :meth:`state` is the truth at any flight time."""

    def __init__(self, seed: int = 0) -> None:
        rng = random.Random(seed)
        self.seed = seed
        self.waypoints, self._oblique_s = _mission(rng)
        # The hill sits under the first (40 m) and last (12 m) legs' neighbourhood.
        self.terrain = Terrain(hill_north_m=150.0 + rng.uniform(-20, 20), hill_east_m=30.0)
        self._wobble = [rng.uniform(0.0, 2.0 * math.pi) for _ in range(3)]

    @property
    def duration_s(self) -> float:
        return self.waypoints[-1].t_s

    @property
    def oblique_span_s(self) -> Tuple[float, float]:
        """When the gimbal sweeps from nadir to 45° and back."""
        return self._oblique_s

    def position(self, t_s: float) -> Tuple[float, float, float]:
        """(north, east, altitude above home) at t; held before the start and after the end."""
        points = self.waypoints
        if t_s <= points[0].t_s:
            p = points[0]
            return p.north_m, p.east_m, p.altitude_rel_m
        for a, b in zip(points, points[1:]):
            if t_s <= b.t_s:
                f = (t_s - a.t_s) / (b.t_s - a.t_s)
                return (
                    a.north_m + f * (b.north_m - a.north_m),
                    a.east_m + f * (b.east_m - a.east_m),
                    a.altitude_rel_m + f * (b.altitude_rel_m - a.altitude_rel_m),
                )
        p = points[-1]
        return p.north_m, p.east_m, p.altitude_rel_m

    def velocity(self, t_s: float, smoothing_s: float = 0.0) -> Tuple[float, float, float]:
        """NED velocity; smoothed over ±smoothing_s (a real airframe cannot turn in no time)."""
        h = max(smoothing_s, 1e-3)
        n0, e0, a0 = self.position(t_s - h)
        n1, e1, a1 = self.position(t_s + h)
        return ((n1 - n0) / (2 * h), (e1 - e0) / (2 * h), -(a1 - a0) / (2 * h))

    def _heading_rad(self, t_s: float) -> float:
        # Along the smoothed track; while hovering or climbing straight up,
        # the heading of the last horizontal motion (or north).
        probe = t_s
        while probe >= 0.0:
            vn, ve, _ = self.velocity(probe, TILT_SMOOTHING_S)
            if math.hypot(vn, ve) > 0.5:
                return math.atan2(ve, vn)
            probe -= 2.0
        return 0.0

    def state(self, t_s: float) -> TrueState:
        north, east, altitude_rel = self.position(t_s)
        velocity = self.velocity(t_s)
        yaw = self._heading_rad(t_s)
        smooth = self.velocity(t_s, TILT_SMOOTHING_S)
        before = self.velocity(t_s - TILT_SMOOTHING_S / 2, TILT_SMOOTHING_S)
        after = self.velocity(t_s + TILT_SMOOTHING_S / 2, TILT_SMOOTHING_S)
        # Horizontal specific force the rotors must give: acceleration plus drag.
        force_n = (after[0] - before[0]) / TILT_SMOOTHING_S + DRAG_PER_S * smooth[0]
        force_e = (after[1] - before[1]) / TILT_SMOOTHING_S + DRAG_PER_S * smooth[1]
        forward = force_n * math.cos(yaw) + force_e * math.sin(yaw)
        right = -force_n * math.sin(yaw) + force_e * math.cos(yaw)
        airborne = altitude_rel > 0.05
        w0, w1, _w2 = self._wobble
        wobble = (
            (
                0.6 * math.sin(2 * math.pi * 0.31 * t_s + w0),
                0.5 * math.sin(2 * math.pi * 0.23 * t_s + w1),
            )
            if airborne
            else (0.0, 0.0)
        )
        pitch = -math.atan2(forward, GRAVITY_M_S2) + math.radians(wobble[1])
        roll = math.atan2(right, GRAVITY_M_S2) + math.radians(wobble[0])
        attitude = quat_from_euler(roll, pitch, yaw)
        start, end = self._oblique_s
        gimbal_pitch = -90.0
        if start < t_s < end:
            # Nadir → 45° oblique → nadir, smoothly over the leg.
            gimbal_pitch = -90.0 + 45.0 * 0.5 * (
                1.0 - math.cos(2 * math.pi * (t_s - start) / (end - start))
            )
        lat, lon = lat_lon_of(north, east)
        return TrueState(
            t_s=t_s,
            north_m=north,
            east_m=east,
            altitude_rel_m=altitude_rel,
            ground_rel_m=self.terrain.height_m(north, east),
            lat_deg=lat,
            lon_deg=lon,
            altitude_amsl_m=HOME_AMSL_M + altitude_rel,
            velocity_ned_m_s=velocity,
            attitude=attitude,
            roll_deg=math.degrees(roll),
            pitch_deg=math.degrees(pitch),
            yaw_deg=math.degrees(yaw),
            gimbal_pitch_deg=gimbal_pitch,
            gimbal_roll_deg=0.0,
            gimbal_yaw_deg=0.0,
        )
