"""`onboard replay`: recorded flights through the same pipeline, deterministic, compared."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import json
import math
import threading
from pathlib import Path
from typing import Any, Dict, List, Mapping

import jsonschema
import pytest

from onboard.gcs import watch
from onboard.logs import read_summary
from onboard.ports import Sink
from onboard.replay import compare, flight_messages, read_log
from onboard.sim.flight import build_sim, fly
from tests.helpers import assert_one_line_error, run_onboard
from tests.test_service import SCHEMAS, loopback_config, loopback_toml
from tools.replay_identity import differences, replayed_messages

#: Frames a recorded flight has at least, however slow the machine.
FLIGHT_FRAMES = 8


class StopAfter(Sink):
    """Ends the flight once ``frames`` detections messages have been published."""

    def __init__(self, frames: int) -> None:
        self.frames = frames
        self.seen = 0
        self.stop = asyncio.Event()

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        self.seen += topic == "detections"
        if self.seen >= self.frames:
            self.stop.set()


def record_flight(folder: Path, image_format: str) -> Path:
    """A flight of at least FLIGHT_FRAMES processed frames (on any machine: counted, not
    timed), recorded."""
    config = loopback_config(rate_hz=4.0)
    config = dataclasses.replace(
        config,
        recorder=dataclasses.replace(
            config.recorder,
            enabled=True,
            directory=str(folder),
            image_format=image_format,
            flush_s=0.2,
        ),
    )

    async def flight() -> None:
        stopper = StopAfter(FLIGHT_FRAMES)  # its Event binds to this loop (Python 3.8)
        # Into the gimbal sweep; 120 s bounds a machine too slow to get there at all.
        run = build_sim(config, seed=0, start_at_s=104.0, extra_sinks=[stopper], zenoh=False)
        run.service.warm_up()
        await fly(run, 120.0, stopper.stop)

    asyncio.run(flight())
    (path,) = folder.glob("*.mcap")
    return path


@pytest.fixture(scope="module")
def png_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_flight(tmp_path_factory.mktemp("png"), "png")


@pytest.fixture(scope="module")
def jpeg_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_flight(tmp_path_factory.mktemp("jpeg"), "jpeg")


def ground_distance_m(a: Dict[str, Any], b: Dict[str, Any]) -> float:
    """Metres between two records' lat_deg/lon_deg (a local tangent plane)."""
    north = (a["lat_deg"] - b["lat_deg"]) * 111_320.0
    east = (a["lon_deg"] - b["lon_deg"]) * 111_320.0 * math.cos(math.radians(b["lat_deg"]))
    return math.hypot(north, east)


def replay_messages(log: Path, *args: str) -> List[Dict[str, Any]]:
    done = run_onboard("replay", str(log), "--json", *args)
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


def test_a_lossless_log_replays_to_the_flights_own_detections(png_flight: Path) -> None:
    flight = flight_messages(read_log(str(png_flight)))
    replayed = replay_messages(png_flight)
    assert len(replayed) == len(flight) >= FLIGHT_FRAMES
    out = io.StringIO()
    assert compare(replayed, flight, out) == 1.0
    check = jsonschema.Draft202012Validator(
        json.loads((SCHEMAS / "detections.schema.json").read_text())
    )
    for new, old in zip(replayed, flight):
        check.validate(new)
        assert new["frame"]["t_exposure_local_ns"] == old["frame"]["t_exposure_local_ns"]
        assert new["expert"]["name"] == old["expert"]["name"]
        # The ground plane of an oblique frame again, from the camera attitude the flight
        # recorded with its plan inputs.
        assert new["expert"]["view"] == old["expert"]["view"]
        # (Equal to the last bit but one: a busy machine once gave 0.7103444866944577 for
        # 0.7103444866944576, the same attitude.)
        assert new["expert"]["camera_q_wxyz"] == pytest.approx(
            old["expert"]["camera_q_wxyz"], abs=1e-12
        )
        assert new["expert"]["ground"] == old["expert"]["ground"]
        # The state at exposure is rebuilt from the logged MAVLink (clock sync included).
        assert new["vehicle"]["t_boot_ns"] == pytest.approx(old["vehicle"]["t_boot_ns"], abs=2e6)
        assert new["vehicle"]["altitude_agl_m"] == pytest.approx(
            old["vehicle"]["altitude_agl_m"], abs=0.05
        )
        for a, b in zip(new["detections"], old["detections"]):
            if a["lat_deg"] is not None and b["lat_deg"] is not None:
                # The flight's state at an exposure is interpolated from what had arrived
                # by the time the frame was processed, which a busy machine changes (0.22 m
                # once): the replay places each box within the flight's own stated 1-sigma.
                assert ground_distance_m(a, b) <= max(0.25, b["sigma_m"])


def test_replays_are_deterministic_and_write_a_log_that_replays(
    jpeg_flight: Path, tmp_path: Path
) -> None:
    first = replay_messages(jpeg_flight, "--out", str(tmp_path / "replay.mcap"))
    second = replay_messages(jpeg_flight)
    assert [m["detections"] for m in first] == [m["detections"] for m in second]
    summary = read_summary(str(tmp_path / "replay.mcap"))
    assert summary.truncated is None
    assert summary.channels["/onboard/detections"].messages == len(first)
    assert summary.channels["/mavlink/in"].messages == len(read_log(str(jpeg_flight)).mavlink)
    # The new log's frames are the flight's own JPEG bytes, not encoded again.
    again = [f.encoded for f in read_log(str(tmp_path / "replay.mcap")).images()]
    assert again == [f.encoded for f in read_log(str(jpeg_flight)).images()]
    done = run_onboard("replay", str(tmp_path / "replay.mcap"), "--compare", str(jpeg_flight))
    assert done.returncode == 0, done.stderr
    assert "agreement" in done.stdout


def test_a_replays_status_and_telemetry_are_on_the_logs_clock_with_its_state(
    jpeg_flight: Path, tmp_path: Path
) -> None:
    """`replay --out`: the new log's status and telemetry are stamped on the flight's own
    timeline, as far as it had been played (not the replay's clock: a 40 s flight read
    "over 98.5 s"), and carry the vehicle's state there, its altitude included."""
    from mcap.reader import make_reader

    out = tmp_path / "replay.mcap"
    replay_messages(jpeg_flight, "--out", str(out))
    flight = read_log(str(jpeg_flight))
    times = [t for t, _ in flight.mavlink] + [f.capture_ns for f in flight.frames]
    start, end = min(times), max(max(times), max(f.done_ns for f in flight.frames))
    found: Dict[str, List[Dict[str, Any]]] = {"/onboard/telemetry": [], "/onboard/status": []}
    with open(out, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(topics=list(found)):
            record = json.loads(message.data)
            assert start <= record["t_local_ns"] <= end, channel.topic
            assert message.publish_time == record["t_local_ns"]
            found[channel.topic].append(record)
    assert found["/onboard/status"]
    assert found["/onboard/telemetry"]
    with_altitude = [m for m in found["/onboard/telemetry"] if m["vehicle"]["altitude_agl_m"]]
    assert len(with_altitude) >= len(found["/onboard/telemetry"]) // 2
    # The new log spans the flight's (its frames are stamped at their exposures, which a
    # loaded machine's first frame has seconds before its capture), not the replay's time.
    summary, flown = read_summary(str(out)), read_summary(str(jpeg_flight))
    assert summary.duration_s <= flown.duration_s + 1.0


def test_two_replays_agree_on_every_message_but_the_clocks(
    jpeg_flight: Path, tmp_path: Path
) -> None:
    # What tools/replay_identity holds a change to, across two revisions: here, one code.
    for name in ("a.mcap", "b.mcap"):
        replay_messages(jpeg_flight, "--out", str(tmp_path / name))
    first = replayed_messages(tmp_path / "a.mcap")
    second = replayed_messages(tmp_path / "b.mcap")
    assert differences(first, second) == []
    for channel in ("/onboard/detections", "/onboard/tracks", "/onboard/frame_state"):
        assert len(first[channel]) >= FLIGHT_FRAMES, channel
    shorter = {**second, "/onboard/tracks": second["/onboard/tracks"][:-1]}
    assert differences(first, shorter) == [
        f"/onboard/tracks: {len(first['/onboard/tracks'])} messages against "
        f"{len(shorter['/onboard/tracks'])}"
    ]


def test_a_replay_never_overwrites_a_log_and_says_where_it_cannot_write(
    jpeg_flight: Path, tmp_path: Path
) -> None:
    before = jpeg_flight.read_bytes()
    done = run_onboard("replay", str(jpeg_flight), "--out", str(jpeg_flight))
    assert_one_line_error(done, f"--out {jpeg_flight} exists; give a new file")
    assert jpeg_flight.read_bytes() == before  # the flight's own log, untouched
    assert_one_line_error(
        run_onboard("replay", str(jpeg_flight), "--out", "/proc/nope.mcap"), "cannot be created"
    )
    missing = tmp_path / "no" / "such" / "replay.mcap"
    assert_one_line_error(
        run_onboard("replay", str(jpeg_flight), "--out", str(missing)), "no folder"
    )


def test_the_index_holds_no_image_and_the_frames_stream_from_the_file(jpeg_flight: Path) -> None:
    log = read_log(str(jpeg_flight))
    # The index: times and plan inputs only (a long flight's images stay on disk).
    assert log.frames
    assert all(f.encoded == b"" for f in log.frames)
    streamed = list(log.images())
    assert [f.exposure_ns for f in streamed] == [f.exposure_ns for f in log.frames]
    assert [f.index for f in streamed] == [f.index for f in log.frames]
    assert all(f.image() is not None for f in streamed)
    # The flight's messages are read again from the file, one per frame.
    assert [m["frame"]["index"] for m in flight_messages(log)] == [f.index for f in log.frames]


def test_a_truncated_log_replays_what_can_be_read(jpeg_flight: Path, tmp_path: Path) -> None:
    data = jpeg_flight.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    done = run_onboard("replay", str(cut))
    assert done.returncode == 0, done.stderr
    assert done.stderr.startswith(f"onboard replay: warning: {cut} is cut short")
    assert "Traceback" not in done.stderr
    replayed = int(done.stdout.split("replayed ")[1].split()[0])
    assert 0 < replayed < len(read_log(str(jpeg_flight)).frames)


def test_foreign_and_empty_logs_are_one_line(tmp_path: Path) -> None:
    foreign = tmp_path / "notes.mcap"
    foreign.write_text("these are not the logs you are looking for\n" * 10)
    assert_one_line_error(run_onboard("replay", str(foreign)), str(foreign), "not an MCAP file")
    from mcap.writer import Writer

    other = tmp_path / "other.mcap"
    with open(other, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        channel = writer.register_channel("/lidar", "json", 0)
        writer.add_message(channel, log_time=1, data=b"{}", publish_time=1)
        writer.finish()
    assert_one_line_error(run_onboard("replay", str(other)), str(other), "no onboard flight")


def test_a_replay_publishes_on_zenoh(jpeg_flight: Path, tmp_path: Path) -> None:
    config = loopback_config()
    endpoint = config.zenoh.listen[0]
    out = io.StringIO()
    station = threading.Thread(
        target=watch, args=([endpoint], "uav-3", True, 3, out, 60.0), daemon=True
    )
    station.start()
    done = run_onboard(
        "replay",
        str(jpeg_flight),
        "--publish",
        # A quarter of real time: 8 s for the 8 frames, so that the ground station, whose
        # session retries its connection with a back-off of up to 4 s, is there for the
        # last 3 on a busy machine too (at real time it missed them once under load).
        "--speed",
        "0.25",
        "--config",
        str(loopback_toml(tmp_path, config)),
    )
    assert done.returncode == 0, done.stderr
    station.join(timeout=30)
    heard = [json.loads(line) for line in out.getvalue().splitlines()]
    assert len([m for m in heard if m.get("schema") == "onboard.detections/1"]) == 3


def logged(path: Path, topic: str) -> List[Dict[str, Any]]:
    """Every JSON message of one channel of a log, in log order (mcap's own reader)."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return [
            json.loads(message.data)
            for _, channel, message in make_reader(stream).iter_messages(topics=[topic])
            if channel.topic == topic
        ]


def identities(messages: List[Dict[str, Any]]) -> List[List[Any]]:
    return [
        [(t["track_id"], t["class"], t["seen"], t["frames_seen"]) for t in m["tracks"]]
        for m in messages
    ]


def test_a_replay_reproduces_the_flights_tracks(png_flight: Path, tmp_path: Path) -> None:
    flight = logged(png_flight, "/onboard/tracks")
    assert len(flight) >= FLIGHT_FRAMES
    assert any(m["tracks"] for m in flight), "the flight confirmed no track"
    layers = logged(png_flight, "/tracks/geojson")
    assert len(layers) == len(flight)
    first = json.loads(layers[-1]["geojson"])
    assert first["type"] == "FeatureCollection"
    replays = []
    for name in ("a.mcap", "b.mcap"):
        replay_messages(png_flight, "--out", str(tmp_path / name))
        replays.append(logged(tmp_path / name, "/onboard/tracks"))
    # The tracker is deterministic: two replays agree exactly.
    assert replays[0] == replays[1]
    # And a replay makes the flight's tracks: the same identities, classes and counts, at
    # the same places up to the state's interpolation (as the detections are).
    replayed = replays[0]
    assert identities(replayed) == identities(flight)
    for new, old in zip(replayed, flight):
        for a, b in zip(new["tracks"], old["tracks"]):
            if a["lat_deg"] is not None and b["lat_deg"] is not None:
                assert ground_distance_m(a, b) <= max(0.25, b["sigma_m"])  # as the detections


def test_a_logged_quaternion_is_taken_only_when_it_is_one() -> None:
    from onboard.replay import logged_quaternion

    assert logged_quaternion([1.0, 0.0, 0.0, 0.0]) == (1.0, 0.0, 0.0, 0.0)
    w, x, y, z = logged_quaternion([0.7072, 0.0, -0.7072, 0.0]) or (0, 0, 0, 0)
    assert w * w + x * x + y * y + z * z == pytest.approx(1.0)
    for bad in (
        None,
        [],
        [1, 0, 0],
        [float("nan"), 0, 0, 1],
        [2.0, 0, 0, 0],
        "1,0,0,0",
        [True, 0, 0, 0],
    ):
        assert logged_quaternion(bad) is None
