"""``onboard bench``: both experts over the same frames of a simulated nadir survey, and the
oblique path against the baseline over the same oblique frames.

The frames are rendered first (not timed) by the synthetic camera looking
straight down from altitudes spread evenly over 10–120 m, over a scene the
bundled models were not trained on. Each expert then runs every frame
through the service's path (:func:`onboard.pipeline.detect_still`, the way
``onboard detect`` and the service take a frame) after its warm-up; the
adaptive expert with its altitude, the baseline letterboxed. Then the same
poses with the gimbal 45° off nadir: the BEV expert on each frame's ground
plane (the service's route for them) and the baseline, on the same frames.
Reported per route: frames per second, the mean time of each stage (resize —
for the ground plane the warp —, inference, decode), the peak resident memory
while it ran, and its recall and precision at IoU 0.5 against the world's
truth — a faster detector that finds nothing would be no result. The oblique
truth holds every vehicle in view up to the horizon; the ground plane stops
where its GSD would be too coarse (docs/detectors.md), so its recall here
counts the far vehicles it is not meant to see.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import random
import resource
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Dict, List, Sequence

import numpy as np

from onboard.config import Config
from onboard.core import paired
from onboard.core.experts import ExpertChoice
from onboard.core.geometry import Quaternion, off_nadir_deg, quat_from_euler_deg, quat_multiply
from onboard.core.photo_meta import PhotoPose
from onboard.pipeline import Detector, detect_still, open_expert, warm_up
from onboard.sim.camera import RenderedFrame, SyntheticCamera, match_counts
from onboard.sim.scene import Scene
from onboard.sim.world import Flight

#: The paired speedup's goal (issue 37: >= 5x).
SPEEDUP_GOAL = 5.0
#: A scene seed the bundled models' training data did not use.
BENCH_SEED = 7
ALTITUDE_RANGE_M = (10.0, 120.0)
#: The oblique survey's gimbal: 45° off nadir (the middle of the real photographs' 41–58°).
OBLIQUE_PITCH_DEG = -45.0
#: Each route: the expert, how it sees a frame.
ROUTES = {
    "bev": ExpertChoice("bev", "bench"),
    "ground": ExpertChoice("bev", "bench", "ground"),
    "baseline": ExpertChoice("baseline", "bench"),
}


@dataclass(frozen=True)
class SurveyFrame:
    altitude_agl_m: float
    rendered: RenderedFrame
    camera_to_ned: Quaternion

    @property
    def off_nadir_deg(self) -> float:
        return off_nadir_deg(self.camera_to_ned)


def survey_frames(
    config: Config, count: int, seed: int = BENCH_SEED, pitch_deg: float = -90.0
) -> List[SurveyFrame]:
    """``count`` frames, altitudes evenly over 10–120 m, positions and headings drawn; the
    camera looks ``pitch_deg`` below the horizon (−90: nadir, the survey's)."""
    rng = random.Random(seed)
    flight = Flight(seed)
    scene = Scene(flight.terrain, seed)
    camera = SyntheticCamera(config.camera, scene, seed=seed)
    low, high = ALTITUDE_RANGE_M
    frames = []
    for index in range(count):
        altitude = low + (high - low) * (index / max(1, count - 1))
        north, east = rng.uniform(0.0, 300.0), rng.uniform(0.0, 250.0)
        ground = flight.terrain.height_m(north, east)
        heading = quat_from_euler_deg(0.0, 0.0, rng.uniform(-180.0, 180.0))
        attitude = quat_multiply(heading, quat_from_euler_deg(0.0, pitch_deg, 0.0))
        rendered = camera.render((north, east, -(ground + altitude)), attitude, noise_sigma=2.0)
        frames.append(SurveyFrame(altitude, rendered, attitude))
    return frames


def _reset_peak_rss() -> bool:
    """Zero the kernel's high-water mark of this process (Linux); False where it cannot."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _peak_rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    # ru_maxrss: kilobytes on Linux, bytes on macOS; never reset.
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (1024.0 * 1024.0 if sys.platform == "darwin" else 1024.0)


def run_expert(route: str, config: Config, frames: Sequence[SurveyFrame]) -> Dict[str, Any]:
    """One route over the frames: FPS, stage means, peak RSS, recall and precision."""
    resettable = _reset_peak_rss()
    choice = ROUTES[route]
    detector = open_expert(choice.expert, config)
    shapes = warm_up(detector, config)

    def only(expert: str) -> Detector:
        assert expert == choice.expert, (expert, choice)  # the ground plane never falls back here
        return detector

    times, inputs, hits, found_total, true_total = [], [], 0, 0, 0
    cpu_started_ns = time.process_time_ns()
    for frame in frames:
        pose = PhotoPose(
            config.camera, frame.altitude_agl_m, frame.off_nadir_deg, frame.camera_to_ned, ""
        )
        _, result = detect_still(only, frame.rendered.image, pose, choice, config)
        times.append(result.times)
        inputs.append(result.plan.input_wh[0] * result.plan.input_wh[1])
        tp, found, true = match_counts(result, frame.rendered, detector.decoder.service_classes)
        hits, found_total, true_total = hits + tp, found_total + found, true_total + true
    cpu_ns = time.process_time_ns() - cpu_started_ns
    total_s = sum(t.total_ns for t in times) / 1e9
    return {
        "expert": route,
        "model": detector.spec.name,
        "provider": detector.model.providers[0],
        "frames": len(frames),
        "fps": len(frames) / total_s if total_s > 0 else math.inf,
        # The process's, every thread (onnxruntime's pool among them, spinning or not).
        "cpu_ms_per_frame": cpu_ns / 1e6 / len(frames),
        "resize_ms": float(np.mean([t.resize_ns for t in times])) / 1e6,
        "inference_ms": float(np.mean([t.inference_ns for t in times])) / 1e6,
        "decode_ms": float(np.mean([t.decode_ns for t in times])) / 1e6,
        "p95_ms": float(np.percentile([t.total_ns for t in times], 95)) / 1e6,
        "mean_input_mpx": float(np.mean(inputs)) / 1e6,
        "warm_up_shapes": shapes,
        "peak_rss_mb": _peak_rss_mb(),
        "peak_rss_scope": "this expert" if resettable else "the process so far",
        "recall": hits / true_total if true_total else math.nan,
        "precision": hits / found_total if found_total else math.nan,
    }


def _only(detector: Detector, expert: str) -> Detector:
    return detector


def paired_speedup(config: Config, frames: Sequence[SurveyFrame], pairs: int) -> paired.Estimate:
    """``pairs`` pairs of passes over the same frames, the BEV expert's and the baseline's,
    A B B A … (onboard/core/paired.py): per pair the baseline's time over the BEV
    expert's, the median with its 95 % interval — a machine whose speed drifts moves both
    passes of a pair alike."""
    detectors = {name: open_expert(name, config) for name in ("bev", "baseline")}
    for detector in detectors.values():
        warm_up(detector, config)
    windows = []
    for pair, condition in paired.schedule(pairs):
        name = "bev" if condition == "a" else "baseline"
        choice, detector = ROUTES[name], detectors[name]
        total_ns = 0
        for frame in frames:
            pose = PhotoPose(
                config.camera, frame.altitude_agl_m, frame.off_nadir_deg, frame.camera_to_ned, ""
            )
            _, result = detect_still(
                functools.partial(_only, detector), frame.rendered.image, pose, choice, config
            )
            total_ns += result.times.total_ns
        windows.append((pair, condition, float(total_ns)))
    return paired.estimate(paired.ratios(windows, lambda bev, baseline: baseline / bev))


def run_bench(config: Config, count: int, pairs: int = 6) -> Dict[str, Any]:
    frames = survey_frames(config, count)
    adaptive = run_expert("bev", config, frames)
    baseline = run_expert("baseline", config, frames)
    speedup = paired_speedup(config, frames, pairs)
    oblique = survey_frames(config, count, pitch_deg=OBLIQUE_PITCH_DEG)
    ground = run_expert("ground", config, oblique)
    oblique_baseline = run_expert("baseline", config, oblique)
    return {
        "frames": count,
        "altitudes_m": list(ALTITUDE_RANGE_M),
        "frame_wh": [config.camera.image_width_px, config.camera.image_height_px],
        "fps_adaptive": adaptive["fps"],
        "fps_baseline": baseline["fps"],
        "speedup": adaptive["fps"] / baseline["fps"],
        "speedup_paired": dataclasses.asdict(speedup),
        "adaptive": adaptive,
        "baseline": baseline,
        "oblique_off_nadir_deg": 90.0 + OBLIQUE_PITCH_DEG,
        "oblique_ground": ground,
        "oblique_baseline": oblique_baseline,
        "oblique_cost_ratio": oblique_baseline["fps"] / ground["fps"],
    }


def _rows(report: Dict[str, Any], keys: Sequence[str], out: IO[str]) -> None:
    print(
        f"  {'route':<9}{'model':<16}{'fps':>7}{'resize':>9}{'infer':>9}{'decode':>9}"
        f"{'p95':>9}{'input':>9}{'peak RSS':>10}{'recall':>8}{'prec.':>7}",
        file=out,
    )
    for key in keys:
        r = report[key]
        print(
            f"  {r['expert']:<9}{r['model']:<16}{r['fps']:7.1f}{r['resize_ms']:7.1f}ms"
            f"{r['inference_ms']:7.1f}ms{r['decode_ms']:7.1f}ms{r['p95_ms']:7.1f}ms"
            f"{r['mean_input_mpx']:6.2f}Mpx{r['peak_rss_mb']:7.0f} MB"
            f"{r['recall']:8.2f}{r['precision']:7.2f}",
            file=out,
        )


def print_report(report: Dict[str, Any], out: IO[str]) -> None:
    width, height = report["frame_wh"]
    low, high = report["altitudes_m"]
    print(
        f"onboard bench: {report['frames']} nadir frames {width} × {height}, altitudes "
        f"{low:g}–{high:g} m, same frames for both experts",
        file=out,
    )
    _rows(report, ("adaptive", "baseline"), out)
    print(f"  speedup (fps adaptive / fps baseline): {report['speedup']:.2f}x", file=out)
    speedup = paired.Estimate(**report["speedup_paired"])
    line = paired.describe(
        "  paired, passes over the same frames alternating (the baseline's time over the "
        "BEV expert's)",
        speedup,
        SPEEDUP_GOAL,
        at_least=True,
        scale=1.0,
        unit="x",
        digits=2,
    )
    print(line, file=out)
    print(
        f"then the same poses {report['oblique_off_nadir_deg']:g}° off nadir, the same frames "
        "for both routes: the BEV expert on the ground plane (the service's route) and the "
        "baseline",
        file=out,
    )
    _rows(report, ("oblique_ground", "oblique_baseline"), out)
    ground, baseline = report["oblique_ground"], report["oblique_baseline"]
    print(
        f"  ground plane per frame: {1e3 / ground['fps']:.1f} ms against the baseline's "
        f"{1e3 / baseline['fps']:.1f} ms ({1 / report['oblique_cost_ratio']:.2f}x its "
        "frames per second); recall counts every vehicle up to the horizon",
        file=out,
    )
    print(
        f"  provider {report['adaptive']['provider']}; input = mean model input; peak RSS of "
        f"{report['adaptive']['peak_rss_scope']}",
        file=out,
    )


def bench_main(config: Config, frames: int, as_json: bool, out: IO[str], pairs: int = 6) -> int:
    report = run_bench(config, frames, pairs)
    if as_json:
        print(json.dumps(report), file=out)
    else:
        print_report(report, out)
    return 0
