"""COCO-standard evaluation, overall and per altitude bin, with the paper's plots.

    python3 tools/dev.py tool evaluate --dataset annotations.json --predictions P.json [--out DIR]
    python3 tools/dev.py tool evaluate --format visdrone|uavdt|dota|coco|yolo|voc --root DIR
        [--expert auto|bev|baseline] [--model F] [--config onboard.toml] [--out DIR]
        [--names FILE] [--sidecar FILE.json] [--gsd-m G | --altitude-m A]
        [--off-nadir-deg D] [--draw DIR] [--per-image]

The shared real set (../shared/realdata, evaluation only):

    python3 tools/dev.py tool evaluate --format yolo --root ../shared/realdata/images/jekhor \
        --sidecar tools/real_sets/jekhor.json --expert auto

The second form judges a model on labelled imagery you have: it reads the
dataset (:mod:`tools.datasets`), maps its categories to the service's
classes (buses and DOTA's large vehicles are trucks, its small vehicles
cars), runs every image through the service's own path
(:func:`onboard.pipeline.detect_frame`) at the image's scale — its
``altitude_agl_m``, else its GSD (a DOTA ``gsd:`` line: the altitude at which
``[camera]`` sees that GSD), else a pseudo-altitude — and scores the boxes.
Images without a scale cannot be resized for the BEV expert and are
counted and left out (the baseline takes them all).

With ``--expert auto`` every image takes the service's own route from its pose
(:func:`onboard.pipeline.detect_still`, as ``onboard detect`` does): the BEV
expert on the frame at nadir, on the ground plane when oblique, the baseline
near the horizon or without a pose. An image's pose comes from, first to last:
its ``--sidecar`` entry (a JSON ``{"images": {"<file name>": {"gsd_m_per_px" |
"altitude_agl_m", "off_nadir_deg" | "gimbal_pitch_deg", "complete"}}}``),
the flags, the dataset's own fields, the photo's EXIF/XMP (DJI's height,
gimbal pitch, focal length, camera model). Per image and per set it prints
class-agnostic vehicle recall and precision at the service's score threshold
(IoU 0.5, a detection matched once) and COCOeval's AP50 of "a vehicle";
``"complete": false`` marks labels that leave vehicles out (only moving traffic
labelled): their precision is not a precision, and is shown as "—". ``--draw
DIR`` writes each image with the truth matched (green), the truth missed
(yellow), the boxes matched (blue) and the false boxes (red). The false boxes
are counted by what they lie on (:func:`false_kinds`): a second box on a
vehicle found, a box on a vehicle nobody found (shifted, part-length,
straddling two), or on no labelled vehicle at all.

AP50, AP70 and COCO mAP (AP at IoU 0.50:0.95) come from pycocotools' COCOeval,
the reference implementation: nothing here computes an AP of its own; AP70
is read from COCOeval's precision table at IoU 0.70 exactly as its summary
reads AP50 and AP75. Per altitude bin, the same evaluation runs on that
bin's images. Predictions are COCO results: a list of ``{"image_id",
"category_id", "bbox": [x, y, w, h], "score"}``.

With ``--out`` it writes ``ap50_by_altitude.png`` and ``input_sizes.png`` —
the paper's Fig. 4: the longer side of the model input after adaptive
resizing over the evaluated images (from each image's altitude), with the
inference time over it when ``--times`` gives a JSON of ``{side: ms}``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from onboard.config import Config, default_config
from onboard.core.boxes import iou_matrix
from onboard.core.classes import VEHICLE_CLASSES
from onboard.core.gsd import altitude_agl_m_for_gsd
from onboard.core.resize import plan_for_altitude
from tools.dataset_splits import is_birds_eye, recorded_camera

ALTITUDE_BINS_M: Tuple[Tuple[float, float], ...] = (
    (0.0, 25.0),
    (25.0, 50.0),
    (50.0, 75.0),
    (75.0, 100.0),
    (100.0, 125.0),
)


#: The score threshold of AP evaluations: low, so that the precision–recall curve is whole.
AP_SCORE_THRESHOLD = 0.05


def ap_config(config: Config) -> Config:
    """``config`` as COCO's per-class AP is measured: the score threshold low (the whole
    precision–recall curve), NMS within each class only — the service's merge across car,
    van and truck (``[detector] merge_classes``) can only lose per-class AP, since the box
    of the right class it suppresses under a better one of another class is gone (on our
    synthetic test frames −1.2 AP50 over the four classes, vans −6.4, any vehicle −0.2).
    The per-image, class-agnostic judgement (:func:`evaluate_stills`) keeps the service's
    NMS."""
    detector = dataclasses.replace(
        config.detector, score_threshold=AP_SCORE_THRESHOLD, merge_classes=()
    )
    return dataclasses.replace(config, detector=detector)


class EvaluationError(Exception):
    """Input the evaluation cannot use; the message names the file and the problem."""


def _load(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise EvaluationError(f"{path}: no such {what} file") from None
    except json.JSONDecodeError as error:
        raise EvaluationError(f"{path}: not JSON ({error.msg} at line {error.lineno})") from None


def coco_results(image_id: int, detections: Any, limit: int = 100) -> List[Dict[str, Any]]:
    """COCO results of one image from :class:`onboard.core.boxes.Detections` (best first)."""
    rows = list(zip(detections.boxes_xyxy, detections.scores, detections.classes))[:limit]
    return [
        {
            "image_id": image_id,
            "category_id": int(cls) + 1,
            "bbox": [float(box[0]), float(box[1]), float(box[2] - box[0]), float(box[3] - box[1])],
            "score": float(score),
        }
        for box, score, cls in rows
    ]


def _cocoeval(
    truth: Dict[str, Any],
    chosen: List[Dict[str, Any]],
    ids: Sequence[int],
    area_ranges: Optional[Sequence[Tuple[str, float, float]]] = None,
) -> Any:
    """COCOeval of the boxes ``chosen`` on the images ``ids``, evaluated, accumulated and
    summarised (quietly); ``area_ranges`` (label, low, high in px²) after COCO's "all"."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints progress
        coco = COCO()
        coco.dataset = truth
        coco.createIndex()
        evaluation = COCOeval(coco, coco.loadRes(chosen), "bbox")
        evaluation.params.imgIds = list(ids)
        if area_ranges:
            evaluation.params.areaRng = [[0.0, 1e10], *([lo, hi] for _, lo, hi in area_ranges)]
            evaluation.params.areaRngLbl = ["all", *(label for label, _, _ in area_ranges)]
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    return evaluation


def _precision(evaluation: Any, iou: float, klass: Optional[int] = None, area: int = 0) -> float:
    """AP at one IoU threshold from COCOeval's precision table, as its own summary reads
    it: precision[T, R, K, A, M] (threshold, recall, class, area range, maxDets 100),
    its mean over the cells that hold a value; NaN where none does."""
    thresholds = evaluation.params.iouThrs
    cell = evaluation.eval["precision"][int(np.argmin(np.abs(thresholds - iou))), :, :, area, -1]
    if klass is not None:
        cell = cell[:, klass]
    valid = cell[cell > -1]
    return float(valid.mean()) if valid.size else float("nan")


def coco_scores(
    ground_truth: Dict[str, Any],
    predictions: List[Dict[str, Any]],
    image_ids: Optional[Sequence[int]] = None,
) -> Dict[str, Any]:
    """AP50, AP70 and mAP from COCOeval over the given images (all by default)."""
    ids = list(image_ids) if image_ids is not None else [i["id"] for i in ground_truth["images"]]
    wanted = set(ids)
    chosen = [p for p in predictions if p["image_id"] in wanted]
    if not chosen or not ids:
        return {
            "AP50": float("nan"),
            "AP70": float("nan"),
            "mAP": float("nan"),
            "images": float(len(ids)),
            "AP50_by_class": {},
        }
    evaluation = _cocoeval(ground_truth, chosen, ids)
    names = {c["id"]: c["name"] for c in ground_truth.get("categories", [])}
    by_class = {
        names.get(cat, str(cat)): _precision(evaluation, 0.50, k)
        for k, cat in enumerate(evaluation.params.catIds)
    }
    return {
        "AP50": _precision(evaluation, 0.50),
        "AP70": _precision(evaluation, 0.70),
        "mAP": float(evaluation.stats[0]),
        "images": float(len(ids)),
        "AP50_by_class": by_class,
    }


#: Its size bins: the square root of the box area in pixels (COCO's area ranges).
SIZE_BINS_PX: Tuple[Tuple[float, float], ...] = (
    (0.0, 16.0),
    (16.0, 32.0),
    (32.0, 96.0),
    (96.0, float("inf")),
)
SIZE_LABELS = tuple(
    f"{low:g}–{high:g} px" if high < float("inf") else f"≥ {low:g} px" for low, high in SIZE_BINS_PX
)


def vehicle_scores(
    ground_truth: Dict[str, Any],
    predictions: List[Dict[str, Any]],
    image_ids: Optional[Sequence[int]] = None,
) -> Dict[str, Any]:
    """AP50 of "a vehicle", whatever its class, overall and by size.

    Car, van and truck are merged into one category in the truth and the
    predictions, and COCOeval scores that category; by size, COCOeval's own
    area ranges do the binning on each box's area (truth outside a bin is
    ignored there, as in COCO's small/medium/large). A fixed-size detector
    cannot tell a van from a car that is nearer (they differ by size only):
    this score says whether it finds the vehicles, the per-class AP whether
    it names them.
    """
    names = {c["id"]: c["name"] for c in ground_truth.get("categories", [])}
    merged = [i for i, n in names.items() if n in VEHICLE_CLASSES]
    empty = {"AP50": float("nan"), "AP50_by_size": dict.fromkeys(SIZE_LABELS, float("nan"))}
    ids = list(image_ids) if image_ids is not None else [i["id"] for i in ground_truth["images"]]
    wanted = set(ids)
    one = min(merged, default=0)
    chosen = [
        dict(p, category_id=one)
        for p in predictions
        if p["category_id"] in merged and p["image_id"] in wanted
    ]
    if not chosen or not ids:
        return empty
    truth = dict(
        ground_truth,
        categories=[{"id": one, "name": "vehicle"}],
        # The box's own area: a file's "area" may be a mask's, or wrong (sahi's
        # terrain2_coco.json gives every car the whole image's).
        annotations=[
            dict(a, category_id=one, area=float(a["bbox"][2]) * float(a["bbox"][3]))
            for a in ground_truth["annotations"]
            if a["category_id"] in merged
        ],
    )
    ranges = [
        (label, low**2, min(high**2, 1e10)) for label, (low, high) in zip(SIZE_LABELS, SIZE_BINS_PX)
    ]
    evaluation = _cocoeval(truth, chosen, ids, ranges)
    return {
        "AP50": _precision(evaluation, 0.50),
        "AP50_by_size": {
            label: _precision(evaluation, 0.50, area=k + 1) for k, label in enumerate(SIZE_LABELS)
        },
    }


def by_altitude(
    ground_truth: Dict[str, Any], predictions: List[Dict[str, Any]]
) -> List[Dict[str, Any]]:
    rows = []
    for low, high in ALTITUDE_BINS_M:
        ids = [
            i["id"]
            for i in ground_truth["images"]
            if i.get("altitude_agl_m") is not None and low <= i["altitude_agl_m"] < high
        ]
        rows.append({"bin_m": [low, high], **coco_scores(ground_truth, predictions, ids)})
    return rows


def input_sides(ground_truth: Dict[str, Any]) -> List[int]:
    """The longer side of each nadir image's model input after adaptive resizing (Fig. 4).

    Oblique images (off-nadir above 15°, where known) go to the baseline expert,
    not through the resizer, and are left out.
    """
    config = default_config()
    sides = []
    for image in ground_truth["images"]:
        altitude = image.get("altitude_agl_m")
        if altitude is None or altitude <= 0 or is_birds_eye(image) is False:
            continue
        plan = plan_for_altitude(
            (image["width"], image["height"]), altitude, config.camera, config.adaptive
        )
        sides.append(max(plan.input_wh))
    return sides


def plot_ap_by_altitude(path: Path, series: Dict[str, List[Dict[str, Any]]]) -> Path:
    """AP50 over the altitude bins, one curve per named series (no legend for one unnamed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    for name, rows in series.items():
        centres = [(r["bin_m"][0] + r["bin_m"][1]) / 2 for r in rows]
        axis.plot(centres, [100 * r["AP50"] for r in rows], marker="o", label=name or None)
    axis.set_xlabel("altitude above ground (m)")
    axis.set_ylabel("AP50 (%)")
    axis.set_title("AP50 by altitude")
    axis.grid(True, alpha=0.3)
    if any(series):
        axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def plot_input_sizes(
    path: Path, sides: List[int], times_ms: Optional[Dict[int, float]] = None
) -> Path:
    """Fig. 4: how many images got each longer input side, with the inference time over it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(6, 4))
    values, counts = np.unique(np.array(sides), return_counts=True) if sides else ([], [])
    axis.bar([str(v) for v in values], counts, color="tab:blue")
    axis.set_xlabel("longer side of the model input (px)")
    axis.set_ylabel("images", color="tab:blue")
    axis.set_title("Model input sizes after adaptive resizing")
    if times_ms:
        twin = axis.twinx()
        twin.plot(
            [str(v) for v in values],
            [times_ms.get(int(v), float("nan")) for v in values],
            color="tab:red",
            marker="o",
        )
        twin.set_ylabel("inference time (ms)", color="tab:red")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def plot(
    out: Path,
    rows: List[Dict[str, Any]],
    sides: List[int],
    times_ms: Optional[Dict[int, float]] = None,
) -> List[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_ap_by_altitude(out / "ap50_by_altitude.png", {"": rows}),
        plot_input_sizes(out / "input_sizes.png", sides, times_ms),
    ]


def image_altitude_m(image: Dict[str, Any], config: Config) -> Optional[float]:
    """The altitude an image is resized for: its own, else from its GSD, else pseudo."""
    if image.get("altitude_agl_m") is not None:
        return float(image["altitude_agl_m"])
    if image.get("gsd_m_per_px") is not None:
        wh = (int(image["width"]), int(image["height"]))
        return altitude_agl_m_for_gsd(config.camera, float(image["gsd_m_per_px"]), wh)
    if image.get("pseudo_altitude_m") is not None:
        return float(image["pseudo_altitude_m"])
    return None


def predict(
    detector: Any, root: Path, images: Sequence[Dict[str, Any]], config: Config
) -> Tuple[List[Dict[str, Any]], List[Dict[str, Any]], List[Any]]:
    """The service's path over images: (COCO results, images run, their FrameDetections).

    Category ids are the model's class index + 1 (its classes in order).
    """
    import cv2

    from onboard.pipeline import detect_frame

    results: List[Dict[str, Any]] = []
    run: List[Dict[str, Any]] = []
    frames: List[Any] = []
    adaptive = detector.spec.fixed_input_wh is None
    for image in images:
        altitude = image_altitude_m(image, config)
        if adaptive and altitude is None:
            continue
        frame = cv2.imread(str(root / image["file_name"]), cv2.IMREAD_COLOR)
        if frame is None:
            raise EvaluationError(f"{root / image['file_name']}: not a readable image")
        found = detect_frame(detector, frame, altitude, config)
        results += coco_results(image["id"], found.detections)
        run.append(image)
        frames.append(found)
    return results, run, frames


def evaluate_on(args: argparse.Namespace) -> int:
    """The second form: a dataset on disk, a model, the scores."""
    from onboard.config import load_config
    from onboard.errors import OnboardError
    from onboard.pipeline import open_expert
    from tools.datasets import DatasetError, read_any, to_service_classes

    try:
        config = ap_config(load_config(args.config) if args.config else default_config())
        detector = open_expert(args.expert, config, args.model, None)
        classes = [detector.decoder.mapped_name(i) for i in range(len(detector.spec.classes))]
        dataset = to_service_classes(read_any(args.format, args.root), classes)
        root = args.root.parent if args.format == "coco" else args.root
        results, run, _ = predict(detector, root, dataset["images"], config)
    except (DatasetError, EvaluationError, OnboardError) as error:
        print(f"evaluate: {error}", file=sys.stderr)
        return 2
    skipped = len(dataset["images"]) - len(run)
    ids = [i["id"] for i in run]
    scores = coco_scores(dataset, results, ids)
    print(
        f"evaluate: {detector.spec.name} on {len(run)} images of {args.root} "
        f"({len(dataset['annotations'])} boxes of {', '.join(classes)}"
        + (
            f"; {skipped} images without altitude, GSD or pseudo-altitude left out"
            if skipped
            else ""
        )
        + ")"
    )
    ap50, ap70, ap = (_format(scores[k]) for k in ("AP50", "AP70", "mAP"))
    print(f"AP50 {ap50}  AP70 {ap70}  mAP {ap}")
    for name, value in scores.get("AP50_by_class", {}).items():
        print(f"  AP50 {name:<8} {_format(value)}")
    vehicles = vehicle_scores(dataset, results, ids)
    sizes = "  ".join(f"{k} {_format(v).strip()}" for k, v in vehicles["AP50_by_size"].items())
    print(f"  AP50 any vehicle {_format(vehicles['AP50'])}  by size: {sizes}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.json").write_text(
            json.dumps({"overall": scores, "vehicles": vehicles, "predictions": results})
        )
    return 0


@dataclasses.dataclass(frozen=True)
class StillScore:
    """One image judged: the route it took, its truth, its boxes, what matched."""

    name: str
    route: str
    pose: str
    truth: int
    boxes: int
    matched: int
    complete: bool
    megapixels: float
    ms: float
    off_nadir_deg: float
    #: the false boxes by kind (:func:`false_kinds`): a second box on a found
    #: vehicle, a box on a vehicle not found, a box on no vehicle
    false_duplicate: int = 0
    false_misplaced: int = 0
    false_background: int = 0


#: A false box overlapping a labelled vehicle by at least this IoU is on it.
ON_VEHICLE_IOU = 0.1


def false_kinds(
    boxes: np.ndarray, truth: np.ndarray, pairs: Sequence[Tuple[int, int]]
) -> Tuple[int, int, int]:
    """The false boxes (those in no pair) by what they lie on: (duplicate, misplaced, background).

    A false box overlapping (IoU ≥ :data:`ON_VEHICLE_IOU`) a vehicle that another box
    found is a duplicate (a split or doubled vehicle); one overlapping only vehicles
    nobody found is misplaced (shifted, part-length, straddling two); one on no
    labelled vehicle is background. Where labels are incomplete, "background" holds
    the unlabelled vehicles too.
    """
    false = sorted(set(range(len(boxes))) - {a for a, _ in pairs})
    if not false:
        return 0, 0, 0
    if not len(truth):
        return 0, 0, len(false)
    found = np.zeros(len(truth), dtype=bool)
    found[[b for _, b in pairs]] = True
    on = iou_matrix(boxes[false], truth) >= ON_VEHICLE_IOU
    duplicate = int(np.count_nonzero((on & found).any(axis=1)))
    misplaced = int(np.count_nonzero(~(on & found).any(axis=1) & on.any(axis=1)))
    return duplicate, misplaced, len(false) - duplicate - misplaced


def _sidecar(path: Optional[Path]) -> Dict[str, Dict[str, Any]]:
    if path is None:
        return {}
    data = _load(path, "sidecar")
    images = data.get("images") if isinstance(data, dict) else None
    if not isinstance(images, dict) or not all(isinstance(v, dict) for v in images.values()):
        raise EvaluationError(f'{path}: a sidecar is {{"images": {{name: {{...}}}}}}')
    return images


def still_pose(
    image: Dict[str, Any], entry: Dict[str, Any], path: Path, args: Any, config: Config
) -> Any:
    """An image's pose: its sidecar entry, the flags, the dataset's fields, its EXIF/XMP."""
    from onboard.core.photo_meta import photo_metadata, photo_pose
    from onboard.images import read_head

    def first(*values: Any) -> Optional[float]:
        return next((float(v) for v in values if v is not None), None)

    gsd = first(entry.get("gsd_m_per_px"), args.gsd_m)
    altitude = first(entry.get("altitude_agl_m"), args.altitude_m)
    if gsd is None and altitude is None:
        altitude = first(image.get("altitude_agl_m"))
        gsd = None if altitude is not None else first(image.get("gsd_m_per_px"))
    pitch = first(entry.get("gimbal_pitch_deg"), image.get("gimbal_pitch_deg"))
    off_nadir = first(
        entry.get("off_nadir_deg"),
        args.off_nadir_deg,
        None if pitch is None else abs(90.0 + pitch),
        image.get("off_nadir_deg"),
    )
    camera = recorded_camera(config.camera, image)  # our synthetic sets say their camera
    wh = (int(image["width"]), int(image["height"]))
    return photo_pose(photo_metadata(read_head(str(path))), camera, wh, altitude, gsd, off_nadir)


def evaluate_stills(args: argparse.Namespace) -> int:
    """Each image through the service's route (or the expert named), judged one by one."""
    import cv2

    from onboard.config import load_config
    from onboard.core.boxes import match_boxes
    from onboard.core.experts import ExpertChoice, choose_requested
    from onboard.errors import OnboardError
    from onboard.pipeline import Detector, detect_still, open_expert
    from tools.datasets import DatasetError, read_any, to_service_classes

    detectors: Dict[str, Detector] = {}
    try:
        config = load_config(args.config) if args.config else default_config()
        service_threshold = config.detector.score_threshold
        config = dataclasses.replace(
            config,
            detector=dataclasses.replace(config.detector, score_threshold=AP_SCORE_THRESHOLD),
        )

        def detector_for(expert: str) -> Detector:
            if expert not in detectors:
                detectors[expert] = open_expert(expert, config, args.model)
            return detectors[expert]

        classes = list(detector_for("bev").decoder.service_classes)
        dataset = to_service_classes(read_any(args.format, args.root, names=args.names), classes)
        sidecar = _sidecar(args.sidecar)
        root = args.root.parent if args.format == "coco" else args.root
        vehicle_ids = {i + 1 for i, n in enumerate(classes) if n in VEHICLE_CLASSES}
        results: List[Dict[str, Any]] = []
        scores: List[StillScore] = []
        if args.draw:
            args.draw.mkdir(parents=True, exist_ok=True)
        # Each image's vehicle boxes, gathered in one pass over the annotations.
        vehicles_of: Dict[int, List[Any]] = {}
        for a in dataset["annotations"]:
            if a["category_id"] in vehicle_ids:
                vehicles_of.setdefault(a["image_id"], []).append(a["bbox"])
        for image in dataset["images"]:
            path = root / image["file_name"]
            entry = sidecar.get(Path(image["file_name"]).name, {})
            frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if frame is None:
                raise EvaluationError(f"{path}: not a readable image")
            pose = still_pose(image, entry, path, args, config)
            choice = choose_requested(
                args.expert, pose.off_nadir_deg, pose.altitude_agl_m, config.experts
            )
            if choice.expert == "bev" and pose.altitude_agl_m is None:
                choice = ExpertChoice("baseline", "no altitude or GSD")
            choice, found = detect_still(detector_for, frame, pose, choice, config)
            results += coco_results(image["id"], found.detections)
            names = detector_for(choice.expert).decoder.service_classes
            vehicles = [
                k
                for k, c in enumerate(found.detections.classes)
                if names[int(c)] in VEHICLE_CLASSES
                and found.detections.scores[k] >= service_threshold
            ]
            boxes = found.detections.boxes_xyxy[vehicles]
            truth = np.array(
                [[x, y, x + w, y + h] for x, y, w, h in vehicles_of.get(image["id"], [])],
                dtype=np.float64,
            ).reshape(-1, 4)
            pairs = match_boxes(
                boxes,
                found.detections.scores[vehicles],
                ["v"] * len(boxes),
                truth,
                ["v"] * len(truth),
            )
            route = "ground" if found.ground_view is not None else choice.expert
            scores.append(
                StillScore(
                    Path(image["file_name"]).name,
                    route,
                    pose.said,
                    len(truth),
                    len(boxes),
                    len(pairs),
                    bool(entry.get("complete", True)),
                    frame.shape[0] * frame.shape[1] / 1e6,
                    found.times.total_ns / 1e6,
                    pose.off_nadir_deg,
                    *false_kinds(boxes, truth, pairs),
                )
            )
            if args.draw:
                draw_judged(
                    cv2,
                    frame,
                    truth,
                    boxes,
                    pairs,
                    args.draw / f"{Path(image['file_name']).stem}.png",
                )
    except (DatasetError, EvaluationError, OnboardError) as error:
        print(f"evaluate: {error}", file=sys.stderr)
        return 2
    print_stills(dataset, results, scores, detectors, args)
    return 0


def draw_judged(cv2: Any, frame: Any, truth: Any, boxes: Any, pairs: Any, out: Path) -> None:
    """Truth matched green, truth missed yellow, boxes matched blue, false boxes red."""
    matched_boxes = {a for a, _ in pairs}
    matched_truth = {b for _, b in pairs}
    for k, box in enumerate(truth):
        colour = (0, 200, 0) if k in matched_truth else (0, 220, 255)
        cv2.rectangle(frame, (int(box[0]), int(box[1])), (int(box[2]), int(box[3])), colour, 3)
    for k, box in enumerate(boxes):
        colour = (255, 90, 0) if k in matched_boxes else (0, 0, 255)
        cv2.rectangle(frame, (int(box[0]), int(box[1])), (int(box[2]), int(box[3])), colour, 1)
    if not cv2.imwrite(str(out), frame):
        raise EvaluationError(f"{out}: cannot write the image")


def _ratio(a: int, b: int) -> str:
    return "   —" if b == 0 else f"{a / b:4.2f}"


def print_stills(
    dataset: Dict[str, Any],
    results: List[Dict[str, Any]],
    scores: List[StillScore],
    detectors: Dict[str, Any],
    args: argparse.Namespace,
) -> None:
    """The table: per image, then the set (complete labels only for precision), by route."""
    models = ", ".join(f"{k} {d.spec.name}" for k, d in sorted(detectors.items()))
    print(f"evaluate: {len(scores)} images of {args.root} ({models})")
    print("vehicles, class-agnostic, IoU 0.5; recall and precision at the service's threshold")
    print(
        f"{'image':<28} {'route':<8} {'angle':>5} {'truth':>5} {'boxes':>5} {'found':>5} "
        f"{'recall':>6} {'prec.':>6} {'AP50':>6} {'ms':>7}  false: dup. / off / bg"
    )
    for k, score in enumerate(scores):
        ap = vehicle_scores(dataset, results, [dataset["images"][k]["id"]])["AP50"]
        precision = _ratio(score.matched, score.boxes) if score.complete else "   —"
        print(
            f"{score.name[:28]:<28} {score.route:<8} {score.off_nadir_deg:5.1f} {score.truth:5d} "
            f"{score.boxes:5d} {score.matched:5d} {_ratio(score.matched, score.truth):>6} "
            f"{precision:>6} {_format(ap):>6} {score.ms:7.1f}  "
            f"{score.false_duplicate:5d} {score.false_misplaced:5d} {score.false_background:4d}"
        )
    for low in range(0, 90, 15):
        binned = [s for s in scores if low <= s.off_nadir_deg < low + 15 and s.truth]
        if binned and len(binned) < len(scores):
            found, truth = sum(s.matched for s in binned), sum(s.truth for s in binned)
            print(
                f"off-nadir {low:2d}–{low + 15:2d}°: {len(binned)} images, truth {truth}, "
                f"recall {_ratio(found, truth)}"
            )
    for route in [*sorted({s.route for s in scores}), "all"]:
        chosen = [s for s in scores if route in ("all", s.route)]
        complete = [s for s in chosen if s.complete]
        empty = [s for s in complete if s.truth == 0]
        ids = [
            dataset["images"][k]["id"] for k, s in enumerate(scores) if route in ("all", s.route)
        ]
        ap = vehicle_scores(dataset, results, ids)["AP50"]
        line = (
            f"set {route:<8}: {len(chosen)} images, truth {sum(s.truth for s in chosen)}, "
            f"recall {_ratio(sum(s.matched for s in chosen), sum(s.truth for s in chosen))}, "
            f"precision {_ratio(sum(s.matched for s in complete), sum(s.boxes for s in complete))} "
            f"({len(complete)} with complete labels), AP50 {_format(ap).strip()}, "
            f"{sum(s.ms for s in chosen) / max(1, len(chosen)):.0f} ms an image"
        )
        line += (
            f"; false boxes: {sum(s.false_duplicate for s in chosen)} duplicates, "
            f"{sum(s.false_misplaced for s in chosen)} misplaced, "
            f"{sum(s.false_background for s in chosen)} on no vehicle"
        )
        if empty:
            megapixels = sum(s.megapixels for s in empty)
            line += f"; vehicle-free: {sum(s.boxes for s in empty) / megapixels:.2f} false a MP"
        print(line)


def _format(value: float) -> str:
    return "   —" if value != value else f"{100 * value:5.1f}"


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="evaluate", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path, help="COCO ground truth")
    parser.add_argument("--predictions", type=Path, help="COCO results")
    parser.add_argument("--out", type=Path, help="folder for the plots and results.json")
    parser.add_argument("--times", type=Path, help="JSON {input side px: inference ms}")
    parser.add_argument("--format", choices=("visdrone", "uavdt", "dota", "coco", "yolo", "voc"))
    parser.add_argument("--names", type=Path, help="YOLO: the class names file")
    parser.add_argument("--sidecar", type=Path, help="JSON: each image's GSD or altitude, pose")
    parser.add_argument("--gsd-m", type=float, help="every image's GSD (m/px)")
    parser.add_argument("--altitude-m", type=float, help="every image's altitude above ground")
    parser.add_argument("--off-nadir-deg", type=float, help="every image's camera axis angle")
    parser.add_argument("--draw", type=Path, help="folder for each image drawn with its boxes")
    parser.add_argument(
        "--per-image",
        action="store_true",
        help="judge image by image (implied by yolo, voc, auto, --draw and --sidecar)",
    )
    parser.add_argument("--root", type=Path, help="the dataset (a COCO file for --format coco)")
    parser.add_argument(
        "--expert",
        choices=("auto", "bev", "baseline"),
        default="bev",
        help="auto: the service's route per image from its pose; bev: on the ground plane "
        "where oblique",
    )
    parser.add_argument("--model", help="an ONNX model of your own for the expert")
    parser.add_argument("--config", help="a configuration ([camera], [detector] thresholds)")
    args = parser.parse_args(argv)
    if args.format or args.root:
        if not (args.format and args.root):
            parser.error("--format and --root go together")
        stills = args.per_image or args.format in ("yolo", "voc")
        if stills or args.expert == "auto" or args.draw or args.sidecar:
            return evaluate_stills(args)
        return evaluate_on(args)
    if not (args.dataset and args.predictions):
        parser.error("give --dataset and --predictions, or --format and --root")
    try:
        ground_truth = _load(args.dataset, "dataset")
        predictions = _load(args.predictions, "predictions")
        if not isinstance(predictions, list):
            raise EvaluationError(f"{args.predictions}: COCO results are a list of detections")
        known = {i["id"] for i in ground_truth["images"]}
        strangers = sorted({p["image_id"] for p in predictions} - known)
        if strangers:
            raise EvaluationError(
                f"{args.predictions}: image_id {strangers[0]} is not in {args.dataset}"
            )
        times = (
            {int(k): float(v) for k, v in _load(args.times, "times").items()}
            if args.times
            else None
        )
    except EvaluationError as error:
        print(f"evaluate: {error}", file=sys.stderr)
        return 2
    overall = coco_scores(ground_truth, predictions)
    rows = by_altitude(ground_truth, predictions)
    print(f"{'altitude':>12} {'images':>7} {'AP50':>6} {'AP70':>6} {'mAP':>6}")
    print(
        f"{'all':>12} {overall['images']:7.0f} {_format(overall['AP50'])} "
        f"{_format(overall['AP70'])} {_format(overall['mAP'])}"
    )
    for row in rows:
        low, high = row["bin_m"]
        print(
            f"{f'{low:g}–{high:g} m':>12} {row['images']:7.0f} {_format(row['AP50'])} "
            f"{_format(row['AP70'])} {_format(row['mAP'])}"
        )
    if args.out:
        written = plot(args.out, rows, input_sides(ground_truth), times)
        (args.out / "results.json").write_text(
            json.dumps({"overall": overall, "by_altitude": rows})
        )
        print("plots: " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
