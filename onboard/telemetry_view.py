"""``onboard telemetry``: the live view an integrator watches while wiring a vehicle.

One line (or one JSON object) per tick: altitude above ground with its source
and age, height above home, gimbal pitch, the camera axis's off-nadir angle,
the clock offset to the autopilot, and the link's health.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from typing import IO, Optional

from onboard.adapters.telemetry_source import open_link
from onboard.config import Config
from onboard.core.messages import TelemetryViewRecord, telemetry_view_record
from onboard.core.telemetry import Telemetry
from onboard.errors import OnboardError


def fmt_optional(value: Optional[float], spec: str, unit: str = "") -> str:
    """A number formatted with ``spec`` and ``unit``, or — when unknown or not finite."""
    return "—" if value is None or not math.isfinite(value) else f"{value:{spec}}{unit}"


def format_line(record: TelemetryViewRecord, start_ns: int) -> str:
    age = record["altitude_age_ms"]
    source = record["altitude_source"]
    link = record["link"]
    total_rate = sum(rate for _, rate in link["rates_hz"])
    offset = record["clock_offset_ns"]
    return (
        f"t+{(record['t_local_ns'] - start_ns) / 1e9:6.1f}s "
        f"AGL {fmt_optional(record['altitude_agl_m'], '6.1f', ' m')} "
        f"({source or 'none'}{'' if age is None else f', {age:.0f} ms'})  "
        f"rel {fmt_optional(record['altitude_relative_m'], '6.1f', ' m')}  "
        f"gimbal {fmt_optional(record['gimbal_pitch_deg'], '6.1f', '°')}  "
        f"off-nadir {fmt_optional(record['off_nadir_deg'], '5.1f', '°')}  "
        f"clock {'—' if offset is None else f'{offset / 1e9:+.6f} s'} ({record['clock_source']})  "
        f"link {link['state']} {total_rate:.0f} msg/s, lost {100 * link['loss_fraction']:.1f} %, "
        f"bad {link['bad_frames']}, others {link['other_systems']}, reboots {link['reboots']}"
    )


def known(record: TelemetryViewRecord) -> bool:
    """Whether the line says the vehicle's state: the link ok, an altitude above ground and
    the autopilot's clock."""
    return (
        record["link"]["state"] == "ok"
        and record["altitude_agl_m"] is not None
        and record["clock_offset_ns"] is not None
    )


async def watch(
    config: Config,
    duration_s: Optional[float],
    as_json: bool,
    rate_hz: float,
    out: IO[str],
    count: Optional[int] = None,
) -> int:
    """Run the view until the duration ends, ``count`` lines said the state (:func:`known`),
    or forever; returns the exit status. A duration that ends before ``count`` such lines
    is an error, as is one in which no autopilot was heard."""
    telemetry = Telemetry(config.telemetry, config.camera)
    start = time.monotonic_ns()
    deadline = None if duration_s is None else start + int(duration_s * 1e9)
    period = 1.0 / rate_hz
    lines_known = 0
    async with open_link(config.telemetry, telemetry) as link:
        if not as_json:
            print(
                f"onboard telemetry: {config.telemetry.backend} on "
                f"{config.telemetry.connection}; Ctrl-C stops",
                file=out,
                flush=True,
            )
        while (deadline is None or time.monotonic_ns() < deadline) and (
            count is None or lines_known < count
        ):
            await asyncio.sleep(period)
            now = time.monotonic_ns()
            health = link.health()
            state = telemetry.state_at(now)
            record = telemetry_view_record(state, telemetry.clock_estimate(now), health, now)
            lines_known += known(record)
            if as_json:
                print(json.dumps(record), file=out, flush=True)
            else:
                print(format_line(record, start), file=out, flush=True)
        if link.health().system_id is None:
            raise OnboardError(
                f"onboard telemetry: no autopilot heard on {config.telemetry.connection} "
                f"within {duration_s:g} s"
            )
        if count is not None and lines_known < count:
            raise OnboardError(
                f"onboard telemetry: {lines_known} of {count} lines with the state known "
                f"(link ok, altitude, clock) within {duration_s:g} s"
            )
    return 0
