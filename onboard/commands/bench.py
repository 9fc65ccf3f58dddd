"""``onboard bench``: both experts over the same frames of a simulated nadir survey
(:mod:`onboard.bench`)."""

from __future__ import annotations

import argparse
from typing import IO

from onboard.commands.common import config_flag, json_flag, load
from onboard.errors import OnboardError

NAME = "bench"
HELP = "both experts over the same simulated nadir survey: FPS, speedup, stages, memory"
PARENTS = (config_flag(), json_flag("one JSON object (fps_adaptive, fps_baseline, speedup, ...)"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Render FRAMES nadir frames from 10 to 120 m, run the BEV adaptive and "
        "the baseline expert over them, and print each one's FPS, their ratio, the time of "
        "each stage, peak RSS, and recall/precision against the truth."
    )
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument(
        "--pairs",
        type=int,
        default=6,
        help="pairs of passes over the frames, the two experts alternating, for the speedup's "
        "interval (default 6)",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (the models and the simulated world load when it runs).
    from onboard.bench import bench_main

    config, _ = load(args.config)
    if args.frames < 2:
        raise OnboardError(f"onboard bench: --frames must be at least 2, got {args.frames}")
    if not 1 <= args.pairs <= 100:
        raise OnboardError(f"onboard bench: --pairs must be within [1, 100], got {args.pairs}")
    return bench_main(config, args.frames, args.json, out, args.pairs)
