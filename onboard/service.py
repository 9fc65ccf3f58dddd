"""The onboard service: frames in, detections out — one task group, one way through.

    camera thread ─▶ latest-frame slot ─▶ detector thread ─▶ detection ─▶ publish queue ─▶ sinks
    MAVLink link ─▶ Telemetry ─▶ (expert and plan inputs)   (state at exposure)   ▲ status

The detector thread takes the newest frame, chooses the expert and plans from
the off-nadir angle and altitude the event loop last published, resizes,
infers and decodes, and goes straight on to the next frame. Tasks (named, in
one :class:`~onboard.runtime.TaskGroup`):

- ``telemetry`` — publishes those plan inputs every 50 ms and notes changes of
  the link's state (its reader thread and TIMESYNC tasks belong to the link);
- ``capture`` — watches the camera thread (it reopens a lost source itself);
- ``detection`` — takes each result of the detector thread, georeferences its
  boxes with the state interpolated at the exposure and queues the message;
- ``publishing`` — hands every message to every sink (Zenoh; the flight
  recorder plugs in here as one more :class:`Sink`);
- ``status`` — the status message at ``[service] status_hz``.

Queues: frames keep the latest (drops counted); messages to the sinks are a
bounded drop-oldest queue (drops counted and reported). Stop (SIGINT, SIGTERM,
the duration, or the source's end): the camera stops, the frame in hand is
finished, the queue is drained, a last status says "stopping", then the sinks
close (the Zenoh liveliness token goes first), then the link.

Replay swaps only :class:`ServiceSources`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import platform
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from onboard import __version__
from onboard.adapters.frame_slot import LatestFrameSlot
from onboard.config import Config
from onboard.core.camera_model import Intrinsics
from onboard.core.experts import ExpertChoice
from onboard.core.georef import GroundPoints, georeference
from onboard.core.messages import (
    SCHEMAS,
    box_records,
    detection_message,
    link_health_record,
)
from onboard.core.service_stats import FrameStat, StatsWindow, service_health
from onboard.core.telemetry import Telemetry
from onboard.pipeline import Experts, FrameDetections, detect_frame, warm_up
from onboard.runtime import CpuMeter, DropOldestQueue, TaskGroup
from onboard.types import Frame, SizeWH, VehicleState

log = logging.getLogger("onboard.service")

#: The GIL's switch interval while the service runs (see Service.run).
SWITCH_INTERVAL_S = 0.001
#: Status figures are over this window.
STATUS_WINDOW_NS = 5_000_000_000
_END: Tuple[str, Dict[str, Any], Any] = ("", {}, None)


@dataclass(frozen=True)
class ServiceSources:
    """What the service reads: the telemetry link and the camera (replay swaps these).

    ``open_link(telemetry)`` returns an async context manager whose value has
    ``health()``; ``open_camera(slot)`` one whose value has a ``status``
    (:class:`~onboard.adapters.camera.CaptureStatus`) and fills the slot.
    """

    open_link: Callable[[Telemetry], Any]
    open_camera: Callable[[LatestFrameSlot], Any]
    describe: Dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ProcessedFrame:
    """Everything known about one frame after the pipeline: for sinks that want more than JSON."""

    frame: Frame
    state: VehicleState
    choice: ExpertChoice
    result: Optional[FrameDetections]
    ground: Optional[GroundPoints]
    class_names: Tuple[str, ...]
    message: Dict[str, Any]
    #: What the expert was chosen and the plan made from: (off-nadir deg, altitude m).
    plan_inputs: Tuple[Optional[float], Optional[float]] = (None, None)


class Sink:
    """Where messages go. ``put`` runs on the publishing task and must not block for long."""

    async def __aenter__(self) -> Sink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        return None

    def put(self, topic: str, message: Dict[str, Any]) -> None:
        """One message: ``detections`` or ``status``."""

    def frame(self, processed: ProcessedFrame) -> None:
        """The frame behind the last ``detections`` message, with its image and arrays."""


class BusSink(Sink):
    """Publishes on the Zenoh bus (owns it: entering the sink opens the session)."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus

    async def __aenter__(self) -> BusSink:
        await self.bus.__aenter__()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.bus.__aexit__(*exc)

    def put(self, topic: str, message: Dict[str, Any]) -> None:
        self.bus.publish(topic, message)


@dataclass
class ServiceReport:
    """What a finished run did (for ``onboard sim``'s summary and the benchmarks)."""

    frames_processed: int = 0
    frames_captured: int = 0
    frames_dropped: int = 0
    frame_errors: int = 0
    detections: int = 0
    by_expert: Dict[str, int] = field(default_factory=dict)
    published: Dict[str, int] = field(default_factory=dict)
    publish_dropped: int = 0
    wall_s: float = 0.0
    cpu_s: Dict[str, float] = field(default_factory=dict)
    stop_s: float = 0.0
    last_status: Dict[str, Any] = field(default_factory=dict)
    #: The extra status parts (the recorder's) once every sink has closed.
    extras: Dict[str, Any] = field(default_factory=dict)


def software_versions() -> Dict[str, str]:
    """Versions of everything that changes what the service does."""
    import cv2
    import onnxruntime

    versions = {
        "onboard": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "onnxruntime": onnxruntime.__version__,
        "opencv": cv2.__version__,
    }
    with contextlib.suppress(Exception):
        import zenoh

        versions["zenoh"] = str(getattr(zenoh, "__version__", "unknown"))
    return versions


class Service:
    """The onboard service over given sources and sinks; :meth:`run` until ``stop`` is set."""

    def __init__(
        self,
        config: Config,
        sources: ServiceSources,
        sinks: Sequence[Sink],
        experts: Optional[Experts] = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.sources = sources
        self.sinks = list(sinks)
        self.experts = experts or Experts(config)
        self.clock_ns = clock_ns
        self.telemetry = Telemetry(config.telemetry, config.camera)
        self.stats = StatsWindow(STATUS_WINDOW_NS)
        self.cpu = CpuMeter()
        self.report = ServiceReport()
        self.frame_errors = 0
        self.last_error = ""
        self.started_ns = 0
        self.stopping = False
        self.events: List[str] = []
        #: More parts of the status message, by key (the recorder's).
        self.extra_status: Dict[str, Callable[[], Dict[str, Any]]] = {}
        self._intrinsics: Dict[SizeWH, Intrinsics] = {}
        #: (off-nadir deg, altitude above ground m) for the detector thread's expert and plan.
        self._plan_inputs: Tuple[Optional[float], Optional[float]] = (None, None)
        self._detected: Any = None
        self._link: Any = None
        self._camera: Any = None
        self._slot: Optional[LatestFrameSlot] = None
        self._queue: Optional[DropOldestQueue[Tuple[str, Dict[str, Any], Any]]] = None
        self._detection_done: Optional[asyncio.Event] = None
        self.info = self._info()

    # -- the parts of a frame -------------------------------------------------------

    def _intrinsics_for(self, size_wh: SizeWH) -> Intrinsics:
        found = self._intrinsics.get(size_wh)
        if found is None:
            found = Intrinsics.from_camera(self.config.camera, size_wh)
            self._intrinsics[size_wh] = found
        return found

    def ground_of(
        self, state: VehicleState, boxes_xyxy: Any, size_wh: SizeWH
    ) -> Tuple[Optional[GroundPoints], str]:
        """The ground under each box centre, or why there is none."""
        agl = state.altitude_agl
        if state.camera_to_ned is None:
            return None, "no camera attitude"
        if state.lat_deg is None or state.lon_deg is None:
            return None, "no position"
        if agl is None:
            return None, "no altitude above ground"
        boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
        centres = (boxes[:, :2] + boxes[:, 2:]) / 2.0
        georef = self.config.georef
        ground = georeference(
            centres, state.camera_to_ned, self._intrinsics_for(size_wh), state.lat_deg,
            state.lon_deg, agl.value, georef.altitude_sigma_m(agl.source),
            georef.attitude_sigma_deg, georef.position_sigma_m,
        )  # fmt: skip
        return ground, "ok"

    def finish_frame(
        self, frame: Frame, state: VehicleState, choice: ExpertChoice, result: FrameDetections,
        times_ns: Tuple[int, int, int], plan_inputs: Tuple[Optional[float], Optional[float]],
    ) -> ProcessedFrame:  # fmt: skip
        """Georeference the boxes with the state at exposure, and the message."""
        taken_ns, inferred_ns, ready_ns = times_ns
        detector = self.experts.detectors[choice.expert]
        found = result.detections
        ground, georef_reason = self.ground_of(state, found.boxes_xyxy, frame.size_wh)
        names = tuple(detector.class_name(int(c)) for c in found.classes)
        nan = [float("nan")] * len(found)
        boxes = box_records(
            found.boxes_xyxy.tolist(), found.scores.tolist(), names,
            nan if ground is None else ground.lat_deg.tolist(),
            nan if ground is None else ground.lon_deg.tolist(),
            nan if ground is None else ground.sigma_m.tolist(),
        )  # fmt: skip
        done_ns = self.clock_ns()
        times = result.times
        capture_ns = frame.t_capture_ns or frame.t_local_ns
        latency_ms = {
            "slot_wait": (taken_ns - capture_ns) / 1e6,
            "telemetry_wait": (ready_ns - inferred_ns) / 1e6,
            "resize": times.resize_ns / 1e6,
            "inference": times.inference_ns / 1e6,
            "decode": times.decode_ns / 1e6,
            "georeference": (done_ns - ready_ns) / 1e6,
            "total": (done_ns - capture_ns) / 1e6,
        }
        width, height = frame.size_wh
        frame_record = {
            "index": frame.index,
            "source": frame.source,
            "width_px": width,
            "height_px": height,
            "t_exposure_local_ns": frame.t_local_ns,
            "t_capture_local_ns": capture_ns,
            "t_exposure_boot_ns": state.t_boot_ns,
        }
        expert = {
            "name": choice.expert, "reason": choice.reason, "model": detector.spec.name,
            "off_nadir_deg": plan_inputs[0], "altitude_agl_m": plan_inputs[1],
        }  # fmt: skip
        message = detection_message(
            self.config.zenoh.vehicle_id, frame_record, state, expert, result.plan, latency_ms,
            georef_reason, boxes,
        )  # fmt: skip
        return ProcessedFrame(frame, state, choice, result, ground, names, message, plan_inputs)

    # -- tasks ------------------------------------------------------------------------

    def _detector_thread(self, loop: asyncio.AbstractEventLoop) -> None:
        """The detector's own thread: newest frame, expert, plan, resize, infer, decode, and
        straight on to the next frame; each result goes to the event loop, which
        georeferences and publishes it meanwhile. The expert and the plan come from the
        state the event loop last published (at most a frame old: altitude and off-nadir
        angle change by centimetres and tenths of a degree in that time)."""
        assert self._slot is not None
        started = time.thread_time_ns()
        try:
            while True:
                frame = self._slot.wait_frame()
                if frame is None:
                    return
                taken_ns = self.clock_ns()
                plan_inputs = self._plan_inputs
                off_nadir_deg, altitude_agl_m = plan_inputs
                choice = self.experts.choose(off_nadir_deg, altitude_agl_m is not None)
                detector = self.experts.detectors[choice.expert]
                try:
                    outcome: Any = detect_frame(detector, frame.image, altitude_agl_m, self.config)
                except Exception as error:  # a bad frame must not end the flight
                    outcome = error
                done = (frame, choice, outcome, taken_ns, self.clock_ns(), plan_inputs)
                loop.call_soon_threadsafe(self._detected.put, done)
        finally:
            self.cpu.add("detection", time.thread_time_ns() - started)
            loop.call_soon_threadsafe(self._detected.put, None)

    def _refresh_plan_inputs(self, state: VehicleState) -> None:
        # One tuple, swapped whole: the detector thread reads it without a lock.
        altitude = state.altitude_agl_m if state.altitude_agl is not None else None
        self._plan_inputs = (state.off_nadir_deg, altitude)

    async def _detection_task(self) -> None:
        """Results of the detector thread, in order: the boxes georeferenced with the state
        *interpolated* at the exposure (waiting, while attitude streams but is behind, at
        most ``telemetry_wait_ms``), the message queued, the figures counted."""
        assert self._queue is not None
        loop = asyncio.get_event_loop()
        wait_ns = int(self.config.service.telemetry_wait_ms * 1e6)
        worker = threading.Thread(
            target=self._detector_thread, args=(loop,), name="detector", daemon=True
        )
        self._refresh_plan_inputs(self.telemetry.state_at(self.clock_ns()))
        worker.start()
        try:
            while True:
                done = await self._detected.get()
                if done is None:
                    return
                frame, choice, outcome, taken_ns, inferred_ns, plan_inputs = done
                if isinstance(outcome, Exception):
                    self.frame_errors += 1
                    self.last_error = f"frame {frame.index}: {type(outcome).__name__}: {outcome}"
                    log.warning("%s", self.last_error)
                    continue
                while self.telemetry.lags(frame.t_local_ns):
                    if self.clock_ns() - inferred_ns >= wait_ns:
                        break
                    await asyncio.sleep(0.002)
                ready_ns = self.clock_ns()
                state = self.telemetry.state_at(frame.t_local_ns)
                processed = self.cpu.measure(
                    "georeference and message", self.finish_frame, frame, state, choice, outcome,
                    (taken_ns, inferred_ns, ready_ns), plan_inputs,
                )  # fmt: skip
                self._refresh_plan_inputs(self.telemetry.state_at(self.clock_ns()))
                self.stats.add(
                    FrameStat(
                        self.clock_ns(), choice.expert,
                        int(processed.message["latency_ms"]["total"] * 1e6),
                        outcome.times.inference_ns, len(outcome.detections),
                    )
                )  # fmt: skip
                self._queue.put(("detections", processed.message, processed))
        finally:
            if self._slot is not None:
                self._slot.close(discard=True)
            await loop.run_in_executor(None, worker.join, 5.0)
            assert self._detection_done is not None
            self._detection_done.set()

    async def _publishing_task(self) -> None:
        assert self._queue is not None
        while True:
            topic, message, processed = await self._queue.get()
            if not topic:
                return
            started = time.thread_time_ns()
            for sink in self.sinks:
                try:
                    sink.put(topic, message)
                    if processed is not None:
                        sink.frame(processed)
                except Exception as error:  # one sink failing must not silence the others
                    self.last_error = f"sink {type(sink).__name__}: {error}"
                    log.warning("%s", self.last_error)
            self.report.published[topic] = self.report.published.get(topic, 0) + 1
            self.cpu.add("publishing", time.thread_time_ns() - started)

    async def _status_task(self) -> None:
        assert self._queue is not None
        assert self._detection_done is not None
        period = 1.0 / self.config.service.status_hz
        while True:
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._detection_done.wait(), period)
            started = time.thread_time_ns()
            finished = self._detection_done.is_set()
            self.stopping = self.stopping or finished
            status = self.status()
            self.report.last_status = status
            self._queue.put(("status", status, None))
            self.cpu.add("status", time.thread_time_ns() - started)
            if finished:
                self._queue.put(_END)
                return

    async def _telemetry_task(self) -> None:
        """Keeps the detector thread's plan inputs fresh (also when no frame comes), and notes
        each change of the link's state."""
        previous = None
        tick = 0
        while True:
            self._refresh_plan_inputs(self.telemetry.state_at(self.clock_ns()))
            if tick % 4 == 0:
                state = self._link.health().state
                if state != previous:
                    self._event(f"autopilot link {state}")
                    previous = state
            tick += 1
            await asyncio.sleep(0.05)

    async def _capture_task(self) -> None:
        seen = 0
        while True:
            history = self._camera.status.history
            for event in history[seen:] if len(history) >= seen else history:
                self._event(event)
            seen = len(history)
            await asyncio.sleep(0.2)

    def _event(self, text: str) -> None:
        self.events = [*self.events, text][-20:]
        log.info("%s", text)

    # -- status and info ----------------------------------------------------------------

    def status(self) -> Dict[str, Any]:
        """The ``status`` message now."""
        now = self.clock_ns()
        health = self._link.health()
        camera = self._camera.status
        state = self.telemetry.state_at(now)
        assert self._slot is not None
        assert self._queue is not None
        queue_drops = int(getattr(health, "queue_drops", 0))
        drops = [("messages to publishers", self._queue.dropped),
                 ("detector results", self._detected.dropped),
                 ("MAVLink messages (reader queue full)", queue_drops)]  # fmt: skip
        verdict, problems = service_health(
            health.state, camera.connected, camera.finished, state.altitude_source, drops,
            self.frame_errors,
        )  # fmt: skip
        summary = self.stats.summary(now, self.started_ns)
        agl = state.altitude_agl
        return {
            "schema": SCHEMAS["status"],
            "vehicle_id": self.config.zenoh.vehicle_id,
            "t_local_ns": now,
            "uptime_s": (now - self.started_ns) / 1e9,
            "state": "stopping" if self.stopping else "running",
            "health": verdict,
            "problems": problems,
            "fps": summary["fps"],
            "window_s": summary["window_s"],
            "latency_ms": summary["latency_ms"],
            "inference_ms": summary["inference_ms"],
            "expert_share": summary["expert_share"],
            "frames": {
                "captured": camera.frames,
                "processed": sum(summary["frames_by_expert"].values()),
                "dropped": self._slot.dropped,
                "failed": self.frame_errors,
                "by_expert": summary["frames_by_expert"],
                "detections": summary["detections"],
            },
            "altitude": {
                "source": None if agl is None else agl.source,
                "altitude_agl_m": None if agl is None else agl.value,
                "age_ms": None if agl is None else agl.age_ns / 1e6,
            },
            "link": link_health_record(health),
            "camera": {
                "source": self.config.capture.source,
                "connected": camera.connected,
                "finished": camera.finished,
                "opens": camera.opens,
                "open_failures": camera.open_failures,
                "read_failures": camera.read_failures,
                "reopens": camera.reopens,
                "last_error": camera.last_error,
            },
            "publish": {"queued": len(self._queue), "dropped": self._queue.dropped},
            "last_error": self.last_error,
            "events": list(self.events),
            **{name: part() for name, part in self.extra_status.items()},
        }

    def _info(self) -> Dict[str, Any]:
        config = self.config
        models = {}
        for name, detector in self.experts.detectors.items():
            models[name] = {
                "name": detector.spec.name,
                "path": str(detector.path),
                "layout": detector.spec.layout,
                "classes": list(detector.spec.classes),
                "providers": list(detector.providers),
                "fixed_input_wh": None
                if detector.spec.fixed_input_wh is None
                else list(detector.spec.fixed_input_wh),
            }
        camera = config.camera
        return {
            "schema": SCHEMAS["info"],
            "vehicle_id": config.zenoh.vehicle_id,
            "versions": software_versions(),
            "models": models,
            "config": {
                "camera": {
                    "image_wh": [camera.image_width_px, camera.image_height_px],
                    "sensor_mm": [camera.sensor_width_mm, camera.sensor_height_mm],
                    "focal_length_mm": camera.focal_length_mm,
                    "mount": camera.mount,
                },
                "capture_source": config.capture.source,
                "telemetry": {
                    "backend": config.telemetry.backend,
                    "connection": config.telemetry.connection,
                    "altitude_priority": list(config.telemetry.altitude_priority),
                },
                "experts": {
                    "bev_max_off_nadir_deg": config.experts.bev_max_off_nadir_deg,
                    "hysteresis_deg": config.experts.hysteresis_deg,
                },
                "zenoh": {
                    "mode": config.zenoh.mode,
                    "listen": list(config.zenoh.listen),
                    "connect": list(config.zenoh.connect),
                    "tls": bool(config.zenoh.tls_root_ca),
                },
                "sources": dict(self.sources.describe),
            },
        }

    # -- the run --------------------------------------------------------------------------

    def warm_up(self) -> Dict[str, int]:
        """Every input shape of both experts, before the first frame."""
        return {name: warm_up(d, self.config) for name, d in self.experts.detectors.items()}

    async def run(self, stop: asyncio.Event) -> ServiceReport:
        """Run until ``stop`` is set or the camera source ends; then stop in order."""
        # The detector thread, the event loop, the MAVLink reader and the recorder share
        # the GIL: a thread that wants it waits up to one switch interval for the holder
        # (5 ms by default, an eighth of a frame). 1 ms keeps the detector's waits short.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        loop = asyncio.get_event_loop()
        self.started_ns = self.clock_ns()
        loop_cpu_started = time.thread_time_ns()
        process_cpu_started = time.process_time_ns()
        self._slot = LatestFrameSlot(loop)
        self._queue = DropOldestQueue(self.config.service.publish_queue)
        self._detection_done = asyncio.Event()
        # Detector results; the thread makes one per frame and this loop takes each at once.
        self._detected = DropOldestQueue(64)
        stop_started = 0
        try:
            async with contextlib.AsyncExitStack() as stack:
                self._link = await stack.enter_async_context(self.sources.open_link(self.telemetry))
                for sink in self.sinks:
                    await stack.enter_async_context(sink)
                # Entered last, left first: no new frames once stopping.
                self._camera = await stack.enter_async_context(self.sources.open_camera(self._slot))
                async with TaskGroup() as group:
                    watchers = [
                        group.create_task(self._telemetry_task(), "telemetry"),
                        group.create_task(self._capture_task(), "capture"),
                    ]
                    detection = group.create_task(self._detection_task(), "detection")
                    group.create_task(self._publishing_task(), "publishing")
                    group.create_task(self._status_task(), "status")
                    stopper = asyncio.ensure_future(stop.wait())
                    await asyncio.wait([stopper, detection], return_when=asyncio.FIRST_COMPLETED)
                    stop_started = self.clock_ns()
                    self.stopping = True
                    stopper.cancel()
                    # The frame in hand is finished; the one waiting is dropped, none is taken.
                    self._slot.close(discard=True)
                    await asyncio.wait([detection])
                    for watcher in watchers:
                        watcher.cancel()
        finally:
            now = self.clock_ns()
            report = self.report
            report.stop_s = (now - stop_started) / 1e9 if stop_started else 0.0
            report.wall_s = (now - self.started_ns) / 1e9
            report.frames_processed = sum(self.stats.totals.values())
            report.by_expert = dict(self.stats.totals)
            report.detections = self.stats.detections_total
            report.frame_errors = self.frame_errors
            if self._slot is not None:
                report.frames_dropped = self._slot.dropped
            if self._camera is not None:
                report.frames_captured = self._camera.status.frames
                capture_cpu = getattr(self._camera.status, "cpu_ns", 0)
                if capture_cpu:
                    self.cpu.add("capture", capture_cpu)
            report.publish_dropped = self._queue.dropped
            self.cpu.add("event loop (telemetry, scheduling)", max(
                0, time.thread_time_ns() - loop_cpu_started
                - sum(v for k, v in self.cpu.cpu_ns.items()
                      if k in ("publishing", "status", "georeference and message"))))  # fmt: skip
            measured = sum(self.cpu.cpu_ns.values())
            total = time.process_time_ns() - process_cpu_started
            self.cpu.add("other threads (ONNX Runtime pool, Zenoh, MAVLink reader)",
                         max(0, total - measured))  # fmt: skip
            report.cpu_s = {k: v / 1e9 for k, v in self.cpu.cpu_ns.items()}
            report.extras = {name: part() for name, part in self.extra_status.items()}
            sys.setswitchinterval(switch_interval)
        return report
