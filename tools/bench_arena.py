"""What onnxruntime's memory settings cost and hold, on the bundled experts' every input
shape: the memory pattern (``[detector] memory_pattern``) and the CPU arena.

    python3 tools/dev.py bench arena [--passes 3] [--json]

Each setting runs in a fresh process (memory is the process's): both experts
loaded, the warm-up (every input shape once, on noise, as the service does
before READY=1), a second warm-up, then ``--passes`` passes over every shape
with random images, timed. Prints the RSS after each step, the growth from
the first warm-up to the end (what a flight would add after READY=1), the
inference time per pass, and both against onnxruntime's defaults (pattern
on, arena on). Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from tools.bench_soak import memory_mb

ROOT = Path(__file__).resolve().parent.parent

#: (name, memory pattern, CPU arena: "on" each session's own, "off", or one arena of the
#: environment shared by both sessions, extended by doubling ("shared") or by what is
#: asked ("shared-same", kSameAsRequested))
SETTINGS = (
    ("onnxruntime's defaults (pattern on, arena on)", True, "on"),
    ("pattern off, arena on", False, "on"),
    ("pattern on, arena off", True, "off"),
    ("pattern off, arena off", False, "off"),
    ("pattern off, one shared arena (kNextPowerOfTwo; the service's default)", False, "shared"),
    ("pattern off, one shared arena (kSameAsRequested)", False, "shared-same"),
)


def rss_mb() -> float:
    return memory_mb(os.getpid())["VmRSS"]


def measure(pattern: bool, arena: str, passes: int) -> Dict[str, Any]:
    """In this process: the experts with these settings, warmed up and run."""
    import dataclasses

    import numpy as np
    import onnxruntime as ort

    from onboard.config import default_config
    from onboard.pipeline import Experts, warm_up_shapes

    plain = ort.SessionOptions

    if arena == "shared-same":
        # The service's shared arena ([detector] shared_arena) with the other strategy:
        # OrtArenaCfg(max_mem, arena_extend_strategy 1 kSameAsRequested, -1 -1 defaults),
        # registered here in its place.
        from onboard.adapters import detector as detector_module

        info = ort.OrtMemoryInfo(
            "Cpu", ort.OrtAllocatorType.ORT_ARENA_ALLOCATOR, 0, ort.OrtMemType.DEFAULT
        )
        ort.create_and_register_allocator(info, ort.OrtArenaCfg(0, 1, -1, -1))
        detector_module._SHARED_ARENA.append(True)

    def options() -> Any:
        made = plain()
        made.enable_cpu_mem_arena = arena != "off"
        return made

    # The arena is not a setting of ours (off, inference is far slower): set here only.
    ort.SessionOptions = options
    config = default_config()
    shared = arena.startswith("shared")
    config = dataclasses.replace(
        config,
        detector=dataclasses.replace(config.detector, memory_pattern=pattern, shared_arena=shared),
    )
    loaded_at = rss_mb()
    experts = Experts(config)
    loaded = rss_mb() - loaded_at
    started = time.perf_counter()
    shapes = experts.warm_up()
    warm_up_s = time.perf_counter() - started
    after_warm_up = rss_mb()
    experts.warm_up()
    after_second = rss_mb()
    rng = np.random.default_rng(0)
    inputs = [(d, d.warm_up_inputs(*warm_up_shapes(d, config))) for d in experts.detectors.values()]
    per_pass: List[float] = []
    for _ in range(passes):
        spent = 0.0
        for detector, runs in inputs:
            for batch, width, height in runs:
                image = rng.random((batch, 3, height, width), dtype=np.float32)
                begun = time.perf_counter()
                detector.model.run(image)
                spent += time.perf_counter() - begun
        per_pass.append(spent)
    end = rss_mb()
    return {
        "shapes": shapes,
        "models_mb": loaded,
        "warm_up_s": warm_up_s,
        "rss_after_warm_up_mb": after_warm_up,
        "rss_after_second_warm_up_mb": after_second,
        "rss_end_mb": end,
        "growth_after_warm_up": (end - after_warm_up) / after_warm_up,
        "pass_ms": 1000 * sorted(per_pass)[len(per_pass) // 2],
    }


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="bench arena", description=__doc__.split("\n")[0])
    parser.add_argument("--passes", type=int, default=3)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--one", nargs=2, metavar=("PATTERN", "ARENA"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.passes < 1:
        parser.exit(2, "bench arena: --passes must be at least 1\n")
    if args.one:  # the child process of one setting
        print(json.dumps(measure(args.one[0] == "1", args.one[1], args.passes)))
        return 0
    print(f"bench arena: both bundled experts, every input shape; {args.passes} passes each")
    results = []
    for name, pattern, arena in SETTINGS:
        flags = ["1" if pattern else "0", arena]
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "tools.bench_arena",
                "--passes",
                str(args.passes),
                "--one",
                *flags,
            ],
            cwd=str(ROOT),
            capture_output=True,
            text=True,
            check=True,
        )
        results.append({"setting": name, **json.loads(done.stdout.splitlines()[-1])})
    base = results[0]
    for result in results:
        print(
            f"  {result['setting']}\n"
            f"    RSS after the warm-up {result['rss_after_warm_up_mb']:.0f} MB, after a second "
            f"{result['rss_after_second_warm_up_mb']:.0f} MB, after the passes "
            f"{result['rss_end_mb']:.0f} MB: growth after the warm-up "
            f"{100 * result['growth_after_warm_up']:+.1f} %\n"
            f"    warm-up {result['warm_up_s']:.1f} s; a pass over every shape "
            f"{result['pass_ms']:.0f} ms; against the defaults: memory at the end "
            f"{result['rss_end_mb'] / base['rss_end_mb']:.2f}x, time "
            f"{result['pass_ms'] / base['pass_ms']:.2f}x"
        )
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
