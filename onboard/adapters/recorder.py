"""The flight recorder: everything the service sees and does, to MCAP, from a writer thread.

A :class:`~onboard.ports.Sink` (detections, status, each processed frame, and
the raw MAVLink of the pymavlink link). Records go through a bounded
queue to one writer thread; when the queue is full a new record is dropped
and counted by kind — logging never slows detection, and never drops
silently. Channels:

=========================  ============================  =====================
topic                      schema                        what
=========================  ============================  =====================
``/mavlink/in``, ``/out``  (none; encoding ``mavlink``)  raw frames as they crossed the link
``/onboard/detections``    ``onboard.detections/1``      the Zenoh message of every frame
``/onboard/tracks``        ``onboard.tracks/1``          the confirmed tracks after every frame
``/onboard/telemetry``     ``onboard.telemetry/1``       the vehicle state at a fixed rate
``/onboard/status``        ``onboard.status/1``          the status messages
``/onboard/frame_state``   ``onboard.frame_state/1``     the vehicle state each frame used
``/camera/image``          ``foxglove.CompressedImage``  frames as JPEG (every ``frame_every``-th)
``/camera/annotations``    ``foxglove.ImageAnnotations``  the boxes, on the image's timestamp
``/vehicle/fix``           ``foxglove.LocationFix``      the vehicle at each frame
``/vehicle/track``         ``foxglove.LocationFix``      the vehicle at each telemetry message
``/detections/fixes``      ``foxglove.LocationFixes``    each frame's georeferenced detections
``/tracks/geojson``        ``foxglove.GeoJSON``          the confirmed tracks, labelled, on the map
=========================  ============================  =====================

``publish_time`` is the CLOCK_MONOTONIC time a message is about — a frame's
exposure, a MAVLink frame's arrival, a message's making — the clock of every
time inside the messages and the one replay orders by. ``log_time`` is the wall
time the record reached the recorder, never earlier than the one before it:
the file is in log-time order (strict readers and Foxglove's timeline want
that), and a frame's records, written when the frame is finished, come after
the MAVLink that arrived while it was processed. Each message is encoded once
by the service (the Zenoh bus sends the same bytes); each schema is one record;
``sequence`` counts each channel's messages from 1. A metadata record
``onboard`` holds versions, the configuration, model fingerprints and the
camera. Crash safety: the chunk in progress is written and flushed every
``flush_s``, so a killed process loses at most that much and the file reads up
to its last whole chunk. Rotation by size and duration. A full disk (ENOSPC)
stops frame images first; the rest goes on while it fits, and the status says
so.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO, Callable, Dict, List, Mapping, Optional, Tuple

import cv2
from mcap.writer import CompressionType, Writer

from onboard.adapters.protocols import McapWriter
from onboard.core import foxglove
from onboard.core.messages import FRAME_STATE, SCHEMAS, encoded, frame_state_message
from onboard.images import compressed_format
from onboard.ports import ProcessedFrame, Sink
from onboard.sections import RecorderConfig
from onboard.types import Frame

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"
FRAME_STATE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "onboard.frame_state/1",
    "description": "The vehicle state a frame used: interpolated at its exposure.",
    "type": "object",
    "properties": {"frame_index": {"type": "integer"}, "vehicle": {"type": "object"}},
}
#: The raw MAVLink channels' message encoding (no MCAP reader decodes it: the decoded
#: vehicle state is on ``/onboard/telemetry`` and ``/onboard/frame_state``), and what
#: their channel records say of it.
MAVLINK_ENCODING = "mavlink"
MAVLINK_CHANNEL = {
    "format": "one MAVLink v1 (0xFE) or v2 (0xFD) frame per message, as it crossed the link",
    "dialect": "ardupilotmega (common.xml and ArduPilot's extensions)",
    "publish_time": "arrival (in) or sending (out), CLOCK_MONOTONIC ns",
    "decoded_on": "/onboard/telemetry, /onboard/frame_state",
}
_END = ("end",)
#: A waiting recorder's caller waits at most this long for room (a writer this far behind
#: has stalled: the record is dropped and counted as any other).
WAIT_S = 10.0


def _compression(name: str) -> Any:
    return {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
        name
    ]


class FlightRecorder(Sink):
    """MCAP files under ``config.directory``; ``async with`` starts and stops the writer."""

    status_name = "recorder"
    wants_raw_mavlink = True

    def __init__(
        self,
        config: RecorderConfig,
        metadata: Dict[str, str],
        name: str = "onboard",
        on_file: Optional[Callable[[str], None]] = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        path: Optional[str] = None,
        wait: bool = False,
        wall_offset_ns: Optional[int] = None,
    ) -> None:
        """``path``: write exactly this one file (no rotation), else files named
        ``<name>-<UTC time>-<n>.mcap`` in ``config.directory``. ``wait``: when the queue
        is full, the caller waits for the writer (up to WAIT_S) instead of the record
        being dropped — for a source with no deadline, a replay. ``wall_offset_ns``: the
        wall clock less the source's clock, for the Foxglove timestamps (a replay: its
        flight's, so that a replayed log's map and images are on the flight's day);
        None: this machine's, now."""
        self.config = config
        self.path = path
        self.metadata = metadata
        self.name = name
        self.on_file = on_file
        self.clock_ns = clock_ns
        self.wait = wait
        # Wall clock = monotonic + this, measured once: the log's timeline.
        self._wall_offset_ns = time.time_ns() - time.monotonic_ns()
        #: Foxglove's timestamps: the source's time plus this (in the metadata, for replays).
        self._stamp_offset_ns = self._wall_offset_ns if wall_offset_ns is None else wall_offset_ns
        # (kind, ...) records; queue.Queue[...] is 3.9+ syntax.
        self._queue: Any = queue.Queue(config.queue)
        self._thread: Optional[threading.Thread] = None
        self.files: List[str] = []
        #: While set, nothing is recorded (counted apart): a benchmark's windows without
        #: the recorder, in the same run. Never set by the service.
        self.paused = False
        self.skipped_paused = 0
        self.records = 0
        self.bytes_written = 0
        self.dropped: Dict[str, int] = {}
        self.frames_logged = 0
        #: Of those, the images logged as the source delivered them (no encoding here).
        self.images_as_delivered = 0
        #: CPU time of the writer thread (encoding, compressing, writing), updated as it goes.
        self.cpu_ns = 0
        self.disk_full = False
        self.last_error = ""
        self._writer: Optional[McapWriter] = None
        self._stream: Optional[BinaryIO] = None
        self._book: Optional[ChannelBook] = None
        self._last_log_ns = 0
        self._file_started_ns = 0
        self._sequence = 0

    # -- the service's side (any thread) -------------------------------------------------

    def _enqueue(self, kind: str, item: Tuple[Any, ...]) -> None:
        if self.paused:
            self.skipped_paused += 1
            return
        try:
            if self.wait:
                self._queue.put(item, timeout=WAIT_S)
            else:
                self._queue.put_nowait(item)
        except queue.Full:
            self.dropped[kind] = self.dropped.get(kind, 0) + 1

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        # The time a message is about: a frame's exposure, else when it was made.
        about_ns = (
            message.get("frame", {}).get("t_exposure_local_ns")
            or message.get("t_exposure_local_ns")
            or message.get("t_local_ns")
        )
        now = self.clock_ns()
        self._enqueue(topic, ("json", f"/onboard/{topic}", about_ns or now, data, now))
        if topic == "telemetry":
            self._enqueue("track", ("track", message, now))

    def frame(self, processed: ProcessedFrame) -> None:
        self._enqueue("frames", ("frame", processed, self.clock_ns()))

    def raw_mavlink(self, arrival_ns: int, direction: str, data: bytes) -> None:
        """The pymavlink link's raw listener: one frame as it crossed the link."""
        topic = f"/mavlink/{direction}"
        self._enqueue("mavlink", ("raw", topic, arrival_ns, bytes(data), arrival_ns))

    def status(self) -> Dict[str, Any]:
        return {
            "file": self.files[-1] if self.files else None,
            "files": len(self.files),
            "records": self.records,
            # What the files hold on disk (compressed, and only what was written: a full
            # disk's summary said 22.2 MB for a file of 8.4 MB); the messages' own bytes apart.
            "bytes": self._bytes_on_disk(),
            "message_bytes": self.bytes_written,
            "frames_logged": self.frames_logged,
            "images_as_delivered": self.images_as_delivered,
            "cpu_s": self.cpu_ns / 1e9,
            "queued": self._queue.qsize(),
            "dropped": dict(self.dropped),
            "disk_full": self.disk_full,
            "last_error": self.last_error,
        }

    def _bytes_on_disk(self) -> int:
        total = 0
        for name in list(self.files):
            with contextlib.suppress(OSError):
                total += os.stat(name).st_size
        return total

    async def __aenter__(self) -> FlightRecorder:
        directory = Path(self.path).parent if self.path else Path(self.config.directory)
        directory.mkdir(parents=True, exist_ok=True)
        self._open_file()
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        # The end marker must get in, even into a full queue: wait for room.
        await asyncio.get_event_loop().run_in_executor(None, self._queue.put, _END)
        if self._thread is not None:
            await asyncio.get_event_loop().run_in_executor(None, self._thread.join, 30.0)

    # -- the writer thread ----------------------------------------------------------------

    def _open_file(self) -> None:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self._sequence += 1
        path = (
            Path(self.path)
            if self.path
            else Path(self.config.directory) / f"{self.name}-{stamp}-{self._sequence:03d}.mcap"
        )
        self._stream = open(path, "wb")  # noqa: SIM115 - owned until _close_file
        self._writer = Writer(
            self._stream,
            chunk_size=4 * 1024 * 1024,
            compression=_compression(self.config.compression),
        )
        self._writer.start(profile="", library="onboard-detector")
        self._book = ChannelBook(self._writer)
        self._writer.add_metadata(
            "onboard", {**self.metadata, "wall_offset_ns": str(self._stamp_offset_ns)}
        )
        self._file_started_ns = self.clock_ns()
        self.files.append(str(path))
        if self.on_file is not None:
            self.on_file(str(path))

    def _close_file(self) -> None:
        if self._writer is not None:
            try:
                self._writer.finish()
            finally:
                if self._stream is not None:
                    self._stream.close()
                self._writer = None

    def _write(
        self,
        topic: str,
        about_ns: int,
        handed_ns: int,
        data: bytes,
        schema_name: str = "",
        encoding: str = "json",
    ) -> None:
        """One message: ``publish_time`` the monotonic time it is about (a frame's exposure,
        a MAVLink frame's arrival), ``log_time`` the wall time it reached the recorder —
        never earlier than the file's last, so that the file is in log-time order."""
        assert self._book is not None  # the writer thread writes only into an open file
        log_ns = self._last_log_ns = max(self._last_log_ns, handed_ns + self._wall_offset_ns)
        self._book.write(topic, about_ns, log_ns, data, schema_name, encoding)
        self.records += 1
        self.bytes_written += len(data)

    def _json(
        self, topic: str, about_ns: int, handed_ns: int, record: Mapping[str, Any], schema: str
    ) -> None:
        self._write(topic, about_ns, handed_ns, encoded(record), schema)

    def _frame(self, processed: ProcessedFrame, handed_ns: int) -> None:
        frame, state, result = processed.frame, processed.state, processed.result
        t_ns = frame.t_local_ns
        wall_ns = t_ns + self._stamp_offset_ns

        def write(topic: str, record: Mapping[str, Any], schema: str) -> None:
            self._json(topic, t_ns, handed_ns, record, schema)

        write("/onboard/frame_state", frame_state_message(frame.index, state), FRAME_STATE)
        if state.lat_deg is not None and state.lon_deg is not None:
            fix = foxglove.location_fix(
                wall_ns, "vehicle", state.lat_deg, state.lon_deg, state.altitude_amsl_m, None
            )
            write("/vehicle/fix", fix, "foxglove.LocationFix")
        ground = processed.ground
        if ground is not None:
            # One message a frame, every georeferenced detection in it (none: the map clears).
            fixes = foxglove.location_fixes(
                wall_ns,
                "detection",
                ground.lat_deg.tolist(),
                ground.lon_deg.tolist(),
                ground.sigma_m.tolist(),
            )
            write("/detections/fixes", fixes, "foxglove.LocationFixes")
        if processed.tracks_message is not None:
            layer = foxglove.tracks_geojson(processed.tracks_message["tracks"])
            write("/tracks/geojson", layer, "foxglove.GeoJSON")
        if self.disk_full or frame.index % self.config.frame_every:
            return
        encoded = self._image_bytes(frame)
        if encoded is None:
            return
        data, image_format, scale = encoded
        picture = foxglove.compressed_image(wall_ns, "camera", data, image_format)
        write("/camera/image", picture, "foxglove.CompressedImage")
        found = result.detections if result is not None else None
        if found is not None:
            annotations = foxglove.image_annotations(
                wall_ns,
                found.boxes_xyxy.tolist(),
                [f"{n} {s:.2f}" for n, s in zip(processed.class_names, found.scores.tolist())],
                found.classes.tolist(),
                scale,
            )
            write("/camera/annotations", annotations, "foxglove.ImageAnnotations")
        self.frames_logged += 1

    def _image_bytes(self, frame: Frame) -> Optional[Tuple[bytes, str, float]]:
        """(bytes, "jpeg" or "png", scale to the logged image) of a frame: the source's own
        compressed bytes where it delivered them and they need no shrinking (a folder of
        stills, a replayed log: no decoding, no encoding, nothing lost again), else the
        frame encoded here at ``image_format``; None where the encoder fails."""
        image = frame.image
        longest = max(image.shape[0], image.shape[1])
        limit = self.config.image_max_side_px
        if frame.encoded is not None and not (limit and longest > limit):
            delivered = compressed_format(frame.encoded)
            if delivered is not None:
                self.images_as_delivered += 1
                return frame.encoded, delivered, 1.0
        scale = 1.0
        if limit and longest > limit:
            scale = limit / longest
            size = (round(image.shape[1] * scale), round(image.shape[0] * scale))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        if self.config.image_format == "png":
            ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        else:
            ok, data = cv2.imencode(
                ".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.config.jpeg_quality]
            )
        return (data.tobytes(), self.config.image_format, scale) if ok else None

    def _handle(self, item: Tuple[Any, ...]) -> None:
        kind = item[0]
        if kind == "raw":
            _, topic, about_ns, data, handed_ns = item
            self._write(topic, about_ns, handed_ns, data, encoding=MAVLINK_ENCODING)
        elif kind == "json":
            _, topic, about_ns, data, handed_ns = item
            name = topic.rsplit("/", 1)[1]
            self._write(topic, about_ns, handed_ns, data, SCHEMAS.get(name, name))
        elif kind == "frame":
            self._frame(item[1], item[2])
        elif kind == "track":
            self._track(item[1], item[2])

    def _track(self, telemetry: Mapping[str, Any], handed_ns: int) -> None:
        """The vehicle's ground track: its position in every telemetry message that has one
        (a log of telemetry alone, without frames, has a track on the map too)."""
        t_ns = telemetry["t_local_ns"]
        fix = foxglove.vehicle_location(t_ns + self._stamp_offset_ns, telemetry["vehicle"])
        if fix is not None:
            self._json("/vehicle/track", t_ns, handed_ns, fix, "foxglove.LocationFix")

    def _run(self) -> None:
        flush_ns = int(self.config.flush_s * 1e9)
        last_flush = self.clock_ns()
        cpu_started = time.thread_time_ns()
        try:
            while True:
                self.cpu_ns = time.thread_time_ns() - cpu_started
                try:
                    item = self._queue.get(timeout=self.config.flush_s)
                except queue.Empty:
                    item = None
                if item is _END:
                    return
                try:
                    if item is not None and self._writer is not None:
                        self._handle(item)
                    now = self.clock_ns()
                    if self._writer is not None and now - last_flush >= flush_ns:
                        self._writer.flush()
                        last_flush = now
                        self._maybe_rotate(now)
                except OSError as error:
                    self._on_os_error(error)
        finally:
            try:
                self._close_file()
            except OSError as error:
                self.last_error = f"closing {self.files[-1]}: {error}"

    def _maybe_rotate(self, now_ns: int) -> None:
        if self.path:
            return  # one named file: no rotation
        assert self._stream is not None
        config = self._stream.tell() / 1e6 >= self.config.rotate_mb > 0 or (
            self.config.rotate_s > 0
            and now_ns - self._file_started_ns >= self.config.rotate_s * 1e9
        )
        if config:
            self._close_file()
            self._open_file()

    def _on_os_error(self, error: OSError) -> None:
        self.last_error = f"{self.files[-1] if self.files else self.config.directory}: {error}"
        if error.errno == errno.ENOSPC:
            # Images are most of the bytes: they go first; the rest goes on while it fits.
            self.disk_full = True
        self.dropped["write errors"] = self.dropped.get("write errors", 0) + 1


class ChannelBook:
    """The channels and schemas of one MCAP file as the service's logs hold them: each
    schema recorded once, whichever channels share it (by name: Foxglove's, the frame
    state's, the service's messages'), each channel's ``sequence`` counting from 1, the
    raw MAVLink channels naming their format. The flight recorder and ``onboard log
    import`` write through it."""

    def __init__(self, writer: McapWriter) -> None:
        self.writer = writer
        self._channels: Dict[str, int] = {}
        self._schemas: Dict[str, int] = {}
        self._sequences: Dict[int, int] = {}

    def write(
        self,
        topic: str,
        publish_ns: int,
        log_ns: int,
        data: bytes,
        schema_name: str = "",
        encoding: str = "json",
    ) -> None:
        """One message on ``topic`` (its channel registered at its first message)."""
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schemas.get(schema_name, 0)
            if schema_name and not schema_id:
                schema_id = self.writer.register_schema(
                    schema_name, "jsonschema", schema_bytes(schema_name)
                )
                self._schemas[schema_name] = schema_id
            metadata = MAVLINK_CHANNEL if encoding == MAVLINK_ENCODING else {}
            channel = self._channels[topic] = int(
                self.writer.register_channel(topic, encoding, schema_id, metadata)
            )
        sequence = self._sequences[channel] = self._sequences.get(channel, 0) + 1
        self.writer.add_message(
            channel, log_time=log_ns, data=data, publish_time=publish_ns, sequence=sequence
        )


_SCHEMA_CACHE: Dict[str, bytes] = {}


def schema_bytes(name: str) -> bytes:
    """The JSON Schema a schema name stands for: Foxglove's own (``foxglove.X``:
    ``onboard/schemas/foxglove/X.json``, as Foxglove publishes it), the frame state's, or
    one of the service's messages (``onboard.<topic>/N``:
    ``onboard/schemas/<topic>.schema.json``)."""
    if name not in _SCHEMA_CACHE:
        if name == FRAME_STATE:
            schema: Any = FRAME_STATE_SCHEMA
        elif name.startswith("foxglove."):
            schema = json.loads((SCHEMA_DIR / "foxglove" / f"{name[9:]}.json").read_text())
        else:
            topic = name.split(".", 1)[-1].split("/", 1)[0]
            path = SCHEMA_DIR / f"{topic}.schema.json"
            schema = json.loads(path.read_text()) if path.exists() else {}
        _SCHEMA_CACHE[name] = json.dumps(schema).encode()
    return _SCHEMA_CACHE[name]
