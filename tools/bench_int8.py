"""The INT8 experts against the float ones: CPU time a frame, paired, and what they find.

    python3 tools/dev.py bench int8 [--frames 24] [--pairs 8] [--dataset data/synth] [--json]

Per expert, one run: passes over the same prepared inputs (``onboard bench``'s survey,
nadir frames at 10–120 m, each planned and resized as the service does for that expert)
alternate between the float model and its INT8 twin, A B B A … (``onboard/core/paired``).
Each pair gives the float pass's process CPU time over the INT8 pass's; the median with
its 95 % interval is judged against the goal (INT8 ≥ 1.8× less CPU a frame). Only the
model's run is timed: resize and decode are the same code for both. Wall-clock frames a
second are printed beside. The sessions are the service's (``[detector]`` as configured:
its threads, its pool sleeping between runs).

With ``--dataset`` (a ``make_dataset`` folder), each model's AP50 on its test split
through the service's path as the model card reports it (the BEV expert on the nadir
frames of the rendered world and of real ground; the baseline on those and the oblique
frames), float and INT8 one after the other. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Sequence

import numpy as np

from onboard.bench import survey_frames
from onboard.config import Config, default_config
from onboard.core import paired
from onboard.models import model_path
from onboard.pipeline import Detector, frame_plan, open_expert

#: Issue 37's goal: the INT8 expert takes at most 1/1.8 of the float one's CPU a frame.
GOAL = 1.8
#: The test subsets each expert is judged on (tools/paper_tables.subset_images).
SUBSETS = {"bev": ("nadir", "real"), "baseline": ("nadir", "real", "oblique")}


def with_precision(config: Config, precision: str) -> Config:
    return dataclasses.replace(
        config, detector=dataclasses.replace(config.detector, precision=precision)
    )


def inputs_for(detector: Detector, config: Config, frames: Sequence[Any]) -> List[np.ndarray]:
    """Each frame planned and prepared as the service prepares it for ``detector``."""
    prepared = []
    for frame in frames:
        image = frame.rendered.image
        wh = (int(image.shape[1]), int(image.shape[0]))
        plan = frame_plan(detector, wh, frame.altitude_agl_m, config)
        prepared.append(np.array(detector.prepare(image, plan)))
    return prepared


def bench_expert(expert: str, config: Config, frames: Sequence[Any], pairs: int) -> Dict[str, Any]:
    """The paired passes of one expert: per window its CPU and wall time a frame."""
    detectors = {
        "a": open_expert(expert, with_precision(config, "fp32")),
        "b": open_expert(expert, with_precision(config, "int8")),
    }
    inputs = inputs_for(detectors["a"], config, frames)
    for detector in detectors.values():  # every shape once before anything is timed
        for tensor in inputs:
            detector.model.run(tensor)
    windows: List[Dict[str, Any]] = []
    for pair, condition in paired.schedule(pairs):
        model = detectors[condition].model
        cpu, wall = time.process_time(), time.perf_counter()
        for tensor in inputs:
            model.run(tensor)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        windows.append(
            {
                "pair": pair,
                "precision": "fp32" if condition == "a" else "int8",
                "cpu_ms": 1000.0 * cpu / len(inputs),
                "fps": len(inputs) / wall,
            }
        )
    ratio = paired.estimate(
        paired.ratios(
            [(w["pair"], "a" if w["precision"] == "fp32" else "b", w["cpu_ms"]) for w in windows],
            lambda fp32, int8: fp32 / int8,
        )
    )

    def median_of(precision: str, key: str) -> float:
        return paired.median([w[key] for w in windows if w["precision"] == precision])

    return {
        "expert": expert,
        "models": {k: Path(d.path).name for k, d in zip(("fp32", "int8"), detectors.values())},
        "frames": len(inputs),
        "mean_input_mpx": float(np.mean([t.shape[2] * t.shape[3] for t in inputs]) / 1e6),
        "windows": windows,
        "cpu_ms": {p: median_of(p, "cpu_ms") for p in ("fp32", "int8")},
        "fps": {p: median_of(p, "fps") for p in ("fp32", "int8")},
        "ratio": dataclasses.asdict(ratio),
        "verdict": paired.verdict(ratio, GOAL, at_least=True),
    }


def accuracy(expert: str, config: Config, dataset: Path) -> Dict[str, Dict[str, float]]:
    """AP50 of the float and INT8 models on the test subsets, as the model card's rows."""
    from tools.evaluate import ap_config  # lazy: pycocotools only with --dataset
    from tools.paper_tables import evaluate_model, load_split, subset_images

    truth = load_split(dataset)
    figures: Dict[str, Dict[str, float]] = {}
    for precision in ("fp32", "int8"):
        at_ap = ap_config(with_precision(config, precision))
        path = model_path(expert, "", precision)
        for subset in SUBSETS[expert]:
            result = evaluate_model(path, truth, dataset, subset_images(truth, subset), at_ap)
            figures.setdefault(subset, {})[precision] = 100.0 * float(result["AP50"])
    return figures


def print_expert(report: Dict[str, Any]) -> None:
    print(
        f"  {report['expert']}: {report['models']['fp32']} against {report['models']['int8']}, "
        f"{report['frames']} frames, mean input {report['mean_input_mpx']:.2f} Mpx"
    )
    for w in report["windows"]:
        print(
            f"    pair {w['pair']:2d} {w['precision']}  {w['cpu_ms']:7.1f} ms CPU a frame  "
            f"{w['fps']:6.1f} fps"
        )
    print(
        f"    medians: fp32 {report['cpu_ms']['fp32']:.1f} ms CPU a frame "
        f"({report['fps']['fp32']:.1f} fps), int8 {report['cpu_ms']['int8']:.1f} ms "
        f"({report['fps']['int8']:.1f} fps)"
    )
    line = paired.describe(
        "    CPU a frame, fp32 over int8",
        paired.Estimate(**report["ratio"]),
        GOAL,
        at_least=True,
        scale=1.0,
        unit="x",
        digits=2,
    )
    print(line)


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench int8", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--pairs", type=int, default=8)
    parser.add_argument("--dataset", type=Path, help="a make_dataset folder: AP50 too")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.frames < 1 or args.pairs < 1:
        print("bench int8: --frames and --pairs must be >= 1", file=sys.stderr)
        return 2
    if args.dataset is not None and not (args.dataset / "test.json").is_file():
        print(f"bench int8: {args.dataset}: no test.json (make_dataset writes it)", file=sys.stderr)
        return 2
    config = default_config()
    frames = survey_frames(config, args.frames)
    threads = config.detector.intra_op_threads or "onnxruntime's default"
    print(
        f"bench int8: {args.frames} nadir survey frames 1280 × 720 at 10–120 m, {args.pairs} "
        f"pairs of passes A B B A … (A float, B INT8), the model's run only; intra_op_threads "
        f"{threads}, the pool sleeping between runs"
    )
    reports = []
    for expert in ("bev", "baseline"):
        report = bench_expert(expert, config, frames, args.pairs)
        if args.dataset is not None:
            report["ap50"] = accuracy(expert, config, args.dataset)
        reports.append(report)
        print_expert(report)
        for subset, figures in report.get("ap50", {}).items():
            print(
                f"    AP50 on the test split's {subset} frames: fp32 {figures['fp32']:.1f}, "
                f"int8 {figures['int8']:.1f} ({figures['int8'] - figures['fp32']:+.1f})"
            )
    if args.json:
        print(json.dumps(reports, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
