"""``onboard replay``: a recorded flight through the service again, in log order.

Replay swaps only the sources (:class:`LogPlayer`): the raw MAVLink the
autopilot sent (``/mavlink/in``) is parsed again and routed into the
service's telemetry with the arrival times it had in flight (TIMESYNC
replies included, so the clock sync is rebuilt too), and the logged frames
(``/camera/image``) are decoded and offered at their exposure. Everything
after is the service's own code — :func:`onboard.pipeline.process` on the
detector thread, the same sinks: Zenoh when asked, a new MCAP log when asked.

The telemetry and status messages follow the log's own time: every
1/``telemetry_hz`` and 1/``status_hz`` of it from its start, stamped with their
instant and reading the state there, at any speed — a log of telemetry alone
(a tlog, a ULog imported without video) replays its telemetry, status and
ground track. Nothing is dropped for speed: the recorder of a replay waits for
its writer.

Deterministic: frames are processed one by one in log order, none dropped;
before a frame, the telemetry that had arrived by its read time is fed; the
expert and plan come from the plan inputs the flight recorded with the frame
(or, for logs without them, the state at exposure); before georeferencing, the
telemetry that had arrived by the time the flight finished the frame. The same
log and models give the same messages every time, and the flight's own
detections: exactly when the frames were logged losslessly (``[recorder]
image_format = "png"``), up to the JPEG compression otherwise.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import dataclasses
import json
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import (
    IO,
    Any,
    AsyncIterator,
    Dict,
    Iterator,
    List,
    Mapping,
    Optional,
    Sequence,
    Set,
    Tuple,
)

import numpy as np
from mcap.exceptions import InvalidMagic
from numpy.typing import NDArray

from onboard.adapters.camera import CaptureStatus
from onboard.adapters.log_link import LogFeed
from onboard.app import Recording, build_service, run_service
from onboard.config import Config
from onboard.core.boxes import match_boxes
from onboard.core.telemetry import Telemetry, lookahead_ns
from onboard.errors import OnboardError
from onboard.files import open_stream
from onboard.images import ImageRefused, decode_image
from onboard.logs import bounded_messages, not_mcap, why_it_ends
from onboard.ports import PlanInputs, RawListener, Sink, Sources
from onboard.runtime import LatestFrameSlot
from onboard.service import ServiceReport
from onboard.types import Frame, Quaternion, VehicleState

SPEEDS = ("1", "2", "max")


#: Frames read and decoded ahead of the detector in a replay (the bounded queue between
#: the log's reader thread and the camera's).
FRAMES_AHEAD = 4


@dataclass
class LoggedFrame:
    """One frame of a log: its times, what the flight made of it, and — only while it is
    on its way through a replay — its image (JPEG or PNG bytes)."""

    exposure_ns: int
    encoded: bytes = b""
    index: int = -1
    capture_ns: int = 0
    #: When the flight had finished the frame (capture + its total latency).
    done_ns: int = 0
    plan_inputs: Optional[PlanInputs] = None
    #: Whether the flight recorded the camera's attitude with the plan inputs.
    camera_recorded: bool = False
    #: Whether a service processed the frame in flight (False: an imported video or photo).
    processed: bool = True

    def image(self) -> Optional[NDArray[np.uint8]]:
        """The frame decoded; None when it cannot be, or declares more pixels than the
        limit (never decoded then: a crafted log must not take gigabytes)."""
        try:
            return decode_image(self.encoded, f"frame {self.index}")
        except ImageRefused:
            return None


@dataclass
class FlightLog:
    """A log's index: its raw MAVLink (``/mavlink/in``, arrival order) and, per frame, its
    times and plan inputs — no image. :meth:`images` streams the frames from the file."""

    path: str
    mavlink: List[Tuple[int, bytes]] = field(default_factory=list)
    frames: List[LoggedFrame] = field(default_factory=list)
    metadata: Dict[str, Dict[str, str]] = field(default_factory=dict)
    truncated: Optional[str] = None
    #: The flight's wall clock less its log's clock: the least log_time - publish_time
    #: (a recorder's first record is a MAVLink packet it logged on arrival; an import's
    #: are both UTC, or UTC and the time since boot).
    wall_offset_ns: Optional[int] = None

    def images(self) -> Iterator[LoggedFrame]:
        """The frames of :attr:`frames` with their image bytes, in exposure order, read
        from the file as they come (chunk by chunk: memory for one chunk and one frame,
        whatever the log's length); a frame out of order, or one the index lacks, is left
        out. Ends quietly where the file is damaged (the index says so)."""
        by_exposure = {f.exposure_ns: f for f in self.frames}
        last = None
        with contextlib.suppress(Exception), open(self.path, "rb") as stream:
            for _, channel, message in bounded_messages(stream):
                if channel.topic != "/camera/image":
                    continue
                indexed = by_exposure.get(message.publish_time)
                if indexed is None or (last is not None and message.publish_time <= last):
                    continue
                last = message.publish_time
                image = json.loads(message.data)
                yield dataclasses.replace(indexed, encoded=base64.b64decode(image["data"]))


def read_log(path: str) -> FlightLog:
    """The index of a log (:class:`FlightLog`): its raw MAVLink in time order and its frames'
    times, without their images; a truncated file up to its last whole chunk
    (``truncated`` says why it ended)."""
    file = Path(path)
    if not file.is_file():
        raise OnboardError(f"{path}: no such file")
    log = FlightLog(str(file))
    frames: Dict[int, LoggedFrame] = {}
    messages: Dict[int, Dict[str, Any]] = {}
    seen_any = False
    with open_stream(str(file), "log", "log") as stream:
        try:
            for _, channel, message in bounded_messages(stream):
                seen_any = True
                topic = channel.topic
                offset = message.log_time - message.publish_time
                if log.wall_offset_ns is None or offset < log.wall_offset_ns:
                    log.wall_offset_ns = offset
                if topic == "/mavlink/in":
                    log.mavlink.append((message.publish_time, bytes(message.data)))
                elif topic == "/camera/image":
                    # The image itself is read again when the frame is replayed.
                    frames[message.publish_time] = LoggedFrame(message.publish_time)
                elif topic == "/onboard/detections":
                    record = json.loads(message.data)
                    # What the replay needs of it, not the whole message (a long log's
                    # messages would take more memory than its frames).
                    messages[record["frame"]["t_exposure_local_ns"]] = {
                        "index": record["frame"]["index"],
                        "capture_ns": record["frame"]["t_capture_local_ns"],
                        "total_ms": record["latency_ms"]["total"],
                        "expert": record.get("expert", {}),
                    }
        except InvalidMagic:
            raise OnboardError(not_mcap(path)) from None
        except Exception as error:
            if not seen_any and file.stat().st_size < 16:
                raise OnboardError(f"{path}: not an MCAP file (too short)") from None
            log.truncated = why_it_ends(error)
    if not frames and not log.mavlink:
        raise OnboardError(f"{path}: no onboard flight in it (no /camera/image, no /mavlink/in)")
    for exposure_ns, frame in frames.items():
        record = messages.get(exposure_ns)
        if record is not None:
            frame.index = record["index"]
            frame.capture_ns = record["capture_ns"]
            frame.done_ns = frame.capture_ns + int(record["total_ms"] * 1e6)
            expert = record["expert"]
            if "altitude_agl_m" in expert:
                camera = expert.get("camera_q_wxyz")
                frame.plan_inputs = PlanInputs(
                    expert.get("off_nadir_deg"),
                    expert.get("altitude_agl_m"),
                    logged_quaternion(camera),
                )
                # A log from before the ground plane did not record the camera's attitude:
                # the replay takes it from telemetry at the exposure instead.
                frame.camera_recorded = "camera_q_wxyz" in expert and (
                    camera is None or logged_quaternion(camera) is not None
                )
        else:
            frame.capture_ns = frame.done_ns = exposure_ns
            frame.processed = False
    log.frames = sorted(frames.values(), key=lambda f: f.exposure_ns)
    log.mavlink.sort(key=lambda m: m[0])
    return log


def logged_quaternion(value: Any) -> Optional[Quaternion]:
    """A quaternion a log recorded: four finite numbers of unit length (within 1 %), made
    exactly unit; None for anything else (a log is not trusted)."""
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        return None
    if not all(
        isinstance(q, (int, float)) and not isinstance(q, bool) and math.isfinite(q) for q in value
    ):
        return None
    norm = math.sqrt(sum(float(q) ** 2 for q in value))
    if not 0.99 <= norm <= 1.01:
        return None
    w, x, y, z = (float(q) / norm for q in value)
    return (w, x, y, z)


class LogPlayer:
    """A flight log as the service's sources: its MAVLink as the link, its frames as the
    camera, each frame's plan inputs and state at exposure as the flight had them, and its
    time as the pace of the periodic messages.

    Deterministic: the slot is lossless (every frame, in log order); before a frame's
    expert and plan, the telemetry that had arrived by its read time is fed, and the plan
    inputs are those the flight recorded (for logs without them, the state at exposure);
    before georeferencing, the telemetry that had arrived when the flight finished it.

    The log is played by its frames and by its time (:meth:`reach`, for the telemetry
    and status messages): between frames, and where there are none (a log of telemetry
    alone), the telemetry is fed up to each periodic message's instant — never past the
    next frame not yet done, which must see the log as the flight did. At a speed other
    than "max", frames and messages are due at the log's time over the speed from one
    start.
    """

    def __init__(self, log: FlightLog, config: Config, speed: str) -> None:
        self.log = log
        self.config = config
        self.factor = None if speed == "max" else float(speed)
        self.feed: Optional[LogFeed] = None
        # No service saw an imported frame in flight: it is read once the log holds the
        # telemetry that follows its exposure (as the import's own telemetry is), so that
        # its state is interpolated between the log's samples, not extrapolated past them.
        settle_ns = lookahead_ns(config.telemetry)
        last_ns = max((t for t, _ in log.mavlink), default=0)
        for frame in log.frames:
            if not frame.processed:
                read_ns = max(frame.exposure_ns, min(frame.exposure_ns + settle_ns, last_ns))
                frame.capture_ns = frame.done_ns = read_ns
        self._frames = {f.exposure_ns: f for f in log.frames}
        times = [t for t, _ in log.mavlink] + [f.done_ns for f in log.frames]
        times += [f.capture_ns for f in log.frames]
        self._start_ns = min(times, default=0)
        self._end_ns = max(times, default=0)
        self._lock = threading.Lock()
        #: How far the log has been played (see stamp_ns).
        self._reached_ns = self._start_ns
        #: Frames the detector is done with, or that will never reach it; the first of
        #: log.frames not among them bounds how far the log's time may feed telemetry.
        self._over: Set[int] = set()
        self._next_frame = 0
        self._wall_started_ns: Optional[int] = None
        #: Set once the log has been played to its end (the camera then ends the replay).
        self.played = threading.Event()
        #: Woken (from the detector's thread) when the log has been played further or a
        #: frame is done with: what :meth:`reach` waits for, on its loop.
        self._progress: Optional[asyncio.Event] = None
        self._progress_loop: Optional[asyncio.AbstractEventLoop] = None

    @property
    def start_ns(self) -> int:
        return self._start_ns

    @property
    def frameless(self) -> bool:
        return not self.log.frames

    def stamp_ns(self) -> int:
        """The log's time as far as it has been played: the latest instant the telemetry
        was fed to, within the log's span (status and telemetry are stamped with it and
        read the state there, so that a replayed log's timeline is the flight's)."""
        return self._reached_ns

    def feed_until(self, t_ns: int) -> None:
        assert self.feed is not None
        self.feed.until(t_ns)
        with self._lock:
            self._reached_ns = max(self._reached_ns, min(t_ns, self._end_ns))
        self._wake()

    def due_ns(self, t_ns: int) -> Optional[int]:
        """The monotonic time at which the log's ``t_ns`` is due at this speed (the first
        call starts the clock); None at the speed "max": at once."""
        if self.factor is None:
            return None
        with self._lock:
            if self._wall_started_ns is None:
                self._wall_started_ns = time.monotonic_ns()
            return self._wall_started_ns + int((t_ns - self._start_ns) / self.factor)

    def over(self, exposure_ns: int) -> None:
        """A frame of the index is done with: processed, failed, or never to be offered."""
        with self._lock:
            self._over.add(exposure_ns)
            frames = self.log.frames
            while self._next_frame < len(frames) and frames[self._next_frame].exposure_ns in (
                self._over
            ):
                self._over.discard(frames[self._next_frame].exposure_ns)
                self._next_frame += 1
        self._wake()

    def _wake(self) -> None:
        """Wake :meth:`reach` (from any thread) to look again."""
        loop, progress = self._progress_loop, self._progress
        if loop is not None and progress is not None:
            with contextlib.suppress(RuntimeError):  # the loop is closed: nobody waits
                loop.call_soon_threadsafe(progress.set)

    def _frontier_ns(self) -> int:
        """The capture time of the first frame not yet done with (the log's time may feed
        telemetry up to it), or past every time once all are."""
        with self._lock:
            if self._next_frame < len(self.log.frames):
                return self.log.frames[self._next_frame].capture_ns
        return 2**63 - 1

    async def reach(self, t_ns: int) -> bool:
        if t_ns > self._end_ns:
            if self.feed is not None:
                self.feed_until(self._end_ns)
            self.played.set()
            return False
        due = self.due_ns(t_ns)
        if due is not None:
            await asyncio.sleep(max(0, due - time.monotonic_ns()) / 1e9)
        # Up to the next frame not yet done, the detector plays the log (by its frames).
        if self._progress is None:
            self._progress_loop = asyncio.get_running_loop()
            self._progress = asyncio.Event()
        while self._frontier_ns() < t_ns and self._reached_ns < t_ns:
            self._progress.clear()
            # Looked at again after the clear: a wake between the two is not lost.
            if self._frontier_ns() >= t_ns or self._reached_ns >= t_ns:
                break
            await self._progress.wait()
        if self._reached_ns < t_ns:
            self.feed_until(t_ns)
        return True

    def sources(self) -> Sources:
        return Sources(
            open_link=self._open_link,
            open_camera=lambda slot: LogCamera(self, slot),
            describe={"replay": self.log.path},
            timing=self,
            lossless=True,
            stamp_ns=self.stamp_ns,
            pace=self,
            wall_offset_ns=self.log.wall_offset_ns,
            camera_name="replay",
        )

    @contextlib.asynccontextmanager
    async def _open_link(
        self, telemetry: Telemetry, raw_listeners: Sequence[RawListener]
    ) -> AsyncIterator[LogFeed]:
        self.feed = LogFeed(
            self.log.mavlink, telemetry, raw_listeners, self.config.telemetry.link_timeout_ms
        )
        yield self.feed

    def plan_inputs(self, frame: Frame, telemetry: Telemetry) -> PlanInputs:
        logged = self._frames[frame.t_local_ns]
        self.feed_until(logged.capture_ns)
        if logged.plan_inputs is not None and logged.camera_recorded:
            return logged.plan_inputs
        known = telemetry.state_at(logged.exposure_ns)
        if logged.plan_inputs is not None:
            return logged.plan_inputs._replace(camera_to_ned=known.camera_to_ned)
        return PlanInputs(known.off_nadir_deg, known.altitude_agl_m, known.camera_to_ned)

    def state_at_exposure(self, frame: Frame, telemetry: Telemetry) -> VehicleState:
        logged = self._frames[frame.t_local_ns]
        self.feed_until(max(logged.done_ns, logged.capture_ns))
        return telemetry.state_at(logged.exposure_ns)

    def frame_over(self, frame: Frame) -> None:
        self.over(frame.t_local_ns)


class LogCamera:
    """The log's frames into the (lossless) slot at the flight's pace times ``speed``, or
    as fast as the detector takes them; it ends once the log has been played to its end
    (:attr:`LogPlayer.played`: a log without frames is its telemetry and status alone).

    Two threads: a reader streams the frames from the file and decodes them, at most
    :data:`FRAMES_AHEAD` ahead (a bounded queue: the reader waits when it is full — in a
    replay none may be dropped); the camera thread offers them to the slot. Memory stays
    that of a chunk of the file and a few frames, whatever the log's length."""

    def __init__(self, player: LogPlayer, slot: LatestFrameSlot) -> None:
        self.player = player
        self.slot = slot
        self.status = CaptureStatus()
        self._stop = threading.Event()
        # (frame, decoded image or None), then None at the end; queue.Queue[...] is 3.9+.
        self._ahead: Any = queue.Queue(FRAMES_AHEAD)
        self._reader = threading.Thread(target=self._read, name="replay-reader", daemon=True)
        self._thread = threading.Thread(target=self._run, name="replay-camera", daemon=True)
        self._reader_cpu_ns = 0

    async def __aenter__(self) -> LogCamera:
        self.status.opens = 1
        self.status.connected = True
        self._reader.start()
        self._thread.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._stop.set()
        self.slot.close()
        loop = asyncio.get_event_loop()
        await loop.run_in_executor(None, self._thread.join, 5.0)
        await loop.run_in_executor(None, self._reader.join, 5.0)

    def _offer(self, item: Optional[Tuple[LoggedFrame, Optional[NDArray[np.uint8]]]]) -> bool:
        """Into the queue, waiting while it is full; False once stopping."""
        while not self._stop.is_set():
            try:
                self._ahead.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _read(self) -> None:
        started = time.thread_time_ns()
        try:
            for logged in self.player.log.images():
                # Decoded here (OpenCV lets go of the GIL), beside the detector's inference.
                if not self._offer((logged, logged.image())):
                    return
        finally:
            self._reader_cpu_ns = time.thread_time_ns() - started
            self._offer(None)

    def _run(self) -> None:
        started = time.thread_time_ns()
        player = self.player
        frames = player.log.frames
        position = 0
        #: The index's frames before this one that the file did not give are never offered.
        unread = 0
        try:
            while not self._stop.is_set():
                try:
                    item = self._ahead.get(timeout=0.1)
                except queue.Empty:
                    continue
                if item is None:
                    for missing in frames[unread:]:
                        player.over(missing.exposure_ns)
                    while not self._stop.is_set() and not player.played.wait(0.1):
                        pass
                    self.status.finished = player.played.is_set()
                    return
                logged, image = item
                while unread < len(frames) and frames[unread].exposure_ns < logged.exposure_ns:
                    player.over(frames[unread].exposure_ns)
                    unread += 1
                unread += 1
                due = player.due_ns(logged.capture_ns)
                if due is not None and self._stop.wait(max(0, due - time.monotonic_ns()) / 1e9):
                    return
                if image is None:
                    player.over(logged.exposure_ns)
                    self.status.read_failures += 1
                    self.status.last_error = f"frame {logged.index}: not a decodable image"
                    position += 1
                    continue
                index = logged.index if logged.index >= 0 else position
                # The logged bytes go on with the frame: a new log takes them as they are.
                frame = Frame(
                    index, logged.exposure_ns, image, "replay", logged.capture_ns, logged.encoded
                )
                self.slot.publish(frame)
                self.status.frames += 1
                position += 1
        finally:
            self.status.cpu_ns = time.thread_time_ns() - started + self._reader_cpu_ns
            self.status.connected = False
            self.slot.close()


class KeepDetections(Sink):
    """Keeps every detections message (for ``--json`` and ``--compare``)."""

    def __init__(self) -> None:
        self.messages: List[Mapping[str, Any]] = []

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        if topic == "detections":
            self.messages.append(message)


@dataclass
class ReplayReport:
    """What a replay did: the service's report, every detections message, the MAVLink."""

    service: ServiceReport
    messages: List[Mapping[str, Any]]
    mavlink_messages: int
    mavlink_bad: int


async def replay(
    log: FlightLog,
    config: Config,
    speed: str,
    publish: bool = False,
    out_path: Optional[str] = None,
    keep: bool = True,
) -> ReplayReport:
    """Every frame of ``log`` through the service at ``speed`` (0.25, 0.5, 1, 2, max); published on
    Zenoh when ``publish``, recorded to ``out_path`` when given; every detections message
    kept in the report when ``keep`` (memory in proportion to the log: the command line
    keeps them only for ``--json`` and ``--compare``)."""
    player = LogPlayer(log, config, speed)
    kept = KeepDetections()
    recording = None if out_path is None else Recording(out_path, {"replay_of": log.path})
    sinks: List[Sink] = [kept] if keep else []
    service = build_service(config, player.sources(), sinks, zenoh=publish, recording=recording)
    report = await run_service(service)
    health = player.feed.health() if player.feed is not None else None
    return ReplayReport(
        report,
        kept.messages,
        health.messages if health is not None else 0,
        (health.bad_frames + health.unknown_ids) if health is not None else 0,
    )


def _boxes(
    message: Mapping[str, Any],
) -> Tuple[NDArray[np.float64], NDArray[np.float64], List[str]]:
    found = message.get("detections", [])
    boxes = np.array([d["box_xyxy"] for d in found], dtype=np.float64).reshape(-1, 4)
    scores = np.array([d["score"] for d in found], dtype=np.float64)
    return boxes, scores, [d["class"] for d in found]


def frame_agreement(
    a: Mapping[str, Any], b: Mapping[str, Any], iou: float = 0.5
) -> Tuple[int, int, int]:
    """(matched, only in a, only in b): :func:`~onboard.core.boxes.match_boxes` of the two."""
    boxes_a, scores_a, classes_a = _boxes(a)
    boxes_b, _, classes_b = _boxes(b)
    matched = len(match_boxes(boxes_a, scores_a, classes_a, boxes_b, classes_b, iou))
    return matched, len(boxes_a) - matched, len(boxes_b) - matched


def compare(
    new: Sequence[Mapping[str, Any]], old: Sequence[Mapping[str, Any]], out: IO[str]
) -> float:
    """Per-frame differences of two runs over the same frames, and their agreement: matched
    boxes over all distinct boxes (1.0: the same detections)."""
    by_exposure = {m["frame"]["t_exposure_local_ns"]: m for m in old}
    matched = only_new = only_old = 0
    frames = 0
    for message in new:
        other = by_exposure.get(message["frame"]["t_exposure_local_ns"])
        if other is None:
            continue
        frames += 1
        m, n, o = frame_agreement(message, other)
        matched, only_new, only_old = matched + m, only_new + n, only_old + o
        changed = message["expert"]["name"] != other["expert"]["name"]
        if n or o or changed:
            print(
                f"  frame {message['frame']['index']}: {m} same, {n} only in this run, "
                f"{o} only in the other"
                + (
                    f"; expert {other['expert']['name']} -> {message['expert']['name']}"
                    if changed
                    else ""
                ),
                file=out,
            )
    total = matched + only_new + only_old
    agreement = matched / total if total else 1.0
    print(
        f"compared {frames} frames: {matched} boxes the same, {only_new} only in this run, "
        f"{only_old} only in the other; agreement {agreement:.3f}",
        file=out,
    )
    return agreement


def flight_messages(log: FlightLog) -> List[Dict[str, Any]]:
    """The detections messages the flight published for the frames of ``log`` (read from
    the file again: the index keeps none), in frame order."""
    wanted = {f.exposure_ns for f in log.frames}
    found: Dict[int, Dict[str, Any]] = {}
    with contextlib.suppress(Exception), open(log.path, "rb") as stream:
        for _, channel, message in bounded_messages(stream):
            if channel.topic == "/onboard/detections":
                record = json.loads(message.data)
                exposure = record["frame"]["t_exposure_local_ns"]
                if exposure in wanted:
                    found[exposure] = record
    return [found[f.exposure_ns] for f in log.frames if f.exposure_ns in found]
