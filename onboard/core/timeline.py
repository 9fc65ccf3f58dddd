"""Timelines: bounded histories of stamped values, read at any local instant.

A frame's exposure rarely coincides with a telemetry message, so every
quantity is kept as a short history in local time and read by interpolation:
linear for positions and altitudes, slerp for attitudes. Beyond the newest
sample a value is extrapolated along its last step for at most
``max_extrapolation_ns`` (and, where a timeline has a ``max_rate_per_s``, no
faster than that), and never further: past that limit (or before the oldest
sample) there is no value, rather than a guess.

Pure: samples and instants are arguments, integer nanoseconds.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from typing import Generic, List, Optional, Tuple, TypeVar

from onboard.core.geometry import Quaternion, quat_normalize, slerp

V = TypeVar("V")


@dataclass(frozen=True)
class Reading(Generic[V]):
    """A value read from a timeline at an instant."""

    value: V
    #: Instant minus the newest sample at or before it (0 when interpolated exactly).
    age_ns: int
    #: True when the instant lies past the newest sample (extrapolated).
    extrapolated: bool


class _Timeline(Generic[V]):
    """Samples kept sorted by time; the oldest dropped beyond ``capacity``."""

    def __init__(
        self,
        capacity: int = 1024,
        max_extrapolation_ns: int = 200_000_000,
        max_rate_per_s: Optional[float] = None,
    ) -> None:
        if capacity < 2:
            raise ValueError("a timeline needs room for two samples")
        self._capacity = capacity
        self._max_extrapolation_ns = max_extrapolation_ns
        #: Beyond the newest sample a value moves at most this much a second (None: along
        #: its last step, however steep: two samples a millisecond apart make a steep one).
        self._max_rate_per_s = max_rate_per_s
        self._times: List[int] = []
        self._values: List[V] = []

    def __len__(self) -> int:
        return len(self._times)

    def clear(self) -> None:
        self._times.clear()
        self._values.clear()

    def latest(self) -> Optional[Tuple[int, V]]:
        return (self._times[-1], self._values[-1]) if self._times else None

    def held(self, t_ns: int) -> Optional[Tuple[int, V]]:
        """The newest sample at or before ``t_ns`` as it was (no interpolation: a state
        such as "landed" holds until the next sample says otherwise)."""
        index = bisect.bisect_right(self._times, t_ns)
        return (self._times[index - 1], self._values[index - 1]) if index else None

    def run_start(self, t_ns: int) -> Optional[int]:
        """When the value held at ``t_ns`` (the newest sample at or before it) was first
        sampled after a different one: the time of a change such as armed → disarmed.
        None when no sample is held there, or when every older sample held has the same
        value (what came before is not known)."""
        index = bisect.bisect_right(self._times, t_ns) - 1
        if index < 0:
            return None
        value = self._values[index]
        while index > 0 and self._values[index - 1] == value:
            index -= 1
        return self._times[index] if index > 0 else None

    def between(self, after_ns: int, until_ns: int) -> List[V]:
        """The values of the samples in (``after_ns``, ``until_ns``]."""
        start = bisect.bisect_right(self._times, after_ns)
        end = bisect.bisect_right(self._times, until_ns)
        return self._values[start:end]

    def add(self, t_ns: int, value: V) -> None:
        """Insert a sample; a sample at a time already held replaces it."""
        times = self._times
        if not times or t_ns > times[-1]:
            times.append(t_ns)
            self._values.append(value)
        else:
            # Jitter reorders messages: insert in place.
            index = bisect.bisect_left(times, t_ns)
            if index < len(times) and times[index] == t_ns:
                self._values[index] = value
            else:
                times.insert(index, t_ns)
                self._values.insert(index, value)
        if len(times) > self._capacity:
            del times[0]
            del self._values[0]

    def at(self, t_ns: int) -> Optional[Reading[V]]:
        """The value at ``t_ns``, or None outside what the samples support."""
        times = self._times
        if not times or t_ns < times[0]:
            return None
        index = bisect.bisect_right(times, t_ns)
        if index == len(times):
            age = t_ns - times[-1]
            if age == 0 or len(times) == 1:
                if age > self._max_extrapolation_ns:
                    return None
                return Reading(self._values[-1], age, age > 0)
            if age > self._max_extrapolation_ns:
                return None
            t0, t1 = times[-2], times[-1]
            fraction = (t_ns - t0) / (t1 - t0)
            value = self._blend(self._values[-2], self._values[-1], fraction)
            if self._max_rate_per_s is not None:
                value = self._bound(self._values[-1], value, self._max_rate_per_s * age / 1e9)
            return Reading(value, age, True)
        t0, t1 = times[index - 1], times[index]
        fraction = (t_ns - t0) / (t1 - t0)
        return Reading(
            self._blend(self._values[index - 1], self._values[index], fraction), t_ns - t0, False
        )

    def _blend(self, a: V, b: V, fraction: float) -> V:
        raise NotImplementedError

    def _bound(self, newest: V, value: V, limit: float) -> V:
        """``value`` moved back to within ``limit`` of ``newest``."""
        raise NotImplementedError


Vector = Tuple[float, ...]


class VectorTimeline(_Timeline[Vector]):
    """Tuples of floats (one or more components), interpolated linearly."""

    def _blend(self, a: Vector, b: Vector, fraction: float) -> Vector:
        return tuple(p + fraction * (q - p) for p, q in zip(a, b))

    def _bound(self, newest: Vector, value: Vector, limit: float) -> Vector:
        return tuple(min(max(v, n - limit), n + limit) for n, v in zip(newest, value))


class QuaternionTimeline(_Timeline[Quaternion]):
    """Attitudes, interpolated by slerp."""

    def add(self, t_ns: int, value: Quaternion) -> None:
        super().add(t_ns, quat_normalize(value))

    def _blend(self, a: Quaternion, b: Quaternion, fraction: float) -> Quaternion:
        return slerp(a, b, fraction)
