"""``onboard plan``: the Adaptive Resizer's plan for an altitude, or a table over altitudes."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from typing import IO, TYPE_CHECKING, Any, Dict, List, Optional

from onboard.commands.common import (
    above_zero_up_to,
    config_flag,
    json_flag,
    load,
    reference_line,
    wh,
)
from onboard.config import Config
from onboard.core.gsd import ground_sample_distance
from onboard.core.messages import resize_plan_record
from onboard.core.resize import bucket_shapes, reference_length_px
from onboard.errors import OnboardError
from onboard.sections import LAYOUTS
from onboard.types import SizeWH

if TYPE_CHECKING:  # pragma: no cover - a name for annotations only
    from onboard.pipeline import Detector

NAME = "plan"
HELP = "print the adaptive resize plan for an altitude, or a table over altitudes"

#: A sweep longer than this is a typo (a step of 0.001 m), not a pre-flight check.
MAX_SWEEP_ROWS = 10_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Print how the Adaptive Resizer sizes a nadir frame for the model: "
        "the ground sample distance, the scale, the resized size and the model input."
    )
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--altitude-m", type=float, metavar="A", help="altitude above the ground in metres"
    )
    which.add_argument(
        "--sweep", metavar="START:STOP:STEP", help="a table over altitudes, e.g. 5:120:5"
    )
    parser.add_argument(
        "--frame", metavar="WxH", help="frame size in pixels (default: the camera's image size)"
    )
    parser.add_argument(
        "--model",
        metavar="F",
        help="the plan of this ONNX model as the BEV expert (default: the configured or "
        "bundled one; its reference; GSD tiles for a fixed input, with the number of "
        "model runs)",
    )
    parser.add_argument("--layout", choices=list(LAYOUTS), help="its layout, if no metadata")


PARENTS = (config_flag(), json_flag())


def parse_sweep(text: str) -> List[float]:
    """``START:STOP:STEP`` in metres, STOP included."""
    usage = f"onboard plan: --sweep must be START:STOP:STEP in metres, e.g. 5:120:5; got {text!r}"
    parts = text.split(":")
    if len(parts) != 3:
        raise OnboardError(usage)
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise OnboardError(usage) from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise OnboardError(usage)
    if start <= 0:
        raise OnboardError(f"onboard plan: --sweep START must be > 0 m above ground, got {start:g}")
    if stop < start:
        raise OnboardError(f"onboard plan: --sweep STOP must be >= START ({start:g}), got {stop:g}")
    if step <= 0:
        raise OnboardError(f"onboard plan: --sweep STEP must be > 0, got {step:g}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_SWEEP_ROWS:
        raise OnboardError(
            f"onboard plan: --sweep {text} gives {count} altitudes, more than {MAX_SWEEP_ROWS}"
        )
    # Multiply rather than accumulate, so 0.1-metre steps do not drift.
    return [start + i * step for i in range(count)]


def parse_frame(text: Optional[str], config: Config) -> SizeWH:
    if text is None:
        return config.camera.image_wh
    parts = text.lower().replace("×", "x").split("x")
    try:
        width_px, height_px = (int(p) for p in parts)
    except ValueError:
        width_px = height_px = 0
    if width_px <= 0 or height_px <= 0 or len(parts) != 2:
        raise OnboardError(f"onboard plan: --frame must be WIDTHxHEIGHT in pixels, got {text!r}")
    return (width_px, height_px)


def plan_record(
    config: Config, frame_wh: SizeWH, altitude_agl_m: float, detector: Detector
) -> Dict[str, Any]:
    """The plan at one altitude as a record: the plan the BEV expert uses with ``detector``
    (``config`` carries the model's reference)."""
    from onboard.pipeline import frame_plan  # lazy: see run

    try:
        plan = frame_plan(detector, frame_wh, altitude_agl_m, config, gsd_tiles=True)
    except ValueError as error:  # a height so small that the frame's scale underflows to 0
        raise OnboardError(
            f"onboard plan: no plan at {altitude_agl_m:g} m above ground: {error}"
        ) from None
    gsd = ground_sample_distance(config.camera, altitude_agl_m, frame_wh)
    record = {"altitude_agl_m": altitude_agl_m, **resize_plan_record(plan)}
    record["gsd_native_xy_m_per_px"] = [gsd.x_m_per_px, gsd.y_m_per_px]
    record["reference_class"] = config.adaptive.reference_class
    record["reference_length_px"] = reference_length_px(plan, config.adaptive.reference_length_m)
    return record


def print_one(record: Dict[str, Any], config: Config, source: str, out: IO[str]) -> None:
    clamp = record["clamp"]
    bucket = record["bucket_px"]
    gsd_x, gsd_y = record["gsd_native_xy_m_per_px"]
    rows = [
        ("frame", f"{wh(record['native_wh'])} px"),
        (
            "native GSD",
            f"{100 * record['gsd_native_m_per_px']:.2f} cm/px "
            f"(x {100 * gsd_x:.2f}, y {100 * gsd_y:.2f})",
        ),
        (
            "target GSD",
            f"{100 * record['gsd_target_m_per_px']:.2f} cm/px: {reference_line(config)}",
        ),
        (
            "scale",
            f"{record['scale']:.4f}"
            + (f" (clamped by {clamp}; ideal {record['ideal_scale']:.4f})" if clamp else ""),
        ),
        ("resized", f"{wh(record['resized_wh'])} px"),
        (
            "model input",
            f"{wh(record['input_wh'])} px"
            + (f", bucket {bucket}" if bucket is not None else "")
            + f", {100 * record['padding_fraction']:.1f} % padding",
        ),
        (
            f"{record['reference_class']} length",
            f"{record['reference_length_px']:.1f} px in the model input",
        ),
        ("interpolation", record["interpolation"]),
    ]
    if record["tiles"]:
        rows.insert(
            5,
            (
                "GSD tiles",
                f"{len(record['tiles'])} of {wh(record['input_wh'])} px: "
                f"{record['model_runs']} model runs per frame",
            ),
        )
    print(f"Resize plan at {record['altitude_agl_m']:g} m above ground ({source})", file=out)
    for name, value in rows:
        print(f"  {name:<16} {value}", file=out)


def print_sweep(
    records: List[Dict[str, Any]], config: Config, source: str, frame_wh: SizeWH, out: IO[str]
) -> None:
    camera = config.camera
    reference = config.adaptive.reference_class
    print(
        f"Resize plans for a {wh(frame_wh)} px frame, sensor {camera.sensor_width_mm:g} × "
        f"{camera.sensor_height_mm:g} mm, f = {camera.focal_length_mm:g} mm ({source})",
        file=out,
    )
    target_cm_per_px = 100 * records[0]["gsd_target_m_per_px"]
    print(f"Target GSD {target_cm_per_px:.2f} cm/px: {reference_line(config)}", file=out)
    header = (
        f"{'alt_m':>7} {'gsd_cm/px':>9} {'scale':>7} {'clamp':<11} {'resized':>11} "
        f"{'input':>11} {'pad_%':>6} {reference + '_px':>8} {'runs':>5}"
    )
    print(header, file=out)
    for r in records:
        print(
            f"{r['altitude_agl_m']:>7g} {100 * r['gsd_native_m_per_px']:>9.2f} "
            f"{r['scale']:>7.4f} {r['clamp'] or '-':<11} {wh(r['resized_wh']):>11} "
            f"{wh(r['input_wh']):>11} {100 * r['padding_fraction']:>6.1f} "
            f"{r['reference_length_px']:>8.1f} {r['model_runs']:>5}",
            file=out,
        )
    if any(r["tiles"] for r in records):
        runs = [r["model_runs"] for r in records]
        print(
            f"GSD tiles of {wh(records[0]['input_wh'])} px: {min(runs)} to {max(runs)} model runs "
            f"per frame, {sum(runs) / len(runs):.1f} on average over this sweep",
            file=out,
        )
        return
    used = {tuple(r["input_wh"]) for r in records}
    shapes = bucket_shapes(frame_wh, config.adaptive)
    if shapes:
        print(
            f"Input shapes to build and warm up: {len(shapes)} buckets, {len(used)} of them "
            "used over this sweep (*):",
            file=out,
        )
        print(
            "  " + "  ".join(f"{w}×{h}" + ("*" if (w, h) in used else "") for w, h in shapes),
            file=out,
        )
    else:
        print(f"No buckets: {len(used)} distinct input shapes over this sweep.", file=out)


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.pipeline import open_expert

    config, source = load(args.config)
    frame_wh = parse_frame(args.frame, config)
    # The plan of the BEV expert the service would run: --model, else the configured
    # or bundled one, whose own reference (the bundled expert's 225 px²) wins over
    # [adaptive] reference_area_px2, as it does in flight.
    detector = open_expert("bev", config, args.model, args.layout)
    config = dataclasses.replace(config, adaptive=detector.policy(config.adaptive))
    source = f"{source}; model {args.model or detector.spec.name}"
    if args.sweep is None:
        above_zero_up_to(
            "plan",
            "--altitude-m",
            args.altitude_m,
            config.telemetry.max_agl_m,
            "m above ground",
            "[telemetry] max_agl_m",
        )
        record = plan_record(config, frame_wh, args.altitude_m, detector)
        if args.json:
            print(json.dumps(record), file=out)
        else:
            print_one(record, config, source, out)
        return 0
    altitudes = parse_sweep(args.sweep)
    above_zero_up_to(
        "plan",
        "--sweep STOP",
        altitudes[-1],
        config.telemetry.max_agl_m,
        "m above ground",
        "[telemetry] max_agl_m",
    )
    records = [plan_record(config, frame_wh, a, detector) for a in altitudes]
    if args.json:
        print(json.dumps(records), file=out)
    else:
        print_sweep(records, config, source, frame_wh, out)
    return 0
