"""``onboard gcs``: a ground station of every vehicle's detections and status."""

from __future__ import annotations

import argparse
from typing import IO, Optional, Tuple

from onboard.commands.common import config_flag, duration_flag, json_flag, load, positive
from onboard.errors import OnboardError
from onboard.settings import host_port

NAME = "gcs"
HELP = "a ground station: every vehicle's detections, tracks and status, live"
PARENTS = (
    config_flag(),
    duration_flag(help_text="exit after S seconds"),
    json_flag("one message per line"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Connect to vehicles over Zenoh and print their detections, confirmed tracks, "
        "status and presence; --json prints each message as one line; --class keeps the "
        "tracks of that class only. With --config, the file's "
        "[zenoh] TLS files (tls_root_ca, tls_certificate, tls_private_key) and "
        "username/password are the ground station's own (its listen is ignored)."
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint, repeatable (default tcp/127.0.0.1:7447)",
    )
    parser.add_argument("--vehicle", default="*", metavar="ID", help="a vehicle id, or * (all)")
    parser.add_argument("--count", type=int, metavar="N", help="exit after N detections messages")
    parser.add_argument(
        "--class",
        dest="classes",
        action="append",
        default=[],
        metavar="NAME",
        help="show the tracks of this class only, repeatable (car, van, truck, person, ...)",
    )
    parser.add_argument(
        "--target",
        metavar="TRACK",
        help="select this confirmed track as the vehicle's MAVLink target (CAMERA_TRACKING_*), "
        "or 'none' to give the choice back to its [targets] rule; needs --vehicle",
    )
    parser.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        metavar="HOST:PORT",
        help="serve what it hears to Foxglove over its WebSocket protocol, on the flight log's "
        "channels (default 127.0.0.1:8765; Python 3.10 or newer with foxglove-sdk)",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.gcs import watch

    if args.count is not None and args.count < 1:
        raise OnboardError(f"onboard gcs: --count must be at least 1, got {args.count}")
    positive("gcs", "--duration", args.duration)
    vehicle = args.vehicle
    if vehicle != "*" and not all(c.isalnum() or c in "-_" for c in vehicle):
        raise OnboardError(
            f"onboard gcs: --vehicle must be * or letters, digits, '-' and '_', got {vehicle!r}"
        )
    target: Optional[Tuple[Optional[int]]] = None
    if args.target is not None:
        if vehicle == "*":
            raise OnboardError("onboard gcs: --target needs one --vehicle, not *")
        if args.target == "none":
            target = (None,)
        elif args.target.isdigit() and int(args.target) >= 1:
            target = (int(args.target),)
        else:
            raise OnboardError(
                f"onboard gcs: --target must be a track id (1 or more) or none, got {args.target!r}"
            )
    zenoh = load(args.config)[0].zenoh if args.config else None
    foxglove = None
    if args.foxglove is not None:
        try:
            foxglove = host_port(args.foxglove)
        except ValueError:
            foxglove = None
        if foxglove is None or not foxglove[0]:
            raise OnboardError(
                f"onboard gcs: --foxglove must be HOST:PORT, such as 127.0.0.1:8765, got "
                f"{args.foxglove!r}"
            )
    status, seen = watch(
        args.connect or ["tcp/127.0.0.1:7447"],
        vehicle,
        args.json,
        args.count,
        out,
        args.duration,
        zenoh,
        tuple(args.classes),
        target,
        foxglove,
    )
    if args.count is not None and args.duration is not None and seen["detections"] < args.count:
        raise OnboardError(
            f"onboard gcs: {seen['detections']} of {args.count} detections messages arrived "
            f"within {args.duration:g} s"
        )
    return status
