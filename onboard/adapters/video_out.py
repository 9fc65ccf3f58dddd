"""The operator's video: processed frames with their boxes drawn, as H.264 over RTP.

A :class:`~onboard.ports.Sink` ([video_out]). For each processed frame, at most
``rate_hz`` by exposure time, the publishing task lays the overlay out
(:mod:`onboard.core.overlay`) and leaves the frame in a one-picture mailbox; a
thread of its own takes the newest, fits it into the stream's size, draws the
boxes and the heads-up line, encodes and sends it. A frame that arrives while
the one before is still waiting replaces it (counted as ``replaced``): a slow
encoder, a full socket or a missing receiver costs pictures, never detection's
time. Sends are non-blocking on an unconnected UDP socket: a ground station that
is not listening, or a network that refuses, is counted in the status, not
raised.

Two encoders, one per machine:

``x264``
    libx264 from the PyAV wheel (FFmpeg bundled: nothing to install beside
    the package), ``ultrafast``/``zerolatency``, no B-frames, SPS and PPS
    repeated before each key frame; its Annex B output is cut into RTP packets
    here (:mod:`onboard.core.rtp`).
``jetson``
    the Jetson's hardware encoder through JetPack's OpenCV built with GStreamer
    (the registry's opencv-python-headless has no GStreamer):
    ``appsrc ! videoconvert ! nvvidconv ! nvv4l2h264enc ! h264parse !
    rtph264pay ! udpsink`` (:func:`jetson_pipeline`); GStreamer packetizes.
    Refused at the start, in one line, where OpenCV has no GStreamer.
"""

from __future__ import annotations

import random
import socket
import threading
import time
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Callable, Dict, Optional, Protocol, Tuple

import cv2
import numpy as np
from numpy.typing import NDArray

from onboard.core import overlay as layout
from onboard.core import rtp
from onboard.core.tracker import confirmed_ids
from onboard.errors import OnboardError
from onboard.ports import ProcessedFrame, Sink
from onboard.sections import VideoOutConfig
from onboard.settings import host_port

Picture = NDArray[np.uint8]


class Encoder(Protocol):
    """Encodes one picture (H × W × 3 BGR, the stream's size) and sends it; returns the
    bytes that went out. Raises OSError where the network refuses."""

    name: str

    def send(self, picture: Picture, t_ns: int) -> int: ...

    def close(self) -> None: ...


def destination(config: VideoOutConfig) -> Tuple[str, int]:
    """``[video_out] url``'s host and port."""
    return host_port(config.url[len("udp://") :])


class X264Rtp:
    """libx264 (PyAV) into RTP packets over one UDP socket."""

    name = "x264"

    def __init__(self, config: VideoOutConfig) -> None:
        try:
            import av  # lazy: FFmpeg's libraries load only when the video is on
        except ImportError as error:  # pragma: no cover - av is a dependency
            raise OnboardError(
                f"[video_out] encoder x264 needs PyAV (pip install av): {error}"
            ) from None
        self.config = config
        self.address = destination(config)
        rate = Fraction(config.rate_hz).limit_denominator(1000)
        codec: Any = av.CodecContext.create("libx264", "w")
        codec.width, codec.height = config.width_px, config.height_px
        codec.pix_fmt = "yuv420p"
        codec.time_base = Fraction(1, rtp.CLOCK_HZ)
        codec.framerate = rate
        codec.bit_rate = config.bitrate_kbps * 1000
        codec.gop_size = max(1, round(config.keyframe_interval_s * config.rate_hz))
        codec.thread_count = 1
        # zerolatency: no look-ahead, no B-frames, one slice per picture; ultrafast: the
        # least CPU. Both keep exposure-to-screen latency to one picture's encoding.
        codec.options = {"preset": "ultrafast", "tune": "zerolatency"}
        codec.open()
        self._av = av
        self._codec = codec
        self._last_pts = -1
        family = socket.AF_INET6 if ":" in self.address[0] else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        self._socket.setblocking(False)
        self._stream = rtp.RtpStream(random.getrandbits(32), config.payload_type)

    def send(self, picture: Picture, t_ns: int) -> int:
        yuv = cv2.cvtColor(picture, cv2.COLOR_BGR2YUV_I420)
        frame = self._av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        # The encoder wants rising timestamps; two exposures within 11 µs share a tick.
        pts = max(int(t_ns) * rtp.CLOCK_HZ // 1_000_000_000, self._last_pts + 1)
        self._last_pts = pts
        frame.pts = pts
        sent = 0
        for packet in self._codec.encode(frame):
            units = rtp.split_annexb(bytes(packet))
            datagrams, self._stream = rtp.packetize(
                self._stream, units, pts & 0xFFFFFFFF, self.config.packet_bytes
            )
            for datagram in datagrams:
                sent += self._socket.sendto(datagram, self.address)
        return sent

    def close(self) -> None:
        self._socket.close()


def jetson_pipeline(config: VideoOutConfig) -> str:
    """The GStreamer pipeline of the Jetson's hardware encoder: BGR from OpenCV, NVMM
    memory, nvv4l2h264enc at the configured rate and key frame interval with SPS/PPS
    before each key frame, RTP with the configured payload type, to the ground station."""
    host, port = destination(config)
    gop = max(1, round(config.keyframe_interval_s * config.rate_hz))
    return (
        "appsrc ! video/x-raw,format=BGR ! videoconvert ! video/x-raw,format=BGRx ! "
        "nvvidconv ! video/x-raw(memory:NVMM),format=NV12 ! "
        f"nvv4l2h264enc bitrate={config.bitrate_kbps * 1000} iframeinterval={gop} "
        "insert-sps-pps=true maxperf-enable=true ! h264parse ! "
        f"rtph264pay pt={config.payload_type} config-interval=1 "
        f"mtu={config.packet_bytes} ! udpsink host={host} port={port} sync=false async=false"
    )


def opencv_has_gstreamer(build_information: Optional[str] = None) -> bool:
    """Whether this OpenCV was built with GStreamer (JetPack's is; the registry's is not)."""
    text = cv2.getBuildInformation() if build_information is None else build_information
    for line in text.splitlines():
        if line.strip().startswith("GStreamer:"):
            return line.split(":", 1)[1].strip().upper().startswith("YES")
    return False


class JetsonGstreamer:
    """The hardware encoder, through OpenCV's GStreamer writer (:func:`jetson_pipeline`)."""

    name = "jetson"

    def __init__(self, config: VideoOutConfig) -> None:
        if not opencv_has_gstreamer():
            raise OnboardError(
                "[video_out] encoder jetson needs OpenCV built with GStreamer (JetPack's "
                'python3-opencv); this one has none: use encoder = "x264"'
            )
        self._writer = cv2.VideoWriter(
            jetson_pipeline(config),
            cv2.CAP_GSTREAMER,
            0,
            float(config.rate_hz),
            (config.width_px, config.height_px),
            True,
        )
        if not self._writer.isOpened():
            raise OnboardError(
                "[video_out] encoder jetson: GStreamer did not open the pipeline "
                "(nvv4l2h264enc missing? see docs/service.md)"
            )

    def send(self, picture: Picture, t_ns: int) -> int:
        self._writer.write(picture)
        return int(picture.nbytes)  # GStreamer does not say what it sent: the raw size

    def close(self) -> None:
        self._writer.release()


ENCODERS: Dict[str, Callable[[VideoOutConfig], Encoder]] = {
    "x264": X264Rtp,
    "jetson": JetsonGstreamer,
}


@dataclass(frozen=True)
class Waiting:
    """A frame waiting for the encoder: its image, what to draw over it, its exposure."""

    image: Picture
    overlay: layout.Overlay
    placement: layout.Fit
    t_ns: int


def draw(waiting: Waiting, output_wh: Tuple[int, int]) -> Picture:
    """The stream's picture: the frame fitted in black bars, its boxes, labels and
    heads-up line drawn."""
    width, height = output_wh
    (w, h), (x, y) = waiting.placement.size_wh, waiting.placement.offset_xy
    image = waiting.image
    interpolation = cv2.INTER_AREA if w < image.shape[1] else cv2.INTER_LINEAR
    if (w, h) == (width, height):
        # The frame fills the stream: one copy (the frame itself is never drawn on).
        same = (image.shape[1], image.shape[0]) == (w, h)
        picture = image.copy() if same else cv2.resize(image, (w, h), interpolation=interpolation)
    else:
        picture = np.zeros((height, width, 3), np.uint8)
        picture[y : y + h, x : x + w] = cv2.resize(image, (w, h), interpolation=interpolation)
    font = cv2.FONT_HERSHEY_SIMPLEX
    scale = max(0.35, height / 1440)
    # At least 2 px: a 1 px line loses its colour to 4:2:0 chroma subsampling.
    thickness = max(2, round(height / 240))
    for box in waiting.overlay.boxes:
        cv2.rectangle(picture, box.top_left, box.bottom_right, box.colour_bgr, thickness)
        (tw, th), base = cv2.getTextSize(box.label, font, scale, 1)
        left, top = box.top_left[0], max(0, box.top_left[1] - th - base - 2)
        cv2.rectangle(picture, (left, top), (left + tw + 2, top + th + base + 2), (0, 0, 0), -1)
        cv2.putText(picture, box.label, (left + 1, top + th + 1), font, scale, box.colour_bgr, 1)
    if waiting.overlay.hud:
        hud = waiting.overlay.hud
        (tw, th), base = cv2.getTextSize(hud, font, scale * 1.2, 1)
        cv2.rectangle(picture, (0, 0), (tw + 8, th + base + 8), (0, 0, 0), -1)
        cv2.putText(picture, hud, (4, th + 4), font, scale * 1.2, (255, 255, 255), 1)
    return picture


def overlay_of(processed: ProcessedFrame, placement: layout.Fit) -> layout.Overlay:
    """What is drawn over a processed frame: its boxes labelled with class, score and
    confirmed track, and the heads-up line of its expert, height and angle."""
    found = processed.result.detections
    tracks = (
        confirmed_ids(processed.tracks) if processed.tracks is not None else [None] * len(found)
    )
    labels = [
        layout.box_label(name, score, track)
        for name, score, track in zip(processed.class_names, found.scores.tolist(), tracks)
    ]
    hud = layout.hud_line(
        processed.frame.index,
        processed.choice.expert,
        processed.plan_inputs.altitude_agl_m,
        processed.plan_inputs.off_nadir_deg,
        len(found),
    )
    return layout.overlay(placement, found.boxes_xyxy.tolist(), labels, found.classes.tolist(), hud)


class VideoOut(Sink):
    """The annotated video, encoded on its own thread from the newest frame."""

    status_name = "video_out"

    def __init__(
        self,
        config: VideoOutConfig,
        open_encoder: Optional[Callable[[VideoOutConfig], Encoder]] = None,
    ) -> None:
        self.config = config
        self._open_encoder = open_encoder or ENCODERS[config.encoder]
        self._encoder: Optional[Encoder] = None
        self._thread: Optional[threading.Thread] = None
        self._lock = threading.Condition()
        self._waiting: Optional[Waiting] = None
        self._closed = False
        self._last_taken_ns: Optional[int] = None
        #: While set, offered frames are counted and dropped: no layout, no encoding (a
        #: benchmark's windows without the video, in the same run).
        self.paused = False
        self.offered = 0  # frames the service handed over
        self.skipped_paused = 0
        self.skipped_rate = 0  # not sent: sooner than 1/rate_hz after the last one taken
        self.replaced = 0  # replaced in the mailbox by a newer frame before it was encoded
        self.sent = 0  # pictures encoded and sent
        self.bytes_sent = 0
        self.send_errors = 0
        self.encode_errors = 0
        self.last_error = ""
        #: CPU time of the encoder thread (fitting, drawing, encoding, sending).
        self.cpu_ns = 0
        self.encode_ns_total = 0

    # -- the service's side ---------------------------------------------------------------

    async def __aenter__(self) -> VideoOut:
        self._encoder = self._open_encoder(self.config)
        self._thread = threading.Thread(target=self._run, name="video-out", daemon=True)
        self._thread.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the thread after the picture it is on, and close the encoder."""
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        if self._encoder is not None:
            self._encoder.close()
            self._encoder = None

    def frame(self, processed: ProcessedFrame) -> None:
        self.offer(
            processed.frame.image,
            processed.frame.t_local_ns,
            lambda placement: overlay_of(processed, placement),
        )

    def offer(
        self,
        image: Picture,
        t_ns: int,
        overlay_for: Optional[Callable[[layout.Fit], layout.Overlay]] = None,
    ) -> bool:
        """Leave a frame exposed at ``t_ns`` for the encoder, with what ``overlay_for``
        lays out over it (None: nothing); False where the rate skips it or the video is
        paused. Never waits for the encoder."""
        self.offered += 1
        if self.paused:
            self.skipped_paused += 1
            return False
        period_ns = round(1e9 / self.config.rate_hz)
        if self._last_taken_ns is not None and t_ns - self._last_taken_ns < period_ns:
            self.skipped_rate += 1
            return False
        self._last_taken_ns = t_ns
        output_wh = (self.config.width_px, self.config.height_px)
        placement = layout.fit((int(image.shape[1]), int(image.shape[0])), output_wh)
        drawn = layout.Overlay((), "") if overlay_for is None else overlay_for(placement)
        with self._lock:
            if self._waiting is not None:
                self.replaced += 1
            self._waiting = Waiting(image, drawn, placement, t_ns)
            self._lock.notify_all()
        return True

    def status(self) -> Dict[str, Any]:
        return {
            "url": self.config.url,
            "encoder": self.config.encoder,
            "size": f"{self.config.width_px}x{self.config.height_px}",
            "offered": self.offered,
            "sent": self.sent,
            "replaced": self.replaced,
            "skipped_rate": self.skipped_rate,
            "bytes_sent": self.bytes_sent,
            "send_errors": self.send_errors,
            "encode_errors": self.encode_errors,
            "last_error": self.last_error,
            "encode_ms_mean": round(self.encode_ns_total / self.sent / 1e6, 3)
            if self.sent
            else None,
        }

    # -- the encoder thread ---------------------------------------------------------------

    def _next(self) -> Optional[Waiting]:
        with self._lock:
            self._lock.wait_for(lambda: self._waiting is not None or self._closed)
            waiting, self._waiting = self._waiting, None
            return waiting

    def _run(self) -> None:
        encoder = self._encoder
        assert encoder is not None  # opened before the thread starts
        output_wh = (self.config.width_px, self.config.height_px)
        started = time.thread_time_ns()
        while True:
            waiting = self._next()
            if waiting is None:
                return
            began = time.monotonic_ns()
            try:
                self.bytes_sent += encoder.send(draw(waiting, output_wh), waiting.t_ns)
                self.sent += 1
                self.encode_ns_total += time.monotonic_ns() - began
            except OSError as error:  # no route, a full buffer: counted, the flight goes on
                self.send_errors += 1
                self.last_error = f"{self.config.url}: {error}"
            except Exception as error:  # the encoder's own (FFmpeg's): counted, never fatal
                self.encode_errors += 1
                self.last_error = f"{self.config.encoder}: {type(error).__name__}: {error}"
            self.cpu_ns = time.thread_time_ns() - started
