"""``onboard config check F``, ``onboard config example`` and ``onboard config reference``."""

from __future__ import annotations

import argparse
import sys
from typing import IO

from onboard.commands.common import load, reference_line
from onboard.config import render_example, render_reference

NAME = "config"
HELP = "check a configuration, or print the example"
PARENTS = ()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    actions = parser.add_subparsers(dest="config_command", metavar="ACTION")
    actions.required = True
    check = actions.add_parser(
        "check",
        help="validate a configuration file and what onboard run will meet with it: TLS "
        "files, ports, models, the camera source, the recorder's folder",
    )
    check.add_argument("config", metavar="F", help="TOML configuration")
    check.set_defaults(handler=check_config)
    example = actions.add_parser(
        "example", help="print a configuration with every key, its unit and default"
    )
    example.set_defaults(handler=print_example)
    reference = actions.add_parser(
        "reference", help="print every key as Markdown tables (docs/configuration.md)"
    )
    reference.set_defaults(handler=print_reference)


def check_config(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.preflight import problems

    config, source = load(args.config)
    found = problems(config)
    for problem in found:
        print(f"{source}: {problem}", file=sys.stderr)
    if found:
        return 2
    camera = config.camera
    print(
        f"{source}: valid; camera {camera.image_width_px}×{camera.image_height_px} px, "
        f"{camera.mount} mount; reference {reference_line(config)}",
        file=out,
    )
    return 0


def print_example(args: argparse.Namespace, out: IO[str]) -> int:
    out.write(render_example())
    return 0


def print_reference(args: argparse.Namespace, out: IO[str]) -> int:
    out.write(render_reference())
    return 0
