"""Write a COCO-format dataset of synthetic aerial frames, with the truth of every frame.

    python3 tools/dev.py tool make_dataset --out DIR --count N --seed S
        [--oblique-fraction 0.3] [--altitude-shift] [--frame 1280x720]
        [--splits 0.7,0.15,0.15] [--jpeg-quality 90]
        [--real-fraction 0.4] [--negative-fraction 0.3] [--optics-blur-px 0] [--solid-vehicles]

Frames are rendered by the synthetic camera (``onboard/sim``) at random poses
over the simulated ground: altitudes between 5 and 120 m, most between 20 and
80 m (a Beta distribution, as survey flights are flown); nadir frames and, for
``--oblique-fraction`` of them, a gimbal pitched 30–70° off nadir. With
``--altitude-shift`` the training split is flown low (5–60 m) and the test
split high (40–120 m), as UAVDT's split is. ``--optics-blur-px`` blurs each
rendered frame as a lens would (a Gaussian, before the sensor noise and the
JPEG); 0 leaves it out. The same seed gives the same dataset.

``--real-fraction`` of the nadir frames are on **real ground** instead
(:mod:`tools.composite`): a real orthophoto (:mod:`tools.real_imagery`,
10 cm/px) at the frame's GSD, flown 28–120 m (GSD 3–13 cm/px, never more than
3× finer than the photograph), with car parks, roads, vehicles, people and
distractors laid on it; ``--negative-fraction`` of those are **hard
negatives** with no object of any class (forest, grassland, roofs,
containers). The training and validation splits take the training
photographs, the test split the test photographs (never the same pixels).

Written: ``DIR/images/<split>/<id>.jpg``, ``DIR/annotations.json`` (every
image, with its ``split``) and ``DIR/<split>.json`` per split. Each image
carries ``altitude_agl_m``, ``gimbal_pitch_deg``, ``off_nadir_deg``,
``gsd_m_per_px`` and ``camera`` (sensor, lens, size); each annotation the COCO
``bbox`` [x, y, w, h] in pixels, ``area``, ``category_id`` and the scene's
``object_id``; images on real ground also carry ``ground: "real"``, the
``background`` photograph and ``negative``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import random
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import cv2

from onboard.config import default_config
from onboard.core.geometry import off_nadir_deg, quat_from_euler_deg, quat_multiply
from onboard.core.gsd import altitude_agl_m_for_gsd, ground_sample_distance
from onboard.sim.camera import SyntheticCamera
from onboard.sim.scene import CLASSES, Scene
from onboard.sim.world import Flight
from tools import composite, real_imagery

SPLITS = ("train", "val", "test")
#: The survey area poses are drawn over (north, east), inside the scene.
POSE_AREA = ((-50.0, 350.0), (-50.0, 300.0))
CATEGORIES = [
    {"id": i + 1, "name": name, "supercategory": "object"} for i, name in enumerate(CLASSES)
]


class Progress:
    """A one-line progress bar on stderr (no dependency for a bar)."""

    def __init__(self, total: int, label: str) -> None:
        self.total, self.label, self.started = total, label, time.monotonic()

    def update(self, done: int) -> None:
        rate = done / max(1e-9, time.monotonic() - self.started)
        filled = int(30 * done / self.total)
        eta = (self.total - done) / rate if rate > 0 else 0.0
        sys.stderr.write(
            f"\r{self.label} [{'#' * filled}{'.' * (30 - filled)}] {done}/"
            f"{self.total} {rate:.1f}/s, {eta:.0f} s left "
        )
        if done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def parse_splits(text: str) -> Tuple[float, float, float]:
    parts = [float(p) for p in text.split(",")]
    if len(parts) != 3 or any(p < 0 for p in parts) or abs(sum(parts) - 1.0) > 1e-6:
        raise SystemExit(
            f"make_dataset: --splits must be three fractions that sum to 1, got {text!r}"
        )
    return parts[0], parts[1], parts[2]


def draw_altitude_m(rng: random.Random, split: str, shift: bool) -> float:
    if shift:
        low, high = (5.0, 60.0) if split == "train" else (40.0, 120.0)
        return low + (high - low) * rng.betavariate(1.3, 1.3)
    return 5.0 + 115.0 * rng.betavariate(1.6, 2.2)


def make(
    out: Path,
    count: int,
    seed: int,
    oblique_fraction: float = 0.3,
    altitude_shift: bool = False,
    frame_wh: Optional[Tuple[int, int]] = None,
    splits: Tuple[float, float, float] = (0.7, 0.15, 0.15),
    jpeg_quality: int = 90,
    progress: bool = True,
    real_fraction: float = 0.0,
    negative_fraction: float = 0.3,
    optics_blur_px: float = 0.0,
    solid_vehicles: bool = False,
) -> Dict[str, Any]:
    """Render and write the dataset; returns the whole COCO dictionary.

    ``real_fraction`` is 0 here (the synthetic world only, no package needed
    beyond the service's) and 0.4 on the command line, the recipe of the
    bundled experts.
    """
    rng = random.Random(seed)
    camera_config = default_config().camera
    flight = Flight(seed)
    scene = Scene(flight.terrain, seed)
    camera = SyntheticCamera(
        camera_config, scene, frame_wh=frame_wh, seed=seed, solid=solid_vehicles
    )
    width, height = camera.frame_wh
    camera_record = {
        f.name: getattr(camera_config, f.name)
        for f in dataclasses.fields(camera_config)
        if f.name in ("sensor_width_mm", "sensor_height_mm", "focal_length_mm")
    }
    camera_record.update({"image_width_px": width, "image_height_px": height})
    split_of = ["train"] * round(count * splits[0]) + ["val"] * round(count * splits[1])
    split_of += ["test"] * (count - len(split_of))
    rng.shuffle(split_of)
    photos: Dict[str, List[Tuple[Any, float]]] = {"train": [], "test": []}
    names: Dict[str, List[str]] = {"train": [], "test": []}
    if real_fraction > 0:
        for use in photos:
            for source, photo in real_imagery.load_all(use):
                photos[use].append((photo, source.gsd_m_per_px))
                names[use].append(source.name)
    images: List[Dict[str, Any]] = []
    annotations: List[Dict[str, Any]] = []
    bar = Progress(count, "make_dataset") if progress else None
    for image_id in range(1, count + 1):
        split = split_of[image_id - 1]
        altitude = draw_altitude_m(rng, split, altitude_shift)
        north = rng.uniform(*POSE_AREA[0])
        east = rng.uniform(*POSE_AREA[1])
        ground = flight.terrain.height_m(north, east)
        oblique = rng.random() < oblique_fraction
        pitch = rng.uniform(-60.0, -20.0) if oblique else -90.0 + rng.uniform(0.0, 3.0)
        yaw = rng.uniform(-180.0, 180.0)
        heading = quat_from_euler_deg(0.0, 0.0, yaw)
        attitude = quat_multiply(heading, quat_from_euler_deg(rng.gauss(0.0, 1.0), pitch, 0.0))
        real = not oblique and rng.random() < real_fraction
        record: Dict[str, Any] = {}
        if real:
            # Real ground: the frame's GSD from its altitude, no finer than a
            # third of the photographs' 10 cm/px (28 m with the default camera).
            altitude = max(altitude, altitude_agl_m_for_gsd(camera_config, 0.03, (width, height)))
            gsd = ground_sample_distance(camera_config, altitude, (width, height)).mean_m_per_px
            negative = rng.random() < negative_fraction
            use = "test" if split == "test" else "train"
            image, placed = composite.compose(photos[use], (width, height), gsd, rng, negative)
            boxes = [p.box_xyxy for p in placed]
            categories = [p.label for p in placed]
            object_ids = list(range(-1, -len(placed) - 1, -1))  # not objects of the scene
            record = {"ground": "real", "background": use, "negative": negative}
        else:
            frame = camera.render(
                (north, east, -(ground + altitude)),
                attitude,
                noise_sigma=rng.uniform(0.0, 4.0),
                exposure=rng.uniform(0.85, 1.15),
                optics_sigma_px=optics_blur_px,
            )
            image = frame.image
            boxes = [(float(b[0]), float(b[1]), float(b[2]), float(b[3])) for b in frame.boxes_xyxy]
            categories, object_ids = list(frame.categories), list(frame.object_ids)
        name = f"images/{split}/{image_id:06d}.jpg"
        path = out / name
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        images.append(
            {
                "id": image_id,
                "file_name": name,
                "width": width,
                "height": height,
                "split": split,
                "altitude_agl_m": altitude,
                "gimbal_pitch_deg": pitch,
                "off_nadir_deg": off_nadir_deg(attitude),
                "gsd_m_per_px": ground_sample_distance(
                    camera_config, altitude, (width, height)
                ).mean_m_per_px,
                "camera": camera_record,
                **record,
            }
        )
        for box, category, object_id in zip(boxes, categories, object_ids):
            x0, y0, x1, y1 = (float(v) for v in box)
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": CLASSES.index(category) + 1,
                    "bbox": [x0, y0, x1 - x0, y1 - y0],
                    "area": (x1 - x0) * (y1 - y0),
                    "iscrowd": 0,
                    "object_id": object_id,
                }
            )
        if bar is not None:
            bar.update(image_id)
    info = {
        "description": "onboard-detector synthetic aerial dataset",
        "seed": seed,
        "count": count,
        "oblique_fraction": oblique_fraction,
        "altitude_shift": altitude_shift,
        "real_fraction": real_fraction,
        "negative_fraction": negative_fraction,
        "real_photographs": names,
        "version": 2,
    }
    if optics_blur_px > 0:  # absent when 0: the datasets made before it keep their hash
        info["optics_blur_px"] = optics_blur_px
    if solid_vehicles:  # likewise
        info["solid_vehicles"] = True
    dataset = {"info": info, "images": images, "annotations": annotations, "categories": CATEGORIES}
    out.mkdir(parents=True, exist_ok=True)
    (out / "annotations.json").write_text(json.dumps(dataset))
    for split in SPLITS:
        ids = {i["id"] for i in images if i["split"] == split}
        subset = dict(
            dataset,
            images=[i for i in images if i["id"] in ids],
            annotations=[a for a in annotations if a["image_id"] in ids],
        )
        (out / f"{split}.json").write_text(json.dumps(subset))
    return dataset


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="make_dataset", description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--count", required=True, type=int)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--oblique-fraction", type=float, default=0.3)
    parser.add_argument("--altitude-shift", action="store_true")
    parser.add_argument("--frame", default=None, help="WIDTHxHEIGHT (default: the camera's)")
    parser.add_argument("--splits", default="0.7,0.15,0.15")
    parser.add_argument("--jpeg-quality", type=int, default=90)
    parser.add_argument(
        "--real-fraction", type=float, default=0.4, help="nadir frames on real ground (0: none)"
    )
    parser.add_argument(
        "--negative-fraction",
        type=float,
        default=0.3,
        help="frames on real ground with no object at all",
    )
    parser.add_argument(
        "--optics-blur-px",
        type=float,
        default=0.0,
        help="the lens's blur on the rendered world, a Gaussian sigma in pixels (0: none)",
    )
    parser.add_argument(
        "--solid-vehicles",
        action="store_true",
        help="vehicles of the rendered world as bodies with their height, seen in perspective "
        "(their boxes the whole body's); without it, flat footprints",
    )
    args = parser.parse_args(argv)
    if not 0.0 <= args.optics_blur_px <= 5.0:
        raise SystemExit(
            f"make_dataset: --optics-blur-px must be within [0, 5], got {args.optics_blur_px:g}"
        )
    if args.count <= 0:
        raise SystemExit(f"make_dataset: --count must be > 0, got {args.count}")
    if not 0.0 <= args.oblique_fraction <= 1.0:
        raise SystemExit(
            f"make_dataset: --oblique-fraction must be within [0, 1], got {args.oblique_fraction:g}"
        )
    for name in ("real_fraction", "negative_fraction"):
        value = getattr(args, name)
        if not 0.0 <= value <= 1.0:
            flag = "--" + name.replace("_", "-")
            raise SystemExit(f"make_dataset: {flag} must be within [0, 1], got {value:g}")
    frame_wh = None
    if args.frame:
        try:
            w, h = (int(v) for v in args.frame.lower().split("x"))
        except ValueError:
            raise SystemExit(
                f"make_dataset: --frame must be WIDTHxHEIGHT, got {args.frame!r}"
            ) from None
        frame_wh = (w, h)
    try:
        dataset = make(
            args.out,
            args.count,
            args.seed,
            args.oblique_fraction,
            args.altitude_shift,
            frame_wh,
            parse_splits(args.splits),
            args.jpeg_quality,
            real_fraction=args.real_fraction,
            negative_fraction=args.negative_fraction,
            optics_blur_px=args.optics_blur_px,
            solid_vehicles=args.solid_vehicles,
        )
    except real_imagery.RealImageryError as error:
        raise SystemExit(f"make_dataset: {error}") from None
    per_split = {s: sum(1 for i in dataset["images"] if i["split"] == s) for s in SPLITS}
    altitudes = sorted(i["altitude_agl_m"] for i in dataset["images"])
    low, high, median = altitudes[0], altitudes[-1], altitudes[len(altitudes) // 2]
    print(
        f"make_dataset: {len(dataset['images'])} images {per_split}, "
        f"{len(dataset['annotations'])} boxes, altitudes {low:.1f}–{high:.1f} m "
        f"(median {median:.1f}), written to {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
