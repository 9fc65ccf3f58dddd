"""``onboard detect``: images through the detector path, boxes printed."""

from __future__ import annotations

import argparse
import json
import math
from typing import IO, Tuple

from onboard.commands.common import above_zero_up_to, config_flag, json_flag, load, wh
from onboard.config import Config
from onboard.core.experts import EXPERTS, choose_expert
from onboard.core.gsd import altitude_agl_m_for_gsd
from onboard.core.messages import detection_records
from onboard.errors import OnboardError
from onboard.sections import LAYOUTS

NAME = "detect"
HELP = "run images through the detector path and print the boxes"
PARENTS = (config_flag(), json_flag("a list of {image, expert, class, score, box_xyxy}"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Resize each image for its altitude (or letterbox it into a fixed-size "
        "model), run the ONNX model, decode, NMS, and print boxes in native pixels."
    )
    parser.add_argument("images", nargs="+", metavar="IMAGE")
    scale = parser.add_mutually_exclusive_group()
    scale.add_argument(
        "--altitude-m",
        type=float,
        metavar="A",
        help="altitude above ground of the images, taken by [camera] (the BEV expert needs it "
        "or --gsd-m)",
    )
    scale.add_argument(
        "--gsd-m",
        type=float,
        metavar="G",
        help="ground sample distance of the images in m/px, for imagery whose GSD is known "
        "(orthophotos, satellite tiles) instead of an altitude",
    )
    parser.add_argument(
        "--expert",
        choices=["auto", *EXPERTS],
        default="auto",
        help="auto (default): the service's choice from --off-nadir-deg and the altitude",
    )
    parser.add_argument(
        "--off-nadir-deg",
        type=float,
        default=0.0,
        metavar="D",
        help="camera axis from straight down, for --expert auto (default 0)",
    )
    parser.add_argument(
        "--model",
        metavar="F",
        help="an ONNX model of your own in place of the expert's bundled one",
    )
    parser.add_argument(
        "--layout",
        choices=list(LAYOUTS),
        help="output layout when the model's metadata does not say",
    )
    parser.add_argument("--draw", metavar="OUT.png", help="write the image with its boxes")


def detect_expert(args: argparse.Namespace, config: Config) -> Tuple[str, str]:
    """The expert ``onboard detect`` uses, and why (auto: the service's own choice)."""
    if args.expert != "auto":
        return args.expert, "--expert"
    altitude_m = args.altitude_m
    if args.gsd_m is not None:
        # The altitude at which the configured camera has this GSD.
        altitude_m = altitude_agl_m_for_gsd(config.camera, args.gsd_m, config.camera.image_wh)
    choice = choose_expert(args.off_nadir_deg, altitude_m, None, config.experts)
    return choice.expert, choice.reason


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    import cv2

    from onboard.images import read_image
    from onboard.pipeline import check_thresholds, detect_frame, open_expert

    config, _ = load(args.config)
    above_zero_up_to(
        "detect",
        "--altitude-m",
        args.altitude_m,
        config.telemetry.max_agl_m,
        "m above ground",
        "[telemetry] max_agl_m",
    )
    if args.gsd_m is not None and not (math.isfinite(args.gsd_m) and 0 < args.gsd_m <= 100):
        raise OnboardError(
            f"onboard detect: --gsd-m must be within (0, 100] m per pixel, got {args.gsd_m:g}"
        )
    if not (math.isfinite(args.off_nadir_deg) and 0 <= args.off_nadir_deg <= 180):
        raise OnboardError(
            f"onboard detect: --off-nadir-deg must be within [0, 180], got {args.off_nadir_deg:g}"
        )
    if args.draw is not None and len(args.images) != 1:
        raise OnboardError(f"onboard detect: --draw takes one image, got {len(args.images)}")
    expert, reason = detect_expert(args, config)
    detector = open_expert(expert, config, args.model, args.layout)
    check_thresholds(config, [detector])
    if detector.spec.fixed_input_wh is None and args.altitude_m is None and args.gsd_m is None:
        raise OnboardError(
            f"onboard detect: {detector.path} resizes by altitude: give --altitude-m or --gsd-m "
            "(or --expert baseline)"
        )
    spec = detector.spec
    # What the model was given, as the layout or its metadata says: stated with every box.
    model_input = {
        "layout": spec.layout,
        "channels": spec.channels,
        "scale": spec.input_scale,
        "pad_value": spec.pad_value,
        "mean": None if spec.mean is None else list(spec.mean),
        "std": None if spec.std is None else list(spec.std),
        "padding": spec.padding,
        "classes_from": spec.classes_from,
    }
    results = []
    for name in args.images:
        image = read_image(name)  # refused in one line when it declares too many pixels
        if image is None:
            raise OnboardError(f"{name}: not a readable image")
        altitude_m = args.altitude_m
        if args.gsd_m is not None:
            # The altitude at which [camera] would see this image at its GSD: eq. (1)
            # with the image's own width, so the plan resizes it to the target GSD.
            wh_px = (image.shape[1], image.shape[0])
            altitude_m = altitude_agl_m_for_gsd(config.camera, args.gsd_m, wh_px)
        frame = detect_frame(detector, image, altitude_m, config, gsd_tiles=expert == "bev")
        records = [
            {"image": name, "expert": expert, **r, "input": model_input}
            for r in detection_records(detector.decoder, frame.detections)
        ]
        results += records
        if args.draw is not None:
            for record in records:
                x0, y0, x1, y1 = (int(v) for v in record["box_xyxy"])
                cv2.rectangle(image, (x0, y0), (x1, y1), (0, 0, 255), 2)
                cv2.putText(
                    image,
                    record["class"],
                    (x0, max(0, y0 - 4)),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.5,
                    (0, 0, 255),
                    1,
                )
            if not cv2.imwrite(args.draw, image):
                raise OnboardError(f"{args.draw}: cannot write the image")
        if not args.json:
            print(
                f"{name}: {len(records)} detections by {expert} ({reason}"
                + (f", GSD {args.gsd_m:g} m/px" if args.gsd_m is not None else "")
                + "): "
                f"{detector.spec.name}, model input {wh(frame.plan.input_wh)}"
                + (f" × {len(frame.plan.tiles)} GSD tiles" if frame.plan.tiles else "")
                + ", "
                f"{frame.times.total_ns / 1e6:.1f} ms on {detector.model.providers[0]}",
                file=out,
            )
            for record in records:
                x0, y0, x1, y1 = record["box_xyxy"]
                print(
                    f"  {record['class']:<10} {record['score']:.2f}  "
                    f"[{x0:.1f}, {y0:.1f}, {x1:.1f}, {y1:.1f}]",
                    file=out,
                )
    if args.json:
        print(json.dumps(results), file=out)
    return 0
