"""`onboard sim --video-out udp://127.0.0.1:PORT`: the simulated flight's annotated video
reaches a ground station's port as RTP, and FFmpeg's H.264 decoder (PyAV) turns it into
pictures of the stream's size with the heads-up line drawn on them. The test holds the
port it listens on (bound before the flight starts: nothing can take it in between) and
joins the packets into H.264 as RFC 6184 says (onboard/core/rtp.py) for the decoder."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

from tests.test_service import GroundStation, validator
from tests.test_systemd_notify import sim_toml
from tools.bench_video import pictures_from


def test_the_simulated_flights_video_plays_with_its_overlay(tmp_path: Path) -> None:
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    port = receiver.getsockname()[1]
    toml = sim_toml(tmp_path, "[video_out]\nrate_hz = 5.0\n")
    sim = subprocess.Popen(
        [sys.executable, "-m", "onboard", "sim", "--config", str(toml), "--duration", "300",
         "--video-out", f"udp://127.0.0.1:{port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    zenoh = GroundStation(re.findall(r'listen = \["([^"]+)"\]', toml.read_text())[0], 100_000)
    zenoh.thread.start()
    try:
        # A busy machine warms the models up for minutes before the first frame.
        pictures = pictures_from(receiver, 8, 240.0, lambda: sim.poll() is None)
    finally:
        sim.terminate()
        output, _ = sim.communicate(timeout=60)
        receiver.close()
        zenoh.thread.join(90.0)  # it ends when the vehicle's liveliness ends
    assert f"annotated video to udp://127.0.0.1:{port}" in output, output[-2000:]
    assert len(pictures) >= 8, output[-2000:]
    for picture in pictures:
        assert picture.shape == (720, 1280, 3)
        # The heads-up line: white text on its black bar over the scene's top-left corner.
        corner = picture[0:20, 0:200].astype(int)
        assert (corner.max(axis=2) < 40).mean() > 0.4
        assert (corner.min(axis=2) > 200).any()
    # The scene itself is there too: a rendered world, not a black stream.
    assert np.mean([p[100:].std() for p in pictures]) > 5
    # The service's status says what the video did, valid against its schema.
    statuses = [m for m in zenoh.messages() if m.get("schema") == "onboard.status/1"]
    assert statuses, "the ground station heard no status"
    check = validator("status")
    for status in statuses:
        check.validate(status)
    video = statuses[-1]["video_out"]
    assert video["url"] == f"udp://127.0.0.1:{port}"
    assert video["sent"] >= 1
    assert video["send_errors"] == 0
