"""``onboard sim``: the whole service on one machine, against a simulated flight.

On loopback: the simulated autopilot (real MAVLink over UDP, on its own
thread), the synthetic camera rendering the world at the autopilot's true
pose at each exposure, and :class:`onboard.service.Service` — the code path
of ``onboard run`` — with the bundled models, publishing on Zenoh. Two more
sinks watch it: a live summary on the terminal, and the score against the
world's truth (recall, precision, and the georeferencing error at nadir).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import threading
import time
from dataclasses import dataclass, field
from typing import IO, Any, Callable, Dict, List, Optional, OrderedDict, Sequence, Tuple

import numpy as np

from onboard.adapters.camera import CameraCapture, CaptureOptions, FrameReader
from onboard.adapters.telemetry_source import open_link
from onboard.app import build_service, recording_of, run_service
from onboard.config import Config
from onboard.core.georef import meters_per_degree
from onboard.errors import OnboardError
from onboard.pipeline import Experts, Georeferencer
from onboard.ports import ProcessedFrame, Sink, Sources
from onboard.runtime import LatestFrameSlot
from onboard.service import Service, ServiceReport
from onboard.sim.autopilot import SimAutopilot, SimOptions
from onboard.sim.camera import RenderedFrame, SyntheticCamera, match_pairs
from onboard.sim.scene import Scene
from onboard.sim.world import TrueState, lat_lon_of
from onboard.telemetry_view import fmt_optional

#: Flight time the demo starts at: the end of the 70 m leg, the climb to 100 m,
#: and the leg on which the gimbal sweeps to 45° oblique and back.
DEFAULT_START_S = 80.0
#: Frames this close to nadir (true camera axis) count for the georeferencing error.
NADIR_DEG = 5.0
TRUTH_KEPT = 512
#: The truth kept per frame is its boxes, not its pixels.
NO_IMAGE = np.zeros((0, 0, 3), np.uint8)


class SimCameraReader(FrameReader):
    """The synthetic camera as a capture source: renders the true pose at each tick."""

    def __init__(
        self,
        autopilot: SimAutopilot,
        camera: SyntheticCamera,
        rate_hz: float,
        fixed_mount: bool = False,
        clock_ns: Any = time.monotonic_ns,
    ) -> None:
        self.autopilot, self.camera, self.fixed_mount = autopilot, camera, fixed_mount
        self.period_ns = int(1e9 / rate_hz)
        self.clock_ns = clock_ns
        self._next_ns = clock_ns()
        self._lock = threading.Lock()
        self._truth: OrderedDict[int, Tuple[TrueState, RenderedFrame]] = OrderedDict()
        self.exposure_ns: Optional[int] = None

    def read(self) -> Tuple[bool, Any]:
        delay_ns = self._next_ns - self.clock_ns()
        if delay_ns > 0:
            time.sleep(delay_ns / 1e9)
        exposure = self.clock_ns()
        # A camera too slow for its rate skips ticks rather than falling behind.
        self._next_ns = max(self._next_ns + self.period_ns, exposure)
        state = self.autopilot.truth(exposure)
        rendered = self.camera.render_state(state, self.fixed_mount, noise_sigma=2.0)
        with self._lock:
            self._truth[exposure] = (state, dataclasses.replace(rendered, image=NO_IMAGE))
            while len(self._truth) > TRUTH_KEPT:
                self._truth.popitem(last=False)
        self.exposure_ns = exposure
        return True, rendered.image

    def release(self) -> None:
        return None

    def truth(self, exposure_ns: int) -> Optional[Tuple[TrueState, RenderedFrame]]:
        with self._lock:
            return self._truth.get(exposure_ns)


@dataclass
class Score:
    """Detections against the world's truth, per expert, and the georeferencing error."""

    matched: Dict[str, int] = field(default_factory=dict)
    found: Dict[str, int] = field(default_factory=dict)
    true: Dict[str, int] = field(default_factory=dict)
    #: Nadir frames: (error of the detection's ground point, its bound), metres.
    nadir_errors_m: List[Tuple[float, float]] = field(default_factory=list)
    #: The same through the true box centre: the georeferencing alone, no detector.
    nadir_truth_box_errors_m: List[Tuple[float, float]] = field(default_factory=list)

    def rates(self, expert: Optional[str] = None) -> Tuple[float, float]:
        keys = [expert] if expert else list(self.true)
        matched = sum(self.matched.get(k, 0) for k in keys)
        found = sum(self.found.get(k, 0) for k in keys)
        true = sum(self.true.get(k, 0) for k in keys)
        return (matched / true if true else math.nan, matched / found if found else math.nan)


def _error_m(lat: float, lon: float, true_lat: float, true_lon: float) -> float:
    per_north, per_east = meters_per_degree(true_lat)
    return math.hypot((lat - true_lat) * per_north, (lon - true_lon) * per_east)


class ScoreSink(Sink):
    """Scores every processed frame against the truth the synthetic camera kept."""

    def __init__(self, reader: SimCameraReader, experts: Experts, scene: Scene) -> None:
        self.reader, self.experts, self.scene = reader, experts, scene
        self.georeferencer = Georeferencer(experts.config)
        self.score = Score()

    def frame(self, processed: ProcessedFrame) -> None:
        found = self.reader.truth(processed.frame.t_local_ns)
        if found is None:
            return
        state, truth = found
        expert = processed.choice.expert
        detector = self.experts.detectors[expert]
        pairs = match_pairs(processed.result, truth, detector.decoder.service_classes)
        score = self.score
        # The BEV expert on the ground plane is scored apart from it on the frame.
        route = "bev, ground plane" if processed.result.ground_view is not None else expert
        score.matched[route] = score.matched.get(route, 0) + len(pairs)
        score.found[route] = score.found.get(route, 0) + len(processed.result.detections)
        score.true[route] = score.true.get(route, 0) + len(truth.categories)
        if state.off_nadir_deg() > NADIR_DEG or not pairs or processed.ground is None:
            return
        gsd = processed.result.plan.gsd_model_m_per_px
        estimated_agl = processed.state.altitude_agl_m or 0.0
        true_boxes = np.asarray(truth.boxes_xyxy).reshape(-1, 4)
        through_truth, _ = self.georeferencer.ground_of(
            processed.state, true_boxes[[t for _, t in pairs]], processed.frame.size_wh
        )
        # Where the objects were at the exposure: they move.
        centres = self.scene.centres_at(state.t_s)
        for k, (d, t) in enumerate(pairs):
            north, east = (float(v) for v in centres[truth.object_ids[t]])
            true_lat, true_lon = lat_lon_of(north, east)
            ground_here = self.scene.terrain.height_m(north, east)
            true_agl_here = state.altitude_rel_m - ground_here
            tan_theta = math.hypot(north - state.north_m, east - state.east_m) / max(
                true_agl_here, 1e-6
            )
            bound = 2.0 * gsd + abs(estimated_agl - true_agl_here) * tan_theta
            ground = processed.ground
            score.nadir_errors_m.append(
                (_error_m(ground.lat_deg[d], ground.lon_deg[d], true_lat, true_lon), bound)
            )
            if through_truth is not None:
                score.nadir_truth_box_errors_m.append(
                    (
                        _error_m(
                            through_truth.lat_deg[k], through_truth.lon_deg[k], true_lat, true_lon
                        ),
                        bound,
                    )
                )


def autopilot_connection(connection: str) -> str:
    """The autopilot's side of the service's UDP connection string."""
    if connection.startswith("udpin:"):
        return "udpout:" + connection[len("udpin:") :]
    if connection.startswith("udpout:"):
        return "udpin:" + connection[len("udpout:") :]
    raise OnboardError(
        f"onboard sim: telemetry.connection must be udpin:HOST:PORT or udpout:HOST:PORT "
        f"for the simulated autopilot, got {connection!r}"
    )


@dataclass
class SimRun:
    """The pieces of one simulated flight, for the command and the benchmark."""

    autopilot: SimAutopilot
    reader: SimCameraReader
    service: Service
    score: ScoreSink


def build_sim(
    config: Config,
    seed: int,
    start_at_s: float,
    extra_sinks: Sequence[Sink] = (),
    zenoh: bool = True,
    out: Optional[IO[str]] = None,
    opener: Optional[Callable[[SimCameraReader], Callable[[], Optional[FrameReader]]]] = None,
    watchers: Sequence[Callable[[SimCameraReader, Scene], Sink]] = (),
    **misbehaviour: Any,
) -> SimRun:
    """The autopilot (not yet opened), the synthetic camera and the service with its sinks
    (:func:`onboard.app.build_service`), the score against the truth among them.

    ``opener(reader)`` gives the capture's opener in place of the synthetic camera's
    reader itself (one that fails, one that plays prerendered frames); each of ``watchers``
    makes one more sink from the camera's reader (its truth) and the scene (a benchmark's
    score); ``misbehaviour``
    overrides :class:`SimOptions` (for tests: garbage bytes, loss, a reboot).
    """
    options = SimOptions(
        **{
            "connection": autopilot_connection(config.telemetry.connection),
            "seed": seed,
            "start_at_s": start_at_s,
            "gimbal": "fixed" if config.camera.mount == "fixed" else "v2",
            **misbehaviour,
        }
    )
    autopilot = SimAutopilot(options)
    scene = Scene(autopilot.flight.terrain, seed)
    camera = SyntheticCamera(config.camera, scene, seed=seed)
    fixed = config.camera.mount == "fixed"
    reader = SimCameraReader(autopilot, camera, config.capture.rate_hz, fixed_mount=fixed)
    capture = config.capture
    options_capture = CaptureOptions.from_config(capture)

    opens = opener(reader) if opener is not None else lambda: reader

    def open_camera(slot: LatestFrameSlot) -> CameraCapture:
        return CameraCapture("sim", slot, options_capture, opener=opens)

    sources = Sources(
        open_link=lambda telemetry, raw: open_link(config.telemetry, telemetry, raw),
        open_camera=open_camera,
        describe={
            "autopilot": f"simulated ({options.profile}, seed {seed})",
            "camera": f"synthetic, {capture.rate_hz:g} Hz",
        },
    )
    experts = Experts(config)
    score = ScoreSink(reader, experts, scene)
    service = build_service(
        config,
        sources,
        [*extra_sinks, score, *(watch(reader, scene) for watch in watchers)],
        zenoh=zenoh,
        recording=recording_of(config),
        out=out,
        experts=experts,
    )
    return SimRun(autopilot, reader, service, score)


async def fly(
    run: SimRun,
    duration_s: float,
    stop: Optional[asyncio.Event] = None,
    autopilot_thread: bool = True,
) -> ServiceReport:
    """Fly for ``duration_s`` (or until ``stop``): the autopilot on its thread, the service here.

    ``autopilot_thread=False``: the autopilot flies elsewhere (another process,
    whose clocks ``run.autopilot`` has adopted).
    """
    thread = threading.Thread(target=run.autopilot.run, name="sim-autopilot", daemon=True)
    if autopilot_thread:
        try:
            run.autopilot.open()
        except Exception as error:
            raise OnboardError(
                f"onboard sim: the simulated autopilot cannot open "
                f"{run.autopilot.options.connection!r}: {error}"
            ) from None
        thread.start()
    try:
        return await run_service(run.service, duration_s, stop)
    finally:
        run.autopilot.stop()
        if autopilot_thread:
            thread.join(timeout=2.0)


def score_lines(score: Score) -> List[str]:
    """The flight against the world's truth: recall, precision, georeferencing at nadir."""
    recall, precision = score.rates()
    lines = [
        f"against the truth: recall {fmt_optional(recall, '.2f')}, precision "
        f"{fmt_optional(precision, '.2f')}"
    ]
    for name in sorted(score.true):
        r, p = score.rates(name)
        lines.append(
            f"  {name}: recall {fmt_optional(r, '.2f')}, precision "
            f"{fmt_optional(p, '.2f')} ({score.true[name]} true objects)"
        )
    for label, errors in (
        ("detected boxes", score.nadir_errors_m),
        ("true boxes", score.nadir_truth_box_errors_m),
    ):
        if errors:
            values = np.array([e for e, _ in errors])
            within = float(np.mean([e <= b for e, b in errors]))
            lines.append(
                f"georeferencing at nadir ({label}, {len(errors)}): median "
                f"{np.median(values):.2f} m, p95 {np.percentile(values, 95):.2f} m, "
                f"{100 * within:.0f} % within 2 GSD + the altitude term"
            )
    return lines
