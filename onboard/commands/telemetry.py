"""``onboard telemetry``: live view of the vehicle state and the link."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
from pathlib import Path
from typing import IO

from onboard.commands.common import above_zero_up_to, config_flag, duration_flag, json_flag, load
from onboard.errors import OnboardError

#: Faster than this the lines scroll by unread (and a typo like 1e9 is a busy loop).
MAX_RATE_HZ = 50.0
#: A year of lines at the highest rate: beyond it a count is a typo.
MAX_COUNT = 1_600_000_000

NAME = "telemetry"
HELP = "live view of the vehicle state and the link"
PARENTS = (config_flag(), duration_flag(), json_flag("one JSON object per line"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Connect to the autopilot and print, per tick, the altitude above "
        "ground with its source, the gimbal, the camera's off-nadir angle, the clock offset "
        "and the link's health."
    )
    parser.add_argument(
        "--mavlink", metavar="URL", help="connection string (default: telemetry.connection)"
    )
    parser.add_argument("--backend", choices=["pymavlink", "mavsdk"])
    parser.add_argument(
        "--rate-hz", type=float, default=2.0, help=f"lines a second, at most {MAX_RATE_HZ:g}"
    )
    parser.add_argument(
        "--count",
        type=int,
        metavar="N",
        help="exit after N lines with the state known (link ok, an altitude above ground "
        "and the autopilot's clock)",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.logs import foreign_log_hint
    from onboard.telemetry_view import watch

    config, _ = load(args.config)
    overrides = {}
    if args.mavlink is not None:
        # A flight log is no link: say how to bring it in rather than hear no autopilot.
        hint = foreign_log_hint(args.mavlink) if Path(args.mavlink).is_file() else None
        if hint is not None:
            raise OnboardError(f"onboard telemetry --mavlink {hint}")
        overrides["connection"] = args.mavlink
    if args.backend is not None:
        overrides["backend"] = args.backend
    if overrides:
        config = dataclasses.replace(
            config, telemetry=dataclasses.replace(config.telemetry, **overrides)
        )
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise OnboardError(f"onboard telemetry: --duration must be > 0 s, got {args.duration:g}")
    above_zero_up_to("telemetry", "--rate-hz", args.rate_hz, MAX_RATE_HZ, "Hz")
    if args.count is not None and not 1 <= args.count <= MAX_COUNT:
        raise OnboardError(
            f"onboard telemetry: --count must be within 1–{MAX_COUNT}, got {args.count}"
        )
    try:
        return asyncio.run(watch(config, args.duration, args.json, args.rate_hz, out, args.count))
    except KeyboardInterrupt:
        return 0
