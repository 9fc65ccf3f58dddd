"""The onboard service: frames in, detections out — one task group, one way through.

    camera ─▶ latest-frame slot ─▶ detector thread: pipeline.process ─▶ publish queue ─▶ sinks
    MAVLink link ─▶ Telemetry ─▶ (plan inputs at exposure; state at exposure) ▲ status

Built by :func:`onboard.app.build_service` (the one place that wires it), never
by hand. The detector thread takes the newest frame and runs
:func:`onboard.pipeline.process` on it — the one path a frame takes — with the
plan inputs at the exposure as telemetry knows it when the frame is taken and,
after inference, the state interpolated at the exposure (waiting, while
attitude streams but is behind, at most ``telemetry_wait_ms``); a source that
times its own frames (a log) says where both come from instead. Tasks (named,
in one :class:`~onboard.runtime.TaskGroup`):

- ``telemetry`` — notes changes of the link's state (its reader thread and
  TIMESYNC tasks belong to the link);
- ``capture`` — notes the camera's events (it reopens a lost source itself);
- ``detection`` — takes each processed frame of the detector thread, counts
  it and queues its ``detections`` and ``tracks`` messages;
- ``publishing`` — hands every message to every sink;
- ``status`` — the status message at ``[service] status_hz``;
- ``vehicle`` — the telemetry message at ``[service] telemetry_hz``; for a
  source with its own time (a replay: the log's), ``log time`` instead makes
  both periodic messages on that time, as the log is played.

Queues: frames keep the latest (drops counted), or, for a log, wait for the
detector; messages to the sinks are a bounded drop-oldest queue (drops
counted and reported). Stop (SIGINT, SIGTERM, the duration, or the source's
end): the camera stops, the frame in hand is finished, the queue is drained,
a last status says "stopping", then the sinks close (the Zenoh liveliness
token goes first), then the link.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from onboard.config import Config
from onboard.core.messages import (
    InfoMessage,
    ServiceSnapshot,
    StatusMessage,
    encoded,
    status_message,
    telemetry_message,
    tracks_message,
)
from onboard.core.service_stats import FrameStat, StatsWindow
from onboard.core.telemetry import Telemetry
from onboard.core.tracker import Assign
from onboard.engines import missing_engines, warm_up_and_record
from onboard.pipeline import Experts, Georeferencer, Tracking, process
from onboard.ports import Camera, FrameTiming, Link, Pace, PlanInputs, ProcessedFrame, Sink, Sources
from onboard.runtime import CpuMeter, DropOldestQueue, LatestFrameSlot, SharedTelemetry, TaskGroup
from onboard.types import Frame, VehicleState

log = logging.getLogger("onboard.service")

#: The GIL's switch interval while the service runs (see Service.run).
SWITCH_INTERVAL_S = 0.001
#: Status figures are over this window.
STATUS_WINDOW_NS = 5_000_000_000
#: How often the detector thread looks again while telemetry lags the exposure.
TELEMETRY_POLL_S = 0.002
#: Detector results on their way to the event loop, at most (then the detector waits).
HANDOFFS_PENDING = 8

#: (topic, message, the processed frame behind a detections message); "" topic ends.
Outgoing = Tuple[str, Mapping[str, Any], Optional[ProcessedFrame]]
_END: Outgoing = ("", {}, None)
#: What the detector thread hands the event loop: a processed frame, or a frame's failure.
Detected = Optional[Union[ProcessedFrame, Tuple[Frame, Exception]]]


@dataclass
class ServiceReport:
    """What a finished run did (for the end-of-run summary and the benchmarks)."""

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
    last_status: Mapping[str, Any] = field(default_factory=dict)
    #: The sinks' parts of the status (the recorder's) once every sink has closed.
    extras: Dict[str, Any] = field(default_factory=dict)
    #: Tracks started, ended, and confirmed when the run ended.
    tracks_started: int = 0
    tracks_ended: int = 0
    tracks_confirmed: int = 0
    #: The detector was still on a frame ``detector_stall_s`` after the stop (abandoned).
    detector_hung: bool = False


class LiveTiming:
    """How a live frame is timed (the service's :class:`~onboard.ports.FrameTiming` when its
    sources give none): the plan inputs at the exposure as telemetry knows it when the
    detector takes the frame (interpolated, or extrapolated a little where telemetry has
    not yet reached the exposure); the state once telemetry has reached the exposure,
    waiting at most ``wait_ns``."""

    def __init__(self, wait_ns: int, clock_ns: Callable[[], int]) -> None:
        self.wait_ns = wait_ns
        self.clock_ns = clock_ns

    def plan_inputs(self, frame: Frame, telemetry: Telemetry) -> PlanInputs:
        state = telemetry.state_at(frame.t_local_ns)
        return PlanInputs(state.off_nadir_deg, state.altitude_agl_m, state.camera_to_ned)

    def state_at_exposure(self, frame: Frame, telemetry: Telemetry) -> VehicleState:
        deadline_ns = self.clock_ns() + self.wait_ns
        while telemetry.lags(frame.t_local_ns) and self.clock_ns() < deadline_ns:
            time.sleep(TELEMETRY_POLL_S)
        return telemetry.state_at(frame.t_local_ns)

    def frame_over(self, frame: Frame) -> None:
        return None


class Service:
    """The onboard service over given sources and sinks; :meth:`run` until ``stop`` is set."""

    def __init__(
        self,
        config: Config,
        sources: Sources,
        sinks: Sequence[Sink],
        experts: Experts,
        info: InfoMessage,
        assign: Assign,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.sources = sources
        self.sinks: Tuple[Sink, ...] = tuple(sinks)
        self.experts = experts
        #: The ``info`` message: a function of the configuration, the models and the sources.
        self.info = info
        self.clock_ns = clock_ns
        #: The messages' time (the log's in a replay): see Sources.stamp_ns.
        self.stamp_ns = sources.stamp_ns or clock_ns
        self.started_stamp_ns = 0
        self.telemetry = SharedTelemetry(config.telemetry, config.camera)
        self.georeferencer = Georeferencer(config)
        self.tracking = Tracking(config, assign)
        self.stats = StatsWindow(STATUS_WINDOW_NS)
        self.cpu = CpuMeter()
        self.report = ServiceReport()
        self.frame_errors = 0
        self.last_error = ""
        self.started_ns = 0
        self.stopping = False
        self.events: List[str] = []
        self._live = LiveTiming(int(config.service.telemetry_wait_ms * 1e6), clock_ns)
        self._link: Optional[Link] = None
        self._camera: Optional[Camera] = None
        self._slot: Optional[LatestFrameSlot] = None
        # Made in run(): before 3.10, asyncio objects bind to the loop there is when they
        # are made, and the service is built before asyncio.run starts its loop.
        self._queues: Optional[Tuple[DropOldestQueue[Outgoing], DropOldestQueue[Detected]]] = None
        self._detection_done: Optional[asyncio.Event] = None
        #: When the detector thread took the frame it is on (None between frames): a
        #: frame held too long is a hung detector (the status's ``detector``).
        self._busy_since_ns: Optional[int] = None
        #: Results handed to the event loop and not yet taken: a stalled loop must not
        #: pile up frames (each holds its image) without bound; the detector waits.
        self._handoffs = threading.BoundedSemaphore(HANDOFFS_PENDING)

    @property
    def _queue(self) -> DropOldestQueue[Outgoing]:
        """Messages to the sinks (bounded, drop-oldest)."""
        assert self._queues is not None, "inside run()"
        return self._queues[0]

    @property
    def _detected(self) -> DropOldestQueue[Detected]:
        """Detector results: the thread makes one per frame and the loop takes each at once."""
        assert self._queues is not None, "inside run()"
        return self._queues[1]

    def warm_up(self) -> Dict[str, int]:
        """Every input shape of both experts, before the first frame; each sink hears the
        progress (systemd's STATUS=)."""
        # With TensorRT, an engine not cached as the flight needs it is built here, before
        # READY=1, and the STATUS= line says so (onboard engines build does it on the
        # ground instead).
        on_tensorrt = any(d.model.tensorrt_active for d in self.experts.detectors.values())
        gaps = missing_engines(self.experts, self.config) if on_tensorrt else {}
        building = "; ".join(f"{expert}: {why}" for expert, why in gaps.items())
        if building:
            log.warning("building TensorRT engines before ready (%s)", building)

        def progress(done: int, total: int) -> None:
            for sink in self.sinks:
                sink.warm_up_progress(done, total, building)

        return warm_up_and_record(self.experts, self.config, progress)[0]

    # -- the detector thread ---------------------------------------------------------------

    def _process(self, frame: Frame) -> ProcessedFrame:
        """:func:`~onboard.pipeline.process`, with the plan inputs and the state at the
        exposure as the sources time them (a log), or as a live frame's are."""
        timing = self._timing
        telemetry = self.telemetry
        return process(
            frame,
            timing.plan_inputs(frame, telemetry),
            lambda: timing.state_at_exposure(frame, telemetry),
            self.experts,
            self.georeferencer,
            self.clock_ns,
            self.tracking,
        )

    @property
    def _timing(self) -> FrameTiming:
        return self.sources.timing or self._live

    def _detector_thread(self, loop: asyncio.AbstractEventLoop) -> None:
        """Newest frame → :func:`~onboard.pipeline.process` → the event loop, and straight on
        to the next frame."""
        assert self._slot is not None
        started = time.thread_time_ns()
        try:
            while True:
                frame = self._slot.wait_frame()
                if frame is None:
                    return
                done: Detected
                self._busy_since_ns = self.clock_ns()
                try:
                    done = self._process(frame)
                except Exception as error:  # a bad frame must not end the flight
                    done = (frame, error)
                finally:
                    self._busy_since_ns = None
                    self._timing.frame_over(frame)
                self._handoffs.acquire()
                loop.call_soon_threadsafe(self._taken, done)
        finally:
            self.cpu.add("detection", time.thread_time_ns() - started)
            loop.call_soon_threadsafe(self._detected.put, None)

    def _taken(self, done: Detected) -> None:
        """On the event loop: a detector result arrives (and frees its hand-off)."""
        self._handoffs.release()
        self._detected.put(done)

    # -- tasks ------------------------------------------------------------------------------

    async def _detection_task(self) -> None:
        """Processed frames of the detector thread, in order: counted, their message queued."""
        loop = asyncio.get_event_loop()
        worker = threading.Thread(
            target=self._detector_thread, args=(loop,), name="detector", daemon=True
        )
        worker.start()
        try:
            while True:
                done = await self._detected.get()
                if done is None:
                    return
                if isinstance(done, tuple):
                    frame, error = done
                    self.frame_errors += 1
                    self.last_error = f"frame {frame.index}: {type(error).__name__}: {error}"
                    log.warning("%s", self.last_error)
                    continue
                result = done.result
                self.stats.add(
                    FrameStat(
                        self.clock_ns(),
                        done.choice.expert,
                        int(done.message["latency_ms"]["total"] * 1e6),
                        result.times.inference_ns,
                        len(result.detections),
                    )
                )
                self._queue.put(("detections", done.message, done))
                if done.tracks_message is not None:
                    self._queue.put(("tracks", done.tracks_message, None))
        finally:
            if self._slot is not None:
                self._slot.close(discard=True)
            # A hung detector's thread is left to the process's exit (a daemon).
            await loop.run_in_executor(None, worker.join, 0 if self.report.detector_hung else 5.0)
            assert self._detection_done is not None
            self._detection_done.set()

    async def _publishing_task(self) -> None:
        while True:
            topic, message, processed = await self._queue.get()
            if not topic:
                return
            started = time.thread_time_ns()
            data = encoded(message)
            for sink in self.sinks:
                try:
                    sink.put(topic, message, data)
                    if processed is not None:
                        sink.frame(processed)
                except Exception as error:  # one sink failing must not silence the others
                    self.last_error = f"sink {type(sink).__name__}: {error}"
                    log.warning("%s", self.last_error)
            self.report.published[topic] = self.report.published.get(topic, 0) + 1
            self.cpu.add("publishing", time.thread_time_ns() - started)

    async def _status_task(self) -> None:
        assert self._detection_done is not None
        # On a source's own time the periodic status comes from _paced_task: only the last here.
        period = None if self.sources.pace else 1.0 / self.config.service.status_hz
        while True:
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._detection_done.wait(), period)
            started = time.thread_time_ns()
            finished = self._detection_done.is_set()
            self.stopping = self.stopping or finished
            self._put_status(None)
            self.cpu.add("status", time.thread_time_ns() - started)
            if finished:
                self._queue.put(_END)
                return

    async def _telemetry_task(self) -> None:
        """Notes each change of the link's state."""
        assert self._link is not None
        previous = None
        events_seen = 0
        while True:
            health = self._link.health()
            # Locks and re-locks since the last look (the history keeps the last 20).
            unseen = min(health.event_count - events_seen, len(health.events))
            for event in health.events[len(health.events) - unseen :]:
                self._event(event)
            events_seen = health.event_count
            if health.state != previous:
                self._event(f"autopilot link {health.state}")
                previous = health.state
            await asyncio.sleep(0.2)

    async def _vehicle_task(self) -> None:
        """The ``telemetry`` message at ``[service] telemetry_hz``."""
        period = 1.0 / self.config.service.telemetry_hz
        while True:
            self._put_telemetry(self.stamp_ns())
            await asyncio.sleep(period)

    def _put_telemetry(self, t_ns: int) -> None:
        """The ``telemetry`` message of the state at ``t_ns``, queued."""
        assert self._link is not None
        message = telemetry_message(
            self.config.zenoh.vehicle_id,
            t_ns,
            self.telemetry.state_at(t_ns),
            self.telemetry.clock_estimate(t_ns),
            self._link.health(),
        )
        self._queue.put(("telemetry", message, None))

    def _put_status(self, t_ns: Optional[int]) -> None:
        """The ``status`` message stamped ``t_ns`` (None: now), kept as the last and queued."""
        status = self.status(t_ns)
        self.report.last_status = status
        self._queue.put(("status", status, None))

    def _put_no_frame_tracks(self, t_ns: int) -> None:
        """The ``tracks`` message of no frame at ``t_ns`` (the tracker's, empty), queued."""
        message = tracks_message(
            self.config.zenoh.vehicle_id, None, t_ns, None, self.tracking.state
        )
        self._queue.put(("tracks", message, None))

    async def _paced_task(self, pace: Pace) -> None:
        """The periodic messages on a source's own time (a replay: the log's): ``telemetry``
        every 1/``telemetry_hz`` and ``status`` every 1/``status_hz`` of it from its start,
        each stamped with its instant and reading the state there, once the source has been
        played to it. Nothing is dropped for speed: at the speed "max" it waits while the
        queue to the sinks is over half full. Ends at the source's end."""
        hz = self.config.service.telemetry_hz
        telemetry_ns = round(1e9 / hz) if hz > 0 else 0
        status_ns = round(1e9 / self.config.service.status_hz)
        next_telemetry = next_status = pace.start_ns
        while True:
            t_ns = min(next_status, next_telemetry) if telemetry_ns else next_status
            if not await pace.reach(t_ns):
                return
            started = time.thread_time_ns()
            if telemetry_ns and t_ns == next_telemetry:
                self._put_telemetry(t_ns)
                next_telemetry += telemetry_ns
            if t_ns == next_status:
                self._put_status(t_ns)
                if pace.frameless:
                    # No frame will make a tracks message: one says there are none.
                    self._put_no_frame_tracks(t_ns)
                next_status += status_ns
            self.cpu.add("status", time.thread_time_ns() - started)
            await self._queue.room()

    async def _capture_task(self) -> None:
        assert self._camera is not None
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

    # -- status -----------------------------------------------------------------------------

    def _sink_status(self) -> Dict[str, Dict[str, Any]]:
        return {s.status_name: s.status() for s in self.sinks if s.status_name is not None}

    def status(self, stamp_ns: Optional[int] = None) -> StatusMessage:
        """The ``status`` message now (stamped ``stamp_ns``, and with the state there, when
        given: a source's own time)."""
        assert self._link is not None
        assert self._camera is not None
        assert self._slot is not None
        # Read before the time: the detector thread may stamp a new frame at any moment
        # after it, and a stamp later than `now` would make busy_s negative.
        busy_since = self._busy_since_ns
        now = self.clock_ns()
        stamp = self.stamp_ns() if stamp_ns is None else stamp_ns
        return status_message(
            ServiceSnapshot(
                vehicle_id=self.config.zenoh.vehicle_id,
                now_ns=stamp,
                started_ns=self.started_stamp_ns,
                stopping=self.stopping,
                busy_s=None if busy_since is None else (now - busy_since) / 1e9,
                link=self._link.health(),
                camera_source=self.sources.camera_name or self.config.capture.source,
                camera=self._camera.status,
                state=self.telemetry.state_at(stamp),
                window=self.stats.summary(now, self.started_ns),
                frames_dropped=self._slot.dropped,
                frames_failed=self.frame_errors,
                rejected=self.telemetry.gates.rejected,
                publish_queued=len(self._queue),
                publish_dropped=self._queue.dropped,
                results_dropped=self._detected.dropped,
                last_error=self.last_error,
                events=self.events,
                sinks=self._sink_status(),
            )
        )

    # -- the run ----------------------------------------------------------------------------

    async def run(self, stop: asyncio.Event) -> ServiceReport:
        """Run until ``stop`` is set or the camera source ends; then stop in order."""
        # The detector thread, the event loop, the MAVLink reader and the recorder share
        # the GIL: a thread that wants it waits up to one switch interval for the holder
        # (5 ms by default, an eighth of a frame). 1 ms keeps the detector's waits short.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        loop = asyncio.get_event_loop()
        self.started_ns = self.clock_ns()
        self.started_stamp_ns = self.stamp_ns()
        loop_cpu_started = time.thread_time_ns()
        process_cpu_started = time.process_time_ns()
        self._slot = LatestFrameSlot(loop, lossless=self.sources.lossless)
        self._queues = (DropOldestQueue(self.config.service.publish_queue), DropOldestQueue(64))
        self._detection_done = asyncio.Event()
        raw = [s.raw_mavlink for s in self.sinks if s.wants_raw_mavlink]
        stop_started = 0
        try:
            async with contextlib.AsyncExitStack() as stack:
                self._link = await stack.enter_async_context(
                    self.sources.open_link(self.telemetry, raw)
                )
                for sink in self.sinks:
                    sink.attach_link(self._link)
                    await stack.enter_async_context(sink)
                # Entered last, left first: no new frames once stopping.
                self._camera = await stack.enter_async_context(self.sources.open_camera(self._slot))
                async with TaskGroup() as group:
                    watchers = [
                        group.create_task(self._telemetry_task(), "telemetry"),
                        group.create_task(self._capture_task(), "capture"),
                    ]
                    if self.sources.pace is not None:
                        paced = self._paced_task(self.sources.pace)
                        watchers.append(group.create_task(paced, "log time"))
                    elif self.config.service.telemetry_hz > 0:
                        watchers.append(group.create_task(self._vehicle_task(), "vehicle"))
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
                    # A hung detector would hold the stop for ever: it is given up on after
                    # detector_stall_s (its thread is a daemon), and the run says so.
                    await asyncio.wait([detection], timeout=self.config.service.detector_stall_s)
                    if not detection.done():
                        self.report.detector_hung = True
                        self.last_error = (
                            "the detector hung: its frame was abandoned after "
                            f"{self.config.service.detector_stall_s:g} s"
                        )
                        log.error("%s", self.last_error)
                        detection.cancel()
                        await asyncio.wait([detection])
                    for watcher in watchers:
                        watcher.cancel()
        finally:
            self._finish_report(stop_started, loop_cpu_started, process_cpu_started)
            sys.setswitchinterval(switch_interval)
        return self.report

    def _finish_report(self, stop_started: int, loop_cpu_started: int, cpu_started: int) -> None:
        now = self.clock_ns()
        report = self.report
        report.stop_s = (now - stop_started) / 1e9 if stop_started else 0.0
        report.wall_s = (now - self.started_ns) / 1e9
        report.frames_processed = sum(self.stats.totals.values())
        report.by_expert = dict(self.stats.totals)
        report.detections = self.stats.detections_total
        report.frame_errors = self.frame_errors
        tracks = self.tracking.state
        report.tracks_started = tracks.next_id - 1
        report.tracks_ended = tracks.ended
        report.tracks_confirmed = int(tracks.is_confirmed.sum())
        if self._slot is not None:
            report.frames_dropped = self._slot.dropped
        if self._camera is not None:
            report.frames_captured = self._camera.status.frames
            if self._camera.status.cpu_ns:
                self.cpu.add("capture", self._camera.status.cpu_ns)
        if self._queues is not None:
            report.publish_dropped = self._queue.dropped
        on_loop = ("publishing", "status")
        loop_cpu = time.thread_time_ns() - loop_cpu_started
        loop_cpu -= sum(v for k, v in self.cpu.cpu_ns.items() if k in on_loop)
        self.cpu.add("event loop (telemetry, scheduling)", max(0, loop_cpu))
        measured = sum(self.cpu.cpu_ns.values())
        total = time.process_time_ns() - cpu_started
        others = "other threads (ONNX Runtime pool, Zenoh, MAVLink reader)"
        self.cpu.add(others, max(0, total - measured))
        report.cpu_s = {k: v / 1e9 for k, v in self.cpu.cpu_ns.items()}
        report.extras = self._sink_status()
