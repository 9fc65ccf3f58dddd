"""Reproduce the paper's Tables I, V and VI on the synthetic test sets, into docs/results.md.

    python3 tools/dev.py tool paper_tables --dataset DIR --shift-dataset DIR2
        --runs DIR3 [--out docs/results.md] [--train-missing] [--limit N]

Each table compares detectors trained by ``tools/train.py`` (the variants
below, one folder each under ``--runs``, with ``checkpoint.pt``; the BEV and
baseline experts may instead be the bundled models). Every model is
exported to ONNX and evaluated through the service's own path
(:func:`onboard.pipeline.detect_frame`: plan, resize, onnxruntime, decode,
NMS) on the test split; AP from pycocotools, FPS from the timed stages.

- Table I — nadir test frames: the baseline at two fixed input sizes
  against the adaptive detector without FPN (AP50, AP70, FPS, speed-up).
- Table V — adaptive resizing with and without the feature pyramid.
- Table VI — height transfer: trained on the low half of the altitudes
  (``make_dataset --altitude-shift``: training 5–60 m, test 40–120 m),
  baseline against adaptive, next to the same nets trained on all altitudes.

``--train-missing`` trains the variants without a checkpoint first (their
recipes are in ``VARIANTS``; minutes each, see the model card).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import cv2
import numpy as np

from onboard.adapters.detector import OnnxDetector
from onboard.config import Config, default_config
from onboard.models import model_path
from onboard.pipeline import detect_frame
from tools import recorded_command
from tools.dataset_splits import is_birds_eye
from tools.evaluate import (
    ALTITUDE_BINS_M,
    coco_results,
    coco_scores,
    input_sides,
    plot_ap_by_altitude,
    plot_input_sizes,
)


@dataclasses.dataclass(frozen=True)
class Variant:
    label: str
    dataset: str  # "main" or "shift"
    train_args: Sequence[str]
    #: The bundled expert that this variant is, when it has no checkpoint of its own.
    bundled: Optional[str] = None


VARIANTS: Dict[str, Variant] = {
    "bev": Variant(
        "adaptive, no FPN (BEV expert)",
        "main",
        ["--net", "bev", "--iterations", "500", "--batch", "16", "--crop", "256"],
        "bev",
    ),
    # The bundled baseline was trained in two runs (600, then 550 more with --init);
    # one run of the same length stands in for them here.
    "fpn": Variant(
        "baseline 1280×736 (FPN)",
        "main",
        [
            "--net",
            "fpn",
            "--iterations",
            "1150",
            "--max-minutes",
            "45",
            "--batch",
            "8",
            "--crop",
            "320",
        ],
        "baseline",
    ),
    "fpn640": Variant(
        "baseline 640×384 (FPN)",
        "main",
        [
            "--net",
            "fpn",
            "--input",
            "640x384",
            "--iterations",
            "400",
            "--max-minutes",
            "10",
            "--batch",
            "8",
            "--crop",
            "320",
        ],
    ),
    "fpn_adaptive": Variant(
        "adaptive with FPN",
        "main",
        [
            "--net",
            "fpn",
            "--resize",
            "adaptive",
            "--iterations",
            "300",
            "--max-minutes",
            "10",
            "--batch",
            "16",
            "--crop",
            "256",
        ],
    ),
    "shift_bev": Variant(
        "adaptive, no FPN, trained 5–60 m",
        "shift",
        [
            "--net",
            "bev",
            "--iterations",
            "250",
            "--max-minutes",
            "8",
            "--batch",
            "16",
            "--crop",
            "256",
        ],
    ),
    "shift_fpn": Variant(
        "baseline 1280×736, trained 5–60 m",
        "shift",
        [
            "--net",
            "fpn",
            "--nadir-only",
            "--iterations",
            "300",
            "--max-minutes",
            "10",
            "--batch",
            "8",
            "--crop",
            "320",
        ],
    ),
}


def model_file(name: str, runs: Path) -> Path:
    """The variant's ONNX model: exported from its checkpoint, else the bundled expert."""
    run = runs / name
    onnx_path = run / "model.onnx"
    checkpoint = run / "checkpoint.pt"
    if checkpoint.exists():
        from tools import export  # the train extra (torch) is needed only to export

        if not onnx_path.exists() or onnx_path.stat().st_mtime < checkpoint.stat().st_mtime:
            export.main(["--checkpoint", str(checkpoint), "--out", str(onnx_path), "--name", name])
        return onnx_path
    bundled = VARIANTS[name].bundled
    if bundled and model_path(bundled).exists():
        return model_path(bundled)
    raise SystemExit(f"paper_tables: {run}: no checkpoint.pt (train it, or pass --train-missing)")


def evaluate_model(
    model: Path, truth: Dict[str, Any], root: Path, images: List[Dict[str, Any]], config: Config
) -> Dict[str, Any]:
    """The service path over the images: COCO scores overall and by altitude, and speed."""
    detector = OnnxDetector(model, config.detector)
    results: List[Dict[str, Any]] = []
    total_ms: List[float] = []
    by_side: Dict[int, List[float]] = {}
    for image in images:
        frame = cv2.imread(str(root / image["file_name"]), cv2.IMREAD_COLOR)
        found = detect_frame(detector, frame, image.get("altitude_agl_m"), config)
        total_ms.append(found.times.total_ns / 1e6)
        by_side.setdefault(max(found.plan.input_wh), []).append(found.times.inference_ns / 1e6)
        results += coco_results(image["id"], found.detections)
    ids = [i["id"] for i in images]
    rows = []
    for low, high in ALTITUDE_BINS_M:
        chosen = [i["id"] for i in images if low <= i["altitude_agl_m"] < high]
        rows.append({"bin_m": [low, high], **coco_scores(truth, results, chosen)})
    metadata = detector.spec.metadata
    return {
        **coco_scores(truth, results, ids),
        "by_altitude": rows,
        "fps": 1000.0 / float(np.mean(total_ms)),
        "ms_by_side": {side: float(np.mean(v)) for side, v in sorted(by_side.items())},
        "parameters": _training(metadata).get("parameters"),
        "training": _budget(_training(metadata)),
        "model": str(model),
    }


def _budget(training: Dict[str, Any]) -> str:
    """'1150 it, 42 min' from a model's onboard.training (all its runs together)."""
    iterations = training.get("total_iterations", training.get("iterations"))
    seconds = training.get("total_seconds", training.get("seconds"))
    if iterations is None or seconds is None:
        return "—"
    return f"{iterations} it, {float(seconds) / 60:.0f} min"


def _training(metadata: Dict[str, str]) -> Dict[str, Any]:
    import json

    return dict(json.loads(metadata.get("onboard.training", "{}")))


def load_split(root: Path) -> Dict[str, Any]:
    import json

    path = root / "test.json"
    if not path.exists():
        raise SystemExit(f"paper_tables: {path}: no test split (write it with make_dataset)")
    return dict(json.loads(path.read_text()))


def _pct(value: float) -> str:
    return "—" if value != value else f"{100 * value:.1f}"


def render(results: Dict[str, Dict[str, Dict[str, Any]]], counts: Dict[str, int]) -> str:
    nadir = results["main_nadir"]
    shift = results["shift_nadir"]
    base_fps = nadir["fpn"]["fps"]
    lines = [
        "# Results: the paper's tables on the synthetic test sets",
        "",
        f"Written by `python3 tools/dev.py tool paper_tables` on "
        f"{datetime.date.today().isoformat()} — {platform.machine()}, {os.cpu_count()} CPU "
        f"cores, onnxruntime CPU provider. Every figure comes from the service's own path "
        "(`onboard.pipeline.detect_frame`) on ONNX exports; AP from pycocotools; FPS = 1 / mean "
        "(resize + inference + decode) per frame. Training recipes and times: "
        "`onboard/models/README.md`.",
        "",
        f"Test frames: {counts['main_nadir']} nadir and {counts['main_oblique']} oblique "
        f"(main set, altitudes 5–120 m); {counts['shift_nadir']} nadir of the height-transfer "
        "set (test 40–120 m).",
        "",
        "## Table I — baseline at two fixed sizes against adaptive resizing (nadir frames)",
        "",
        "| model | training | AP50 | AP70 | mAP | FPS | speed-up vs baseline 1280 |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in ("fpn640", "fpn", "bev"):
        r = nadir[name]
        lines.append(
            f"| {VARIANTS[name].label} | {r.get('training', '—')} | {_pct(r['AP50'])} | "
            f"{_pct(r['AP70'])} | "
            f"{_pct(r['mAP'])} | {r['fps']:.1f} | {r['fps'] / base_fps:.2f}× |"
        )
    classes = list(nadir["bev"].get("AP50_by_class", {}))
    lines += [
        "",
        "AP50 by class, nadir frames:",
        "",
        "| model | " + " | ".join(classes) + " |",
        "|---|" + "---:|" * len(classes),
    ]
    for name in ("fpn640", "fpn", "fpn_adaptive", "bev"):
        by_class = nadir[name].get("AP50_by_class", {})
        cells = " | ".join(_pct(by_class.get(c, float("nan"))) for c in classes)
        lines.append(f"| {VARIANTS[name].label} | {cells} |")
    oblique = results["main_oblique"]
    lines += [
        "",
        "Oblique frames, the baseline expert's own domain (the adaptive expert never sees them "
        "in the service):",
        "",
        "| model | AP50 | AP70 | FPS |",
        "|---|---:|---:|---:|",
    ]
    for name in ("fpn640", "fpn"):
        r = oblique[name]
        lines.append(
            f"| {VARIANTS[name].label} | {_pct(r['AP50'])} | {_pct(r['AP70'])} | {r['fps']:.1f} |"
        )
    lines += [
        "",
        "## Table V — adaptive resizing with and without the FPN (nadir frames)",
        "",
        "| model | parameters | training | AP50 | AP70 | FPS |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name in ("fpn_adaptive", "bev"):
        r = nadir[name]
        params = f"{r['parameters']:,}" if r.get("parameters") else "—"
        lines.append(
            f"| {VARIANTS[name].label} | {params} | {r.get('training', '—')} | {_pct(r['AP50'])} | "
            f"{_pct(r['AP70'])} | {r['fps']:.1f} |"
        )
    lines += [
        "",
        "## Table VI — height transfer: trained at 5–60 m, tested at 40–120 m (nadir)",
        "",
        "| net | trained on all altitudes (main set) | trained 5–60 m | change |",
        "|---|---:|---:|---:|",
    ]
    for full, low in (("fpn", "shift_fpn"), ("bev", "shift_bev")):
        a, b = shift[full], shift[low]
        lines.append(
            f"| {VARIANTS[full].label} | {_pct(a['AP50'])} ({a.get('training', '—')}) | "
            f"{_pct(b['AP50'])} ({b.get('training', '—')}) | "
            f"{100 * (b['AP50'] - a['AP50']):+.1f} AP50 |"
        )
    lines += [
        "",
        "Both columns are measured on the same test frames of the height-transfer set; the "
        "models of the first column were trained on the main set (all altitudes, another "
        "scene), those of the second on the low half of the height-transfer set.",
        "",
        "## AP50 by altitude",
        "",
        "![AP50 by altitude, nadir test frames](results/ap50_by_altitude.png)",
        "",
        "![AP50 by altitude, height transfer](results/ap50_by_altitude_transfer.png)",
        "",
        "| model | " + " | ".join(f"{lo:g}–{hi:g} m" for lo, hi in ALTITUDE_BINS_M) + " |",
        "|---|" + "---:|" * len(ALTITUDE_BINS_M),
    ]
    for name in ("fpn640", "fpn", "fpn_adaptive", "bev"):
        cells = " | ".join(_pct(row["AP50"]) for row in nadir[name]["by_altitude"])
        lines.append(f"| {VARIANTS[name].label} | {cells} |")
    lines += [
        "",
        "## Model input sizes of the adaptive expert (the paper's Fig. 4)",
        "",
        "![input sizes and inference time](results/input_sizes.png)",
        "",
        "| longer input side (px) | "
        + " | ".join(str(s) for s in nadir["bev"]["ms_by_side"])
        + " |",
        "|---|" + "---:|" * len(nadir["bev"]["ms_by_side"]),
        "| inference (ms) | "
        + " | ".join(f"{v:.1f}" for v in nadir["bev"]["ms_by_side"].values())
        + " |",
        "",
        f"Command: `{recorded_command('tools.paper_tables', sys.argv[1:])}`",
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="paper_tables", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--shift-dataset", type=Path, required=True)
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    parser.add_argument("--limit", type=int, default=0, help="test images per set (0: all)")
    parser.add_argument("--train-missing", action="store_true")
    args = parser.parse_args(argv)
    datasets = {"main": args.dataset, "shift": args.shift_dataset}
    if args.train_missing:
        from tools import train

        for name, variant in VARIANTS.items():
            if not (args.runs / name / "checkpoint.pt").exists():
                train.main(
                    [
                        "--dataset",
                        str(datasets[variant.dataset]),
                        "--out",
                        str(args.runs / name),
                        "--eval-split",
                        "",
                        *variant.train_args,
                    ]
                )
    config = default_config()
    # AP needs the whole precision–recall curve: keep low-scoring boxes.
    config = dataclasses.replace(
        config, detector=dataclasses.replace(config.detector, score_threshold=0.05)
    )
    models = {name: model_file(name, args.runs) for name in VARIANTS}
    subsets = {
        "main_nadir": ("main", True, ("fpn640", "fpn", "fpn_adaptive", "bev")),
        "main_oblique": ("main", False, ("fpn640", "fpn")),
        "shift_nadir": ("shift", True, ("fpn", "shift_fpn", "bev", "shift_bev")),
    }
    results: Dict[str, Dict[str, Dict[str, Any]]] = {}
    counts: Dict[str, int] = {}
    for subset, (which, nadir, names) in subsets.items():
        truth = load_split(datasets[which])
        images = [i for i in truth["images"] if bool(is_birds_eye(i)) == nadir]
        images = images[: args.limit] if args.limit else images
        counts[subset] = len(images)
        results[subset] = {}
        for name in names:
            print(f"paper_tables: {name} on {subset} ({len(images)} images)", flush=True)
            results[subset][name] = evaluate_model(
                models[name], truth, datasets[which], images, config
            )
    plots = args.out.parent / "results"
    plots.mkdir(parents=True, exist_ok=True)
    plot_ap_by_altitude(
        plots / "ap50_by_altitude.png",
        {
            VARIANTS[n].label: results["main_nadir"][n]["by_altitude"]
            for n in subsets["main_nadir"][2]
        },
    )
    plot_ap_by_altitude(
        plots / "ap50_by_altitude_transfer.png",
        {
            VARIANTS[n].label: results["shift_nadir"][n]["by_altitude"]
            for n in subsets["shift_nadir"][2]
        },
    )
    sides = input_sides(load_split(args.dataset))  # nadir images only
    plot_input_sizes(plots / "input_sizes.png", sides, results["main_nadir"]["bev"]["ms_by_side"])
    args.out.write_text(render(results, counts))
    print(f"paper_tables: wrote {args.out} and {plots}/")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
