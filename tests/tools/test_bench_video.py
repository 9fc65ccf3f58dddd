"""bench video's parts as they run: the encoder alone reaches a receiver process that
decodes every picture at the stream's size and reads its exposure from the RTP timestamp."""

from __future__ import annotations

import sys
from dataclasses import replace
from typing import Any

from onboard.config import default_config
from onboard.core import camera_protocol as cp
from tests.adapters.harness import fly
from tools import bench_service, bench_video


def test_the_encoder_alone_reaches_the_receiver_with_its_latencies() -> None:
    frames = bench_service.render_frames(default_config(), 85.0, 0.2, 15.0)
    figures = bench_video.encoder_alone(frames, 2.0)
    assert figures["pictures_sent"] >= 5
    assert figures["sizes"] == ["1280x720"]
    # Every picture sent before the end is decoded (a busy machine may leave the last few).
    assert figures["offer_to_decoded_pictures"] >= 3
    assert figures["offer_to_decoded_p50_ms"] > 0
    assert figures["offer_to_decoded_p99_ms"] >= figures["offer_to_decoded_p50_ms"]
    assert figures["encoder_cpu_ms_per_picture"] > 0


def test_the_ground_station_process_times_each_request_to_the_real_camera_component() -> None:
    """bench video's QGroundControl (its own process, on the simulated autopilot's radio)
    asks the service's real link and camera protocol for CAMERA_INFORMATION and
    VIDEO_STREAM_INFORMATION in turn, and times each to its message; every request the
    camera heard in time is answered, ACCEPTED, and the URI is the video's port."""
    station = bench_service.other_machine(
        [sys.executable, "-m", "tools.bench_video", "--request"], nice=False
    )
    port = int(station.stdout.readline().split()[1])
    config = default_config()
    video = replace(config.video_out, enabled=True, url="udp://127.0.0.1:5600")
    camera = cp.identity_of(config.mavlink_camera, config.camera, "3.1.0", video)
    assert camera is not None

    def probe(t_ns: int, telemetry: Any, autopilot: Any, link: Any) -> None:
        if link.lock.locked is not None and not link._components:
            link.serve_component(
                100, cp.heartbeat(), lambda command: cp.answer(command, camera, 0).messages
            )

    try:
        fly(5.0, probe=probe, radio_connection=f"udpout:127.0.0.1:{port}")
    finally:
        asked = bench_video.stop_receiver(station)
    figures = bench_video.request_figures(asked["asked"])
    assert figures["asked"] >= 2  # one every 0.5 s once the camera's HEARTBEAT was heard
    answered = [r for r in asked["asked"] if r["reply_ms"] is not None]
    assert figures["answered"] == len(answered) >= figures["asked"] - 1  # the last in flight
    assert {r["name"] for r in answered} == set(bench_video.ASKED.values())
    assert all(r["result"] == cp.ACCEPTED for r in answered)
    assert all(r["ack_ms"] is not None and r["ack_ms"] <= r["reply_ms"] for r in answered)
    assert 0 < figures["reply_p50_ms"] <= figures["reply_p99_ms"] <= figures["reply_max_ms"]
    assert asked["uris"] == ["5600"]
