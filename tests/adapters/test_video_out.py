"""The annotated video as a ground station receives it: libx264's stream over RTP on
loopback at the port the MAVLink camera announces, opened by FFmpeg (PyAV) from its session
description alone — pictures of the configured size, the box where it was drawn, in its
colour — and the promises to the service: a stuck encoder or a refusing network never
holds a frame back, the rate counts what it skips, and the Jetson's encoder is refused in
one line where OpenCV cannot run it."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time
from pathlib import Path
from typing import Any, Dict, List, Optional

import av
import jsonschema
import numpy as np
import pytest

from onboard.adapters import video_out as vo
from onboard.core import overlay as ov
from onboard.core import rtp
from onboard.core.camera_protocol import identity_of
from onboard.errors import OnboardError
from onboard.sections import CameraConfig, MavlinkCameraConfig, VideoOutConfig
from tests.helpers import ROOT

STATUS = json.loads((ROOT / "onboard" / "schemas" / "status.schema.json").read_text())


def valid_status(sink: vo.VideoOut) -> Dict[str, Any]:
    """The sink's part of the status, checked against the status schema's."""
    status = sink.status()
    jsonschema.Draft202012Validator(STATUS["properties"]["video_out"]).validate(status)
    return status


GREY = 128
#: How long FFmpeg waits to open the stream and for each packet (a busy machine).
BOUND_S: Any = (60.0, 60.0)
#: Class 3's colour (red in Foxglove's palette): far from grey in every channel.
RED_CLASS = 3
BOX = [400.0, 200.0, 880.0, 520.0]  # in the 1280 x 720 frame; half that in the stream


def held_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class Player:
    """FFmpeg as a ground station: it opens the stream's SDP (binding the port the SDP
    names) and decodes pictures on a thread of its own until it has ``wanted``."""

    def __init__(self, folder: Path, port: int, wanted: int) -> None:
        self.sdp = folder / f"stream-{port}.sdp"
        self.sdp.write_text(rtp.sdp("127.0.0.1", port))
        self.wanted = wanted
        self.pictures: List[Any] = []
        self.error: Optional[BaseException] = None
        self.opened = threading.Event()
        self.thread = threading.Thread(target=self._play, daemon=True)
        self.thread.start()

    def _play(self) -> None:
        try:
            container = av.open(
                str(self.sdp),
                format="sdp",
                options={"protocol_whitelist": "file,udp,rtp"},
                timeout=BOUND_S,
            )
        except Exception as error:  # the port taken in between: the test picks another
            self.error = error
            self.opened.set()
            return
        self.opened.set()
        try:
            for picture in container.decode(video=0):
                self.pictures.append(picture.to_ndarray(format="bgr24"))
                if len(self.pictures) >= self.wanted:
                    break
        except Exception as error:
            self.error = error
        finally:
            container.close()


def the_box(placement: ov.Fit) -> ov.Overlay:
    return ov.overlay(placement, [BOX], ["person 0.90 #7"], [RED_CLASS], "#1  bev  AGL 50 m")


def stream_until(player: Player, sink: vo.VideoOut, bound_s: float) -> None:
    """Offer grey frames at the stream's rate until the player has its pictures (a busy
    machine probes slowly), the player fails, or ``bound_s``."""
    image = np.full((720, 1280, 3), GREY, np.uint8)
    deadline = time.monotonic() + bound_s
    while len(player.pictures) < player.wanted and player.error is None:
        assert time.monotonic() < deadline, f"{len(player.pictures)} pictures in {bound_s} s"
        sink.offer(image, time.monotonic_ns(), the_box)
        time.sleep(1 / sink.config.rate_hz)


def test_ffmpeg_plays_the_announced_stream_with_the_box_where_it_was_drawn(tmp_path: Path) -> None:
    for _ in range(5):
        port = held_port()
        config = VideoOutConfig(
            enabled=True, url=f"udp://127.0.0.1:{port}", width_px=640, height_px=360
        )
        # The player listens where the MAVLink camera says the stream is, as QGroundControl
        # reads an RTP/UDP stream's URI: the port (udp://0.0.0.0:URI; loopback here).
        camera = identity_of(MavlinkCameraConfig(), CameraConfig(), "1.0.0", config)
        assert camera is not None
        assert camera.stream is not None
        assert (camera.stream.kind, camera.stream.uri) == ("rtp-udp", str(port))
        player = Player(tmp_path, int(camera.stream.uri), wanted=10)
        sink = vo.VideoOut(config)

        async def run(sink: vo.VideoOut = sink, player: Player = player) -> None:
            async with sink:
                stream_until(player, sink, 120.0)

        asyncio.run(run())
        if player.error is None or player.pictures:
            break
    player.thread.join(30)
    assert player.error is None, player.error
    assert len(player.pictures) >= 10
    assert valid_status(sink)["sent"] >= 10
    assert sink.send_errors == 0
    picture = player.pictures[-1].astype(int)
    assert picture.shape == (360, 640, 3)
    red = np.array(ov.class_colour(RED_CLASS))
    # The box's left edge, 2-3 px wide at x = 200 in the half-size stream, y 100..260.
    edge = picture[120:240, 200:202].reshape(-1, 3)
    inside = picture[150:210, 300:340].reshape(-1, 3)
    distance_to_red = np.abs(edge - red).sum(axis=1)
    distance_to_grey = np.abs(edge - GREY).sum(axis=1)
    assert np.median(distance_to_red) < np.median(distance_to_grey), np.median(edge, axis=0)
    assert np.abs(inside - GREY).max() <= 12  # the inside of the box untouched
    # The heads-up line: white text on its black bar in the top-left corner.
    corner = picture[0:14, 0:120]
    assert (corner.max(axis=2) < 40).mean() > 0.5
    assert (corner.min(axis=2) > 200).any()


class Stuck:
    """An encoder that hangs until released (a GPU stall, a full pipe)."""

    name = "stuck"

    def __init__(self, config: VideoOutConfig) -> None:
        self.release = threading.Event()
        self.entered = threading.Event()
        self.sent = 0

    def send(self, picture: Any, t_ns: int) -> int:
        self.entered.set()
        self.release.wait(60)
        self.sent += 1
        return 1

    def close(self) -> None:
        self.release.set()


def test_a_stuck_encoder_never_holds_a_frame_back() -> None:
    stuck: List[Stuck] = []

    def opened(config: VideoOutConfig) -> Stuck:
        stuck.append(Stuck(config))
        return stuck[0]

    sink = vo.VideoOut(VideoOutConfig(enabled=True, rate_hz=10.0), opened)
    image = np.zeros((72, 128, 3), np.uint8)
    period_ns = 100_000_000

    async def run() -> None:
        async with sink:
            sink.offer(image, 0)
            assert stuck[0].entered.wait(60), "the encoder thread never took a frame"
            # 200 frames while the encoder hangs: each one offered at once, each
            # replacing the one waiting, none blocking.
            for n in range(1, 201):
                assert sink.offer(image, n * period_ns, the_box)
            assert (sink.offered, sink.replaced, stuck[0].sent) == (201, 199, 0)
            stuck[0].release.set()

    asyncio.run(run())
    assert stuck[0].sent in (1, 2)  # the one it hung on, and the last one waiting
    assert valid_status(sink)["replaced"] == 199


def test_the_rate_skips_by_exposure_time_and_counts_it() -> None:
    sink = vo.VideoOut(VideoOutConfig(enabled=True, rate_hz=15.0), Stuck)
    image = np.zeros((72, 128, 3), np.uint8)
    taken = [sink.offer(image, n * 10_000_000) for n in range(30)]  # 100 Hz for 0.3 s
    # Taken at 0, 70, 140, 210 and 280 ms: the first exposure 1/15 s after the last taken.
    assert [n for n, t in enumerate(taken) if t] == [0, 7, 14, 21, 28]
    assert (sink.skipped_rate, sink.offered) == (25, 30)


def test_a_paused_video_takes_nothing_and_lays_nothing_out() -> None:
    sink = vo.VideoOut(VideoOutConfig(enabled=True, rate_hz=15.0), Stuck)
    image = np.zeros((72, 128, 3), np.uint8)
    laid_out: List[ov.Fit] = []

    def lay_out(placement: ov.Fit) -> ov.Overlay:
        laid_out.append(placement)
        return the_box(placement)

    sink.paused = True
    assert not any(sink.offer(image, n * 100_000_000, lay_out) for n in range(5))
    assert (sink.skipped_paused, sink.skipped_rate, laid_out) == (5, 0, [])
    sink.paused = False
    assert sink.offer(image, 500_000_000, lay_out)
    assert len(laid_out) == 1
    assert (sink.offered, sink.skipped_paused) == (6, 5)


def offer_until(sink: vo.VideoOut, done: Any, bound_s: float = 60.0) -> None:
    """Offer small frames 20 ms apart (exposure time) until ``done()`` or ``bound_s``."""
    image = np.zeros((72, 128, 3), np.uint8)

    async def run() -> None:
        async with sink:
            n = 0
            deadline = time.monotonic() + bound_s
            while not done() and time.monotonic() < deadline:
                n += 1
                sink.offer(image, n * 20_000_000)
                await asyncio.sleep(0.02)

    asyncio.run(run())


class Refused:
    """A network that refuses every send (no route, a full buffer)."""

    name = "refused"

    def __init__(self, config: VideoOutConfig) -> None:
        self.tries = 0

    def send(self, picture: Any, t_ns: int) -> int:
        self.tries += 1
        raise OSError(101, "Network is unreachable")

    def close(self) -> None:
        return None


def test_a_refusing_network_is_counted_in_the_status_not_raised() -> None:
    sink = vo.VideoOut(VideoOutConfig(enabled=True, rate_hz=50.0), Refused)
    offer_until(sink, lambda: sink.send_errors >= 3)
    status = valid_status(sink)
    assert status["send_errors"] >= 3
    assert status["sent"] == 0
    assert status["last_error"] == "udp://127.0.0.1:5600: [Errno 101] Network is unreachable"


def test_nobody_listening_costs_nothing_but_the_pictures(tmp_path: Path) -> None:
    port = held_port()  # closed again: nobody listens there
    config = VideoOutConfig(enabled=True, url=f"udp://127.0.0.1:{port}", width_px=320,
                            height_px=180)  # fmt: skip
    sink = vo.VideoOut(config)
    image = np.full((720, 1280, 3), GREY, np.uint8)

    async def run() -> None:
        async with sink:
            deadline = time.monotonic() + 60
            n = 0
            while sink.sent < 5 and time.monotonic() < deadline:
                n += 1
                sink.offer(image, n * 100_000_000, the_box)
                await asyncio.sleep(0.05)

    asyncio.run(run())
    assert sink.sent >= 5
    assert sink.send_errors == 0
    assert sink.bytes_sent > 0


def test_the_jetson_encoder_is_refused_in_one_line_where_opencv_has_no_gstreamer() -> None:
    config = VideoOutConfig(enabled=True, encoder="jetson")
    if vo.opencv_has_gstreamer():
        pytest.skip("this OpenCV has GStreamer: the refusal cannot be shown here")
    with pytest.raises(OnboardError) as refused:
        vo.JetsonGstreamer(config)
    assert "\n" not in str(refused.value)
    assert "GStreamer" in str(refused.value)


def test_the_jetson_pipeline_encodes_in_hardware_and_sends_rtp_where_configured() -> None:
    config = VideoOutConfig(
        url="udp://10.0.0.5:5600",
        bitrate_kbps=4000,
        rate_hz=30.0,
        keyframe_interval_s=2.0,
        payload_type=96,
        packet_bytes=1400,
    )
    pipeline = vo.jetson_pipeline(config)
    assert "nvv4l2h264enc bitrate=4000000 iframeinterval=60 insert-sps-pps=true" in pipeline
    assert "rtph264pay pt=96 config-interval=1 mtu=1400" in pipeline
    assert pipeline.endswith("udpsink host=10.0.0.5 port=5600 sync=false async=false")
    assert vo.opencv_has_gstreamer("  Video I/O:\n    GStreamer:   YES (1.16.3)\n")
    assert not vo.opencv_has_gstreamer("  Video I/O:\n    GStreamer:   NO\n")


class Failing:
    """An encoder that fails on every picture, as FFmpeg's own error would."""

    name = "failing"

    def __init__(self, config: VideoOutConfig) -> None:
        return None

    def send(self, picture: Any, t_ns: int) -> int:
        raise ValueError("avcodec_send_frame: Invalid argument")

    def close(self) -> None:
        return None


def test_an_encoder_that_fails_is_counted_and_the_thread_goes_on() -> None:
    sink = vo.VideoOut(VideoOutConfig(enabled=True, rate_hz=50.0), Failing)
    offer_until(sink, lambda: sink.encode_errors >= 3)
    status = valid_status(sink)
    assert status["encode_errors"] >= 3
    assert status["last_error"] == "x264: ValueError: avcodec_send_frame: Invalid argument"


def test_a_frame_of_another_aspect_is_drawn_between_black_bars_with_its_box() -> None:
    image = np.full((300, 400, 3), GREY, np.uint8)  # 4:3 into 16:9
    placement = ov.fit((400, 300), (320, 180))
    drawn = ov.overlay(placement, [[100.0, 100.0, 300.0, 200.0]], ["car 0.90"], [RED_CLASS], "")
    picture = vo.draw(vo.Waiting(image, drawn, placement, 0), (320, 180))
    assert picture.shape == (180, 320, 3)
    assert placement.offset_xy == (40, 0)
    assert picture[:, :40].max() == 0  # the bars
    assert picture[:, 280:].max() == 0
    assert (picture[90, 160] == GREY).all()  # inside the box: the frame, untouched
    assert tuple(picture[90, 100]) == ov.class_colour(RED_CLASS)  # its left edge, at x = 100
    assert (image == GREY).all()  # the frame itself is never drawn on
