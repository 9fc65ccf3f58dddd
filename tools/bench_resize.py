"""The BEV expert's shrink (``onboard.preprocess.shrink``) against OpenCV's INTER_AREA.

    python3 tools/dev.py bench resize [--dataset data/synth] [--frames 60] [--json]

Both resizes run the bundled BEV expert over the same frames in the same run, frame by
frame in alternating order (so that a busy machine slows both alike); the bundled
baseline expert (whose 1280 × 720 frames are letterboxed, not resized) runs the same
frames before them, in a pass of its own, for the speed-up. Printed per resize: the mean
resize and whole-frame time (resize + inference + decode), frames per second, the
speed-up over the baseline, and the accuracy:

- on the simulated nadir survey of ``onboard bench`` (altitudes evenly 10–120 m, a scene
  the models were not trained on): recall and precision at IoU 0.5 at the service's
  thresholds;
- with ``--dataset`` (a split written by ``tools/make_dataset.py``): AP50 (pycocotools,
  score threshold 0.05) on its nadir test frames of the synthetic world and of real
  ground, as ``tools/paper_tables.py`` measures it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from onboard.bench import survey_frames
from onboard.config import Config, default_config
from onboard.pipeline import detect_frame, detect_with_plan, frame_plan, open_expert
from onboard.ports import FrameDetections
from onboard.sim.camera import match_counts
from tools.evaluate import ap_config, coco_results, coco_scores, image_altitude_m
from tools.paper_tables import load_split, subset_images

RESIZES = ("INTER_AREA", "shrink")
Detect = Callable[[np.ndarray, float], FrameDetections]


def detectors(config: Config) -> Tuple[Dict[str, Detect], Detect]:
    """The BEV expert with each resize, and the baseline expert."""
    bev = open_expert("bev", config)
    baseline = open_expert("baseline", config)

    def with_resize(exact: bool) -> Detect:
        def detect(image: np.ndarray, altitude_m: float) -> FrameDetections:
            started = time.perf_counter_ns()
            native_wh = (int(image.shape[1]), int(image.shape[0]))
            plan = frame_plan(bev, native_wh, altitude_m, config)
            if exact and plan.interpolation == "area":
                plan = dataclasses.replace(plan, interpolation="area-exact")
            return detect_with_plan(bev, image, plan, started_ns=started)

        return detect

    detects = {"INTER_AREA": with_resize(True), "shrink": with_resize(False)}
    return detects, lambda image, altitude_m: detect_frame(baseline, image, altitude_m, config)


def timed_runs(
    frames: Sequence[Tuple[np.ndarray, float]],
    detects: Dict[str, Detect],
    baseline: Detect,
    on_result: Callable[[str, int, FrameDetections], None],
) -> Dict[str, Dict[str, float]]:
    """Every frame through every detector: mean resize and total milliseconds per detector.

    The baseline runs its own pass first; then the two resizes take each frame in turn,
    the order alternating frame by frame. (Run after the baseline, a model runs slower
    for a while — its caches are cold — so the baseline must not sit between them.)"""
    resize_ms: Dict[str, List[float]] = {name: [] for name in (*RESIZES, "baseline")}
    total_ms: Dict[str, List[float]] = {name: [] for name in (*RESIZES, "baseline")}

    def one(name: str, detect: Detect, index: int) -> None:
        found = detect(*frames[index])
        resize_ms[name].append(found.times.resize_ns / 1e6)
        total_ms[name].append(found.times.total_ns / 1e6)
        on_result(name, index, found)

    baseline(*frames[0])  # warm-up: the first run of a shape pays for its allocation
    for index in range(len(frames)):
        one("baseline", baseline, index)
    for name in RESIZES:
        detects[name](*frames[0])
    for index in range(len(frames)):
        for name in RESIZES if index % 2 == 0 else RESIZES[::-1]:
            one(name, detects[name], index)
    return {
        name: {
            "resize_ms": float(np.mean(resize_ms[name])),
            "total_ms": float(np.mean(total_ms[name])),
            "fps": 1000.0 / float(np.mean(total_ms[name])),
        }
        for name in resize_ms
    }


def survey(config: Config, count: int, detects: Dict[str, Detect], baseline: Detect) -> Any:
    """Speed and recall/precision on the simulated survey."""
    frames = survey_frames(config, count)
    counts = {name: [0, 0, 0] for name in (*RESIZES, "baseline")}

    def score(name: str, index: int, found: FrameDetections) -> None:
        hits, detected, true = match_counts(found, frames[index].rendered, classes)
        for k, value in enumerate((hits, detected, true)):
            counts[name][k] += value

    classes = open_expert("bev", config).decoder.service_classes
    speed = timed_runs(
        [(f.rendered.image, f.altitude_agl_m) for f in frames], detects, baseline, score
    )
    for name, (hits, detected, true) in counts.items():
        speed[name]["recall"] = hits / max(1, true)
        speed[name]["precision"] = hits / max(1, detected)
    return speed


def dataset_ap50(
    root: Path, config: Config, detects: Dict[str, Detect]
) -> Dict[str, Dict[str, float]]:
    """AP50 of each resize on the split's nadir test frames (synthetic world, real ground)."""
    truth = load_split(root)
    scores: Dict[str, Dict[str, float]] = {}
    for subset in ("nadir", "real"):
        images = [i for i in subset_images(truth, subset) if image_altitude_m(i, config)]
        for name, detect in detects.items():
            results: List[Dict[str, Any]] = []
            for image in images:
                frame = cv2.imread(str(root / image["file_name"]), cv2.IMREAD_COLOR)
                altitude = image_altitude_m(image, config)
                assert frame is not None, image["file_name"]
                assert altitude is not None, image["file_name"]
                results += coco_results(image["id"], detect(frame, altitude).detections)
            ids = [i["id"] for i in images]
            scores.setdefault(name, {})[subset] = coco_scores(truth, results, ids)["AP50"]
    return scores


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench resize", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=60, help="survey frames (default 60)")
    parser.add_argument("--dataset", type=Path, help="a make_dataset split for AP50")
    parser.add_argument("--json", action="store_true", help="one JSON object instead")
    args = parser.parse_args(argv)
    if args.frames < 2:
        raise SystemExit(f"bench resize: --frames must be >= 2, got {args.frames}")
    if args.dataset is not None and not (args.dataset / "test.json").is_file():
        raise SystemExit(f"bench resize: {args.dataset}: no test.json (a make_dataset split)")
    cv2.setNumThreads(1)
    config = default_config()
    detects, baseline = detectors(config)
    figures: Dict[str, Any] = {"survey": survey(config, args.frames, detects, baseline)}
    if args.dataset is not None:
        at_ap = ap_config(config)
        figures["ap50"] = dataset_ap50(args.dataset, at_ap, detectors(at_ap)[0])
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    print(report(figures, args.frames))
    return 0


def report(figures: Dict[str, Any], frames: int) -> str:
    speed = figures["survey"]
    base = speed["baseline"]["total_ms"]
    lines = [
        f"bench resize: the bundled BEV expert, {frames} survey frames (10-120 m), one thread",
        "  resize       resize ms  frame ms    fps  speed-up vs baseline  recall  precision",
    ]
    for name in (*RESIZES, "baseline"):
        row = speed[name]
        lines.append(
            f"  {name:<11} {row['resize_ms']:9.2f} {row['total_ms']:9.2f} {row['fps']:6.1f}"
            f" {base / row['total_ms']:20.2f}× {row['recall']:7.3f} {row['precision']:10.3f}"
        )
    exact, fast = speed["INTER_AREA"], speed["shrink"]
    lines.append(
        f"  shrink against INTER_AREA: resize {exact['resize_ms'] / fast['resize_ms']:.2f}× "
        f"faster, frame {exact['total_ms'] / fast['total_ms']:.2f}× faster"
    )
    ap50: Optional[Dict[str, Dict[str, float]]] = figures.get("ap50")
    if ap50:
        for subset, label in (("nadir", "synthetic nadir test"), ("real", "real-ground test")):
            lines.append(
                f"  AP50 on the {label} frames: INTER_AREA {100 * ap50['INTER_AREA'][subset]:.1f}"
                f", shrink {100 * ap50['shrink'][subset]:.1f}"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
