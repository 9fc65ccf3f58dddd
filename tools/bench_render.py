"""Synthetic camera benchmark: frames per second at 1280 × 720 on one core.

    python3 tools/dev.py bench render [--frames N] [--threads 1]

Renders the simulated flight's frames (nadir and oblique, 10–120 m) plain
and with every effect (noise, motion blur, exposure, JPEG at 85), with
OpenCV held to one thread, and prints frames per second against the goal of
10. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from typing import Dict, List, Sequence

import cv2
import numpy as np

from onboard.config import default_config
from onboard.sim.camera import SyntheticCamera
from onboard.sim.scene import Scene
from onboard.sim.world import Flight


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench render", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    args = parser.parse_args(argv)
    cv2.setNumThreads(args.threads)
    flight = Flight(0)
    started = time.perf_counter()
    scene = Scene(flight.terrain, 0)
    camera = SyntheticCamera(default_config().camera, scene)
    setup_s = time.perf_counter() - started
    times = np.linspace(14.0, flight.duration_s - 20.0, args.frames)
    states = [flight.state(float(t)) for t in times]
    effects = {"noise_sigma": 3.0, "motion_blur_px": 5, "exposure": 0.9, "jpeg_quality": 85}
    results: Dict[str, List[float]] = {"plain": [], "effects": []}
    boxes: List[int] = []
    for state in states:
        t0 = time.perf_counter()
        frame = camera.render_state(state)
        results["plain"].append(time.perf_counter() - t0)
        boxes.append(len(frame.boxes_xyxy))
        t0 = time.perf_counter()
        camera.render_state(state, **effects)  # type: ignore[arg-type]
        results["effects"].append(time.perf_counter() - t0)
    oblique = sum(1 for s in states if s.off_nadir_deg() > 5)
    print(
        f"Synthetic camera, {camera.frame_wh[0]} × {camera.frame_wh[1]}, OpenCV threads "
        f"{args.threads}; {args.frames} frames of the flight ({oblique} oblique), "
        f"{statistics.mean(boxes):.1f} boxes a frame; scene built in {setup_s:.2f} s"
    )
    for name, durations in results.items():
        median = statistics.median(durations)
        print(
            f"  {name:<8} {1.0 / statistics.mean(durations):6.1f} frames/s "
            f"(median {1000 * median:.1f} ms, max {1000 * max(durations):.1f} ms)  goal >= 10"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
