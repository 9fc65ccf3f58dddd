"""``onboard <command>``: the registry of commands (each a module of :mod:`onboard.commands`).

Every failure the user can fix is an :class:`~onboard.errors.OnboardError`:
printed as one line on stderr, without a traceback, with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from types import ModuleType
from typing import IO, Optional, Sequence

from onboard.commands import (
    bench,
    config,
    detect,
    engines,
    gcs,
    log,
    plan,
    replay,
    router,
    run,
    sim,
    sim_autopilot,
    telemetry,
)
from onboard.errors import OnboardError
from onboard.version import __version__

#: In the order ``onboard --help`` lists them.
COMMANDS: Sequence[ModuleType] = (
    sim,
    run,
    gcs,
    router,
    replay,
    log,
    plan,
    config,
    detect,
    engines,
    bench,
    telemetry,
    sim_autopilot,
)

EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    """``onboard``'s parser: one sub-parser per command module."""
    parser = argparse.ArgumentParser(
        prog="onboard",
        description="Altitude-aware object detection on a drone's companion computer.",
    )
    parser.add_argument("--version", action="version", version=f"onboard-detector {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True
    for module in COMMANDS:
        sub = commands.add_parser(module.NAME, help=module.HELP, parents=list(module.PARENTS))
        module.add_arguments(sub)
        if hasattr(module, "run"):
            sub.set_defaults(handler=module.run)
    return parser


def main(argv: Optional[Sequence[str]] = None, out: Optional[IO[str]] = None) -> int:
    """Run one command; returns the exit status (0, or 2 for a user error)."""
    args = build_parser().parse_args(argv)
    stream = sys.stdout if out is None else out
    try:
        status: int = args.handler(args, stream)
        return status
    except OnboardError as error:
        print(error, file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # `onboard plan --sweep ... | head` closes the pipe early: not an error.
        return 0
    except KeyboardInterrupt:
        return 130
