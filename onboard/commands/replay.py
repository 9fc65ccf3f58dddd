"""``onboard replay``: a flight log through the service again (software in the loop)."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from typing import IO

from onboard.commands.common import (
    config_flag,
    json_flag,
    load,
    new_output_file,
    video_out_flag,
    with_video_out,
)

NAME = "replay"
HELP = "a flight log through the same pipeline (software in the loop)"
PARENTS = (
    config_flag(),
    json_flag("also print every detections message, one per line"),
    video_out_flag(),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Feed a log's raw MAVLink and frames, in log order, through the expert "
        "choice, detection and georeferencing of the service; publish on Zenoh, write a new "
        "log, and compare with another run."
    )
    parser.add_argument("log", metavar="LOG.mcap")
    parser.add_argument(
        "--speed",
        choices=["0.25", "0.5", "1", "2", "max"],
        default="max",
        help="times real time (0.25 and 0.5: slower, to watch a ground station), or as fast "
        "as it goes (default)",
    )
    parser.add_argument("--out", metavar="NEW.mcap", help="write the replay as a new log")
    parser.add_argument("--publish", action="store_true", help="publish on Zenoh ([zenoh])")
    parser.add_argument(
        "--compare",
        metavar="OLD.mcap",
        help="per-frame differences and agreement with the detections of another log (the "
        "flight's own, or an earlier replay)",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.replay import compare, flight_messages, read_log, replay
    from onboard.service_view import exit_status

    config, name = load(args.config)
    config = with_video_out("replay", config, args.video_out)
    if args.out is not None:
        new_output_file("replay", "--out", args.out)
    log = read_log(args.log)
    other = read_log(args.compare) if args.compare else None
    if log.truncated:
        print(
            f"onboard replay: warning: {args.log} is cut short ({log.truncated}); "
            "replaying what can be read",
            file=sys.stderr,
        )
    print(
        f"onboard replay: {args.log}: {len(log.frames)} frames"
        + ("" if log.frames else " (telemetry and status only)")
        + f", {len(log.mavlink)} MAVLink packets; {name}; speed {args.speed}"
        + (f"; publishing as onboard/{config.zenoh.vehicle_id}/" if args.publish else "")
        + (f"; writing {args.out}" if args.out else "")
        + (f"; annotated video to {config.video_out.url}" if config.video_out.enabled else ""),
        file=out,
        flush=True,
    )
    keep = bool(args.json or args.compare)
    done = asyncio.run(replay(log, config, args.speed, args.publish, args.out, keep))
    report = done.service
    fps = report.frames_processed / report.wall_s if report.wall_s else 0.0
    experts = ", ".join(f"{k} {v}" for k, v in sorted(report.by_expert.items()))
    print(
        f"replayed {report.frames_processed} frames in {report.wall_s:.1f} s ({fps:.2f} fps): "
        f"{report.detections} detections; experts {experts}; MAVLink {done.mavlink_messages} "
        f"messages, {done.mavlink_bad} bad; published "
        + ", ".join(f"{topic} {n}" for topic, n in sorted(report.published.items())),
        file=out,
    )
    if args.json:
        for message in done.messages:
            print(json.dumps(message, separators=(",", ":")), file=out)
    if other is not None:
        old = flight_messages(other)
        print(f"against {args.compare} ({len(old)} frames):", file=out)
        compare(done.messages, old, out)
    return exit_status(report, "replay", args.log)
