"""``onboard router``: a Zenoh router for a fleet of vehicles and ground stations."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import signal
import threading
from typing import IO, Any

from onboard.commands.common import config_flag, duration_flag, load, positive
from onboard.core.fleet import access_control, summary
from onboard.errors import OnboardError
from onboard.sections import ServiceConfig
from onboard.settings import zenoh_endpoint

NAME = "router"
HELP = "a Zenoh router for a fleet: vehicles and ground stations connect to it"
PARENTS = (config_flag(), duration_flag(help_text="exit after S seconds"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run a Zenoh router (the Zenoh library's router mode) from the file's [router]: "
        'vehicles ([zenoh] mode = "client") and ground stations (onboard gcs) connect to '
        "its endpoints; with access_control each vehicle may publish only under its own "
        "onboard/<vehicle_id>/ and ground stations may only subscribe, query and select "
        "targets. Runs until SIGINT or SIGTERM (or --duration)."
    )
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="listen here instead of [router] listen, repeatable",
    )
    parser.add_argument(
        "--zenohd-config",
        action="store_true",
        help="print the same router as a configuration file for zenohd (zenohd -c FILE) and exit",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.adapters.systemd_notify import SystemdNotify
    from onboard.adapters.zenoh_router import ZenohRouter, zenohd_config

    positive("router", "--duration", args.duration)
    router = load(args.config)[0].router
    if args.listen:
        for endpoint in args.listen:
            problem = zenoh_endpoint(endpoint)
            if problem is not None:
                raise OnboardError(f"onboard router: --listen {endpoint!r} {problem}")
        router = dataclasses.replace(router, listen=tuple(args.listen))
    if args.zenohd_config:
        print(zenohd_config(router), file=out)
        return 0
    stop = threading.Event()

    def stopping(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, stopping)
    with ZenohRouter(router):
        acl = access_control(router.vehicles, router.ground_stations)
        rules = summary(acl if router.access_control else {"enabled": False})
        print(f"onboard router: listening on {', '.join(router.listen)}; {rules}", file=out)
        out.flush()
        # Under a Type=notify unit: ready once it listens.
        systemd = SystemdNotify(ServiceConfig())
        systemd.send(READY="1", STATUS=f"listening on {', '.join(router.listen)}")
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C: the same clean stop
            stop.wait(args.duration)
        systemd.send(STOPPING="1")
    print("onboard router: stopped", file=out)
    return 0
