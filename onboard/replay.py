"""``onboard replay``: a recorded flight through the same per-frame pipeline, in log order.

The sources are swapped for the log: the raw MAVLink the autopilot sent
(``/mavlink/in``) is parsed again and fed to a fresh
:class:`~onboard.core.telemetry.Telemetry` with the arrival times it had in
flight (TIMESYNC replies included, so the clock sync is rebuilt too), and the
logged frames (``/camera/image``) are decoded and offered at their exposure.
Each frame then goes through the service's own code — expert choice (with its
hysteresis), :func:`~onboard.pipeline.detect_frame`, and
:meth:`~onboard.service.Service.finish_frame` (georeferencing, the message) —
to the same sinks: Zenoh when asked, a new MCAP log when asked.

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
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from onboard.errors import OnboardError

SPEEDS = ("1", "2", "max")


@dataclass
class LoggedFrame:
    """One frame of a log: its image (JPEG or PNG bytes), times, and what the flight made
    of it."""

    exposure_ns: int
    encoded: bytes
    index: int = -1
    capture_ns: int = 0
    #: When the flight had finished the frame (capture + its total latency).
    done_ns: int = 0
    plan_inputs: Optional[Tuple[Optional[float], Optional[float]]] = None
    flight_message: Optional[Dict[str, Any]] = None

    def image(self) -> Any:
        return cv2.imdecode(np.frombuffer(self.encoded, np.uint8), cv2.IMREAD_COLOR)


@dataclass
class FlightLog:
    path: str
    mavlink: List[Tuple[int, bytes]] = field(default_factory=list)
    frames: List[LoggedFrame] = field(default_factory=list)
    metadata: Dict[str, Dict[str, str]] = field(default_factory=dict)
    truncated: Optional[str] = None


def read_log(path: str) -> FlightLog:
    """The frames and raw MAVLink of a log, in time order; a truncated file up to its last
    whole chunk (``truncated`` says why it ended)."""
    from mcap.exceptions import InvalidMagic
    from mcap.reader import NonSeekingReader

    file = Path(path)
    if not file.is_file():
        raise OnboardError(f"{path}: no such file")
    log = FlightLog(str(file))
    frames: Dict[int, LoggedFrame] = {}
    messages: Dict[int, Dict[str, Any]] = {}
    seen_any = False
    with open(file, "rb") as stream:
        try:
            for _, channel, message in NonSeekingReader(stream).iter_messages(log_time_order=False):
                seen_any = True
                topic = channel.topic
                if topic == "/mavlink/in":
                    log.mavlink.append((message.publish_time, bytes(message.data)))
                elif topic == "/camera/image":
                    image = json.loads(message.data)
                    frames[message.publish_time] = LoggedFrame(
                        message.publish_time, base64.b64decode(image["data"])
                    )
                elif topic == "/onboard/detections":
                    record = json.loads(message.data)
                    messages[record["frame"]["t_exposure_local_ns"]] = record
        except InvalidMagic:
            raise OnboardError(f"{path}: not an MCAP file (no MCAP magic bytes)") from None
        except Exception as error:
            if not seen_any and file.stat().st_size < 16:
                raise OnboardError(f"{path}: not an MCAP file (too short)") from None
            log.truncated = f"{type(error).__name__}: {error}"[:200]
    if not frames and not log.mavlink:
        raise OnboardError(f"{path}: no onboard flight in it (no /camera/image, no /mavlink/in)")
    for exposure_ns, frame in frames.items():
        record = messages.get(exposure_ns)
        if record is not None:
            frame.index = record["frame"]["index"]
            frame.capture_ns = record["frame"]["t_capture_local_ns"]
            frame.done_ns = frame.capture_ns + int(record["latency_ms"]["total"] * 1e6)
            expert = record.get("expert", {})
            if "altitude_agl_m" in expert:
                frame.plan_inputs = (expert.get("off_nadir_deg"), expert.get("altitude_agl_m"))
            frame.flight_message = record
        else:
            frame.capture_ns = frame.done_ns = exposure_ns
    log.frames = sorted(frames.values(), key=lambda f: f.exposure_ns)
    log.mavlink.sort(key=lambda m: m[0])
    return log


class MavlinkFeed:
    """Raw MAVLink of a log into a Telemetry, as the pymavlink link fed it in flight."""

    def __init__(self, telemetry: Any, packets: Sequence[Tuple[int, bytes]],
                 raw_listeners: Sequence[Any] = ()) -> None:  # fmt: skip
        from onboard.adapters.pymavlink_import import mavutil

        self.telemetry = telemetry
        self.packets = packets
        self.raw_listeners = list(raw_listeners)
        self.next = 0
        self.parser = mavutil.mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.messages = 0
        self.bad = 0

    def until(self, t_ns: int) -> None:
        """Feed every packet that had arrived by ``t_ns``."""
        packets = self.packets
        while self.next < len(packets) and packets[self.next][0] <= t_ns:
            arrival_ns, data = packets[self.next]
            self.next += 1
            for listener in self.raw_listeners:
                listener(arrival_ns, "in", data)
            try:
                parsed = self.parser.parse_buffer(data) or []
            except Exception:
                self.bad += 1
                continue
            for msg in parsed:
                kind = msg.get_type()
                if kind == "BAD_DATA" or kind.startswith("UNKNOWN"):
                    self.bad += 1
                elif kind == "TIMESYNC":
                    if msg.tc1 != 0:
                        # ts1 is the time we sent the request: our clock, in the reply.
                        self.telemetry.add_timesync(msg.ts1, msg.tc1, arrival_ns)
                elif kind != "COMMAND_ACK":
                    self.telemetry.handle(kind, msg, arrival_ns)
                self.messages += 1


@dataclass
class ReplayReport:
    frames: int = 0
    detections: int = 0
    wall_s: float = 0.0
    by_expert: Dict[str, int] = field(default_factory=dict)
    messages: List[Dict[str, Any]] = field(default_factory=list)
    mavlink_messages: int = 0
    mavlink_bad: int = 0


async def replay(
    log: FlightLog, config: Any, speed: str, sinks: Sequence[Any], out: Optional[IO[str]],
    service: Any = None,
) -> ReplayReport:  # fmt: skip
    """Every frame of ``log`` through the pipeline, to ``sinks``, at ``speed`` (1, 2, max)."""
    from onboard.core.telemetry import Telemetry
    from onboard.pipeline import detect_frame
    from onboard.service import Service, ServiceSources
    from onboard.types import Frame

    if service is None:
        service = Service(config, ServiceSources(lambda t: None, lambda s: None), [])
    telemetry = Telemetry(config.telemetry, config.camera)
    raw = [s.raw_mavlink for s in sinks if hasattr(s, "raw_mavlink")]
    feed = MavlinkFeed(telemetry, log.mavlink, raw)
    report = ReplayReport()
    factor = None if speed == "max" else float(speed)
    started = time.monotonic_ns()
    first = log.frames[0].capture_ns if log.frames else 0
    # Frames are decoded ahead on a thread (OpenCV lets go of the GIL while it decodes),
    # so that decoding overlaps the detection of the frame before.
    from concurrent.futures import ThreadPoolExecutor

    decoder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-decode")
    decoded = [decoder.submit(f.image) for f in log.frames[:2]]
    for sink in sinks:
        await sink.__aenter__()
    try:
        for position, logged in enumerate(log.frames):
            if factor is not None:
                due = started + int((logged.capture_ns - first) / factor)
                delay = due - time.monotonic_ns()
                if delay > 0:
                    await asyncio.sleep(delay / 1e9)
            feed.until(logged.capture_ns)
            plan_inputs = logged.plan_inputs
            if plan_inputs is None:
                known = telemetry.state_at(logged.exposure_ns)
                plan_inputs = (known.off_nadir_deg, known.altitude_agl_m)
            choice = service.experts.choose(plan_inputs[0], plan_inputs[1] is not None)
            detector = service.experts.detectors[choice.expert]
            image = decoded[position].result()
            if position + 2 < len(log.frames):
                decoded.append(decoder.submit(log.frames[position + 2].image))
            frame = Frame(max(logged.index, report.frames), logged.exposure_ns, image, "replay",
                          logged.capture_ns)  # fmt: skip
            taken = time.monotonic_ns()
            result = detect_frame(detector, frame.image, plan_inputs[1], config)
            inferred = time.monotonic_ns()
            feed.until(max(logged.done_ns, logged.capture_ns))
            state = telemetry.state_at(logged.exposure_ns)
            processed = service.finish_frame(frame, state, choice, result,
                                             (taken, inferred, time.monotonic_ns()),
                                             plan_inputs)  # fmt: skip
            for sink in sinks:
                sink.put("detections", processed.message)
                sink.frame(processed)
            report.messages.append(processed.message)
            report.frames += 1
            report.detections += len(result.detections)
            report.by_expert[choice.expert] = report.by_expert.get(choice.expert, 0) + 1
        feed.until(2**63 - 1)  # what came after the last frame, for the new log
    finally:
        decoder.shutdown(wait=False)
        for sink in reversed(list(sinks)):
            await sink.__aexit__(None, None, None)
    report.wall_s = (time.monotonic_ns() - started) / 1e9
    report.mavlink_messages, report.mavlink_bad = feed.messages, feed.bad
    return report


def _boxes(message: Dict[str, Any]) -> Tuple[np.ndarray, List[str]]:
    found = message.get("detections", [])
    boxes = np.array([d["box_xyxy"] for d in found], dtype=np.float64).reshape(-1, 4)
    return boxes, [d["class"] for d in found]


def frame_agreement(a: Dict[str, Any], b: Dict[str, Any], iou: float = 0.5) -> Tuple[int, int, int]:
    """(matched, only in a, only in b): same class, IoU ≥ ``iou``, greedy by overlap."""
    from onboard.core.boxes import iou_matrix

    boxes_a, classes_a = _boxes(a)
    boxes_b, classes_b = _boxes(b)
    if not len(boxes_a) or not len(boxes_b):
        return 0, len(boxes_a), len(boxes_b)
    overlaps = iou_matrix(boxes_a, boxes_b)
    same = np.array([[ca == cb for cb in classes_b] for ca in classes_a])
    overlaps = np.where(same, overlaps, 0.0)
    matched = 0
    while True:
        i, j = np.unravel_index(int(np.argmax(overlaps)), overlaps.shape)
        if overlaps[i, j] < iou:
            break
        matched += 1
        overlaps[i, :] = 0.0
        overlaps[:, j] = 0.0
    return matched, len(boxes_a) - matched, len(boxes_b) - matched


def compare(new: Sequence[Dict[str, Any]], old: Sequence[Dict[str, Any]],
            out: IO[str]) -> float:  # fmt: skip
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
            print(f"  frame {message['frame']['index']}: {m} same, {n} only in this run, "
                  f"{o} only in the other"
                  + (f"; expert {other['expert']['name']} -> {message['expert']['name']}"
                     if changed else ""), file=out)  # fmt: skip
    total = matched + only_new + only_old
    agreement = matched / total if total else 1.0
    print(f"compared {frames} frames: {matched} boxes the same, {only_new} only in this run, "
          f"{only_old} only in the other; agreement {agreement:.3f}", file=out)  # fmt: skip
    return agreement


def flight_messages(log: FlightLog) -> List[Dict[str, Any]]:
    return [f.flight_message for f in log.frames if f.flight_message is not None]
