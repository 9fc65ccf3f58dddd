"""Benchmark of the tracks: a simulated flight with moving objects, scored against the
truth's identities with the MOT Challenge's metrics library (motmetrics).

    python3 tools/dev.py bench tracks [--seconds 60] [--start-at-s 15] [--rate-hz 10] [--pairs 12]
                                      [--json]

The flight is ``onboard sim``'s: the simulated autopilot in real time over real
MAVLink, the synthetic camera with the world's vehicles driving their lanes
(some stopping and starting) and people walking, the service with the bundled
models and its tracker. Every processed frame flown at nadir (true camera
axis within 5°: the BEV expert's domain) is scored on the ground: the truth
is every object the frame shows, at its true position at the exposure, with
its identity; the hypotheses are the confirmed tracks seen in the frame, at
their filtered positions; a pair matches within ``--max-distance-m``. Printed
per group (vehicles: car, van and truck as one; people): MOTA, IDF1, identity
switches per true object, fragmentations, false tracks per minute (confirmed
tracks that never matched an object), and the matched tracks' position error
(median, p95).

Then the tracker's cost: ``onboard.core.tracker.step`` on 100 objects a frame
(100 tracks, 100 detections) and the frame's tracks message, against the BEV
expert's inference on one of the flight's frames, both CPU time in this
process, paired (``--pairs`` pairs A B B A …, onboard/core/paired.py): per pair their
ratio, the median with a 95 % interval and the goal's verdict (<= 2 %).
Asserts nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import math
import socket
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Set, Tuple

import numpy as np

from onboard.config import default_config
from onboard.core import paired
from onboard.core.classes import VEHICLE_CLASSES
from onboard.core.georef import meters_per_degree
from onboard.core.messages import tracks_message
from onboard.core.tracker import Measurements, Track, TrackerState, step
from onboard.pipeline import detect_frame
from onboard.ports import ProcessedFrame, Sink
from onboard.sim.flight import NADIR_DEG, SimCameraReader, build_sim, fly
from onboard.sim.scene import Scene
from onboard.sim.world import lat_lon_of
from tools.bench_recorder import free_port

GROUPS = {"vehicles": VEHICLE_CLASSES, "people": ("person",)}


def group_of(class_name: str) -> Optional[str]:
    for group, members in GROUPS.items():
        if class_name in members:
            return group
    return None


class TrackScore(Sink):
    """Per nadir frame: the truth's objects and the confirmed tracks seen, on the ground,
    into one motmetrics accumulator per group."""

    def __init__(self, reader: SimCameraReader, scene: Scene, max_distance_m: float) -> None:
        import motmetrics

        self.reader, self.scene = reader, scene
        self.max_distance_m = max_distance_m
        self.accumulators = {g: motmetrics.MOTAccumulator(auto_id=True) for g in GROUPS}
        self.hypotheses: Dict[str, Set[int]] = {g: set() for g in GROUPS}
        self.errors_m: Dict[str, List[float]] = {g: [] for g in GROUPS}
        self.frames = 0
        self.first_ns: Optional[int] = None
        self.last_ns: Optional[int] = None

    def frame(self, processed: ProcessedFrame) -> None:
        tracks = processed.tracks
        found = self.reader.truth(processed.frame.t_local_ns)
        if tracks is None or found is None:
            return
        state, rendered = found
        if state.off_nadir_deg() > NADIR_DEG:
            return
        self.frames += 1
        t_ns = processed.frame.t_local_ns
        self.first_ns = t_ns if self.first_ns is None else self.first_ns
        self.last_ns = t_ns
        centres = self.scene.centres_at(state.t_s)
        seen = [t for t in tracks.tracks if t.confirmed and t.on_ground and t.last_seen_ns == t_ns]
        for group in GROUPS:
            truth = [
                (object_id, centres[object_id])
                for object_id, category in zip(rendered.object_ids, rendered.categories)
                if group_of(category) == group
            ]
            partial = [
                centres[object_id]
                for object_id in rendered.partial_ids
                if group_of(self.scene.objects[object_id].category) == group
            ]
            true_centres = [c for _, c in truth]
            kept: List[Track] = []
            columns: List[List[float]] = []
            for track in (t for t in seen if group_of(t.class_name) == group):
                to_truth = self._distances_m(tracks, track, true_centres)
                # A track on an object the frame shows less than half of (the truth's
                # rule) is neither right nor wrong: left out, as MOT benchmarks leave
                # out what their truth marks ambiguous.
                nearest = min(min(to_truth, default=math.inf), self.max_distance_m)
                if min(self._distances_m(tracks, track, partial), default=math.inf) >= nearest:
                    kept.append(track)
                    columns.append(to_truth)
            mine = kept
            distances = np.full((len(truth), len(mine)), np.nan)
            for j, to_truth in enumerate(columns):
                for i, d in enumerate(to_truth):
                    if d <= self.max_distance_m:
                        distances[i, j] = d
            self.accumulators[group].update(
                [object_id for object_id, _ in truth], [t.track_id for t in mine], distances
            )
            self.hypotheses[group].update(t.track_id for t in mine)

    @staticmethod
    def _distances_m(tracks: TrackerState, track: Track, centres: Sequence[Any]) -> List[float]:
        """The track's distance on the ground to each of these true centres (north,
        east of the world's origin)."""
        lat, lon = tracks.position_deg(track)
        out = []
        for north, east in centres:
            true_lat, true_lon = lat_lon_of(float(north), float(east))
            per_north, per_east = meters_per_degree(true_lat)
            out.append(math.hypot((lat - true_lat) * per_north, (lon - true_lon) * per_east))
        return out

    def summary(self) -> Dict[str, Dict[str, Any]]:
        import motmetrics

        metrics = motmetrics.metrics.create()
        minutes = ((self.last_ns or 0) - (self.first_ns or 0)) / 60e9
        out: Dict[str, Dict[str, Any]] = {}
        for group, accumulator in self.accumulators.items():
            events = accumulator.mot_events
            matched = events[events["Type"].isin(["MATCH", "SWITCH"])]
            errors = matched["D"].to_numpy(dtype=np.float64)
            names = [
                "mota",
                "idf1",
                "num_switches",
                "num_fragmentations",
                "num_unique_objects",
                "num_objects",
                "num_false_positives",
                "num_misses",
                "mostly_tracked",
            ]
            row = metrics.compute(accumulator, metrics=names, name=group).iloc[0]
            matched_ids = {int(h) for h in matched["HId"].dropna()}
            false_tracks = len(self.hypotheses[group] - matched_ids)
            objects = int(row["num_unique_objects"])
            out[group] = {
                "mota": float(row["mota"]),
                "idf1": float(row["idf1"]),
                "switches": int(row["num_switches"]),
                "switches_per_object": int(row["num_switches"]) / objects if objects else None,
                "fragmentations": int(row["num_fragmentations"]),
                "true_objects": objects,
                "object_frames": int(row["num_objects"]),
                "misses": int(row["num_misses"]),
                "false_positives": int(row["num_false_positives"]),
                "mostly_tracked": int(row["mostly_tracked"]),
                "confirmed_tracks": len(self.hypotheses[group]),
                "false_tracks": false_tracks,
                "false_tracks_per_min": false_tracks / minutes if minutes > 0 else None,
                "error_median_m": float(np.median(errors)) if len(errors) else None,
                "error_p95_m": float(np.percentile(errors, 95)) if len(errors) else None,
            }
        return out


def tracker_cost(objects: int, frames: int, seed: int = 1) -> Tuple[float, float]:
    """Median CPU seconds of one tracker step with ``objects`` moving objects detected in
    every frame (10 Hz, 0.5 m noise), and of the frame's ``tracks`` message after it."""
    from scipy.optimize import linear_sum_assignment

    config = default_config().tracker
    rng = np.random.default_rng(seed)
    start = rng.uniform(-200.0, 200.0, (objects, 2))
    velocity = rng.uniform(-10.0, 10.0, (objects, 2))
    state = TrackerState()
    per_north, per_east = meters_per_degree(48.52)
    times: List[float] = []
    messages: List[float] = []
    # Boxes on a grid of their own: apart in the image, whatever the ground positions.
    grid = np.arange(objects)
    corners = np.column_stack([(grid % 20) * 60.0, (grid // 20) * 60.0])
    boxes = np.column_stack([corners, corners + 40.0])
    for k in range(frames):
        t_s = k / 10.0
        where = start + velocity * t_s + rng.normal(0.0, 0.5, (objects, 2))
        # As the pipeline hands them over: arrays (onboard.pipeline.Tracking).
        measurements = Measurements(
            48.52 + where[:, 0] / per_north,
            9.05 + where[:, 1] / per_east,
            np.full(objects, 0.5),
            ("car",) * objects,
            np.full(objects, 0.9),
            boxes,
        )
        began = time.thread_time()
        state = step(state, int(t_s * 1e9), measurements, config, linear_sum_assignment)
        stepped = time.thread_time()
        tracks_message("bench", k, int(t_s * 1e9), "bev", state)
        times.append(stepped - began)
        messages.append(time.thread_time() - stepped)
    return float(np.median(times[5:])), float(np.median(messages[5:]))


def detector_probe(config: Any) -> Callable[[int], float]:
    """``probe(frames)``: the median CPU seconds of the BEV expert on a nadir frame of the
    flight at 40 m over ``frames`` runs (all threads of this process: ONNX Runtime's pool
    works for it), the first two left out."""
    run = build_sim(config, seed=0, start_at_s=30.0, zenoh=False)
    image = run.reader.camera.render_state(run.autopilot.flight.state(30.0)).image
    detector = run.service.experts.detectors["bev"]
    agl = run.autopilot.flight.state(30.0).altitude_agl_m

    def probe(frames: int) -> float:
        times = []
        for _ in range(frames):
            began = time.process_time()
            detect_frame(detector, image, agl, config, gsd_tiles=True)
            times.append(time.process_time() - began)
        return float(np.median(times[2:]))

    return probe


def paired_cost(config: Any, objects: int, pairs: int) -> Dict[str, Any]:
    """The tracker against the BEV inference, ``pairs`` pairs A B B A … (onboard/core/paired.py):
    A the tracker's step and its tracks message at ``objects`` objects (30 frames), B the
    inference (8 frames); per pair their ratio, the median with its 95 % interval."""
    probe = detector_probe(config)
    probe(3)  # warm
    windows: List[Tuple[int, str, float]] = []
    steps: List[Tuple[float, float]] = []
    for pair, condition in paired.schedule(pairs):
        if condition == "a":
            step_s, message_s = tracker_cost(objects, 30, seed=pair + 1)
            steps.append((step_s, message_s))
            windows.append((pair, "a", step_s + message_s))
        else:
            windows.append((pair, "b", probe(8)))
    ratio = paired.estimate(paired.ratios(windows, lambda tracker, bev: tracker / bev))
    return {
        "objects": objects,
        "tracker_ms": paired.median([a for a, _ in steps]) * 1e3,
        "tracks_message_ms": paired.median([b for _, b in steps]) * 1e3,
        "detector_ms": paired.median([f for _, c, f in windows if c == "b"]) * 1e3,
        "ratio": dataclasses.asdict(ratio),
    }


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench tracks", description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--start-at-s", type=float, default=15.0, help="flight time")
    parser.add_argument("--rate-hz", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-distance-m", type=float, default=3.0)
    parser.add_argument("--objects", type=int, default=100, help="for the tracker's cost")
    parser.add_argument("--pairs", type=int, default=12, help="pairs (tracker, inference)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    defaults = default_config()
    config = dataclasses.replace(
        defaults,
        telemetry=dataclasses.replace(
            defaults.telemetry, connection=f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
        ),
        capture=dataclasses.replace(defaults.capture, rate_hz=args.rate_hz),
        recorder=dataclasses.replace(defaults.recorder, enabled=False),
    )
    scores: List[TrackScore] = []

    def scorer(reader: SimCameraReader, scene: Scene) -> TrackScore:
        scores.append(TrackScore(reader, scene, args.max_distance_m))
        return scores[-1]

    run = build_sim(
        config, seed=args.seed, start_at_s=args.start_at_s, zenoh=False, watchers=[scorer]
    )
    score = scores[0]
    run.service.warm_up()
    report = asyncio.run(fly(run, args.seconds))
    summary = score.summary()
    cost = paired_cost(config, args.objects, args.pairs)
    result = {
        "flight": {
            "seconds": args.seconds,
            "start_at_s": args.start_at_s,
            "frames_processed": report.frames_processed,
            "nadir_frames_scored": score.frames,
            "fps": report.frames_processed / report.wall_s if report.wall_s else 0.0,
        },
        "groups": summary,
        "cost": cost,
    }
    flight = result["flight"]
    print(
        f"flight: {flight['frames_processed']} frames ({flight['fps']:.1f} FPS), "
        f"{flight['nadir_frames_scored']} at nadir scored, from flight time "
        f"{args.start_at_s:g} s for {args.seconds:g} s"
    )
    for group, row in summary.items():

        def f(value: Any, form: str) -> str:
            return "—" if value is None else format(value, form)

        print(
            f"  {group:9s} MOTA {f(row['mota'], '.3f')}  IDF1 {f(row['idf1'], '.3f')}  "
            f"switches {row['switches']} ({f(row['switches_per_object'], '.3f')} per object, "
            f"{row['true_objects']} objects)  fragmentations {row['fragmentations']}  "
            f"false tracks {row['false_tracks']} of {row['confirmed_tracks']} "
            f"({f(row['false_tracks_per_min'], '.2f')}/min)  error median "
            f"{f(row['error_median_m'], '.2f')} m, p95 {f(row['error_p95_m'], '.2f')} m"
        )
    print(
        f"tracker at {args.objects} objects ({args.pairs} pairs A B B A ..., CPU time): "
        f"{cost['tracker_ms']:.2f} ms a frame and {cost['tracks_message_ms']:.2f} ms for its "
        f"tracks message; BEV inference {cost['detector_ms']:.1f} ms a frame (medians)"
    )
    ratio = paired.Estimate(**cost["ratio"])
    print("  " + paired.describe("the tracker and its message over the inference", ratio, 0.02,
                                 at_least=False, digits=2))  # fmt: skip
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
