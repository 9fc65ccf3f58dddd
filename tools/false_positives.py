"""False vehicles per megapixel on real vehicle-free imagery, through the service's own path.

    python3 tools/dev.py tool false_positives [--model bev=F] [--model baseline=F]
        [--config onboard.toml] [--json]

A drone flying over a forest must not report a car park. Each test
photograph of :mod:`tools.real_imagery` (held out from training, no vehicle
in it) is cut into frames of the configured camera's size at the
photograph's true GSD — no rescaling: the frame a drone would take at the
altitude where its camera sees that GSD — the last row and column padded
with black. Each frame goes through :func:`onboard.pipeline.detect_frame`
with the service's thresholds (``[detector]``), and every car, van or truck
it reports is a false positive; boxes centred in the padding are not counted.
The figure is false vehicles per megapixel of real imagery, per expert
(people are counted apart).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any, Dict, List, Sequence, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.config import Config, default_config, load_config
from onboard.core.classes import VEHICLE_CLASSES
from onboard.core.gsd import altitude_agl_m_for_gsd
from onboard.errors import OnboardError
from onboard.models import model_path
from onboard.pipeline import Detector, detect_frame, open_detector
from tools import real_imagery


def frames_of(
    photo: NDArray[np.uint8], frame_wh: Tuple[int, int]
) -> List[Tuple[NDArray[np.uint8], Tuple[int, int]]]:
    """The photograph cut into frames of ``frame_wh`` (padded black); with each its real size."""
    width, height = frame_wh
    cuts = []
    for y in range(0, photo.shape[0], height):
        for x in range(0, photo.shape[1], width):
            part = photo[y : y + height, x : x + width]
            frame = np.zeros((height, width, 3), np.uint8)
            frame[: part.shape[0], : part.shape[1]] = part
            cuts.append((frame, (part.shape[1], part.shape[0])))
    return cuts


Photographs = Sequence[Tuple[real_imagery.RealImage, NDArray[np.uint8]]]


def count(detector: Detector, config: Config, photos: Photographs) -> Dict[str, Any]:
    """False vehicles (and people) per photograph and per megapixel for one model.

    ``photos`` come loaded (:func:`tools.real_imagery.load_all`): read once for every model.
    """
    frame_wh = (config.camera.image_width_px, config.camera.image_height_px)
    rows: List[Dict[str, Any]] = []
    for source, photo in photos:
        vehicles = people = 0
        altitude_m = altitude_agl_m_for_gsd(config.camera, source.gsd_m_per_px, frame_wh)
        for frame, (real_w, real_h) in frames_of(photo, frame_wh):
            found = detect_frame(detector, frame, altitude_m, config, gsd_tiles=True)
            for box, index in zip(found.detections.boxes_xyxy, found.detections.classes):
                x0, y0, x1, y1 = (float(v) for v in box)
                if (x0 + x1) / 2 >= real_w or (y0 + y1) / 2 >= real_h:
                    continue  # in the padding, not on the photograph
                name = detector.decoder.mapped_name(int(index))
                vehicles += name in VEHICLE_CLASSES
                people += name == "person"
        megapixels = photo.shape[0] * photo.shape[1] / 1e6
        rows.append(
            {
                "image": source.name,
                "megapixels": round(megapixels, 3),
                "gsd_m_per_px": source.gsd_m_per_px,
                "altitude_agl_m": round(altitude_m, 1),
                "vehicles": vehicles,
                "people": people,
            }
        )
    total_mp = float(sum(r["megapixels"] for r in rows))
    vehicles = int(sum(r["vehicles"] for r in rows))
    people = int(sum(r["people"] for r in rows))
    return {
        "model": str(detector.path),
        "name": detector.spec.name,
        "images": rows,
        "megapixels": round(total_mp, 3),
        "false_vehicles": vehicles,
        "false_vehicles_per_mp": vehicles / total_mp if total_mp else float("nan"),
        "false_people_per_mp": people / total_mp if total_mp else float("nan"),
    }


def measure(models: Dict[str, str], config: Config) -> Dict[str, Dict[str, Any]]:
    """:func:`count` for each expert's model, on every test photograph."""
    photos = real_imagery.load_all("test")
    return {
        expert: count(open_detector(path, config.detector), config, photos)
        for expert, path in models.items()
    }


def render(results: Dict[str, Dict[str, Any]]) -> str:
    lines = []
    for expert, r in results.items():
        lines.append(
            f"{expert:<9} {r['false_vehicles_per_mp']:7.2f} false vehicles/MP "
            f"({r['false_vehicles']} on {r['megapixels']:.2f} MP), "
            f"{r['false_people_per_mp']:.2f} false people/MP — {r['name']}"
        )
        for row in r["images"]:
            lines.append(
                f"  {row['image']:<26} {row['megapixels']:5.2f} MP at "
                f"{100 * row['gsd_m_per_px']:.0f} cm/px ({row['altitude_agl_m']:.0f} m): "
                f"{row['vehicles']} vehicles, {row['people']} people"
            )
    return "\n".join(lines)


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="false_positives", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="EXPERT=FILE",
        help="a model to measure in place of a bundled expert (repeatable)",
    )
    parser.add_argument("--config", help="a configuration (its [detector] thresholds count)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config) if args.config else default_config()
        # The configured models and precision, as the service would open them.
        models = {
            expert: str(model_path(expert, configured, config.detector.precision))
            for expert, configured in (
                ("bev", config.experts.bev_model),
                ("baseline", config.experts.baseline_model),
            )
        }
        for item in args.model:
            expert, _, path = item.partition("=")
            if not path:
                raise SystemExit(f"false_positives: --model must be EXPERT=FILE, got {item!r}")
            models[expert] = path
        results = measure(models, config)
    except (OnboardError, real_imagery.RealImageryError) as error:
        raise SystemExit(f"false_positives: {error}") from None
    print(json.dumps(results, indent=1) if args.json else render(results))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
