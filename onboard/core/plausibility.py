"""Plausibility gates: every telemetry value is checked before it enters a timeline.

A value the vehicle cannot have — not finite, outside the configured envelope
(AMSL, above ground, pressure), a latitude or longitude outside WGS-84, a
quaternion that is not one, or a height that changed faster than the
configured climb rate allows since the last value accepted — is rejected, and
counted by its reason; it never reaches a timeline, so it can neither be
read nor extrapolated from.

A rate gate that rejects every value after one bad value would lock the good
ones out for good: after ``REANCHOR_AFTER`` rejections in a row the gate takes
the new value as its anchor (the old one was the wrong one, or the link was
down while the vehicle climbed), and counts that too.

Pure: values and local times are arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

from onboard.sections import TelemetryConfig

#: Rejections in a row after which a rate gate takes the new value as its anchor.
REANCHOR_AFTER = 5
#: A quaternion whose norm is further than this from 1 is not an attitude.
QUATERNION_NORM_TOLERANCE = 0.1
#: Static pressure a flying vehicle can read (hPa): 10 km ISA is 264 hPa.
PRESSURE_RANGE_HPA = (100.0, 1100.0)
#: Heights whose rate of change is gated (ground_amsl is not: terrain under a
#: moving vehicle may step by its whole relief; a rangefinder's distance steps
#: at every roof edge).
RATE_GATED = ("altitude_amsl", "altitude_relative", "altitude_gps", "terrain")


@dataclass(frozen=True)
class Envelope:
    """What the vehicle can be: heights in metres, climb in m/s."""

    min_amsl_m: float
    max_amsl_m: float
    max_agl_m: float
    max_climb_rate_mps: float
    max_ground_speed_mps: float
    #: Two sources of one height (GLOBAL_POSITION_INT and ALTITUDE both give AMSL) and
    #: GPS noise differ by this much at the same instant without either being wrong.
    height_noise_m: float

    @classmethod
    def of(cls, config: TelemetryConfig) -> Envelope:
        return cls(
            min_amsl_m=config.min_amsl_m,
            max_amsl_m=config.max_amsl_m,
            max_agl_m=config.max_agl_m,
            max_climb_rate_mps=config.max_climb_rate_mps,
            max_ground_speed_mps=config.max_ground_speed_mps,
            height_noise_m=config.height_noise_m,
        )


def value_problem(channel: str, value: Tuple[float, ...], envelope: Envelope) -> Optional[str]:
    """Why ``value`` cannot be the vehicle's ``channel``, or None when it can."""
    if not all(math.isfinite(v) for v in value):
        return "not finite"
    if channel in ("position", "home"):
        lat, lon = value[0], value[1]
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return "outside WGS-84"
        if channel == "home" and not envelope.min_amsl_m <= value[2] <= envelope.max_amsl_m:
            return "AMSL outside the envelope"
        return None
    if channel in ("attitude", "gimbal"):
        norm = math.sqrt(sum(v * v for v in value))
        return None if abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE else "not a unit quaternion"
    if channel in ("altitude_amsl", "altitude_gps", "ground_amsl"):
        inside = envelope.min_amsl_m <= value[0] <= envelope.max_amsl_m
        return None if inside else "AMSL outside the envelope"
    if channel in ("altitude_relative", "terrain"):
        inside = -envelope.max_agl_m <= value[0] <= envelope.max_agl_m
        return None if inside else "height outside the envelope"
    if channel == "rangefinder":
        return None if 0.0 <= value[0] <= envelope.max_agl_m else "distance outside the envelope"
    if channel == "pressure":
        low, high = PRESSURE_RANGE_HPA
        return None if low <= value[0] <= high else "pressure outside the envelope"
    return None


#: GPS noise a position may jump by at one instant without being wrong.
POSITION_NOISE_M = 50.0
#: Degrees of longitude a metre is at most, where a vehicle is likely (80° of latitude):
#: a position is extrapolated no faster than the ground speed in these.
METRES_PER_DEGREE_AT_80 = 19_400.0


class _RateGate:
    """The last accepted value of one channel, and the rejections since."""

    def __init__(self) -> None:
        self.anchor: Optional[Tuple[int, Tuple[float, ...]]] = None
        self.in_row = 0


class Gates:
    """Every channel's gate; :meth:`check` says whether a value may enter its timeline."""

    def __init__(self, envelope: Envelope) -> None:
        self.envelope = envelope
        self._rates: Dict[str, _RateGate] = {
            name: _RateGate() for name in (*RATE_GATED, "position")
        }
        #: Rejections by "channel: reason", and re-anchored rate gates by channel.
        self.rejected: Dict[str, int] = {}

    def _count(self, key: str) -> None:
        self.rejected[key] = self.rejected.get(key, 0) + 1

    def check(
        self,
        channel: str,
        value: Tuple[float, ...],
        t_local_ns: int,
        problem: Optional[str] = None,
    ) -> bool:
        """True when ``value`` may enter ``channel``'s timeline; a rejection is counted.
        ``problem``: what the message's decoder already found wrong with its fields."""
        problem = problem or value_problem(channel, value, self.envelope)
        if problem is not None:
            self._count(f"{channel}: {problem}")
            return False
        gate = self._rates.get(channel)
        if gate is None:
            return True
        if gate.anchor is not None:
            anchor_ns, anchor = gate.anchor
            seconds = abs(t_local_ns - anchor_ns) / 1e9
            if channel == "position":
                moved = _ground_distance_m(anchor, value)
                allowed = self.envelope.max_ground_speed_mps * seconds + POSITION_NOISE_M
                too_fast = "faster than the ground speed"
            else:
                moved = abs(value[0] - anchor[0])
                allowed = self.envelope.max_climb_rate_mps * seconds + self.envelope.height_noise_m
                too_fast = "faster than the climb rate"
            if moved > allowed:
                gate.in_row += 1
                if gate.in_row < REANCHOR_AFTER:
                    self._count(f"{channel}: {too_fast}")
                    return False
                self._count(f"{channel}: re-anchored after {REANCHOR_AFTER} rejections")
        gate.anchor = (t_local_ns, value)
        gate.in_row = 0
        return True


def _ground_distance_m(a: Tuple[float, ...], b: Tuple[float, ...]) -> float:
    """Metres between two (lat, lon) on the local tangent plane (ample for a gate)."""
    north = (b[0] - a[0]) * 111_320.0
    east = (b[1] - a[1]) * 111_320.0 * math.cos(math.radians((a[0] + b[0]) / 2.0))
    return math.hypot(north, east)
