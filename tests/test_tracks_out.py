"""The tracks of a simulated flight reach three kinds of ground station: a Zenoh subscriber
(`onboard gcs`), a MAVLink ground station behind MAVProxy as a real router, and a
Cursor-on-Target listener on UDP; all on loopback, on ports of their own."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import shutil
import socket
import subprocess
import sys
import threading
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Set, Tuple

import pytest

from onboard.adapters.pymavlink_import import mavutil
from onboard.gcs import watch
from onboard.sim.flight import build_sim, fly
from tests.adapters.harness import free_udp_port
from tests.adapters.test_zenoh_bus import ground_station, wait_for
from tests.test_service import GroundStation, KeepSink, loopback_config, validator

VEHICLES = ("car", "van", "truck")
#: The tracking messages come from the service's MAVLink camera ([mavlink_camera]).
CAMERA = 100

needs_mavproxy = pytest.mark.skipif(
    shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) is None,
    reason="MAVProxy is installed by `python3 tools/dev.py venv` for Python 3.10 and newer",
)


class CotListener:
    """A TAK client's UDP input: every datagram parsed as a CoT event."""

    def __init__(self) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(0.2)
        self.port = self.socket.getsockname()[1]
        self.events: List[ElementTree.Element] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._listen, daemon=True)
        self.thread.start()

    def _listen(self) -> None:
        while not self.stop.is_set():
            try:
                data, _ = self.socket.recvfrom(65535)
            except socket.timeout:
                continue
            self.events.append(ElementTree.fromstring(data))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.socket.close()


class MavlinkGroundStation:
    """A QGroundControl-like listener on MAVProxy's output: everything it hears, by type."""

    def __init__(self, port: int) -> None:
        self.connection = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.heard: List[Any] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._listen, daemon=True)
        self.thread.start()

    def _listen(self) -> None:
        while not self.stop.is_set():
            message = self.connection.recv_match(blocking=True, timeout=0.2)
            if message is not None and message.get_type() != "BAD_DATA":
                self.heard.append(message)

    def of(self, kind: str, component: Optional[int] = None) -> List[Any]:
        return [
            m
            for m in self.heard
            if m.get_type() == kind and (component is None or m.get_srcComponent() == component)
        ]

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.connection.close()


def start_mavproxy(master_port: int, out_port: int, folder: Path) -> Any:
    """MAVProxy as a router: the autopilot's radio in, the ground station out."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "MAVProxy.mavproxy",
            f"--master=udpin:127.0.0.1:{master_port}",
            f"--out=udp:127.0.0.1:{out_port}",
            "--daemon",
            "--non-interactive",
            "--no-state",
            "--default-modules=",
            "--streamrate=-1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=str(folder),
    )


@needs_mavproxy
def test_the_same_confirmed_tracks_reach_zenoh_mavlink_and_cot(tmp_path: Path) -> None:
    cot = CotListener()
    radio, gcs_port = free_udp_port(), free_udp_port()
    config = loopback_config(rate_hz=5.0)
    config = dataclasses.replace(
        config,
        targets=dataclasses.replace(
            config.targets,
            announce=("car", "van", "truck"),
            announce_interval_s=0.5,
            target_classes=("car", "van", "truck"),
        ),
        cot=dataclasses.replace(config.cot, enabled=True, address=f"127.0.0.1:{cot.port}"),
        # Statuses often enough to see a selected track as the target before it leaves.
        service=dataclasses.replace(config.service, status_hz=10.0),
    )
    router = start_mavproxy(radio, gcs_port, tmp_path)
    gcs = MavlinkGroundStation(gcs_port)
    endpoint = config.zenoh.listen[0]
    station = GroundStation(endpoint, count=100_000)
    # The 40 m leg along the road: cars driving both ways under the camera.
    kept = KeepSink()  # what the service published, whole (Zenoh's subscriber joins late)
    selected: List[int] = []
    run = build_sim(
        config,
        seed=0,
        start_at_s=22.0,
        extra_sinks=[kept],
        radio_connection=f"udpout:127.0.0.1:{radio}",
    )
    run.service.warm_up()
    try:

        def vehicle_in_view() -> Optional[Mapping[str, Any]]:
            """The newest tracks message with a confirmed vehicle seen in its frame."""
            return next(
                (
                    m
                    for m in reversed(kept.messages["tracks"])
                    if any(t["seen"] and t["class"] in VEHICLES for t in m["tracks"])
                ),
                None,
            )

        async def until(condition: Callable[[], Any], task: Any, bound_s: float = 60.0) -> None:
            """Wait for ``condition`` (a busy machine confirms tracks later), bounded."""
            deadline = time.monotonic() + bound_s
            while not condition() and time.monotonic() < deadline and not task.done():
                await asyncio.sleep(0.2)

        async def flight() -> Any:
            stop = asyncio.Event()
            task = asyncio.ensure_future(fly(run, 120.0, stop))
            await asyncio.sleep(0.5)
            station.thread.start()
            await until(lambda: vehicle_in_view() is not None, task)
            # A ground station selects a vehicle as the target, by `onboard gcs --target`:
            # the one seen nearest the frame's centre (the longest in view still); another
            # sends a selection that is not one.
            last = vehicle_in_view()
            assert last is not None, "no vehicle was confirmed as a track"
            central = min(
                (t for t in last["tracks"] if t["seen"] and t["class"] in VEHICLES),
                key=lambda t: (
                    abs((t["box_xyxy"][0] + t["box_xyxy"][2]) / 2 - 640)
                    + abs((t["box_xyxy"][1] + t["box_xyxy"][3]) / 2 - 360)
                ),
            )
            selected.append(central["track_id"])
            loop = asyncio.get_event_loop()
            await loop.run_in_executor(
                None,
                lambda: watch(
                    [endpoint], "uav-3", True, None, io.StringIO(), 1.0, None, (), (selected[0],)
                ),
            )
            other = await loop.run_in_executor(None, ground_station, endpoint)
            other.put("onboard/uav-3/target", b'{"track_id": "12; DROP"}')
            await asyncio.sleep(0.3)
            other.close()
            # Until the target reached the MAVLink ground station, on the ground and in the
            # image (a busy machine once stopped between the two), then a second more.
            await until(
                lambda: (
                    any(
                        m.tracking_status == 1 and m.lat != 0
                        for m in gcs.of("CAMERA_TRACKING_GEO_STATUS", component=CAMERA)
                    )
                    and any(
                        m.tracking_status == 1
                        for m in gcs.of("CAMERA_TRACKING_IMAGE_STATUS", component=CAMERA)
                    )
                    and gcs.of("STATUSTEXT", component=191)
                ),
                task,
            )
            await asyncio.sleep(1.0)
            stop.set()
            return await task

        report = asyncio.run(flight())
        assert wait_for(lambda: '"alive": false' in station.out.getvalue(), 30.0)
        time.sleep(0.5)  # the last datagrams through the router
    finally:
        router.terminate()
        router.wait(5)
        gcs.close()
        cot.close()

    assert report.frame_errors == 0
    messages = station.messages()
    heard = [m for m in messages if m.get("schema") == "onboard.tracks/1"]
    tracks, detections = kept.messages["tracks"], kept.messages["detections"]
    assert tracks
    assert report.published["tracks"] == report.frames_processed
    # The Zenoh ground station heard the same messages, from when it joined.
    assert heard
    assert heard == tracks[len(tracks) - len(heard) :]
    check = validator("tracks")
    for message in tracks:
        check.validate(message)
    # Every detection names its confirmed track; a track's boxes are among them.
    by_frame = {m["frame"]["index"]: m for m in detections}
    for message in tracks:
        boxes = by_frame[message["frame_index"]]["detections"]
        seen = {b["track_id"] for b in boxes if b["track_id"] is not None}
        assert seen == {t["track_id"] for t in message["tracks"] if t["seen"]}

    positions: Dict[int, List[Tuple[float, float]]] = {}
    classes: Dict[int, str] = {}  # the last
    votes: Dict[int, Set[str]] = {}  # every class the vote gave it
    for message in tracks:
        for t in message["tracks"]:
            classes[t["track_id"]] = t["class"]
            votes.setdefault(t["track_id"], set()).add(t["class"])
            if t["lat_deg"] is not None:
                positions.setdefault(t["track_id"], []).append((t["lat_deg"], t["lon_deg"]))
    vehicles = {i for i, c in classes.items() if c in VEHICLES}
    # How many tracks are confirmed depends on how many frames a busy machine processes
    # (3 or more when idle, 2 under CI's load): what matters is that the sinks agree on
    # every one.
    assert vehicles, classes

    # Cursor-on-Target: one uid per confirmed track on the ground, at its positions.
    uids = {e.get("uid") for e in cot.events}
    assert uids == {f"onboard-uav-3-track-{i}" for i in positions}
    for element in cot.events:
        track_id = int(str(element.get("uid")).rsplit("-", 1)[1])
        point = element.find("point")
        assert point is not None
        lat, lon = float(point.get("lat", "nan")), float(point.get("lon", "nan"))
        assert any(abs(lat - a) < 1e-6 and abs(lon - b) < 1e-6 for a, b in positions[track_id])
        assert element.get("type") == "a-u-G-E-V-C" or classes[track_id] == "person"
        assert float(point.get("ce", "0")) > 0

    # MAVLink through the router: the onboard component's own messages.
    assert gcs.of("HEARTBEAT", component=191), "the ground station never heard the service"
    texts = [m.text for m in gcs.of("STATUSTEXT", component=191)]
    assert texts, "no announcement reached the ground station"
    for text in texts:
        name, _, where = text.partition(" at ")
        track_id = int(name.rsplit("#", 1)[1])
        assert track_id in vehicles
        assert name.rsplit(" ", 2)[1] in votes[track_id], (text, votes[track_id])
        if not where:
            continue  # a track seen as a box only (before the clock was synchronised)
        lat, lon = (float(v) for v in where.split(", "))
        assert any(abs(lat - a) < 1e-5 and abs(lon - b) < 1e-5 for a, b in positions[track_id])
    geo = gcs.of("CAMERA_TRACKING_GEO_STATUS", component=CAMERA)
    active = [m for m in geo if m.tracking_status == 1 and m.lat != 0]
    assert active, "no target reached the ground station"
    every_position = [p for track in positions.values() for p in track]
    for m in active:
        assert any(
            abs(m.lat / 1e7 - a) < 2e-7 and abs(m.lon / 1e7 - b) < 2e-7 for a, b in every_position
        )
    image = gcs.of("CAMERA_TRACKING_IMAGE_STATUS", component=CAMERA)
    tracking = [m for m in image if m.tracking_status == 1]
    assert tracking
    assert all(0.0 <= m.point_x <= 1.0 and 0.0 <= m.point_y <= 1.0 for m in tracking)
    # An ended target is said so: IDLE, and no box (NaN, as MAVLink has it for unknown).
    assert all(m.point_x != m.point_x for m in image if m.tracking_status == 0)
    status = report.last_status
    assert status["mavlink_out"]["sent"] > 0
    assert status["cot"]["sent"] == len(cot.events)

    # The selection reached the vehicle and became its target; the bad one was refused.
    out = status["mavlink_out"]
    assert out["selections"] == 1
    assert out["selections_refused"] == 1
    assert "track_id must be" in out["last_refusal"]
    assert any(
        m["mavlink_out"]["target_id"] == selected[0] == m["mavlink_out"]["selected"]
        for m in kept.messages["status"]
    ), (
        selected,
        [
            (m["mavlink_out"]["target_id"], m["mavlink_out"]["selected"])
            for m in kept.messages["status"]
        ],
    )
