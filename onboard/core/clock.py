"""The autopilot's clock against ours: offset and drift, from TIMESYNC or message times.

The autopilot stamps its messages in its own time since boot
(``time_boot_ms``); frames are stamped in our CLOCK_MONOTONIC. This module
keeps the map ``local = remote + offset(local)`` with ``offset(local) =
offset_ns + drift · (local - reference)``.

- **TIMESYNC** (preferred): we send ``ts1`` = our time, the autopilot answers
  with ``tc1`` = its time. The offset of one exchange is the midpoint of the
  round trip minus ``tc1``; its error is at most half the round trip, so the
  samples with the smallest round trips win (min-RTT filter): the best
  exchange of the last ``recent_ns`` gives the offset, and a line through the
  lowest-round-trip share of the window gives the drift.
- **Message times** (fallback, when the autopilot does not answer TIMESYNC):
  ``arrival - time_boot`` is the offset plus the one-way latency, never less;
  the lower envelope over the window is the estimate.
- **Reboot**: the autopilot's time going back by more than
  ``reboot_backstep_ns``, in ``REBOOT_CONFIRMATIONS`` messages in a row, means
  it restarted; every sample is dropped, the count of reboots goes up, and
  estimation starts again. A time that steps back alone (a replayed or forged
  frame; genuine frames come between) is not used and is counted in
  ``time_travel``: one forged frame no longer wipes the clock sync, 41 in a
  row make one reboot, not 41, and a reboot within ``REBOOT_MIN_INTERVAL_NS``
  of the last is none (bursts of three forged frames cannot wipe it again and
  again).
- **Unsynchronised**: a fitted drift beyond ``MAX_PLAUSIBLE_DRIFT`` (±500 ppm)
  is no pair of crystals but a broken input (a log played faster than real
  time); ``implausible_drift`` says so, and the telemetry then gives no value
  at all rather than values stamped by a broken fit.

Pure: every time is an argument, in integer nanoseconds.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from typing import Deque, List, Optional, Tuple

SOURCES = ("timesync", "message_times", "none")
#: Messages in a row whose time stepped back that make a reboot.
REBOOT_CONFIRMATIONS = 3
#: At most one reboot in this long (local time): an autopilot takes seconds to boot.
REBOOT_MIN_INTERVAL_NS = 10_000_000_000
MAX_DRIFT = 200e-6
#: Beyond this the two clocks cannot both be crystals (a log sent faster than real time
#: gives 10^6 ppm): the clock is unsynchronised and nothing is stamped by it.
MAX_PLAUSIBLE_DRIFT = 500e-6
ARRIVAL_REFIT_NS = 200_000_000


@dataclass(frozen=True)
class ClockEstimate:
    """The current map from the autopilot's time to ours."""

    source: str  # one of SOURCES
    #: local - remote at ``reference_local_ns``.
    offset_ns: int
    #: d(offset)/d(local), dimensionless (1e-6 is 1 ppm: our clock gains 1 µs a second).
    drift: float
    reference_local_ns: int
    #: Smallest round trip among the samples used (TIMESYNC), else the spread of the envelope.
    best_rtt_ns: int
    samples: int
    reboots: int

    def to_local_ns(self, remote_ns: int) -> int:
        """Our CLOCK_MONOTONIC time of an autopilot time."""
        # The drift term is evaluated at the approximate local time; its own
        # error is drift² · span, far below a nanosecond.
        approx_local = remote_ns + self.offset_ns
        return int(approx_local + self.drift * (approx_local - self.reference_local_ns))

    def offset_at(self, local_ns: int) -> int:
        return int(self.offset_ns + self.drift * (local_ns - self.reference_local_ns))


@dataclass(frozen=True)
class _Sample:
    local_ns: int  # midpoint of the round trip, or the arrival time
    offset_ns: int
    rtt_ns: int


def _fit(samples: List[_Sample]) -> Tuple[int, float, int]:
    """Least-squares line offset(local) through the samples: (offset at ref, drift, ref)."""
    reference = samples[-1].local_ns
    if len(samples) < 2:
        return samples[0].offset_ns, 0.0, samples[0].local_ns
    xs = [float(s.local_ns - reference) for s in samples]
    ys = [float(s.offset_ns) for s in samples]
    mean_x = sum(xs) / len(xs)
    mean_y = sum(ys) / len(ys)
    sxx = sum((x - mean_x) ** 2 for x in xs)
    if sxx == 0.0:
        return round(mean_y), 0.0, reference
    slope = sum((x - mean_x) * (y - mean_y) for x, y in zip(xs, ys)) / sxx
    return round(mean_y - slope * mean_x), slope, reference


class ClockSync:
    """Estimates the autopilot→local clock map; feed it samples, ask for the estimate.

    ``window_ns`` bounds the history (the drift is fitted over it);
    ``min_span_for_drift_ns`` is the shortest history over which a drift is
    fitted at all (over a few seconds the jitter would dominate the slope).
    """

    def __init__(
        self,
        window_ns: int = 60_000_000_000,
        min_span_for_drift_ns: int = 20_000_000_000,
        reboot_backstep_ns: int = 1_000_000_000,
        max_samples: int = 1024,
        timesync_stale_ns: int = 10_000_000_000,
        recent_ns: int = 20_000_000_000,
        slices: int = 6,
    ) -> None:
        self._recent_ns = recent_ns
        self._slices = slices
        self._window_ns = window_ns
        self._min_span_ns = min_span_for_drift_ns
        self._reboot_backstep_ns = reboot_backstep_ns
        self._timesync_stale_ns = timesync_stale_ns
        self._timesync: Deque[_Sample] = deque(maxlen=max_samples)
        self._arrivals: Deque[_Sample] = deque(maxlen=max_samples)
        self._last_remote_ns: Optional[int] = None
        self._backsteps_in_row = 0
        self._last_reboot_local_ns: Optional[int] = None
        self.reboots = 0
        #: Times that stepped back without making a reboot (not used).
        self.time_travel = 0
        #: The drift of the last fit when it is beyond MAX_PLAUSIBLE_DRIFT, else None.
        self.implausible_drift: Optional[float] = None
        # Estimates are cached: every message carries a time, and refitting on
        # each would cost more than the rest of the telemetry together.
        self._timesync_estimate: Optional[ClockEstimate] = None
        self._arrival_estimate: Optional[ClockEstimate] = None
        #: The local time of the arrival estimate's last fit (refitted ARRIVAL_REFIT_NS after).
        self._arrival_fitted_ns = 0

    # -- samples -----------------------------------------------------------

    def _note_remote(self, remote_ns: int, local_ns: int) -> bool:
        """Take a remote time; False when it stepped back and is not (yet) a reboot."""
        last = self._last_remote_ns
        if last is not None and remote_ns < last - self._reboot_backstep_ns:
            self._backsteps_in_row += 1
            recent = (
                self._last_reboot_local_ns is not None
                and local_ns - self._last_reboot_local_ns < REBOOT_MIN_INTERVAL_NS
            )
            if self._backsteps_in_row < REBOOT_CONFIRMATIONS or recent:
                # Not yet confirmed, or a reboot again within seconds of the last: no
                # autopilot boots that fast; it is a replay or a forgery, not used.
                self.time_travel += 1
                return False
            self.reboots += 1
            self._last_reboot_local_ns = local_ns
            self._timesync.clear()
            self._arrivals.clear()
            self._timesync_estimate = self._arrival_estimate = None
            self.implausible_drift = None
            last = None
        self._backsteps_in_row = 0
        # Jitter reorders messages by milliseconds: keep the newest time seen.
        self._last_remote_ns = remote_ns if last is None else max(last, remote_ns)
        return True

    def add_timesync(self, sent_local_ns: int, remote_ns: int, received_local_ns: int) -> bool:
        """One TIMESYNC exchange; False (and ignored) when the times cannot be one."""
        rtt = received_local_ns - sent_local_ns
        if rtt < 0 or remote_ns <= 0 or not self._note_remote(remote_ns, received_local_ns):
            return False
        midpoint = sent_local_ns + rtt // 2
        self._timesync.append(_Sample(midpoint, midpoint - remote_ns, rtt))
        self._trim(self._timesync, midpoint)
        self._timesync_estimate = None
        return True

    def add_message_time(self, remote_ns: int, arrival_local_ns: int) -> None:
        """A message's own time (``time_boot_ms`` · 1e6) and when it arrived."""
        if remote_ns <= 0 or not self._note_remote(remote_ns, arrival_local_ns):
            return
        sample = _Sample(arrival_local_ns, arrival_local_ns - remote_ns, 0)
        self._arrivals.append(sample)
        self._trim(self._arrivals, arrival_local_ns)
        cached = self._arrival_estimate
        if cached is None:
            return
        if arrival_local_ns - self._arrival_fitted_ns > ARRIVAL_REFIT_NS:
            self._arrival_estimate = None  # the line refitted at 5 Hz
            return
        above = cached.offset_at(arrival_local_ns) - sample.offset_ns
        if above > 0:
            # A faster message lowers the envelope at once: the offset is its own, on the
            # fitted drift — what a refit makes of it but for the drift, without going over
            # the whole window for every such message (a replay of a jittery tlog refitted
            # 35 times a second: 19 of its 25 s of CPU).
            self._arrival_estimate = dataclasses.replace(
                cached,
                offset_ns=sample.offset_ns,
                reference_local_ns=arrival_local_ns,
                best_rtt_ns=cached.best_rtt_ns + above,
                samples=len(self._arrivals),
            )

    def _trim(self, samples: Deque[_Sample], now_ns: int) -> None:
        while samples and samples[0].local_ns < now_ns - self._window_ns:
            samples.popleft()

    # -- estimate ----------------------------------------------------------

    def estimate(self, now_ns: Optional[int] = None) -> Optional[ClockEstimate]:
        """The best current estimate, or None before any usable sample.

        TIMESYNC is used while its newest sample is younger than
        ``timesync_stale_ns`` (at ``now_ns``, default: the newest sample).
        """
        if self._timesync:
            newest = self._timesync[-1].local_ns
            if now_ns is None or now_ns - newest <= self._timesync_stale_ns:
                if self._timesync_estimate is None:
                    self._timesync_estimate = self._from_timesync()
                return self._timesync_estimate
        if self._arrivals:
            if self._arrival_estimate is None:
                self._arrival_estimate = self._from_arrivals()
                self._arrival_fitted_ns = self._arrival_estimate.reference_local_ns
            return self._arrival_estimate
        return None

    def _from_timesync(self) -> ClockEstimate:
        samples = list(self._timesync)
        # The line over the whole window gives the drift (each slice's best
        # exchange, so that bursts do not lean it); the single best exchange of
        # the recent past gives the offset, carried to the newest sample.
        drift = self._drift(_lowest_rtt_share(samples, 0.15), samples)
        newest = samples[-1].local_ns
        recent = [s for s in samples if s.local_ns >= newest - self._recent_ns]
        best = min(recent, key=lambda s: s.rtt_ns)
        offset = int(best.offset_ns + drift * (newest - best.local_ns))
        return ClockEstimate(
            "timesync", offset, drift, newest, best.rtt_ns, len(samples), self.reboots
        )

    def _from_arrivals(self) -> ClockEstimate:
        samples = list(self._arrivals)
        # Latency only ever adds to arrival - remote: the lower envelope is the offset.
        drift = self._drift(_lowest_offset_per_slice(samples, self._slices), samples)
        newest = samples[-1].local_ns
        recent = [s for s in samples if s.local_ns >= newest - self._recent_ns]
        best = min(recent, key=lambda s: s.offset_ns - drift * (s.local_ns - newest))
        offset = int(best.offset_ns + drift * (newest - best.local_ns))
        spread = max(s.offset_ns for s in recent) - best.offset_ns
        return ClockEstimate(
            "message_times", offset, drift, newest, spread, len(samples), self.reboots
        )

    def _drift(self, chosen: List[_Sample], samples: List[_Sample]) -> float:
        span = samples[-1].local_ns - samples[0].local_ns
        if span < self._min_span_ns or len(chosen) < 3:
            return 0.0
        _, drift, _ = _fit(chosen)
        self.implausible_drift = drift if abs(drift) > MAX_PLAUSIBLE_DRIFT else None
        # Crystals are good to tens of ppm; a steeper line is noise or a step.
        return max(-MAX_DRIFT, min(MAX_DRIFT, drift))


def _slices(samples: List[_Sample], slices: int) -> List[List[_Sample]]:
    start, end = samples[0].local_ns, samples[-1].local_ns
    width = max(1, (end - start) // slices + 1)
    groups: List[List[_Sample]] = [[] for _ in range(slices)]
    for sample in samples:
        groups[min(slices - 1, (sample.local_ns - start) // width)].append(sample)
    return [g for g in groups if g]


def _lowest_rtt_share(samples: List[_Sample], share: float) -> List[_Sample]:
    """The exchanges with the smallest round trips (a share of them, at least 8), in time order.

    Their offsets scatter by at most half their round trips, so a line through
    many of them is steadier than one through a few best ones.
    """
    count = max(8, int(len(samples) * share))
    best = sorted(samples, key=lambda s: s.rtt_ns)[:count]
    return sorted(best, key=lambda s: s.local_ns)


def _lowest_offset_per_slice(samples: List[_Sample], slices: int) -> List[_Sample]:
    return [min(g, key=lambda s: s.offset_ns) for g in _slices(samples, slices)]
