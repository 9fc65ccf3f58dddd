"""``onboard log info``, ``recover``, ``import`` and ``truth``: what a flight log holds; a
log cut short made whole; a flight recorded the usual way (tlog, DataFlash, ULog, and a
video) brought in for replay; the heights the service makes of such a flight against the
log's own."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import IO

from onboard.commands.common import config_flag, json_flag, load, new_output_file
from onboard.errors import OnboardError

NAME = "log"
#: The largest camera clock error --camera-offset-s takes: a year.
MAX_CAMERA_OFFSET_S = 366 * 86400.0
HELP = "flight logs (MCAP): what they hold"
PARENTS = ()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="log_command", metavar="COMMAND")
    actions.required = True
    info = actions.add_parser(
        "info",
        parents=[json_flag()],
        help="channels, message counts, duration and gaps of a flight log",
    )
    info.add_argument("file", metavar="FILE")
    info.set_defaults(handler=info_of)
    recover = actions.add_parser(
        "recover", help="rewrite a log cut short (a crash) as a whole file with its summary"
    )
    recover.add_argument("file", metavar="FILE")
    recover.add_argument("out", metavar="OUT")
    recover.set_defaults(handler=recover_log)
    bring = actions.add_parser(
        "import",
        parents=[json_flag()],
        help="a MAVLink .tlog, an ArduPilot DataFlash .bin or a PX4 .ulg (and a video of the "
        "flight) as an MCAP log that onboard replay takes",
    )
    bring.add_argument("file", metavar="FLIGHT", help=".tlog, .bin or .ulg (told by content)")
    bring.add_argument("out", metavar="OUT", help="the new MCAP log (never overwritten)")
    bring.add_argument("--video", metavar="FILE", help="a video of the flight (what OpenCV opens)")
    bring.add_argument(
        "--video-start",
        metavar="WHEN",
        default="auto",
        help="the video's first frame: auto (the log's first camera record, else the video's "
        "creation time), a UTC time (2026-12-20T10:15:00Z) or +SECONDS after the log's start",
    )
    bring.add_argument(
        "--frame-rate-hz",
        type=float,
        default=10.0,
        metavar="HZ",
        help="at most this many of the video's frames a second (default 10)",
    )
    bring.add_argument(
        "--images",
        metavar="DIR",
        help="the photographs the flight took (a folder of .jpg/.png), each at its capture "
        "time: its EXIF DateTimeOriginal, or its name by --time-pattern",
    )
    bring.add_argument(
        "--time-pattern",
        metavar="PATTERN",
        help="the capture time in each photo's file name, strptime's codes matched where "
        "they first match (%%f takes hundredths too), UTC unless %%z: e.g. %%Y%%m%%d%%H%%M%%S%%fZ",
    )
    bring.add_argument(
        "--camera-offset-s",
        type=float,
        default=0.0,
        metavar="S",
        help="added to each photo's capture time: a camera clock S seconds behind (default 0)",
    )
    bring.set_defaults(handler=import_flight)
    truth = actions.add_parser(
        "truth",
        parents=[
            config_flag("TOML configuration whose [telemetry] is used (default: built-in)"),
            json_flag(),
        ],
        help="the height above ground the service publishes from a flight log (.tlog, .bin, "
        ".ulg) against the log's own heights: coverage, error, gaps, on the ground",
    )
    truth.add_argument(
        "files", nargs="+", metavar="FLIGHT", help=".tlog, .bin or .ulg (told by content)"
    )
    truth.set_defaults(handler=truth_of)


def info_of(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.logs import print_info, read_summary

    print_info(read_summary(args.file), args.json, out)
    return 0


def recover_log(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.logs import read_summary, recover

    new_output_file("log recover", "OUT", args.out)
    source, written = recover(args.file, args.out)
    state = f"cut short ({source.truncated})" if source.truncated else "whole already"
    print(f"{args.file}: {state}; wrote {written} messages to {args.out}", file=out)
    recovered = read_summary(args.out)
    print(
        f"{args.out}: {recovered.messages} messages over {recovered.duration_s:.1f} s, "
        f"readable to the end",
        file=out,
    )
    return 0


def import_flight(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.importer import import_log, photos_of

    rate = args.frame_rate_hz
    if not (math.isfinite(rate) and 0 < rate <= 1000):
        raise OnboardError(f"onboard log import: --frame-rate-hz must be in (0, 1000], got {rate}")
    offset = args.camera_offset_s
    if not (math.isfinite(offset) and abs(offset) <= MAX_CAMERA_OFFSET_S):
        raise OnboardError(
            f"onboard log import: --camera-offset-s must be within ±{MAX_CAMERA_OFFSET_S:g} s "
            f"(a year), got {offset}"
        )
    if args.images is not None and args.video is not None:
        raise OnboardError("onboard log import: --images or --video, not both")
    if args.time_pattern is not None and args.images is None:
        raise OnboardError("onboard log import: --time-pattern is for --images")
    new_output_file("log import", "OUT", args.out)
    photos = photos_of(args.images, args.time_pattern, offset) if args.images else ()
    written = import_log(args.file, args.out, args.video, args.video_start, rate, photos=photos)
    if args.json:
        print(json.dumps(written), file=out)
    else:
        print(
            f"{args.file}: {written['kind']}, {written['records']} records; wrote {args.out}: "
            f"{written['mavlink']} MAVLink packets, {written['telemetry']} telemetry messages, "
            f"{written['frames']} frames"
            + (f" (video start: {written['video_start']})" if written["video_start"] else ""),
            file=out,
        )
        if written["photos_outside"]:
            print(
                f"left out {len(written['photos_outside'])} photographs outside the log's time "
                f"(first: {written['photos_outside'][0]})",
                file=out,
            )
        if written.get("photo_times"):
            print(f"photo times from {', '.join(written['photo_times'])}", file=out)
        if written["cut_short"]:
            print(f"{args.file}: {written['cut_short']}", file=out)
        if written["left_out"]:
            left = ", ".join(f"{name} {count}" for name, count in written["left_out"].items())
            print(f"left out (an integer field the log does not hold): {left}", file=out)
        print(f"replay it: onboard replay {args.out}", file=out)
    return 0


def truth_of(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from dataclasses import asdict

    from onboard.log_truth import table, truth_of_file

    config, _ = load(args.config)
    found = [(path, *truth_of_file(path, config)) for path in args.files]
    if args.json:
        for path, imported, truth in found:
            print(json.dumps({"file": path, "kind": imported.kind, **asdict(truth)}), file=out)
        return 0
    for path, imported, _ in found:
        print(f"{path}: {imported.kind}, {imported.records} records", file=out)
    for line in table([(Path(path).name, truth) for path, _, truth in found]):
        print(line, file=out)
    print(
        "coverage: of the airborne time (the log's height above 0.3 m), the share with a "
        "published height; error: against the log's own height of the source published; "
        "extrapolated: carried on from a sample of the last max_age_ms where the log has no "
        "next one near; in gaps: published from an older sample; landed airborne: 0 m "
        "published where the log's height is above 0.3 m",
        file=out,
    )
    return 0
