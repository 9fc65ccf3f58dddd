"""``onboard detect``: images through the detector path, boxes printed.

Each image's scale and pose come from the flags, else from the photo itself (a DJI
photo's XMP height and gimbal pitch, its EXIF focal length and camera model, the
sensor's width from :data:`onboard.core.photo_meta.SENSOR_WIDTH_MM`); the expert and
its view (the frame, or the ground plane of an oblique photo) are the service's choice
from them.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import IO, Any, Dict, List

from onboard.commands.common import above_zero_up_to, config_flag, json_flag, load, wh
from onboard.core.experts import EXPERTS, choose_requested
from onboard.core.messages import detection_records
from onboard.core.photo_meta import photo_metadata, photo_pose
from onboard.core.resize import frame_problem
from onboard.errors import OnboardError
from onboard.sections import LAYOUTS

NAME = "detect"
HELP = "run images through the detector path and print the boxes"
PARENTS = (config_flag(), json_flag("a list of {image, expert, class, score, box_xyxy}"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Resize each image for its altitude (or letterbox it into a fixed-size "
        "model), run the ONNX model, decode, NMS, and print boxes in native pixels. "
        "Without --altitude-m or --gsd-m a drone photo's own metadata gives its height, "
        "gimbal pitch, focal length and sensor (DJI's XMP and EXIF); an oblique photo "
        "is seen on its ground plane."
    )
    parser.add_argument("images", nargs="+", metavar="IMAGE")
    scale = parser.add_mutually_exclusive_group()
    scale.add_argument(
        "--altitude-m",
        type=float,
        metavar="A",
        help="altitude above ground of the images, taken by [camera] (else the photo's own "
        "height; the BEV expert needs one, or --gsd-m)",
    )
    scale.add_argument(
        "--gsd-m",
        type=float,
        metavar="G",
        help="ground sample distance of the images in m/px (square pixels, any image size), "
        "for imagery whose GSD is known (orthophotos, satellite tiles)",
    )
    parser.add_argument(
        "--expert",
        choices=["auto", *EXPERTS],
        default="auto",
        help="auto (default): the service's choice from the off-nadir angle and the altitude",
    )
    parser.add_argument(
        "--off-nadir-deg",
        type=float,
        metavar="D",
        help="camera axis from straight down, for --expert auto (default: the photo's gimbal "
        "pitch, else 0)",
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
    parser.add_argument(
        "--labels",
        metavar="FILE",
        help="class names of --model, one a line in class order (a foreign model's names)",
    )
    parser.add_argument("--draw", metavar="OUT.png", help="write the image with its boxes")


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    import cv2

    from onboard.images import read_head, read_image
    from onboard.pipeline import Detector, check_thresholds, detect_still, open_expert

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
    if args.off_nadir_deg is not None and not (
        math.isfinite(args.off_nadir_deg) and 0 <= args.off_nadir_deg <= 180
    ):
        raise OnboardError(
            f"onboard detect: --off-nadir-deg must be within [0, 180], got {args.off_nadir_deg:g}"
        )
    if args.draw is not None and len(args.images) != 1:
        raise OnboardError(f"onboard detect: --draw takes one image, got {len(args.images)}")
    if args.labels is not None and args.model is None:
        raise OnboardError("onboard detect: --labels names the classes of --model; give --model")
    detectors: Dict[str, Detector] = {}

    def detector_for(expert: str) -> Detector:
        if expert not in detectors:
            detectors[expert] = open_expert(expert, config, args.model, args.layout, args.labels)
            check_thresholds(config, [detectors[expert]])
        return detectors[expert]

    results: List[Dict[str, Any]] = []
    for name in args.images:
        image = read_image(name)  # refused in one line when it declares too many pixels
        if image is None:
            raise OnboardError(f"{name}: not a readable image")
        wh_px = (image.shape[1], image.shape[0])
        problem = frame_problem(wh_px)
        if problem is not None:
            raise OnboardError(f"{name}: {problem}")
        meta = photo_metadata(read_head(name))
        pose = photo_pose(
            meta, config.camera, wh_px, args.altitude_m, args.gsd_m, args.off_nadir_deg
        )
        choice = choose_requested(
            args.expert, pose.off_nadir_deg, pose.altitude_agl_m, config.experts
        )
        detector = detector_for(choice.expert)
        if detector.spec.fixed_input_wh is None and pose.altitude_agl_m is None:
            raise OnboardError(
                f"onboard detect: {detector.path} resizes by altitude and {name} says none: "
                "give --altitude-m or --gsd-m (or --expert baseline)"
            )
        choice, frame = detect_still(detector_for, image, pose, choice, config)
        detector = detector_for(choice.expert)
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
        records = [
            {"image": name, "expert": choice.expert, "view": choice.view, **r, "input": model_input}
            for r in detection_records(detector.decoder, frame.detections)
        ]
        results += records
        if args.draw is not None:
            draw_boxes(cv2, image, records)
            if not cv2.imwrite(args.draw, image):
                raise OnboardError(f"{args.draw}: cannot write the image")
        if not args.json:
            view = frame.ground_view
            ground = (
                f" on the ground plane {wh(view.raster_wh)} at {view.gsd_m_per_px:.2f} m/px, "
                f"{view.near_m:.0f}–{view.far_m:.0f} m ahead"
                if view is not None
                else ""
            )
            print(
                f"{name}: {len(records)} detections by {choice.expert}{ground} ({choice.reason}"
                + (f"; {pose.said}" if pose.said else "")
                + "): "
                f"{spec.name}, model input {wh(frame.plan.input_wh)}"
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


def draw_boxes(cv2: Any, image: Any, records: List[Dict[str, Any]]) -> None:
    """Each record's box and class on the image, in red."""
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
