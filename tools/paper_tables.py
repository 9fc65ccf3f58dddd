"""Reproduce the paper's tables at equal budgets, into docs/paper-tables.md: one command.

    python3 tools/dev.py tool make_dataset --out data/synth --count 2400 --seed 1
    python3 tools/dev.py tool paper_tables --dataset data/synth --runs runs/tables
        --train-missing [--jobs 2] [--out docs/paper-tables.md] [--json F] [--limit N]
    python3 tools/dev.py tool paper_tables --dataset data/synth --runs runs/pack
        --rows bev bev_low25 [--train-missing]

Each row is a detector trained by ``tools/train.py`` with one recipe of
:data:`VARIANTS` and the **same budget** (:data:`BUDGET_ITERATIONS`
iterations, :data:`BUDGET_MINUTES` minutes at most, one thread), one folder
each under ``--runs``; ``--train-missing`` trains the rows without a
checkpoint, ``--jobs`` at a time (the page's rows, or with ``--rows`` those rows,
whose figures are printed — AP50 by altitude and class, false vehicles per
megapixel — and the page not written). Every model is exported to ONNX and
evaluated through the service's own path (:func:`onboard.pipeline.detect_frame`:
plan, resize, onnxruntime, decode, NMS) on the test split; AP from
pycocotools, FPS from the timed stages.

- Table I — nadir test frames: the baseline at two fixed input sizes against
  the adaptive detector without FPN, with Lite0 (pretrained) and B0 (from
  scratch) backbones, the two bundled experts with two seeds each.
- Real ground — nadir frames on held-out real orthophotos; false vehicles
  per megapixel on real vehicle-free photographs (:mod:`tools.false_positives`).
- Oblique frames — the baseline's own domain.
- Table V — adaptive resizing with and without the feature pyramid.
- Table VI — height transfer as the paper ran it: trained below 25 % and
  below 50 % of the altitude range, tested on all altitudes, both nets.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from onboard.config import Config, default_config
from onboard.models import model_path
from onboard.pipeline import open_detector
from tools import false_positives, real_imagery, recorded_command
from tools.dataset_splits import is_birds_eye
from tools.evaluate import (
    ALTITUDE_BINS_M,
    SIZE_LABELS,
    ap_config,
    coco_scores,
    input_sides,
    plot_ap_by_altitude,
    plot_input_sizes,
    predict,
    vehicle_scores,
)

#: Every row of every table is trained with this budget: the same iterations,
#: the same time cap, one thread, two rows at a time on a 2-core machine. The
#: comparison is then the method's, not the budget's. The cap is a guard that a
#: row on this machine does not reach (a BEV row takes 12 minutes, a baseline row
#: 8): every row gets the same iterations.
BUDGET_ITERATIONS = 200
BUDGET_MINUTES = 35.0
BUDGET_THREADS = 1
#: The adaptive rows' reference area: a car covers 225 px² (23.7 × 9.5 px, 19 cm/px).
REFERENCE_AREA_PX2 = 225.0
#: Repeat-factor sampling (``tools/train.py --repeat-threshold``) in every row: a
#: class in fewer than half the training images is seen more often. Below 25 % of
#: the altitudes trucks are in 9 % of the frames (a low frame is too small for
#: most of them), over every altitude in 27 %.
REPEAT_THRESHOLD = 0.5
REPEAT = ["--repeat-threshold", f"{REPEAT_THRESHOLD:g}"]
#: Packed crops (``tools/train.py --pack``): low frames, shrunk below a crop, share it.
BEV_SAMPLES = [
    *("--batch", "16", "--crop", "256", "--pack", *REPEAT),
    *("--reference-area-px2", f"{REFERENCE_AREA_PX2:g}"),
]
#: The rows of the previous bundled expert's reference area (2.0.0).
BEV_SAMPLES_R450 = [*BEV_SAMPLES[:-1], "450"]
FPN_SAMPLES = ["--batch", "8", "--crop", "320", *REPEAT]


@dataclasses.dataclass(frozen=True)
class Variant:
    label: str
    train_args: Sequence[str]
    #: The bundled expert that this variant is, when it has no checkpoint of its own.
    bundled: Optional[str] = None


def _variant(label: str, *args: str, bundled: Optional[str] = None) -> Variant:
    return Variant(label, list(args), bundled)


#: The rows, in the order they are trained (the bundled experts first).
VARIANTS: Dict[str, Variant] = {
    "bev": _variant(
        "adaptive, no FPN, Lite0 (BEV expert)", "--net", "bev", *BEV_SAMPLES, bundled="bev"
    ),
    "fpn": _variant(
        "baseline 1280×736, FPN, Lite0 (baseline expert)",
        "--net",
        "fpn",
        *FPN_SAMPLES,
        bundled="baseline",
    ),
    "bev_b0": _variant(
        "adaptive, no FPN, B0 from scratch", "--net", "bev", "--backbone", "b0", *BEV_SAMPLES
    ),
    "bev_low25": _variant(
        "adaptive, no FPN, trained below 25 % of the altitudes",
        "--net",
        "bev",
        "--below-altitude-fraction",
        "0.25",
        *BEV_SAMPLES,
    ),
    "bev_seed2": _variant(
        "adaptive, no FPN, Lite0, seed 2", "--net", "bev", "--seed", "2", *BEV_SAMPLES
    ),
    "bev_low25_seed2": _variant(
        "adaptive, no FPN, trained below 25 % of the altitudes, seed 2",
        "--net",
        "bev",
        "--below-altitude-fraction",
        "0.25",
        "--seed",
        "2",
        *BEV_SAMPLES,
    ),
    "fpn_seed2": _variant(
        "baseline 1280×736, FPN, Lite0, seed 2", "--net", "fpn", "--seed", "2", *FPN_SAMPLES
    ),
    "fpn_low25": _variant(
        "baseline 1280×736, trained below 25 % of the altitudes",
        "--net",
        "fpn",
        "--below-altitude-fraction",
        "0.25",
        *FPN_SAMPLES,
    ),
    "fpn_low25_seed2": _variant(
        "baseline 1280×736, trained below 25 % of the altitudes, seed 2",
        "--net",
        "fpn",
        "--below-altitude-fraction",
        "0.25",
        "--seed",
        "2",
        *FPN_SAMPLES,
    ),
    "bev_random25": _variant(
        "adaptive, no FPN, a random sample of all altitudes as large as below 25 %",
        "--net",
        "bev",
        "--random-like-below",
        "0.25",
        *BEV_SAMPLES,
    ),
    "bev_objects25": _variant(
        "adaptive, no FPN, a random sample of all altitudes with as many objects as below 25 %",
        "--net",
        "bev",
        "--random-like-below",
        "0.25",
        "--random-match",
        "objects",
        *BEV_SAMPLES,
    ),
    "bev_low50": _variant(
        "adaptive, no FPN, trained below 50 % of the altitudes",
        "--net",
        "bev",
        "--below-altitude-fraction",
        "0.5",
        *BEV_SAMPLES,
    ),
    "fpn_low50": _variant(
        "baseline 1280×736, trained below 50 % of the altitudes",
        "--net",
        "fpn",
        "--below-altitude-fraction",
        "0.5",
        *FPN_SAMPLES,
    ),
    "bev_r450": _variant("adaptive, no FPN, Lite0, R = 450 px²", "--net", "bev", *BEV_SAMPLES_R450),
    "bev_r450_seed2": _variant(
        "adaptive, no FPN, Lite0, R = 450 px², seed 2",
        "--net",
        "bev",
        "--seed",
        "2",
        *BEV_SAMPLES_R450,
    ),
    "fpn640": _variant(
        "baseline 640×384, FPN, Lite0", "--net", "fpn", "--input", "640x384", *FPN_SAMPLES
    ),
    "fpn_adaptive": _variant(
        "adaptive with FPN, Lite0", "--net", "fpn", "--resize", "adaptive", *BEV_SAMPLES
    ),
}


def budget_args() -> List[str]:
    return [
        "--iterations",
        str(BUDGET_ITERATIONS),
        "--max-minutes",
        f"{BUDGET_MINUTES:g}",
        "--threads",
        str(BUDGET_THREADS),
    ]


def train_missing(dataset: Path, runs: Path, names: Sequence[str], jobs: int) -> None:
    """Train the rows without a checkpoint, ``jobs`` at a time, each in its own process."""
    queue = [n for n in names if not (runs / n / "checkpoint.pt").exists()]
    running: List[Any] = []
    while queue or running:
        while queue and len(running) < jobs:
            name = queue.pop(0)
            (runs / name).mkdir(parents=True, exist_ok=True)
            command = [
                sys.executable,
                "-m",
                "tools.train",
                "--dataset",
                str(dataset),
                "--out",
                str(runs / name),
                "--eval-split",
                "",
                *budget_args(),
                *VARIANTS[name].train_args,
            ]
            print(f"paper_tables: training {name}: {' '.join(command[2:])}", flush=True)
            log = (runs / name / "train.log").open("w")
            running.append((name, subprocess.Popen(command, stdout=log, stderr=log), log))
        for entry in list(running):
            name, process, log = entry
            if process.poll() is not None:
                log.close()
                running.remove(entry)
                if process.returncode:
                    raise SystemExit(
                        f"paper_tables: training {name} failed (see {runs / name}/train.log)"
                    )
                print(f"paper_tables: trained {name}", flush=True)
        if running:
            time.sleep(2.0)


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
    detector = open_detector(model, config.detector)
    results, run, frames = predict(detector, root, images, config)
    by_side: Dict[int, List[float]] = {}
    for found in frames:
        by_side.setdefault(max(found.plan.input_wh), []).append(found.times.inference_ns / 1e6)
    rows = []
    for low, high in ALTITUDE_BINS_M:
        chosen = [i["id"] for i in run if low <= i["altitude_agl_m"] < high]
        rows.append({"bin_m": [low, high], **coco_scores(truth, results, chosen)})
    training = _training(detector.spec.metadata)
    return {
        **coco_scores(truth, results, [i["id"] for i in run]),
        "vehicles": vehicle_scores(truth, results, [i["id"] for i in run]),
        "by_altitude": rows,
        # NaN, as the scores of a subset without frames: "—" in the tables.
        "fps": (
            1000.0 / float(np.mean([f.times.total_ns / 1e6 for f in frames]))
            if frames
            else float("nan")
        ),
        "ms_by_side": {side: float(np.mean(v)) for side, v in sorted(by_side.items())},
        "parameters": training.get("parameters"),
        "training": _budget(training),
        "model": str(model),
    }


def _budget(training: Dict[str, Any]) -> str:
    """'300 it, 14 min' from a model's onboard.training (all its runs together)."""
    iterations = training.get("total_iterations", training.get("iterations"))
    seconds = training.get("total_seconds", training.get("seconds"))
    if iterations is None or seconds is None:
        return "—"
    return f"{iterations} it, {float(seconds) / 60:.1f} min"


def _training(metadata: Dict[str, str]) -> Dict[str, Any]:
    return dict(json.loads(metadata.get("onboard.training", "{}")))


def load_split(root: Path) -> Dict[str, Any]:
    path = root / "test.json"
    if not path.exists():
        raise SystemExit(f"paper_tables: {path}: no test split (write it with make_dataset)")
    return dict(json.loads(path.read_text()))


def _pct(value: float) -> str:
    return "—" if value != value else f"{100 * value:.1f}"


def _fps(value: float) -> str:
    return "—" if value != value else f"{value:.1f}"


def _vehicles(row: Dict[str, Any]) -> str:
    """'AP50 any vehicle | by size…' cells of a row."""
    vehicles = row.get("vehicles", {})
    by_size = vehicles.get("AP50_by_size", {})
    cells = [_pct(vehicles.get("AP50", float("nan")))]
    cells += [_pct(by_size.get(label, float("nan"))) for label in SIZE_LABELS]
    return " | ".join(cells)


def _spread(a: float, b: float) -> str:
    """Two seeds: their mean ± half their difference, in AP points."""
    return f"{50 * (a + b):.1f} ± {50 * abs(a - b):.1f}"


#: Which rows are measured on which test frames.
SUBSETS: Dict[str, Sequence[str]] = {
    "nadir": (
        "fpn640",
        "fpn",
        "fpn_seed2",
        "fpn_adaptive",
        "bev_b0",
        "bev",
        "bev_seed2",
        "bev_low25",
        "bev_low50",
        "bev_random25",
        "bev_objects25",
        "bev_r450",
        "bev_r450_seed2",
        "fpn_low25",
        "fpn_low50",
        "bev_low25_seed2",
        "fpn_low25_seed2",
    ),
    "oblique": ("fpn640", "fpn", "fpn_seed2"),
    "real": (
        *("fpn", "fpn_seed2", "bev_b0", "bev", "bev_seed2", "bev_r450", "bev_r450_seed2"),
        *("fpn_low50", "fpn_low25", "bev_low50", "bev_low25", "bev_random25", "bev_objects25"),
        *("bev_low25_seed2", "fpn_low25_seed2"),
    ),
}
#: The rows of the real-ground table (the height-transfer rows are in Table VI).
REAL_ROWS = ("fpn", "fpn_seed2", "bev_b0", "bev", "bev_seed2", "bev_r450", "bev_r450_seed2")
#: The rows measured for false vehicles on real vehicle-free photographs.
NEGATIVE_ROWS = ("fpn", "fpn_seed2", "bev_b0", "bev", "bev_seed2", "bev_r450", "bev_r450_seed2")


def subset_images(truth: Dict[str, Any], subset: str) -> List[Dict[str, Any]]:
    """nadir: synthetic-world nadir frames; oblique: every oblique frame; real: nadir frames on
    real ground (held-out photographs)."""
    images = truth["images"]
    if subset == "oblique":
        return [i for i in images if is_birds_eye(i) is False]
    real = subset == "real"
    return [i for i in images if is_birds_eye(i) and (i.get("ground") == "real") == real]


def render(
    results: Dict[str, Dict[str, Dict[str, Any]]],
    negatives: Dict[str, Dict[str, Any]],
    counts: Dict[str, int],
) -> str:
    nadir, oblique, real = results["nadir"], results["oblique"], results["real"]
    base_fps = nadir["fpn"]["fps"]
    label = {n: v.label for n, v in VARIANTS.items()}
    lines = [
        "# Results: the paper's tables at equal budgets",
        "",
        f"Written by `python3 tools/dev.py tool paper_tables` on "
        f"{datetime.date.today().isoformat()} — {platform.machine()}, {os.cpu_count()} CPU "
        f"cores, onnxruntime CPU provider. Every figure comes from the service's own path "
        "(`onboard.pipeline.detect_frame`) on ONNX exports; AP from pycocotools (score "
        "threshold 0.05 for the precision–recall curve); FPS = 1 / mean (resize + inference + "
        "decode) per frame, one frame at a time. FPS on this shared machine drift between "
        "runs, and between rows of one network (the two seeds of a row): the speed ratio of "
        "the experts is `onboard bench`'s, two experts over the same frames in one run.",
        "",
        f"**Budget: every row of every table was trained with the same budget** — "
        f"{BUDGET_ITERATIONS} iterations, capped at {BUDGET_MINUTES:g} minutes, "
        f"{BUDGET_THREADS} thread, two rows at a time on this machine; BEV rows take "
        "16 crops of 256 px an iteration, baseline rows 8 crops of 320 px (about the same "
        f"pixels). Adaptive rows resize every frame so that a car covers "
        f"{REFERENCE_AREA_PX2:g} px². The training column says what each row got. The "
        "bundled BEV expert is the recipe of the row `bev` (seed 0) trained three times as "
        "long; the bundled baseline is the row `fpn` (seed 0) trained on from its weights "
        "with the oblique frames twice as often (their budgets: see the model card). Every "
        "row samples its images "
        f"with repeat factors (`--repeat-threshold {REPEAT_THRESHOLD:g}`): a class in fewer "
        "than half the training images is seen more often.",
        "",
        f"Test frames (the test split, never trained on): {counts['nadir']} nadir frames of "
        f"the synthetic world, {counts['oblique']} oblique frames, {counts['real']} nadir "
        "frames on real ground (held-out NEON orthophotos with vehicles laid on them); "
        "altitudes 5–120 m.",
        "",
        "## Table I — baseline at two fixed sizes against adaptive resizing (nadir frames)",
        "",
        "| model | training | AP50 | AP70 | mAP | FPS | speed-up vs baseline 1280 |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in ("fpn640", "fpn", "fpn_seed2", "bev_b0", "bev", "bev_seed2"):
        r = nadir[name]
        lines.append(
            f"| {label[name]} | {r.get('training', '—')} | {_pct(r['AP50'])} | "
            f"{_pct(r['AP70'])} | {_pct(r['mAP'])} | {r['fps']:.1f} | "
            f"{r['fps'] / base_fps:.2f}× |"
        )
    lines += [
        "",
        "Two seeds (mean ± half the difference, AP50): "
        f"BEV expert {_spread(nadir['bev']['AP50'], nadir['bev_seed2']['AP50'])}, "
        f"baseline {_spread(nadir['fpn']['AP50'], nadir['fpn_seed2']['AP50'])}; "
        f"pretrained Lite0 against B0 from scratch, same budget: "
        f"{100 * (nadir['bev']['AP50'] - nadir['bev_b0']['AP50']):+.1f} AP50.",
    ]
    classes = list(nadir["bev"].get("AP50_by_class", {}))
    lines += [
        "",
        "AP50 by class, nadir frames:",
        "",
        "| model | " + " | ".join(classes) + " |",
        "|---|" + "---:|" * len(classes),
    ]
    for name in ("fpn640", "fpn", "fpn_adaptive", "bev_b0", "bev", "bev_seed2"):
        by_class = nadir[name].get("AP50_by_class", {})
        cells = " | ".join(_pct(by_class.get(c, float("nan"))) for c in classes)
        lines.append(f"| {label[name]} | {cells} |")
    lines += [
        "",
        "## Real ground (nadir frames on held-out real orthophotos)",
        "",
        "| model | AP50 | AP70 | " + " | ".join(f"AP50 {c}" for c in classes) + " |",
        "|---|---:|---:|" + "---:|" * len(classes),
    ]
    for name in REAL_ROWS:
        r = real[name]
        by_class = r.get("AP50_by_class", {})
        cells = " | ".join(_pct(by_class.get(c, float("nan"))) for c in classes)
        lines.append(f"| {label[name]} | {_pct(r['AP50'])} | {_pct(r['AP70'])} | {cells} |")
    lines += [
        "",
        "## False vehicles on real vehicle-free imagery",
        "",
        "The held-out photographs of `tools/real_imagery.py` (forest, grassland with tree "
        "clumps, an empty road; no vehicle in them), cut into camera frames at their true "
        "GSD (10 cm/px), at the service's thresholds (`[detector]` defaults): every car, van "
        "or truck reported is false (`python3 tools/dev.py tool false_positives`).",
        "",
        "| model | megapixels | false vehicles | per megapixel |",
        "|---|---:|---:|---:|",
    ]
    for name in NEGATIVE_ROWS:
        r = negatives[name]
        lines.append(
            f"| {label[name]} | {r['megapixels']:.2f} | {r['false_vehicles']} | "
            f"{r['false_vehicles_per_mp']:.2f} |"
        )
    lines += [
        "",
        "## Oblique frames, the baseline expert's own domain",
        "",
        "(The adaptive expert never sees them in the service.)",
        "",
        "AP50 over the four classes, and of a vehicle whatever its class (car, van and "
        "truck as one; `tools/evaluate.vehicle_scores`), overall and by the size of its box "
        "(√area in native pixels). A fixed-size detector cannot tell a van from a nearer "
        "car: the vehicle columns say whether it finds them.",
        "",
        f"| model | AP50 | AP70 | AP50 any vehicle | {' | '.join(SIZE_LABELS)} | FPS |",
        "|---|---:|---:|---:|" + "---:|" * len(SIZE_LABELS) + "---:|",
    ]
    for name in SUBSETS["oblique"]:
        r = oblique[name]
        lines.append(
            f"| {label[name]} | {_pct(r['AP50'])} | {_pct(r['AP70'])} | {_vehicles(r)} | "
            f"{r['fps']:.1f} |"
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
            f"| {label[name]} | {params} | {r.get('training', '—')} | {_pct(r['AP50'])} | "
            f"{_pct(r['AP70'])} | {r['fps']:.1f} |"
        )
    lines += [
        "",
        "## The reference area R, 450 against 225",
        "",
        "The bundled BEV expert resizes so that a car covers 225 px² (23.7 × 9.5 px, "
        "19.0 cm/px); these rows are the same net and budget at 450 px² (33.5 × 13.4 px, "
        "13.4 cm/px), the previous bundled expert's.",
        "",
        "| model | AP50 nadir | AP50 real ground | FPS | false vehicles per megapixel |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in ("bev", "bev_seed2", "bev_r450", "bev_r450_seed2"):
        lines.append(
            f"| {label[name]} | {_pct(nadir[name]['AP50'])} | {_pct(real[name]['AP50'])} | "
            f"{nadir[name]['fps']:.1f} | {negatives[name]['false_vehicles_per_mp']:.2f} |"
        )
    lines += [
        "",
        "## Table VI — height transfer: trained on the low altitudes only, tested on all",
        "",
        "As the paper ran it: the same training split cut to the images below 25 % and below "
        "50 % of its altitude range (5–120 m: below 33.5 m and below 62 m), tested on every "
        "nadir test frame of the synthetic world, then of real ground.",
        "",
        "| net | all altitudes | below 50 % | change | below 25 % | change |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for subset, where in ((nadir, "synthetic world"), (real, "real ground")):
        if subset is real:
            lines += [
                "",
                "The same rows on the nadir frames on real ground (28–120 m):",
                "",
                "| net | all altitudes | below 50 % | change | below 25 % | change |",
                "|---|---:|---:|---:|---:|---:|",
            ]
        for full, half, quarter in (
            ("fpn", "fpn_low50", "fpn_low25"),
            ("bev", "bev_low50", "bev_low25"),
        ):
            a, b, c = subset[full]["AP50"], subset[half]["AP50"], subset[quarter]["AP50"]
            lines.append(
                f"| {label[full]} | {_pct(a)} | {_pct(b)} | {100 * (b - a):+.1f} | {_pct(c)} | "
                f"{100 * (c - a):+.1f} |"
            )
        seeds = []
        for net, full, quarter in (("baseline", "fpn", "fpn_low25"), ("BEV", "bev", "bev_low25")):
            first = subset[quarter]["AP50"] - subset[full]["AP50"]
            second = subset[f"{quarter}_seed2"]["AP50"] - subset[f"{full}_seed2"]["AP50"]
            seeds.append(
                f"{net} {_pct(subset[f'{full}_seed2']['AP50'])} → "
                f"{_pct(subset[f'{quarter}_seed2']['AP50'])} ({100 * second:+.1f}; over the two "
                f"seeds {50 * (first + second):+.1f} ± {50 * abs(first - second):.1f})"
            )
        lines += ["", f"Seed 2 of both rows below 25 % ({where}): " + "; ".join(seeds) + "."]
        full, control = subset["bev"]["AP50"], subset["bev_random25"]["AP50"]
        objects = subset["bev_objects25"]["AP50"]
        lines += [
            "",
            f"The controls ({where}): the adaptive net trained on a random sample of every "
            f"altitude, as many images as below 25 %, gets {_pct(control)} AP50 "
            f"({100 * (control - full):+.1f}); as many labelled objects as below 25 % (a low "
            "frame covers little ground: as many images hold three times the objects), "
            f"{_pct(objects)} ({100 * (objects - full):+.1f}). What the row below 25 % loses "
            "beyond the second control is the missing altitudes', the rest is fewer objects.",
        ]
    lines += [
        "",
        "## AP50 by altitude (nadir frames)",
        "",
        "![AP50 by altitude, nadir test frames](results/ap50_by_altitude.png)",
        "",
        "![AP50 by altitude, height transfer](results/ap50_by_altitude_transfer.png)",
        "",
        "| model | " + " | ".join(f"{lo:g}–{hi:g} m" for lo, hi in ALTITUDE_BINS_M) + " |",
        "|---|" + "---:|" * len(ALTITUDE_BINS_M),
    ]
    for name in SUBSETS["nadir"]:
        cells = " | ".join(_pct(row["AP50"]) for row in nadir[name]["by_altitude"])
        lines.append(f"| {label[name]} | {cells} |")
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


def page_rows() -> List[str]:
    """The rows the page shows, in the order of :data:`VARIANTS` (a variant that no table
    shows would be one only ``--rows`` evaluates, and is not trained for the page)."""
    shown = {n for names in SUBSETS.values() for n in names} | set(NEGATIVE_ROWS)
    return [n for n in VARIANTS if n in shown]


def print_rows(
    args: argparse.Namespace, truth: Dict[str, Any], ap_config: Config, config: Config
) -> int:
    """``--rows``: each row's AP50 on the synthetic and real-ground nadir test frames, by
    altitude and by class, its FPS, and its false vehicles per megapixel on the real
    vehicle-free photographs at the service's thresholds, printed (and written to
    ``--json``)."""
    figures: Dict[str, Dict[str, Any]] = {}
    bins = " | ".join(f"{low:g}–{high:g} m" for low, high in ALTITUDE_BINS_M)
    classes = " / ".join(c["name"] for c in sorted(truth["categories"], key=lambda c: c["id"]))
    print(f"| row | subset | AP50 | AP70 | FPS | {bins} | AP50 {classes} |")
    print("|---|---|---:|---:|---:|" + "---:|" * len(ALTITUDE_BINS_M) + "---|")
    for name in args.rows:
        model = model_file(name, args.runs)
        subsets = ("nadir", "real", "oblique") if name in SUBSETS["oblique"] else ("nadir", "real")
        for subset in subsets:
            images = subset_images(truth, subset)
            images = images[: args.limit] if args.limit else images
            found = evaluate_model(model, truth, args.dataset, images, ap_config)
            figures.setdefault(name, {})[subset] = found
            by_bin = " | ".join(_pct(b["AP50"]) for b in found["by_altitude"])
            by_class = " / ".join(_pct(v) for v in found.get("AP50_by_class", {}).values())
            print(
                f"| {name} ({found['training']}) | {subset} | {_pct(found['AP50'])} | "
                f"{_pct(found['AP70'])} | {_fps(found['fps'])} | {by_bin} | {by_class} |",
                flush=True,
            )
            if subset == "oblique":
                sizes = " / ".join(SIZE_LABELS)
                print(f"{name} on oblique frames, AP50 any vehicle | {sizes}: {_vehicles(found)}")
    try:
        photos = real_imagery.load_all("test")
    except real_imagery.RealImageryError as error:
        print(f"paper_tables: no false vehicles measured: {error}")
        photos = []
    for name in args.rows if photos else ():
        detector = open_detector(model_file(name, args.runs), config.detector)
        negatives = false_positives.count(detector, config, photos)
        figures[name]["negatives"] = negatives
        print(
            f"{name}: {negatives['false_vehicles_per_mp']:.2f} false vehicles per megapixel "
            f"({negatives['false_vehicles']} on {negatives['megapixels']:.2f} MP of real "
            "vehicle-free photographs)"
        )
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    return 0


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="paper_tables", description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--runs", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=Path("docs/paper-tables.md"))
    parser.add_argument("--limit", type=int, default=0, help="test images per subset (0: all)")
    parser.add_argument("--train-missing", action="store_true")
    parser.add_argument("--jobs", type=int, default=2, help="rows trained at once")
    parser.add_argument("--json", type=Path, help="also write every figure to this file")
    parser.add_argument(
        "--rows",
        nargs="+",
        choices=list(VARIANTS),
        help="evaluate only these rows (their checkpoints under --runs) and print their "
        "figures; the page is not written",
    )
    args = parser.parse_args(argv)
    if args.train_missing:
        train_missing(args.dataset, args.runs, args.rows or page_rows(), max(1, args.jobs))
    config = default_config()
    # AP needs the whole precision–recall curve, per class as COCO measures it.
    at_ap = ap_config(config)
    truth = load_split(args.dataset)
    if args.rows:
        return print_rows(args, truth, at_ap, config)
    models = {name: model_file(name, args.runs) for name in page_rows()}
    results: Dict[str, Dict[str, Dict[str, Any]]] = {}
    counts: Dict[str, int] = {}
    for subset, names in SUBSETS.items():
        images = subset_images(truth, subset)
        images = images[: args.limit] if args.limit else images
        counts[subset] = len(images)
        results[subset] = {}
        for name in names:
            print(f"paper_tables: {name} on {subset} ({len(images)} images)", flush=True)
            results[subset][name] = evaluate_model(models[name], truth, args.dataset, images, at_ap)
    print("paper_tables: false vehicles on real vehicle-free imagery", flush=True)
    photos = real_imagery.load_all("test")
    negatives = {
        name: false_positives.count(open_detector(models[name], config.detector), config, photos)
        for name in NEGATIVE_ROWS
    }
    plots = args.out.parent / "results"
    plots.mkdir(parents=True, exist_ok=True)
    nadir = results["nadir"]
    plot_ap_by_altitude(
        plots / "ap50_by_altitude.png",
        {
            VARIANTS[n].label: nadir[n]["by_altitude"]
            for n in ("fpn640", "fpn", "fpn_adaptive", "bev_b0", "bev")
        },
    )
    plot_ap_by_altitude(
        plots / "ap50_by_altitude_transfer.png",
        {
            VARIANTS[n].label: nadir[n]["by_altitude"]
            for n in (
                "fpn",
                "fpn_low50",
                "fpn_low25",
                "bev",
                "bev_low50",
                "bev_low25",
                "bev_random25",
                "bev_objects25",
            )
        },
    )
    sides = input_sides(truth)  # nadir images only
    plot_input_sizes(plots / "input_sizes.png", sides, nadir["bev"]["ms_by_side"])
    args.out.write_text(render(results, negatives, counts))
    if args.json:
        args.json.write_text(
            json.dumps({"results": results, "negatives": negatives, "counts": counts}, indent=1)
        )
    print(f"paper_tables: wrote {args.out} and {plots}/")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
