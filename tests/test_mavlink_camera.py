"""The service as a MAVLink camera, found and driven as QGroundControl does it: `onboard sim
--radio` behind MAVProxy (a real router, from the registry), and pymavlink as the ground
station — its camera discovery (HEARTBEAT, CAMERA_INFORMATION, VIDEO_STREAM_INFORMATION
by REQUEST_MESSAGE and by the legacy commands), then the operator's rectangle on the
video, the tracked rectangle it draws, and its stop."""

from __future__ import annotations

import functools
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

from onboard.config import CameraConfig
from onboard.core import camera_protocol as cp
from tests.adapters.harness import free_udp_port
from tests.test_service import GroundStation
from tests.test_systemd_notify import sim_toml
from tests.test_tracks_out import MavlinkGroundStation, needs_mavproxy, start_mavproxy

CAMERA = 100


def wait(condition: Callable[[], Any], bound_s: float, process: Any) -> Any:
    """``condition()`` once true (polled), or its last value after ``bound_s`` (a busy
    machine warms the models up slowly) or once the process has ended."""
    deadline = time.monotonic() + bound_s
    value = condition()
    while not value and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
        value = condition()
    return value


class Operator:
    """QGroundControl's side: commands to the camera component, each until acknowledged."""

    def __init__(self, station: MavlinkGroundStation, process: Any) -> None:
        self.station = station
        self.process = process

    def ask(self, command: int, *params: float) -> Optional[Any]:
        """The camera's COMMAND_ACK of ``command``, sent again every 2 s (UDP, as the
        ground station does) for at most 20 s; None if none came."""
        padded = (list(params) + [0.0] * 7)[:7]
        for _ in range(10):
            start = len(self.station.heard)
            self.station.connection.mav.command_long_send(1, CAMERA, command, 0, *padded)
            ack = wait(functools.partial(self._ack_after, start, command), 2.0, self.process)
            if ack is not None:
                return ack
        return None

    def _ack_after(self, start: int, command: int) -> Optional[Any]:
        return next(
            (
                m
                for m in self.station.heard[start:]
                if m.get_type() == "COMMAND_ACK"
                and m.get_srcComponent() == CAMERA
                and m.command == command
            ),
            None,
        )

    def request(self, message_id: int, param2: float = 0.0) -> Any:
        """The message itself, asked for by REQUEST_MESSAGE (accepted, and then heard)."""
        start = len(self.station.heard)
        ack = self.ask(cp.MAV_CMD_REQUEST_MESSAGE, message_id, param2)
        assert ack is not None, f"REQUEST_MESSAGE {message_id} was never acknowledged"
        assert ack.result == cp.ACCEPTED, ack
        name = {
            cp.CAMERA_INFORMATION: "CAMERA_INFORMATION",
            cp.CAMERA_SETTINGS: "CAMERA_SETTINGS",
            cp.VIDEO_STREAM_INFORMATION: "VIDEO_STREAM_INFORMATION",
        }[message_id]

        def heard() -> Optional[Any]:
            return next(
                (
                    m
                    for m in self.station.heard[start:]
                    if m.get_type() == name and m.get_srcComponent() == CAMERA
                ),
                None,
            )

        message = wait(heard, 10.0, self.process)
        assert message is not None, f"{name} was acknowledged, never heard"
        return message


def steady_vehicle(
    messages: List[Dict[str, Any]],
) -> Optional[Tuple[int, Tuple[float, float, float, float]]]:
    """The confirmed track seen in five of the last ten frames, nearest the centre, and the
    rectangle an operator draws around its newest box (a tenth wider each way),
    normalised to the video; None before there is one."""
    tracks = [m for m in messages if m.get("schema") == "onboard.tracks/1"][-10:]
    if not tracks:
        return None
    seen = Counter(t["track_id"] for m in tracks for t in m["tracks"] if t["seen"])
    newest = {t["track_id"]: t["box_xyxy"] for t in tracks[-1]["tracks"] if t["seen"]}
    steady = [i for i in newest if newest[i] is not None and seen[i] >= 5]
    if not steady:
        return None
    w, h = CameraConfig().image_wh

    def off_centre(i: int) -> float:
        box = newest[i]
        return float(abs((box[0] + box[2]) / 2 - w / 2) + abs((box[1] + box[3]) / 2 - h / 2))

    # Nearest the centre: the longest in view still.
    chosen = min(steady, key=lambda i: (off_centre(i), i))
    x0, y0, x1, y1 = newest[chosen]
    dx, dy = (x1 - x0) / 10, (y1 - y0) / 10
    return chosen, (
        max(0.0, (x0 - dx) / w),
        max(0.0, (y0 - dy) / h),
        min(1.0, (x1 + dx) / w),
        min(1.0, (y1 + dy) / h),
    )


def statuses_naming(messages: List[Dict[str, Any]], track_id: int) -> List[Dict[str, Any]]:
    """The status messages whose MAVLink part has ``track_id`` selected and the target."""
    return [
        m
        for m in messages
        if m.get("schema") == "onboard.status/1"
        and m["mavlink_out"]["selected"] == track_id
        and m["mavlink_out"]["target_id"] == track_id
    ]


@needs_mavproxy
def test_a_ground_station_finds_the_camera_and_its_stream_and_tracks_what_it_draws_around(
    tmp_path: Path,
) -> None:
    radio, gcs_port = free_udp_port(), free_udp_port()
    router = start_mavproxy(radio, gcs_port, tmp_path)
    station = MavlinkGroundStation(gcs_port)
    # No target by the rule: what is tracked is what the operator picked.
    extra = (
        '[mavlink_camera]\nstream = "rtp-udp"\nstream_uri = "5600"\n[targets]\ntarget = "none"\n'
    )
    toml = sim_toml(tmp_path, extra)
    sim = subprocess.Popen(
        [sys.executable, "-m", "onboard", "sim", "--config", str(toml),
         "--duration", "300", "--start-at-s", "22", "--radio", f"udpout:127.0.0.1:{radio}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    operator = Operator(station, sim)
    zenoh = GroundStation(re.findall(r'listen = \["([^"]+)"\]', toml.read_text())[0], 100_000)
    zenoh.thread.start()
    try:
        beats = wait(lambda: station.of("HEARTBEAT", component=CAMERA), 150.0, sim)
        assert beats, "the ground station heard no camera"
        assert (beats[-1].type, beats[-1].autopilot) == (30, 8)  # CAMERA, AUTOPILOT_INVALID
        assert beats[-1].get_srcSystem() == 1

        info = operator.request(cp.CAMERA_INFORMATION)
        assert bytes(info.model_name).rstrip(b"\0") == b"onboard"
        assert info.flags & cp.CAMERA_CAP_FLAGS_HAS_TRACKING_RECTANGLE
        assert info.flags & cp.CAMERA_CAP_FLAGS_HAS_VIDEO_STREAM
        assert (info.resolution_h, info.resolution_v) == (1280, 720)
        legacy = operator.ask(cp.MAV_CMD_REQUEST_CAMERA_INFORMATION, 1)
        assert legacy is not None
        assert legacy.result == cp.ACCEPTED
        stream = operator.request(cp.VIDEO_STREAM_INFORMATION, 0)
        assert (stream.type, stream.uri, stream.count) == (1, "5600", 1)
        unknown = operator.ask(cp.MAV_CMD_REQUEST_MESSAGE, 33)
        assert unknown is not None
        assert unknown.result == cp.UNSUPPORTED

        # The operator draws a rectangle around a vehicle it watched on the video (the
        # boxes a ground station hears over Zenoh): FAILED if it has gone by then.
        def pick() -> Optional[int]:
            chosen = steady_vehicle(zenoh.messages())
            if chosen is None:
                return None
            ack = operator.ask(cp.MAV_CMD_CAMERA_TRACK_RECTANGLE, *chosen[1])
            assert ack is not None, "the track command was never acknowledged"
            assert ack.result in (cp.ACCEPTED, cp.FAILED), ack
            return chosen[0] if ack.result == cp.ACCEPTED else None

        interval = operator.ask(
            cp.MAV_CMD_SET_MESSAGE_INTERVAL, cp.CAMERA_TRACKING_IMAGE_STATUS, 500_000
        )
        assert interval is not None
        assert interval.result == cp.ACCEPTED

        def tracking(start: int) -> Any:
            return [
                m
                for m in station.heard[start:]
                if m.get_type() == "CAMERA_TRACKING_IMAGE_STATUS"
                and m.get_srcComponent() == CAMERA
                and m.tracking_status == 1
            ]

        def naming(track_id: int) -> List[Dict[str, Any]]:
            return statuses_naming(zenoh.messages(), track_id)

        # A car may leave the video before its rectangle is drawn: the operator picks
        # another then, as one would.
        drawn: List[Any] = []
        deadline = time.monotonic() + 150.0
        while not drawn and time.monotonic() < deadline and sim.poll() is None:
            start = len(station.heard)
            track_id = wait(pick, 60.0, sim)
            assert track_id is not None, "no vehicle could be picked on the video"
            # The service's status says the pick is the target (the rule names none).
            named = wait(functools.partial(naming, track_id), 30.0, sim)
            assert named, f"no status named track {track_id} as the selected target"
            drawn = wait(functools.partial(tracking, start), 10.0, sim)
        heard = Counter((m.get_type(), m.get_srcComponent()) for m in station.heard)
        assert drawn, f"the tracked rectangle never reached the ground station: {heard}"
        box = drawn[-1]
        assert box.tracking_mode == 2  # RECTANGLE, which QGroundControl draws
        assert 0 <= box.rec_top_x < box.rec_bottom_x <= 1
        assert 0 <= box.rec_top_y < box.rec_bottom_y <= 1
        assert not station.of("CAMERA_TRACKING_IMAGE_STATUS", component=191)

        # Stop, as QGroundControl does: the command, then the message's interval -1.
        stop = operator.ask(cp.MAV_CMD_CAMERA_STOP_TRACKING)
        assert stop is not None
        assert stop.result == cp.ACCEPTED
        off = operator.ask(cp.MAV_CMD_SET_MESSAGE_INTERVAL, cp.CAMERA_TRACKING_IMAGE_STATUS, -1)
        assert off is not None
        assert off.result == cp.ACCEPTED
        # The answer to a later request comes after every status sent before the stop
        # (one path, in order); none may follow it.
        operator.request(cp.CAMERA_SETTINGS)
        before = len(station.of("CAMERA_TRACKING_IMAGE_STATUS", component=CAMERA))
        time.sleep(2.0)
        operator.request(cp.CAMERA_SETTINGS)
        after = len(station.of("CAMERA_TRACKING_IMAGE_STATUS", component=CAMERA))
        assert after == before, "image statuses went on after the stop"
    finally:
        sim.terminate()
        output, _ = sim.communicate(timeout=60)
        station.close()
        zenoh.thread.join(90.0)  # it ends when the vehicle's liveliness ends
        router.terminate()
        router.wait(10)
    assert sim.returncode == 0, output
    # The camera counted what it answered, by result, in the last status.
    last = [m for m in zenoh.messages() if m.get("schema") == "onboard.status/1"][-1]
    counted = last["mavlink_out"]["camera_commands"]
    assert counted["accepted"] >= 9, counted
    assert counted["unsupported"] >= 1, counted
    assert last["mavlink_out"]["camera_component"] == CAMERA
