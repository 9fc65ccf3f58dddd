"""``onboard sim``: the main job on one machine — simulated autopilot and camera, the service."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
from typing import IO

from onboard.commands.common import (
    config_flag,
    duration_flag,
    flight_times,
    json_flag,
    load,
    positive,
    print_lines,
    radio_endpoint,
    radio_flag,
    video_out_flag,
    with_video_out,
)

NAME = "sim"
HELP = "the main job on one machine: simulated autopilot and camera, the service, Zenoh"
PARENTS = (
    config_flag(),
    duration_flag(60.0, "seconds to fly (default 60)"),
    json_flag("also print the summary as JSON"),
    video_out_flag(),
    radio_flag(),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Fly the simulated survey: the simulated autopilot on real MAVLink over "
        "loopback UDP, the synthetic camera rendering the world at its pose, and the service "
        "(the code of onboard run) with the bundled models publishing on Zenoh. Prints a live "
        "summary and, at the end, frames, detections, FPS, expert share and recall/precision "
        "against the world's truth."
    )
    parser.add_argument("--seed", type=int, default=0, help="the world and the flight")
    parser.add_argument(
        "--start-at-s",
        type=float,
        default=80.0,
        metavar="T",
        help="flight time to start at (default 80: the 70 m leg's end, the climb, the oblique "
        "sweep)",
    )
    parser.add_argument("--summary-every-s", type=float, default=5.0, metavar="S")


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.service_view import LiveSummary, exit_status, summary_lines
    from onboard.sim.flight import build_sim, fly, score_lines

    config, name = load(args.config)
    positive("sim", "--duration", args.duration)
    flight_times("sim", args.seed, start_at_s=args.start_at_s)
    config = with_video_out("sim", config, args.video_out)
    if config.capture.source != "sim":
        config = dataclasses.replace(
            config, capture=dataclasses.replace(config.capture, source="sim")
        )
    endpoints = [*config.zenoh.listen, *config.zenoh.connect]
    radio = radio_endpoint("sim", args.radio)
    flight = build_sim(
        config,
        args.seed,
        args.start_at_s,
        [LiveSummary(out, args.summary_every_s)],
        out=out,
        radio_connection=radio,
    )
    print(
        f"onboard sim: {name}; simulated autopilot on {config.telemetry.connection} "
        f"(seed {args.seed}, from flight time {args.start_at_s:g} s), synthetic camera at "
        f"{config.capture.rate_hz:g} Hz, bundled models, Zenoh on {', '.join(endpoints)} as "
        f"onboard/{config.zenoh.vehicle_id}/"
        + (f"; its radio on {args.radio}" if args.radio else "")
        + (f"; annotated video to {config.video_out.url}" if config.video_out.enabled else "")
        + "; warming up the models",
        file=out,
        flush=True,
    )
    flight.service.warm_up()
    print(
        f"onboard sim: flying for {args.duration:g} s; in another terminal: onboard gcs "
        f"--connect {endpoints[0] if endpoints else 'tcp/127.0.0.1:7447'}",
        file=out,
        flush=True,
    )
    report = asyncio.run(fly(flight, args.duration))
    print_lines(summary_lines(report, score_lines(flight.score.score)), out)
    if args.json:
        recall, precision = flight.score.score.rates()
        summary = {
            "frames_processed": report.frames_processed,
            "frames_captured": report.frames_captured,
            "frames_dropped": report.frames_dropped,
            "detections": report.detections,
            "fps": report.frames_processed / report.wall_s if report.wall_s else 0.0,
            "by_expert": report.by_expert,
            "published": report.published,
            "recall": recall,
            "precision": precision,
            "stop_s": report.stop_s,
        }
        print(json.dumps(summary), file=out, flush=True)
    return exit_status(report, "sim", "sim")
