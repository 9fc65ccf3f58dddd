"""GSD tiles against a letterbox and native-resolution tiles, for one fixed-input model.

    python3 tools/dev.py bench tiles [--frames 50] [--input 320x320] [--model F --layout L]

The fixed-input model is the bundled BEV expert exported at a fixed input
(``tools.fixed_input``, 320 × 320 unless ``--model`` names another), so that the
accuracy side means something here. Every strategy runs the same frames — the
simulated nadir survey of ``onboard bench`` (altitudes evenly 10–120 m, a scene
the model was not trained on) — in the same run:

- **GSD tiles**: the frame resized to the target GSD, the fewest tiles covering it
  (the paper's method for a fixed input; ``[detector] fixed_input = "tiles"``);
- **letterbox**: the whole frame scaled into one input (``fixed_input = "letterbox"``);
- **native tiles**: SAHI-style, tiles of the input's size over the frame at its own
  resolution, 20 % overlap, no GSD;
- **adaptive (dynamic)**: the bundled BEV expert with its dynamic input, for reference.

Printed per strategy and altitude band (0–25, …, 100–125 m): recall and precision at
IoU 0.5 against the world's truth, model runs per frame, model-input megapixels per
frame, and frames per second of resize + inference + decoding.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Dict, Sequence, Tuple

from onboard.bench import survey_frames
from onboard.config import Config, default_config
from onboard.core.resize import plan_letterbox, tile_origins
from onboard.models import MODELS_DIR
from onboard.pipeline import detect_frame, detect_with_plan, open_expert
from onboard.ports import FrameDetections
from onboard.sim.camera import match_counts
from tools.fixed_input import fix_input_shape

BANDS_M = ((0, 25), (25, 50), (50, 75), (75, 100), (100, 125))
#: SAHI's default overlap between neighbouring tiles.
NATIVE_OVERLAP = 0.2

Strategy = Callable[[Any, float], FrameDetections]


def strategies(config: Config, fixed: Any, dynamic: Any) -> Dict[str, Strategy]:
    tiles = dataclasses.replace(config.detector, fixed_input="tiles")
    letterbox = dataclasses.replace(config.detector, fixed_input="letterbox")
    with_tiles = dataclasses.replace(config, detector=tiles)
    with_letterbox = dataclasses.replace(config, detector=letterbox)
    tile_wh = fixed.spec.fixed_input_wh

    def native_tiles(image: Any, altitude_m: float) -> FrameDetections:
        native_wh = (int(image.shape[1]), int(image.shape[0]))
        overlap = int(NATIVE_OVERLAP * min(tile_wh))
        plan = dataclasses.replace(
            plan_letterbox(native_wh, tile_wh),
            ideal_scale=1.0,
            scale=1.0,
            resized_wh=native_wh,
            interpolation="none",
            tiles=tile_origins(native_wh, tile_wh, overlap),
        )
        return detect_with_plan(fixed, image, plan)

    return {
        "GSD tiles": lambda image, alt: detect_frame(fixed, image, alt, with_tiles, gsd_tiles=True),
        "letterbox": lambda image, alt: detect_frame(
            fixed, image, alt, with_letterbox, gsd_tiles=True
        ),
        "native tiles": native_tiles,
        "adaptive (dynamic)": lambda image, alt: detect_frame(dynamic, image, alt, config),
    }


def band_of(altitude_m: float) -> Tuple[int, int]:
    return next(b for b in BANDS_M if b[0] <= altitude_m < b[1])


def run(config: Config, model: Path, layout: Any, count: int) -> Dict[str, Any]:
    fixed = open_expert("bev", config, str(model), layout)
    if fixed.spec.fixed_input_wh is None:
        raise SystemExit(f"bench tiles: {model} has a dynamic input; give a fixed-input model")
    dynamic = open_expert("bev", config)
    frames = survey_frames(config, count)
    results: Dict[str, Any] = {}
    for name, strategy in strategies(config, fixed, dynamic).items():
        strategy(frames[0].rendered.image, frames[0].altitude_agl_m)  # warm up
        bands: Dict[str, Dict[str, float]] = {}
        for frame in frames:
            started = time.perf_counter()
            found = strategy(frame.rendered.image, frame.altitude_agl_m)
            seconds = time.perf_counter() - started
            classes = (fixed if name != "adaptive (dynamic)" else dynamic).decoder.service_classes
            hits, detected, true = match_counts(found, frame.rendered, classes)
            width, height = found.plan.input_wh
            low, high = band_of(frame.altitude_agl_m)
            row = bands.setdefault(
                f"{low}-{high}",
                dict.fromkeys(("frames", "hits", "found", "true", "runs", "mpx", "seconds"), 0.0),
            )
            row["frames"] += 1
            row["hits"] += hits
            row["found"] += detected
            row["true"] += true
            row["runs"] += found.plan.model_runs
            row["mpx"] += found.plan.model_runs * width * height / 1e6
            row["seconds"] += seconds
        results[name] = bands
    return {
        "model": str(model),
        "input_wh": list(fixed.spec.fixed_input_wh),
        "frames": count,
        "strategies": results,
    }


def ratio(a: float, b: float) -> float:
    return a / b if b else math.nan


def print_report(report: Dict[str, Any]) -> None:
    width, height = report["input_wh"]
    print(
        f"bench tiles: {report['frames']} nadir frames of the simulated survey (10–120 m), "
        f"fixed-input model {Path(report['model']).name} at {width} × {height}; same frames "
        "for every strategy"
    )
    bands = [f"{low}-{high}" for low, high in BANDS_M]
    print(
        f"  {'strategy':<20}{'band m':>9}{'frames':>7}{'recall':>8}{'prec.':>7}"
        f"{'runs/fr':>9}{'Mpx/fr':>8}{'fps':>7}"
    )
    for name, rows in report["strategies"].items():
        totals = dict.fromkeys(("frames", "hits", "found", "true", "runs", "mpx", "seconds"), 0.0)
        for band in [*bands, "all"]:
            row = totals if band == "all" else rows.get(band)
            if row is None:
                continue
            if band != "all":
                for key in totals:
                    totals[key] += row[key]
            print(
                f"  {name:<20}{band:>9}{int(row['frames']):>7}"
                f"{ratio(row['hits'], row['true']):>8.2f}{ratio(row['hits'], row['found']):>7.2f}"
                f"{ratio(row['runs'], row['frames']):>9.1f}{ratio(row['mpx'], row['frames']):>8.2f}"
                f"{ratio(row['frames'], row['seconds']):>7.1f}"
            )
            name = ""


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench tiles", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument(
        "--input",
        default="320x320",
        metavar="WxH",
        help="the bundled BEV expert's fixed input (default 320x320)",
    )
    parser.add_argument("--model", type=Path, help="a fixed-input model of your own instead")
    parser.add_argument("--layout", help="its layout, if its metadata does not say")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    config = default_config()
    model = args.model
    if model is None:
        width, height = (int(v) for v in args.input.lower().split("x"))
        model = Path(tempfile.mkdtemp(prefix="bench-tiles-")) / f"bev-{width}x{height}.onnx"
        fix_input_shape(MODELS_DIR / "bev.onnx", model, width, height)
    report = run(config, model, args.layout, args.frames)
    if args.json:
        print(json.dumps(report))
    else:
        print_report(report)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
