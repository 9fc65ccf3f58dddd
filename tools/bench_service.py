"""End-to-end benchmark of the service: FPS against bare inference, paired; latency to a
ground station, CPU per task, georeferencing error at nadir.

    python3 tools/dev.py bench service [--pairs 10] [--window-s 2] [--rate-hz 40]
                                       [--start-at-s 85] [--record] [--json]

The simulated autopilot flies in real time over real MAVLink (loopback UDP) in its own
process; the service — the code of ``onboard run`` — runs with the bundled models and
publishes on Zenoh; a ground-station process, connected over loopback TCP, stamps each
detections message on arrival. The frames are the synthetic camera's, rendered *before*
the run at the flight times they are offered (so that rendering takes no CPU from the
service) and offered at ``--rate-hz`` with a 33 ms exposure-to-read latency, as a camera
would.

**Paired** (onboard/core/paired.py): one run of ``--pairs`` pairs of ``--window-s``
windows, A B A B …. In A the camera offers frames and the service detects; in B the
camera is silent and the frames the service processed in that pair's A window run again,
back to back, through ``detect_frame`` alone — the bare inference on the same frames — on
a thread of the same process, while the service idles (its link, Zenoh and event loop
still run: a few % of a core). Per pair the service's FPS over the bare one's, and the
process's CPU time a frame in each; the median with a 95 % interval, and the goal's
verdict (service >= 95 % of bare).

Then, for the latency figures, every frame the service processed once more through the
bare inference. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from onboard.config import default_config
from onboard.core import paired
from onboard.core.experts import ExpertChoice
from onboard.core.geometry import quat_from_euler_deg
from onboard.core.photo_meta import PhotoPose
from onboard.pipeline import detect_still
from onboard.ports import PlanInputs, ProcessedFrame, Sink
from onboard.sim.flight import SimCameraReader, build_sim, fly
from onboard.sim.world import TrueState

EXPOSURE_LATENCY_NS = 33_000_000
#: The fourth survey leg: 120 m above the ground at nadir from 150 to 185 s of the flight.
#: A sink's windows on and off (bench video, bench recorder) are flown there, where one
#: window's scene costs what the next one's does.
LEVEL_LEG_S = 150.0
#: The other machines' processes: at nice 10 they get the ~10 % of a core they need
#: (CFS weight 110 against the service's 1024) without contending as equals; at 19
#: they would starve, and late MAVLink and late arrivals would be measured instead.
NICE = 10


Rendered = List[Tuple[float, TrueState, Any]]


def render_frames(
    config: Any,
    start_at_s: float,
    seconds: float,
    rate_hz: float,
    keep: Optional[Callable[[float], bool]] = None,
) -> Rendered:
    """The synthetic camera's frames at the flight times they will be offered (only those
    ``keep`` keeps, by seconds from the first: a camera silent in between)."""
    run = build_sim(config, seed=0, start_at_s=start_at_s, zenoh=False)
    flight, camera = run.autopilot.flight, run.reader.camera
    frames = []
    for k in range(int(seconds * rate_hz)):
        if keep is not None and not keep(k / rate_hz):
            continue
        t_s = start_at_s + k / rate_hz
        state = flight.state(t_s)
        frames.append((t_s, state, camera.render_state(state, noise_sigma=2.0)))
    return frames


class PrerenderedReader(SimCameraReader):
    """Frames rendered beforehand, offered at their flight times (read 33 ms after exposure)."""

    def __init__(
        self, base: SimCameraReader, frames: Rendered, start_at_s: float, rate_hz: float
    ) -> None:
        super().__init__(base.autopilot, base.camera, rate_hz, base.fixed_mount)
        self.frames = frames
        self.start_at_s = start_at_s
        self.next_index = 0

    def read(self) -> Tuple[bool, Any]:
        if self.next_index >= len(self.frames):
            self.ended = True
            return False, None
        t_s, state, rendered = self.frames[self.next_index]
        self.next_index += 1
        exposure = self.autopilot.start_local_ns + int((t_s - self.start_at_s) * 1e9)
        delay_ns = exposure + EXPOSURE_LATENCY_NS - time.monotonic_ns()
        if delay_ns > 0:
            time.sleep(delay_ns / 1e9)
        with self._lock:
            self._truth[exposure] = (state, rendered)
        self.exposure_ns = exposure
        return True, rendered.image


class Recorder(Sink):
    """Keeps what the bare run needs: each processed frame's image, the expert and view it
    was given (the ground plane, the BEV's plan, the baseline), its plan inputs, and when
    the service was done with it."""

    def __init__(self) -> None:
        self.frames: List[Tuple[Any, ExpertChoice, PlanInputs, int]] = []

    def frame(self, processed: ProcessedFrame) -> None:
        self.frames.append(
            (processed.frame.image, processed.choice, processed.plan_inputs, time.monotonic_ns())
        )


def bare_detect(run: Any, config: Any, frame: Tuple[Any, ExpertChoice, PlanInputs, int]) -> Any:
    """One recorded frame through the bare detection the service gave it — its expert, on
    the ground plane where the service took it there — and nothing else
    (:func:`onboard.pipeline.detect_still`, the service's route for a frame)."""
    image, choice, (off_nadir_deg, altitude_m, camera_to_ned), _ = frame
    axis_deg = off_nadir_deg or 0.0
    # No attitude known: no ground plane was possible, the axis alone stands for it.
    camera_q = camera_to_ned or quat_from_euler_deg(0.0, axis_deg - 90.0, 0.0)
    pose = PhotoPose(config.camera, altitude_m, axis_deg, camera_q, "")
    detectors = run.service.experts.detectors
    return detect_still(detectors.__getitem__, image, pose, choice, config)[1]


#: The ground station: its own process, stamping each detections message on arrival.
GROUND_STATION = r"""
import json, sys, time, zenoh
config = zenoh.Config()
config.insert_json5("mode", '"peer"')
config.insert_json5("scouting/multicast/enabled", "false")
config.insert_json5("listen/endpoints", "[]")
config.insert_json5("connect/endpoints", json.dumps([sys.argv[1]]))
session = zenoh.open(config)
heard = []
subscriber = session.declare_subscriber(
    "onboard/*/detections", lambda s: heard.append((time.monotonic_ns(), s.payload.to_bytes())))
print("ready", flush=True)
sys.stdin.read()
subscriber.undeclare()
session.close()
for arrived, payload in heard:
    sys.stdout.write(f"{arrived}\t{payload.decode()}\n")
"""


def other_machine(command: List[str], nice: bool) -> Any:
    """A process standing for another machine (the flight controller, the ground station):
    niced (unless asked not to), so that on this one machine it does not contend with the
    service as an equal."""
    return subprocess.Popen(
        command,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=(lambda: os.nice(NICE)) if nice else None,
    )


def error_figures(prefix: str, errors: Sequence[Tuple[float, float]]) -> Dict[str, Any]:
    """Median and p95 of (error, bound) pairs in metres, and the share within the bound."""
    if not errors:
        return {f"{prefix}_median_m": None, f"{prefix}_p95_m": None, f"{prefix}_within_bound": None}
    values = np.array([e for e, _ in errors])
    return {
        f"{prefix}_median_m": float(np.median(values)),
        f"{prefix}_p95_m": float(np.percentile(values, 95)),
        f"{prefix}_within_bound": float(np.mean([e <= b for e, b in errors])),
    }


def percentiles(values_ms: Sequence[float]) -> Tuple[float, float]:
    if not values_ms:
        return float("nan"), float("nan")
    p50, p99 = np.percentile(np.asarray(values_ms), [50, 99])
    return float(p50), float(p99)


def autopilot_process(
    port: int, start_at_s: float, nice: bool, radio: Optional[str] = None
) -> Tuple[Any, Dict[str, int]]:
    """`onboard sim-autopilot` in its own process, as a flight controller is its own device
    (with its telemetry radio at ``radio``, a MAVLink endpoint, where given)."""
    process = other_machine(
        [
            sys.executable,
            "-m",
            "onboard",
            "sim-autopilot",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
            "--start-at-s",
            str(start_at_s),
            "--announce",
            *(["--radio", radio] if radio else []),
        ],
        nice,
    )
    clocks = json.loads(process.stdout.readline())
    return process, clocks


@dataclass
class Windows:
    """Short windows of two conditions alternating in one run (onboard/core/paired.py): after
    ``lead_s`` (the link's lock, the first frames), ``pairs`` pairs of ``window_s`` each,
    A B B A …. At each window's start ``switch(condition, run)`` is called on the event
    loop (``run``: the simulated flight, its service among it).
    With ``bare_b``, A B A B …: the camera offers frames in the A windows only, and each
    B window runs the bare inference, on a thread of its own, over the frames the service
    processed in its pair's A window, just before, while the service idles (its link,
    Zenoh and event loop still running)."""

    pairs: int
    window_s: float
    switch: Optional[Callable[[str, Any], None]] = None
    bare_b: bool = False
    lead_s: float = 2.0

    def spans(self) -> List[Tuple[int, str, float, float]]:
        """(pair, condition, start, end): seconds from the first frame's flight time."""
        spans, start = [], self.lead_s
        # The bare inference runs on its pair's frames: after them, never before.
        for pair, condition in paired.schedule(self.pairs, alternate=not self.bare_b):
            spans.append((pair, condition, start, start + self.window_s))
            start += self.window_s
        return spans

    @property
    def seconds(self) -> float:
        return self.lead_s + 2 * self.pairs * self.window_s

    def offered(self, t_s: float) -> bool:
        """Whether the camera offers a frame ``t_s`` after the first."""
        if not self.bare_b or t_s < self.lead_s:
            return True
        return any(c == "a" and a <= t_s < b for _, c, a, b in self.spans())


def bare_until(run: Any, frames: Sequence[Any], config: Any, deadline_ns: int) -> int:
    """The bare inference over ``frames`` (the Recorder's) again and again until
    ``deadline_ns``: how many it did."""
    done = 0
    while frames and time.monotonic_ns() < deadline_ns:
        bare_detect(run, config, frames[done % len(frames)])
        done += 1
    return done


async def watch_windows(
    windows: Windows, run: Any, recorder: Recorder, config: Any, start_ns: int
) -> List[Dict[str, Any]]:
    """Each window's figures: frames done (the service's, or the bare inference's), its
    wall time and the process's CPU time."""
    measured: List[Dict[str, Any]] = []
    last_a: List[Any] = []
    loop = asyncio.get_event_loop()
    for pair, condition, start_s, end_s in windows.spans():
        begin_ns, end_ns = start_ns + int(start_s * 1e9), start_ns + int(end_s * 1e9)
        await asyncio.sleep(max(0, begin_ns - time.monotonic_ns()) / 1e9)
        if windows.switch is not None:
            windows.switch(condition, run)
        cpu_ns, wall_ns, count = time.process_time_ns(), time.monotonic_ns(), len(recorder.frames)
        bare = condition == "b" and windows.bare_b
        if bare:
            frames = await loop.run_in_executor(None, bare_until, run, last_a, config, end_ns)
        else:
            await asyncio.sleep(max(0, end_ns - time.monotonic_ns()) / 1e9)
            frames = len(recorder.frames) - count
            if condition == "a":
                last_a = recorder.frames[count:]
        measured.append(
            {
                "pair": pair,
                "condition": condition,
                "bare": bare,
                "frames": frames,
                "start_ns": wall_ns,
                "end_ns": time.monotonic_ns(),
                "wall_s": (time.monotonic_ns() - wall_ns) / 1e9,
                "cpu_s": (time.process_time_ns() - cpu_ns) / 1e9,
            }
        )
    return measured


def trial(
    config: Any, frames: Rendered, args: Any, windows: Optional[Windows] = None
) -> Dict[str, Any]:
    """One run of the service over the frames, then the bare inference over those it took
    (with ``windows``, each window's figures too, under "windows")."""
    recorder = Recorder()
    played: List[PrerenderedReader] = []

    def prerendered(base: SimCameraReader) -> Any:
        played.append(PrerenderedReader(base, frames, args.start_at_s, args.rate_hz))
        return lambda: played[0]

    latency = dataclasses.replace(config.capture, exposure_latency_ms=EXPOSURE_LATENCY_NS / 1e6)
    config = dataclasses.replace(config, capture=latency)
    run = build_sim(
        config, seed=0, start_at_s=args.start_at_s, extra_sinks=[recorder], opener=prerendered
    )
    run.reader = run.score.reader = played[0]
    run.service.warm_up()
    port = int(config.telemetry.connection.rsplit(":", 1)[1])
    holder: Dict[str, Any] = {}
    nice = not args.no_nice

    async def flight() -> Any:
        stop = asyncio.Event()
        process, clocks = autopilot_process(
            port, args.start_at_s, nice, getattr(args, "radio", None)
        )
        holder["autopilot"] = process
        run.autopilot.adopt_clocks(clocks["start_local_ns"], clocks["boot_local_ns"])
        task = asyncio.ensure_future(fly(run, args.seconds + 5.0, stop, autopilot_thread=False))
        if windows is not None:
            watched = watch_windows(windows, run, recorder, config, run.autopilot.start_local_ns)
            holder["windows"] = asyncio.ensure_future(watched)
        await asyncio.sleep(0.3)
        gcs = other_machine([sys.executable, "-c", GROUND_STATION, config.zenoh.listen[0]], nice)
        holder["gcs"] = gcs
        await asyncio.get_event_loop().run_in_executor(None, gcs.stdout.readline)
        report = await task
        if windows is not None:
            holder["windows"] = await holder["windows"]
        return report

    try:
        report = asyncio.run(flight())
    finally:
        holder["autopilot"].terminate()
        holder["autopilot"].wait(timeout=10)
    time.sleep(0.5)
    out, _ = holder["gcs"].communicate("", timeout=30)
    heard = [(int(a), p.encode()) for a, p in (line.split("\t", 1) for line in out.splitlines())]

    done_ns = [t for *_, t in recorder.frames]
    service_fps = (len(done_ns) - 1) / ((done_ns[-1] - done_ns[0]) / 1e9)
    measured = holder.get("windows")
    if measured:
        # The service's rate where it had frames: its windows (it idles in the others).
        served = [w for w in measured if w["condition"] == "a"]
        service_fps = sum(w["frames"] for w in served) / sum(w["wall_s"] for w in served)
    bare_ms: List[float] = []
    for recorded in recorder.frames:
        bare_ms.append(bare_detect(run, config, recorded).times.total_ns / 1e6)
    bare_fps = len(bare_ms) / (sum(bare_ms) / 1e3)
    messages = [(arrived, json.loads(payload)) for arrived, payload in heard]
    capture_to_gcs = [(a - m["frame"]["t_capture_local_ns"]) / 1e6 for a, m in messages]
    take_to_gcs = [c - m["latency_ms"]["slot_wait"] for c, (_, m) in zip(capture_to_gcs, messages)]
    in_service_ms = [
        m["latency_ms"]["resize"] + m["latency_ms"]["inference"] + m["latency_ms"]["decode"]
        for _, m in messages
    ]
    wall = report.wall_s
    recall, precision = run.score.score.rates()
    figures: Dict[str, Any] = {
        "frames_offered": len(frames),
        "frames_processed": report.frames_processed,
        "frames_dropped": report.frames_dropped,
        "by_expert": report.by_expert,
        "service_fps": service_fps,
        "bare_fps": bare_fps,
        "service_over_bare": service_fps / bare_fps,
        # Where the difference goes: the same stages inside the service, per frame.
        "frame_period_ms": 1e3 / service_fps,
        "in_service_detect_mean_ms": float(np.mean(in_service_ms)) if in_service_ms else None,
        "bare_detect_mean_ms": float(np.mean(bare_ms)),
        "messages_heard": len(messages),
        "cpu_share": {name: sec / wall for name, sec in sorted(report.cpu_s.items())},
        "recall": recall,
        "precision": precision,
        "georef_pairs": len(run.score.score.nadir_errors_m),
        **error_figures("georef_nadir", run.score.score.nadir_errors_m),
        **error_figures("georef_truth_box", run.score.score.nadir_truth_box_errors_m),
        "provider": run.service.experts.detectors["bev"].model.providers[0],
        "recorder": report.extras.get("recorder"),
        "wall_s": wall,
        # Every sink's part of the last status (the recorder's, the video's, ...).
        "sinks": report.extras,
        "windows": measured,
    }
    for name, values in (
        ("bare", bare_ms),
        ("capture_to_gcs", capture_to_gcs),
        ("take_to_gcs", take_to_gcs),
        ("telemetry_wait", [m["latency_ms"]["telemetry_wait"] for _, m in messages]),
    ):
        figures[f"{name}_p50_ms"], figures[f"{name}_p99_ms"] = percentiles(values)
    return figures


def print_trial(index: int, f: Dict[str, Any]) -> None:
    by_expert = f["by_expert"]
    print(
        f"trial {index}: frames processed {f['frames_processed']} (bev {by_expert.get('bev', 0)},"
        f" baseline {by_expert.get('baseline', 0)}), dropped by the latest-frame slot "
        f"{f['frames_dropped']}"
    )
    print(
        f"  the run: service {f['service_fps']:.2f} fps in its windows, the bare inference "
        f"{f['bare_fps']:.2f} fps after it over every frame it took (the paired figure below "
        "holds the goal)"
    )
    print(
        f"  per frame: {f['frame_period_ms']:.1f} ms in the service, of which resize+infer+"
        f"decode {f['in_service_detect_mean_ms']:.1f} ms; the same stages bare "
        f"{f['bare_detect_mean_ms']:.1f} ms"
    )
    print(
        f"  latency capture -> ground station  p50 {f['capture_to_gcs_p50_ms']:6.1f} ms  "
        f"p99 {f['capture_to_gcs_p99_ms']:6.1f} ms ({f['messages_heard']} messages heard)"
    )
    print(
        f"  latency taken -> ground station    p50 {f['take_to_gcs_p50_ms']:6.1f} ms  "
        f"p99 {f['take_to_gcs_p99_ms']:6.1f} ms (without the wait in the latest-frame slot)"
    )
    print(
        f"  bare inference (resize+infer+decode) p50 {f['bare_p50_ms']:6.1f} ms  "
        f"p99 {f['bare_p99_ms']:6.1f} ms   goal: p99 <= {f['bare_p99_ms'] + 10:.1f} ms"
    )
    print(
        f"  telemetry wait (for attitude newer than the exposure) p50 "
        f"{f['telemetry_wait_p50_ms']:.1f} ms  p99 {f['telemetry_wait_p99_ms']:.1f} ms"
    )
    print("  CPU share of one core per task:")
    for name, share in f["cpu_share"].items():
        print(f"    {name:58s} {100 * share:6.1f} %")
    if f["georef_pairs"]:
        print(
            f"  georeferencing at nadir, {f['georef_pairs']} matched detections: median "
            f"{f['georef_nadir_median_m']:.2f} m, p95 {f['georef_nadir_p95_m']:.2f} m, "
            f"{100 * f['georef_nadir_within_bound']:.0f} % within 2 GSD + the altitude term; "
            f"through the true boxes: median {f['georef_truth_box_median_m']:.2f} m, "
            f"{100 * f['georef_truth_box_within_bound']:.0f} % within"
        )
    print(f"  recall {f['recall']:.2f}, precision {f['precision']:.2f} against the world's truth")


def window_rates(
    windows: Sequence[Dict[str, Any]],
) -> Tuple[List[Tuple[int, str, float]], List[Tuple[int, str, float]]]:
    """Each window that did frames as (pair, condition, FPS) and as (pair, condition, the
    process's CPU ms a frame): what paired.ratios takes."""
    done = [w for w in windows if w["frames"]]
    fps = [(w["pair"], w["condition"], w["frames"] / w["wall_s"]) for w in done]
    cpu = [(w["pair"], w["condition"], w["cpu_s"] * 1e3 / w["frames"]) for w in done]
    return fps, cpu


def window_figures(windows: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """Per pair: the service's FPS over the bare inference's, and the process's CPU time a
    frame in each; their medians with 95 % intervals (onboard/core/paired.py)."""
    fps, cpu = window_rates(windows)
    over = paired.ratios(fps, lambda a, b: a / b)
    cpu_a = paired.ratios(cpu, lambda a, b: a)
    cpu_b = paired.ratios(cpu, lambda a, b: b)
    cost = paired.ratios(cpu, lambda a, b: a / b - 1)
    return {
        "service_over_bare": paired.estimate(over) if over else None,
        "cpu_ms_service": paired.estimate(cpu_a) if cpu_a else None,
        "cpu_ms_bare": paired.estimate(cpu_b) if cpu_b else None,
        "cpu_cost": paired.estimate(cost) if cost else None,
    }


def print_windows(figures: Dict[str, Any], windows: Sequence[Dict[str, Any]], args: Any) -> None:
    print(
        f"paired: {args.pairs} pairs of {args.window_s:g} s windows in one run, A B A B ...; "
        "A the service (frames offered), B the bare inference on the frames of the A "
        "window before, on a thread of the same process while the service idles"
    )
    for w in windows:
        print(
            f"  pair {w['pair']:2d} {'bare   ' if w['bare'] else 'service'} "
            f"{w['frames']:4d} frames {w['frames'] / w['wall_s']:6.2f} fps "
            f"{w['cpu_s'] / max(1, w['frames']) * 1e3:6.1f} ms CPU a frame"
        )
    over, cost = figures["service_over_bare"], figures["cpu_cost"]
    if over is None or cost is None:
        print("  no complete pair: nothing to estimate")
        return
    print("  " + paired.describe("FPS, service over bare", over, 0.95, at_least=True))
    service, bare = figures["cpu_ms_service"], figures["cpu_ms_bare"]
    print(
        f"  CPU a frame (the process's): service median {service.median:.1f} ms, bare "
        f"{bare.median:.1f} ms; the service's more, per pair: median "
        f"{100 * cost.median:+.1f} %, 95 % interval {100 * cost.low:+.1f} to "
        f"{100 * cost.high:+.1f} %"
    )


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench service", description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, default=10, help="pairs of windows (A B)")
    parser.add_argument("--window-s", type=float, default=2.0, help="each window's length")
    parser.add_argument(
        "--rate-hz",
        type=float,
        default=40.0,
        help="frames offered per second (above the detector's rate)",
    )
    parser.add_argument("--start-at-s", type=float, default=85.0, help="flight time")
    parser.add_argument(
        "--no-nice", action="store_true", help="the autopilot and ground station at normal priority"
    )
    parser.add_argument(
        "--record", action="store_true", help="with the flight recorder on (to ./runs): its cost"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.pairs < 2 or not 0.5 <= args.window_s <= 60:
        parser.error("--pairs must be at least 2 and --window-s within [0.5, 60]")

    config = default_config()
    config = dataclasses.replace(
        config, recorder=dataclasses.replace(config.recorder, enabled=args.record)
    )
    windows = Windows(args.pairs, args.window_s, bare_b=True)
    args.seconds = windows.seconds
    render_started = time.perf_counter()
    frames = render_frames(config, args.start_at_s, args.seconds, args.rate_hz, windows.offered)
    render_s = time.perf_counter() - render_started
    if not args.json:
        print(
            f"bench service: {args.seconds:g} s of the simulated flight from t = "
            f"{args.start_at_s:g} s, {len(frames)} frames offered at {args.rate_hz:g} Hz in "
            f"the service's windows (rendered beforehand in {render_s:.1f} s); the autopilot "
            "in its own process",
            flush=True,
        )
    figures = trial(config, frames, args, windows)
    paired_figures = window_figures(figures["windows"])
    if args.json:
        shown = {k: dataclasses.asdict(v) if v else None for k, v in paired_figures.items()}
        print(json.dumps({"run": figures, "paired": shown}))
        return 0
    print_trial(1, figures)
    print_windows(paired_figures, figures["windows"], args)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
