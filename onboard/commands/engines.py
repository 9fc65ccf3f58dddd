"""``onboard engines build`` and ``onboard engines list``: TensorRT engines before take-off."""

from __future__ import annotations

import argparse
import json
import sys
from typing import IO

from onboard.commands.common import config_flag, json_flag, load
from onboard.core.engines import Input, build_line, manifest_dict, record_line, why_stale
from onboard.errors import OnboardError

NAME = "engines"
HELP = "build and list the TensorRT engines the flight envelope needs (before take-off)"
PARENTS = ()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "TensorRT builds an engine per model before it runs (minutes on a Jetson). "
        "'build' builds each expert's engine for every input the flight can meet (one "
        "explicit profile over the size buckets and the GSD tiles' batch, FP16 per "
        "[detector] tensorrt_fp16) into [detector] engine_cache_dir, with a progress bar "
        "and the time of each input; 'list' says what is cached, for which model, "
        "TensorRT and device, and what is missing or stale."
    )
    actions = parser.add_subparsers(dest="engines_command", metavar="ACTION")
    actions.required = True
    build = actions.add_parser("build", help="build every engine now", parents=[config_flag()])
    build.set_defaults(handler=build_engines)
    listing = actions.add_parser(
        "list", help="what is cached, and what is missing", parents=[config_flag(), json_flag()]
    )
    listing.set_defaults(handler=list_engines)


def build_engines(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.engines import manifest_path, no_tensorrt_here, warm_up_and_record
    from onboard.pipeline import Experts

    config, _ = load(args.config)
    why = no_tensorrt_here(config)
    if why is not None:
        raise OnboardError(f"onboard engines build: {why}")
    experts = Experts(config)

    def line(done: int, total: int, expert: str, shape: Input, seconds: float) -> None:
        print(build_line(done, total, expert, shape, seconds), file=out, flush=True)

    _, built = warm_up_and_record(experts, config, line=line)
    if not built:
        notes = "; ".join(n for d in experts.detectors.values() for n in d.model.provider_notes)
        raise OnboardError(
            f"onboard engines build: TensorRT did not take either expert ({notes or 'see the log'})"
        )
    for record in built:
        print(record_line(record, None), file=out)
    print(f"onboard engines: {len(built)} engines recorded in {manifest_path(config)}", file=out)
    return 0


def list_engines(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.engines import manifest_path, no_tensorrt_here, read_manifest, wanted
    from onboard.pipeline import Experts

    config, _ = load(args.config)
    records, problem = read_manifest(config)
    if problem is not None:
        raise OnboardError(f"onboard engines list: {problem}")
    now = {w.expert: w for w in wanted(Experts(config), config)}
    if args.json:
        listing = manifest_dict(records)
        listing["stale"] = {
            r.expert: why_stale(r, now[r.expert]) for r in records if r.expert in now
        }
        print(json.dumps(listing), file=out)
        return 0
    why = no_tensorrt_here(config)
    if why is not None:
        print(f"onboard engines: {why}", file=sys.stderr)
    if not records:
        print(
            f"onboard engines: none cached ({manifest_path(config)} does not exist yet)", file=out
        )
    for record in records:
        stale = why_stale(record, now[record.expert]) if record.expert in now else "no such expert"
        print(record_line(record, stale), file=out)
    for expert in now:
        if expert not in {r.expert for r in records}:
            print(f"{expert}: missing: not built (onboard engines build)", file=out)
    return 0
