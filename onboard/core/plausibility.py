"""Plausibility gates: every telemetry value is checked before it enters a timeline.

A value the vehicle cannot have — not finite, outside the configured envelope
(AMSL, above ground, pressure), a latitude or longitude outside WGS-84, a
quaternion that is not one, or a height that changed faster than the
configured climb rate allows since the last value accepted — is rejected, and
counted by its reason; it never reaches a timeline, so it can neither be
read nor extrapolated from.

A rate gate that rejects every value after one bad value would lock the good
ones out for good, so the gate re-anchors — takes a new value as its anchor
(the old one was the wrong one, or the link was down while the vehicle
climbed) and counts that too — but only on a **sustained, consistent**
sequence: ``REANCHOR_AFTER`` rejected values in a row, each consistent with the
one before it by the same rate limit, spanning at least ``REANCHOR_MIN_S``. A
burst of forged values (a teleport to 0, 0 five frames long, interleaved or
not) is not one; a GPS that really jumped keeps saying so for seconds. An
accepted value in between ends the sequence. After a re-anchor
:attr:`Gates.reanchored` says so, and the timeline is started anew: no value
is ever interpolated across the jump (frames in between were published at a
blend of the true and the forged position).

Pure: values and local times are arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

from onboard.sections import TelemetryConfig

#: Rejected values in a row, consistent with each other, after which a rate gate takes the
#: new value as its anchor — and no sooner than ``REANCHOR_MIN_S`` after the first of them.
REANCHOR_AFTER = 5
REANCHOR_MIN_S = 2.0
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
    if channel in ("rangefinder", "rangefinder_ardupilot"):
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
        #: The rejected sequence that may become the anchor: (first time, last time and
        #: value); ``in_row`` counts it.
        self.candidate: Optional[Tuple[int, int, Tuple[float, ...]]] = None


class Gates:
    """Every channel's gate; :meth:`check` says whether a value may enter its timeline."""

    def __init__(self, envelope: Envelope) -> None:
        self.envelope = envelope
        self._rates: Dict[str, _RateGate] = {
            name: _RateGate() for name in (*RATE_GATED, "position")
        }
        #: Rejections by "channel: reason", and re-anchored rate gates by channel.
        self.rejected: Dict[str, int] = {}
        #: Whether the value :meth:`check` just accepted re-anchored its channel (its
        #: timeline must start anew: nothing is interpolated across the jump).
        self.reanchored = False

    def count(self, key: str) -> None:
        """One more rejection of ``key`` ("channel: why")."""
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
        self.reanchored = False
        problem = problem or value_problem(channel, value, self.envelope)
        if problem is not None:
            self.count(f"{channel}: {problem}")
            return False
        gate = self._rates.get(channel)
        if gate is None:
            return True
        if gate.anchor is not None:
            too_fast = self._too_fast(channel, gate.anchor, (t_local_ns, value))
            if too_fast is not None:
                if not self._sustained(channel, gate, t_local_ns, value):
                    self.count(f"{channel}: {too_fast}")
                    return False
                self.count(f"{channel}: re-anchored after {REANCHOR_AFTER} rejections")
                self.reanchored = True
        gate.anchor = (t_local_ns, value)
        gate.in_row = 0
        gate.candidate = None
        return True

    def _too_fast(
        self,
        channel: str,
        before: Tuple[int, Tuple[float, ...]],
        after: Tuple[int, Tuple[float, ...]],
    ) -> Optional[str]:
        """Why ``after`` cannot follow ``before`` (faster than the vehicle), or None."""
        seconds = abs(after[0] - before[0]) / 1e9
        if channel == "position":
            moved = _ground_distance_m(before[1], after[1])
            allowed = self.envelope.max_ground_speed_mps * seconds + POSITION_NOISE_M
            return "faster than the ground speed" if moved > allowed else None
        moved = abs(after[1][0] - before[1][0])
        allowed = self.envelope.max_climb_rate_mps * seconds + self.envelope.height_noise_m
        return "faster than the climb rate" if moved > allowed else None

    def _sustained(
        self, channel: str, gate: _RateGate, t_local_ns: int, value: Tuple[float, ...]
    ) -> bool:
        """A rejected value joins the sequence that may re-anchor (or starts one, when it
        cannot follow the sequence's last); True when the sequence is long enough."""
        candidate = gate.candidate
        if candidate is None or self._too_fast(channel, candidate[1:], (t_local_ns, value)):
            gate.candidate = (t_local_ns, t_local_ns, value)
            gate.in_row = 1
        else:
            gate.candidate = (candidate[0], t_local_ns, value)
            gate.in_row += 1
        first_ns = gate.candidate[0]
        return gate.in_row >= REANCHOR_AFTER and t_local_ns - first_ns >= REANCHOR_MIN_S * 1e9


def _ground_distance_m(a: Tuple[float, ...], b: Tuple[float, ...]) -> float:
    """Metres between two (lat, lon) on the local tangent plane (ample for a gate)."""
    north = (b[0] - a[0]) * 111_320.0
    east = (b[1] - a[1]) * 111_320.0 * math.cos(math.radians((a[0] + b[0]) / 2.0))
    return math.hypot(north, east)
