"""``onboard run``: the onboard service — camera and autopilot in, detections out."""

from __future__ import annotations

import argparse
import asyncio
import logging
from typing import IO

from onboard.commands.common import config_flag, duration_flag, load, positive, print_lines
from onboard.errors import OnboardError

NAME = "run"
HELP = "the onboard service: camera and autopilot in, detections out over Zenoh"
PARENTS = (config_flag(), duration_flag())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the service until SIGINT or SIGTERM (or --duration): frames from "
        "[capture], the vehicle state from [telemetry], both experts, detections and status "
        "on Zenoh under onboard/<vehicle_id>/, everything to the flight log."
    )
    parser.add_argument(
        "--summary-every-s",
        type=float,
        default=10.0,
        metavar="S",
        help="print a status line this often (default 10)",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.app import build_service, live_sources, recording_of, run_service
    from onboard.preflight import problems
    from onboard.service_view import LiveSummary, exit_status, summary_lines

    config, name = load(args.config)
    positive("run", "--duration", args.duration)
    capture, telemetry, zenoh = config.capture, config.telemetry, config.zenoh
    if capture.source == "sim":
        raise OnboardError(
            f'{name}: capture.source "sim" is the synthetic camera of `onboard sim`; '
            "set a camera (an index, a device, a URL, a GStreamer pipeline or folder:DIR) "
            "for onboard run"
        )
    # What `config check` checks, but the models (loaded below anyway): one line each,
    # before the warm-up, instead of a traceback after it.
    found = problems(config, models=False)
    if found:
        raise OnboardError(
            f"{name}: {found[0]}"
            + (f" (and {len(found) - 1} more: onboard config check)" if len(found) > 1 else "")
        )
    logging.basicConfig(level=logging.INFO, format="onboard: %(message)s")
    endpoints = [*zenoh.listen, *zenoh.connect]
    print(
        f"onboard run: {name}; camera {capture.source}, autopilot {telemetry.backend} on "
        f"{telemetry.connection}, Zenoh {zenoh.mode} {endpoints} as onboard/{zenoh.vehicle_id}/; "
        "warming up the models",
        file=out,
        flush=True,
    )
    service = build_service(
        config,
        live_sources(config),
        [LiveSummary(out, args.summary_every_s)],
        recording=recording_of(config),
        out=out,
    )
    service.warm_up()
    print("onboard run: running; SIGINT or SIGTERM stops", file=out, flush=True)
    report = asyncio.run(run_service(service, args.duration))
    print_lines(summary_lines(report), out)
    return exit_status(report, "run", capture.source)
