"""``onboard log truth``: the height above ground the service publishes from a flight log,
against the heights the log itself holds.

At each instant of the log's timeline (10 Hz, as ``onboard log import`` writes its
telemetry; a tlog's on the autopilot's clock, :mod:`onboard.core.log_clock`) the
service's telemetry, fed the log's packets to ``max_age_ms`` past it as the import feeds
them (:func:`~onboard.core.telemetry.lookahead_ns`), gives a height and its source. The log's
own samples of that source — the rangefinder's distance (DISTANCE_SENSOR, ArduPilot's
RANGEFINDER; tilted as the service tilts it), the terrain clearance (TERRAIN_REPORT,
ALTITUDE), the relative altitude — interpolated linearly at the instant are the truth
it is held to, where the sample before is at most
``max_age_ms`` old and the next at most twice that after it; elsewhere the log holds
none. A published "landed" (0 m) is counted apart: its share of the time on the ground,
and the time it was published where the log's height says airborne.

Figures: the airborne time (the log's best height above :data:`GROUND_M`), the share of
it with a published height (coverage), the error against the log's own height (median,
p95, max), heights carried on from a sample of the last ``max_age_ms`` where the log has
no next one near (extrapolated), heights published from older samples (in gaps: the goal
is none), and on the ground the largest height published and the share "landed".
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Tuple

from onboard.adapters.log_link import LogFeed
from onboard.adapters.pymavlink_import import mavutil
from onboard.config import Config, default_config
from onboard.core.geometry import quat_to_euler
from onboard.core.mavlink_map import observations
from onboard.core.telemetry import Telemetry, lookahead_ns, rangefinder_in_range
from onboard.importer import TELEMETRY_HZ, Imported, read_flight

#: At or below this the log's height says the vehicle is on the ground (the issue's
#: tolerance on the ground: a rangefinder reads its own height, 0.12 m).
GROUND_M = 0.3
#: The log's own heights, best first (the service's altitude_priority).
REFERENCE_ORDER = ("rangefinder", "terrain", "relative")

Samples = List[Tuple[int, float]]


def log_heights(packets: List[Tuple[int, bytes]], rangefinder_max_m: float) -> Dict[str, Samples]:
    """The heights the log holds, by source, each at its packet's time on the log's
    timeline (the autopilot's clock: see :mod:`onboard.core.log_clock`), sorted."""
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    heights: Dict[str, Samples] = {}
    for t_ns, data in packets:
        for msg in parser.parse_buffer(data) or []:
            for seen in observations(msg.get_type(), msg):
                source = _source(seen.channel, seen.value, rangefinder_max_m)
                if source is not None and math.isfinite(seen.value[0]):
                    heights.setdefault(source, []).append((t_ns, seen.value[0]))
    for samples in heights.values():
        samples.sort()
    return heights


def _source(channel: str, value: Tuple[float, ...], rangefinder_max_m: float) -> Optional[str]:
    if channel in ("rangefinder", "rangefinder_ardupilot"):
        return "rangefinder" if rangefinder_in_range(value, rangefinder_max_m) else None
    return {"terrain": "terrain", "altitude_relative": "relative"}.get(channel)


def held_at(samples: Samples, t_ns: int, max_age_ns: int) -> Optional[float]:
    """The log's value at ``t_ns``: linear between the samples either side where the one
    before is at most ``max_age_ns`` old and the two at most twice that apart; None in a
    gap, past the last sample or before the first."""
    index = bisect.bisect_left(samples, (t_ns, -math.inf))
    if index < len(samples) and samples[index][0] == t_ns:
        return samples[index][1]
    if index == 0 or index == len(samples):
        return None
    (t0, v0), (t1, v1) = samples[index - 1], samples[index]
    if t_ns - t0 > max_age_ns or t1 - t0 > 2 * max_age_ns:
        return None
    return v0 + (v1 - v0) * (t_ns - t0) / (t1 - t0)


@dataclass(frozen=True)
class Truth:
    """The figures of one log (see the module)."""

    instants: int
    airborne_s: float
    covered_share: Optional[float]  # of the airborne time with a log height
    compared: int
    median_m: Optional[float]
    p95_m: Optional[float]
    max_m: Optional[float]
    #: Published where the log's last sample of the source is older than max_age_ms (or
    #: there is none): the goal is 0.
    in_gaps: int
    #: Published from a sample of the last max_age_ms where the log has no next one
    #: within twice that: carried on, not held to a truth.
    extrapolated: int
    ground_s: float
    ground_max_m: Optional[float]
    #: Of the time on the ground, the share published as "landed" (0 m).
    ground_landed_share: Optional[float]
    #: Published as "landed" where the log's height is above GROUND_M.
    landed_airborne_s: float
    by_source: Dict[str, int]


def _percentile(values: List[float], share: float) -> Optional[float]:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(share * len(ordered)) - 1)]


def measure(imported: Imported, config: Optional[Config] = None) -> Truth:
    """The published heights of ``imported`` at 10 Hz against its own (see the module),
    by the telemetry of ``config`` (default: the defaults)."""
    config = config or default_config()
    max_gap_ns = int(config.telemetry.max_age_ms * 1e6)
    lookahead = lookahead_ns(config.telemetry)
    heights = log_heights(imported.packets, config.telemetry.rangefinder_max_m)
    telemetry = Telemetry(config.telemetry, config.camera)
    feed = LogFeed(imported.packets, telemetry, [], config.telemetry.link_timeout_ms)
    first, last = imported.packets[0][0], imported.packets[-1][0]
    step_ns = int(1e9 / TELEMETRY_HZ)
    errors: List[float] = []
    airborne = covered = in_gaps = extrapolated = ground = instants = 0
    landed_airborne = ground_landed = 0
    ground_heights: List[float] = []
    by_source: Dict[str, int] = {}
    t_ns = first
    while t_ns <= last:
        feed.until(t_ns + lookahead)
        state = telemetry.state_at(t_ns)
        instants += 1
        best = _best(heights, t_ns, max_gap_ns)
        published = state.altitude_agl_m
        source = state.altitude_source
        if best is not None and best > GROUND_M:
            airborne += 1
            covered += published is not None
            landed_airborne += source == "landed"
        elif best is not None:
            ground += 1
            if published is not None:
                ground_heights.append(abs(published))
                ground_landed += source == "landed"
        if published is not None and source is not None:
            by_source[source] = by_source.get(source, 0) + 1
            if source == "landed":
                # 0 m: on the ground (the figures above), or "landed" in the air.
                t_ns += step_ns
                continue
            truth = _truth_of(source, heights, t_ns, max_gap_ns, state.attitude)
            if truth is not None:
                errors.append(abs(published - truth))
            elif source in heights:
                # The log has this source, but not on both sides of this instant: carried
                # on from a sample of the last max_age_ms, or (in a gap) from an older one.
                since = _since_last(heights[source], t_ns)
                if since is not None and since <= max_gap_ns:
                    extrapolated += 1
                else:
                    in_gaps += 1
        t_ns += step_ns
    seconds = 1.0 / TELEMETRY_HZ
    return Truth(
        instants=instants,
        airborne_s=airborne * seconds,
        covered_share=covered / airborne if airborne else None,
        compared=len(errors),
        median_m=_percentile(errors, 0.5),
        p95_m=_percentile(errors, 0.95),
        max_m=max(errors) if errors else None,
        in_gaps=in_gaps,
        extrapolated=extrapolated,
        ground_s=ground * seconds,
        ground_max_m=max(ground_heights) if ground_heights else None,
        ground_landed_share=ground_landed / ground if ground else None,
        landed_airborne_s=landed_airborne * seconds,
        by_source=dict(sorted(by_source.items())),
    )


def _truth_of(
    source: str, heights: Dict[str, Samples], t_ns: int, max_gap_ns: int, attitude: Any
) -> Optional[float]:
    """The log's own height of ``source`` at ``t_ns`` (a rangefinder's distance tilted as
    the service tilts it)."""
    value = held_at(heights.get(source, []), t_ns, max_gap_ns)
    if value is None or source != "rangefinder" or attitude is None:
        return value
    roll, pitch, _ = quat_to_euler(attitude)
    return value * math.cos(roll) * math.cos(pitch)


def _since_last(samples: Samples, t_ns: int) -> Optional[int]:
    """How long before ``t_ns`` the newest sample at or before it was; None: none."""
    index = bisect.bisect_right(samples, (t_ns, math.inf))
    return t_ns - samples[index - 1][0] if index else None


def _best(heights: Dict[str, Samples], t_ns: int, max_gap_ns: int) -> Optional[float]:
    """The log's best height at ``t_ns`` (REFERENCE_ORDER), None where it holds none."""
    for source in REFERENCE_ORDER:
        value = held_at(heights.get(source, []), t_ns, max_gap_ns)
        if value is not None:
            return value
    return None


def truth_of_file(path: str, config: Optional[Config] = None) -> Tuple[Imported, Truth]:
    """The figures of the flight log at ``path`` (by ``config``'s telemetry)."""
    imported = read_flight(path)
    return imported, measure(imported, config)


def _share(value: Optional[float]) -> str:
    return "-" if value is None else f"{100 * value:.1f} %"


def _metres(value: Optional[float]) -> str:
    return "-" if value is None else f"{value:.2f}"


def table(rows: List[Tuple[str, Truth]]) -> List[str]:
    """The figures of each (log, truth) as a Markdown table."""
    lines = [
        "| log | airborne s | coverage | median m | p95 m | max m | extrapolated | in gaps | "
        "landed airborne s | ground s | ground max m | ground landed | published by source |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
        "| --- |",
    ]
    for name, t in rows:
        share = _share(t.covered_share)
        sources = ", ".join(f"{s} {n}" for s, n in t.by_source.items()) or "none"
        lines.append(
            f"| {name} | {t.airborne_s:.1f} | {share} | {_metres(t.median_m)} | "
            f"{_metres(t.p95_m)} | {_metres(t.max_m)} | {t.extrapolated} | {t.in_gaps} | "
            f"{t.landed_airborne_s:.1f} | {t.ground_s:.1f} | {_metres(t.ground_max_m)} | "
            f"{_share(t.ground_landed_share)} | {sources} |"
        )
    return lines
