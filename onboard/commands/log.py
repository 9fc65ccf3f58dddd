"""``onboard log info`` and ``onboard log recover``: what a flight log holds; a log cut
short made whole."""

from __future__ import annotations

import argparse
from typing import IO

from onboard.commands.common import json_flag, new_output_file

NAME = "log"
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


def info_of(args: argparse.Namespace, out: IO[str]) -> int:
    from onboard.logs import print_info, read_summary

    print_info(read_summary(args.file), args.json, out)
    return 0


def recover_log(args: argparse.Namespace, out: IO[str]) -> int:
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
