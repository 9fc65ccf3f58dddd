"""`onboard log import`: flights recorded the usual way, brought in and replayed.

The logs are made here from the simulated flight: a tlog of the simulated autopilot's
real MAVLink packets as they arrived over loopback UDP (the format MAVProxy and the ground
stations write: each packet after its 8-byte receive time), a DataFlash log and a ULog of
its states in those formats' own records, and an MP4 of the frames its camera rendered.
The readers are the real ones (pymavlink's, DFReader, pyulog).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

import cv2
import numpy as np
import pytest

from onboard.config import default_config
from onboard.logs import kind_of, read_summary
from onboard.replay import read_log
from onboard.sim.autopilot import SimOptions, run_in_thread
from onboard.sim.camera import SyntheticCamera
from onboard.sim.scene import Scene
from tests.adapters.harness import free_udp_port
from tests.helpers import assert_one_line_error, assert_second_reader_passes, run_onboard
from tests.test_service import validator

START_AT_S = 85.0  # the end of the survey leg: nadir, cars below
ATTITUDE_ID = 30
GIMBAL_STATUS_ID = 285  # GIMBAL_DEVICE_ATTITUDE_STATUS


def message_id(packet: bytes) -> int:
    """A MAVLink packet's message id (v2: 24 bits after its header, v1: one byte)."""
    if packet[:1] == b"\xfd" and len(packet) >= 10:
        return int.from_bytes(packet[7:10], "little")
    return packet[5] if packet[:1] == b"\xfe" and len(packet) >= 6 else -1


class Flight:
    """A few seconds of the simulated flight: its autopilot's packets (UNIX receive time,
    bytes) and, per camera frame, (UNIX exposure time, true state, image)."""

    def __init__(self, frame_count: int = 14, frame_hz: float = 4.0) -> None:
        port = free_udp_port()
        receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        receiver.bind(("127.0.0.1", port))
        receiver.settimeout(0.05)
        autopilot, thread = run_in_thread(
            SimOptions(connection=f"udpout:127.0.0.1:{port}", start_at_s=START_AT_S)
        )
        config = default_config()
        camera = SyntheticCamera(config.camera, Scene(autopilot.flight.terrain, 0), seed=0)
        self.packets: List[Tuple[float, bytes]] = []
        self.frames: List[Tuple[float, Any, np.ndarray]] = []
        exposures: List[Tuple[float, Any]] = []
        # The camera starts half a second after the autopilot's attitude and gimbal first
        # came (however long a busy machine takes to start its thread), as on a vehicle
        # whose camera is switched on in flight.
        waiting = {ATTITUDE_ID, GIMBAL_STATUS_ID}
        next_frame = float("inf")
        deadline = time.time() + 30.0
        try:
            # And the packets of half a second more after the last frame.
            end = float("inf")
            while time.time() < min(end, deadline):
                try:
                    data = receiver.recv(65536)
                    self.packets.append((time.time(), data))
                    if waiting:
                        waiting.discard(message_id(data))
                        if not waiting:
                            next_frame = time.time() + 0.5
                except socket.timeout:
                    pass
                if time.time() >= next_frame:
                    exposures.append((time.time(), autopilot.truth(time.monotonic_ns())))
                    next_frame += 1.0 / frame_hz
                    if len(exposures) == frame_count:
                        next_frame, end = float("inf"), time.time() + 0.5
        finally:
            autopilot.stop()
            thread.join(5.0)
            receiver.close()
        # Rendered afterwards: a render takes a good part of a second on a slow machine, and
        # packets waiting in the socket meanwhile would be stamped late (a tlog unlike any
        # ground station's, its gimbal messages older than the frame after them).
        assert len(exposures) == frame_count, f"the autopilot's state is incomplete: {waiting}"
        self.frames = [(t_s, state, camera.render_state(state).image) for t_s, state in exposures]
        self.frame_hz = frame_hz

    def write_tlog(self, path: Path) -> Path:
        with open(path, "wb") as stream:
            for t_s, data in self.packets:
                stream.write(struct.pack(">Q", int(t_s * 1e6)) + data)
        return path

    def write_video(self, path: Path) -> Path:
        height, width = self.frames[0][2].shape[:2]
        writer = cv2.VideoWriter(
            str(path), cv2.VideoWriter.fourcc(*"mp4v"), self.frame_hz, (width, height)
        )
        assert writer.isOpened()
        for _, _, image in self.frames:
            writer.write(image)
        writer.release()
        return path

    @property
    def video_start_utc(self) -> str:
        moment = datetime.datetime.fromtimestamp(self.frames[0][0], datetime.timezone.utc)
        return moment.isoformat().replace("+00:00", "Z")


@pytest.fixture(scope="module")
def flight() -> Flight:
    return Flight()


def _replayed(log: Path) -> List[Dict[str, Any]]:
    done = run_onboard("replay", str(log), "--json", "--speed", "max")
    assert done.returncode == 0, done.stderr
    return [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]


def test_a_tlog_and_its_video_import_and_replay(flight: Flight, tmp_path: Path) -> None:
    tlog = flight.write_tlog(tmp_path / "flight.tlog")
    video = flight.write_video(tmp_path / "flight.mp4")
    assert kind_of(str(tlog)) == "tlog"
    out = tmp_path / "flight.mcap"
    done = run_onboard(
        "log", "import", str(tlog), str(out), "--video", str(video),
        "--video-start", flight.video_start_utc, "--json",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    written = json.loads(done.stdout)
    assert written["kind"] == "tlog"
    assert written["frames"] == len(flight.frames)
    assert written["mavlink"] > 100
    # The autopilot's packets, as they came (the ground station's, none here).
    summary = read_summary(str(out))
    assert summary.channels["/mavlink/in"].messages == written["mavlink"]
    assert summary.channels["/camera/image"].messages == len(flight.frames)
    assert summary.channels["/onboard/telemetry"].messages >= 30  # 10 Hz over ~4 s
    assert_second_reader_passes(out)
    # Replayed like a log of ours: every frame, at nadir through the BEV expert, with the
    # altitude the autopilot reported at its exposure (above the ground, or only above
    # home where the log holds no terrain or rangefinder: nobody asked for their streams).
    messages = _replayed(out)
    assert len(messages) == len(flight.frames)
    truths = [state for _, state, _ in flight.frames]
    for message in messages:
        assert message["expert"]["name"] == "bev", message["expert"]
    _assert_altitudes_of([m["vehicle"] for m in messages], truths)
    assert sum(len(m["detections"]) for m in messages) > 0


def test_a_tlog_alone_replays_its_telemetry_status_and_ground_track_at_any_speed(
    flight: Flight, tmp_path: Path
) -> None:
    """A log without frames (a tlog imported without video) replays: its telemetry every
    0.1 s and its status every second of the log's own time, each with the state there
    (the autopilot's altitude), the vehicle's ground track, and the same messages at the
    speed 2 as at "max" (the log's time, not the machine's)."""
    imported = tmp_path / "flight.mcap"
    tlog = flight.write_tlog(tmp_path / "flight.tlog")
    done = run_onboard("log", "import", str(tlog), str(imported))
    assert done.returncode == 0, done.stderr
    replays = {}
    for speed in ("max", "2"):
        out = tmp_path / f"replay-{speed}.mcap"
        done = run_onboard("replay", str(imported), "--out", str(out), "--speed", speed)
        assert done.returncode == 0, done.stderr
        assert "0 frames (telemetry and status only)" in done.stdout
        replays[speed] = out
        assert_second_reader_passes(out)
    telemetry = _channel(replays["max"], "/onboard/telemetry")
    stamps = [m["t_local_ns"] for m in telemetry]
    packets = [t_ns for t_ns, _ in read_log(str(imported)).mavlink]
    # One every 0.1 s of the log's time from its first packet to its last.
    assert stamps[0] == packets[0]
    assert all(b - a == 100_000_000 for a, b in zip(stamps, stamps[1:]))
    assert stamps[-1] <= packets[-1] < stamps[-1] + 100_000_000
    with_altitude = [m["vehicle"] for m in telemetry if m["vehicle"]["altitude_agl_m"]]
    assert len(with_altitude) >= len(telemetry) - 10  # but for the first moments
    # The autopilot's altitude (above the terrain, or home where its report is not fresh),
    # within what a loaded machine allows: its autopilot thread, starved, once sent an
    # untimed TERRAIN_REPORT late, with the timed packets of an earlier instant (3 m off).
    for vehicle in with_altitude[::10]:
        truth = _truth_of_time(flight, vehicle["t_local_ns"] / 1e9)
        assert vehicle["altitude_agl_m"] == pytest.approx(truth.altitude_agl_m, abs=10.0)
    span_s = (packets[-1] - packets[0]) / 1e9
    status = _channel(replays["max"], "/onboard/status")
    assert len(status) >= int(span_s)
    assert all(s["frames"]["processed"] == 0 and s["camera"]["source"] == "replay" for s in status)
    # With each periodic status (not the last, the end's), a tracks message of no frame:
    # nothing is tracked.
    tracks = _channel(replays["max"], "/onboard/tracks")
    assert [m["t_exposure_local_ns"] for m in tracks] == [s["t_local_ns"] for s in status[:-1]]
    check = validator("tracks")
    for message in tracks:
        check.validate(message)
        assert (message["frame_index"], message["expert"], message["tracks"]) == (None, None, [])
    track = _channel(replays["max"], "/vehicle/track")
    assert len(track) == len([m for m in telemetry if m["vehicle"]["lat_deg"] is not None])
    assert len(track) >= len(telemetry) - 10
    assert _channel(replays["2"], "/onboard/telemetry") == telemetry
    assert _channel(replays["2"], "/vehicle/track") == track
    assert _channel(replays["2"], "/onboard/tracks") == tracks


def _truth_of_time(flight: Flight, t_s: float) -> Any:
    """The true state of the frame nearest a UNIX time of the flight (frames at 4 Hz: the
    state within an eighth of a second)."""
    return min(flight.frames, key=lambda f: abs(f[0] - t_s))[1]


def _assert_altitudes_of(vehicles: Sequence[Dict[str, Any]], truths: Sequence[Any]) -> None:
    """The altitude each replayed frame had is the autopilot's at its exposure (above the
    ground, or only above home where the log holds no terrain or rangefinder); or none,
    named stale, where the log's newest height was older than the extrapolation bound (a
    loaded machine's recording starved the autopilot for 350 ms once, Python 3.8, whole
    check under load): never a value the log does not hold. Most frames have one."""
    bound_ms = default_config().telemetry.max_extrapolation_ms
    known = 0
    for vehicle, truth in zip(vehicles, truths):
        if vehicle["altitude_agl_m"] is None:
            assert "altitude_agl" in vehicle["stale"], vehicle
            assert all(c["age_ms"] > bound_ms for c in vehicle["altitude_candidates"]), vehicle
            continue
        source = vehicle["altitude_source"]
        expected = truth.altitude_rel_m if source == "relative" else truth.altitude_agl_m
        assert vehicle["altitude_agl_m"] == pytest.approx(expected, abs=2.0), vehicle
        known += 1
    assert known >= len(vehicles) / 2, f"{known} of {len(vehicles)} frames had an altitude"


def test_the_video_start_from_an_offset_and_bad_starts_are_one_line(
    flight: Flight, tmp_path: Path
) -> None:
    tlog = flight.write_tlog(tmp_path / "flight.tlog")
    video = flight.write_video(tmp_path / "flight.mp4")
    out = tmp_path / "a.mcap"
    first_s = flight.packets[0][0]
    offset = flight.frames[0][0] - first_s
    done = run_onboard(
        "log", "import", str(tlog), str(out), "--video", str(video),
        "--video-start", f"+{offset:.3f}",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "frames" in done.stdout
    assert "onboard replay" in done.stdout
    assert_one_line_error(
        run_onboard("log", "import", str(tlog), str(tmp_path / "b.mcap"), "--video", str(video),
                    "--video-start", "yesterday"),
        "--video-start", "yesterday",
    )  # fmt: skip
    # No camera record in this tlog, and OpenCV's MP4 states no creation time.
    assert_one_line_error(
        run_onboard("log", "import", str(tlog), str(tmp_path / "c.mcap"), "--video", str(video)),
        "--video-start",
    )
    assert_one_line_error(run_onboard("log", "import", str(tlog), str(out)), "new file")


def test_foreign_and_damaged_flight_logs_are_one_line(flight: Flight, tmp_path: Path) -> None:
    tlog = flight.write_tlog(tmp_path / "flight.tlog")
    notes = tmp_path / "notes.ulg"
    notes.write_text("not a log\n" * 100)
    assert_one_line_error(
        run_onboard("log", "import", str(notes), str(tmp_path / "x.mcap")), "not a flight log"
    )
    damaged = tmp_path / "damaged.ulg"
    damaged.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + b"\xff" * 500)
    assert_one_line_error(
        run_onboard("log", "import", str(damaged), str(tmp_path / "y.mcap")), str(damaged)
    )
    # Where an MCAP log is wanted, a flight log of another kind says what to run.
    for command in (["log", "info", str(tlog)], ["replay", str(tlog)]):
        line = assert_one_line_error(run_onboard(*command), "MAVLink telemetry log")
        assert "onboard log import" in line
    line = assert_one_line_error(run_onboard("telemetry", "--mavlink", str(tlog)), "log import")
    assert "MAVLink telemetry log" in line


# -- DataFlash and ULog, written in their own formats from the flight's states -----------


def _dataflash_record(kind: int, fmt: str, values: Tuple[Any, ...]) -> bytes:
    codes = {"Q": "Q", "f": "f", "L": "i", "e": "i", "B": "B", "H": "H", "I": "I", "h": "h"}
    scaled = []
    for code, value in zip(fmt, values):
        if code == "L":
            value = round(value * 1e7)  # degrees × 1e7
        elif code == "e":
            value = round(value * 100)  # centi-units
        scaled.append(value)
    body = struct.pack("<" + "".join(codes[c] for c in fmt), *scaled)
    return bytes([0xA3, 0x95, kind]) + body


def _dataflash_format(kind: int, name: str, fmt: str, labels: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join({"L": "i", "e": "i"}.get(c, c) for c in fmt))
    return bytes([0xA3, 0x95, 0x80]) + struct.pack(
        "<BB4s16s64s", kind, length, name.encode(), fmt.encode(), labels.encode()
    )


def write_dataflash(path: Path, flight: Flight) -> None:
    formats = {
        "ATT": (129, "Qfff", "TimeUS,Roll,Pitch,Yaw"),
        "POS": (130, "QLLff", "TimeUS,Lat,Lng,Alt,RelHomeAlt"),
        "RFND": (131, "QBfBB", "TimeUS,Instance,Dist,Stat,Orient"),
    }
    with open(path, "wb") as stream:
        # FMT describes itself first: n, N, Z are DataFlash's char[4], char[16], char[64].
        stream.write(bytes([0xA3, 0x95, 0x80]) + struct.pack(
            "<BB4s16s64s", 128, 89, b"FMT", b"BBnNZ", b"Type,Length,Name,Format,Columns"
        ))  # fmt: skip
        for name, (kind, fmt, labels) in formats.items():
            stream.write(_dataflash_format(kind, name, fmt, labels))
        for t_s, state, _ in flight.frames:
            time_us = int((t_s - flight.frames[0][0] + 100.0) * 1e6)
            attitude = (time_us, state.roll_deg, state.pitch_deg, state.yaw_deg)
            stream.write(_dataflash_record(129, "Qfff", attitude))
            stream.write(
                _dataflash_record(
                    130,
                    "QLLff",
                    (time_us, state.lat_deg, state.lon_deg, state.altitude_amsl_m,
                     state.altitude_rel_m),
                )
            )  # fmt: skip
            # What a rangefinder fixed to the tilted body reads: the slant range.
            tilt = math.cos(math.radians(state.roll_deg)) * math.cos(math.radians(state.pitch_deg))
            slant = state.altitude_agl_m / tilt
            stream.write(_dataflash_record(131, "QBfBB", (time_us, 0, slant, 4, 25)))


def test_a_dataflash_log_imports_with_its_states(flight: Flight, tmp_path: Path) -> None:
    log = tmp_path / "00000042.BIN"
    write_dataflash(log, flight)
    # The log's records start with the first frame: the video starts with the log.
    video = flight.write_video(tmp_path / "flight.mp4")
    out, written = _imported(log, "dataflash", "--video", str(video), "--video-start", "+0")
    assert written["mavlink"] >= 3 * len(flight.frames)
    assert written["frames"] == len(flight.frames)
    _assert_replays(out, flight)
    last = _channel(out, "/onboard/telemetry")[-1]["vehicle"]
    truth = _truth_at(flight, last)
    # RFND and POS as the telemetry's rangefinder and home-relative altitude (the
    # rangefinder's reading is there; above rangefinder_max_m it is not the one chosen).
    candidates = {c["source"]: c["altitude_m"] for c in last["altitude_candidates"]}
    assert candidates["rangefinder"] == pytest.approx(truth.altitude_agl_m, abs=0.5)
    assert candidates["relative"] == pytest.approx(truth.altitude_rel_m, abs=0.5)
    assert last["lat_deg"] == pytest.approx(truth.lat_deg, abs=5e-5)  # carried to its time
    assert last["roll_deg"] == pytest.approx(truth.roll_deg, abs=1.0)


def test_a_dataflash_log_imports_from_a_users_shell(flight: Flight, tmp_path: Path) -> None:
    # pymavlink reads MAVLINK20 once, when first imported; this suite's own process sets it
    # (and every subprocess inherits it), a user's shell does not. DFReader imported
    # before onboard set it left every .bin a one-line "damaged" error.
    log = tmp_path / "00000043.BIN"
    write_dataflash(log, flight)
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK20", "MAVLINK_DIALECT")}
    done = subprocess.run(
        [sys.executable, "-m", "onboard", "log", "import", str(log), str(tmp_path / "o.mcap")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert "dataflash" in done.stdout


def _imported(log: Path, kind: str, *video: str) -> Tuple[Path, Dict[str, Any]]:
    """``onboard log import LOG [VIDEO ARGS]`` (told as ``kind`` by its bytes) beside it;
    the new log passes the second reader."""
    assert kind_of(str(log)) == kind
    out = log.with_suffix(".mcap")
    done = run_onboard("log", "import", str(log), str(out), "--json", *video)
    assert done.returncode == 0, done.stderr
    written: Dict[str, Any] = json.loads(done.stdout)
    assert written["kind"] == kind
    assert_second_reader_passes(out)
    return out, written


def _assert_replays(out: Path, flight: Flight) -> None:
    """Every frame replays, each with the altitude the log gave the telemetry (these logs
    hold no gimbal: the camera's attitude unknown, the baseline expert takes them)."""
    messages = _replayed(out)
    assert len(messages) == len(flight.frames)
    assert all(m["vehicle"]["altitude_agl_m"] is not None for m in messages)
    assert all(m["vehicle"]["lat_deg"] is not None for m in messages)


def _truth_at(flight: Flight, vehicle: Dict[str, Any]) -> Any:
    """The true state of the frame whose records a telemetry message's state holds (the
    logs below put frame k's records at 100 s + its time after the first frame)."""
    record_s = (vehicle["t_local_ns"] - vehicle["attitude_age_ms"] * 1e6) / 1e9
    first = flight.frames[0][0]
    return min(flight.frames, key=lambda f: abs(f[0] - first + 100.0 - record_s))[1]


def _channel(path: Path, topic: str) -> List[Dict[str, Any]]:
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return [json.loads(m.data) for _, _, m in make_reader(stream).iter_messages(topics=[topic])]


def write_ulog(path: Path, flight: Flight, local_after_us: int = 0) -> None:
    """A ULog (PX4's format, as its logger writes it): header, flag bits, formats,
    subscriptions and data; vehicle_local_position ``local_after_us`` after the global
    position (a real logger writes them microseconds apart), vehicle_land_detected on
    change, as PX4 logs it: landed for the first frame, then in the air."""

    def message(kind: bytes, body: bytes) -> bytes:
        return struct.pack("<HB", len(body), kind[0]) + body

    topics = {
        "vehicle_attitude": ("uint64_t timestamp;float[4] q;", 1),
        "vehicle_global_position": ("uint64_t timestamp;double lat;double lon;float alt;", 2),
        "vehicle_local_position": (
            "uint64_t timestamp;float z;float dist_bottom;bool dist_bottom_valid;",
            3,
        ),
        "vehicle_land_detected": ("uint64_t timestamp;bool landed;", 4),
    }
    with open(path, "wb") as stream:
        stream.write(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))
        stream.write(message(b"B", bytes(40)))  # flag bits: no incompatible flags
        for name, (fields, _) in topics.items():
            stream.write(message(b"F", f"{name}:{fields}".encode()))
        for name, (_, msg_id) in topics.items():
            stream.write(message(b"A", struct.pack("<BH", 0, msg_id) + name.encode()))
        for t_s, state, _ in flight.frames:
            t_us = int((t_s - flight.frames[0][0] + 100.0) * 1e6)
            rows = {
                1: struct.pack("<Q4f", t_us, *state.attitude),
                2: struct.pack("<Qddf", t_us, state.lat_deg, state.lon_deg, state.altitude_amsl_m),
                3: struct.pack(
                    "<Qff?", t_us + local_after_us, -state.altitude_rel_m, state.altitude_agl_m,
                    True,
                ),
            }  # fmt: skip
            if t_s == flight.frames[0][0]:
                rows[4] = struct.pack("<Q?", t_us, True)
            elif t_s == flight.frames[1][0]:
                rows[4] = struct.pack("<Q?", t_us, False)
            for msg_id, row in rows.items():
                stream.write(message(b"D", struct.pack("<H", msg_id) + row))


def test_a_ulog_imports_with_its_states(flight: Flight, tmp_path: Path) -> None:
    pytest.importorskip("pyulog")
    log = tmp_path / "log_7_2026-12-20.ulg"
    write_ulog(log, flight)
    video = flight.write_video(tmp_path / "flight.mp4")
    out, written = _imported(log, "ulog", "--video", str(video), "--video-start", "+0")
    assert written["frames"] == len(flight.frames)
    _assert_replays(out, flight)
    last = _channel(out, "/onboard/telemetry")[-1]["vehicle"]
    truth = _truth_at(flight, last)
    assert last["altitude_agl_m"] == pytest.approx(truth.altitude_agl_m, abs=0.5)
    assert last["lat_deg"] == pytest.approx(truth.lat_deg, abs=5e-5)  # carried to its time
    for command in (["log", "info", str(log)], ["replay", str(log)]):
        assert "onboard log import" in assert_one_line_error(run_onboard(*command), "PX4 ULog")


def test_ulog_topics_logged_microseconds_apart_are_associated(
    flight: Flight, tmp_path: Path
) -> None:
    """A real PX4 logger writes vehicle_global_position and vehicle_local_position 4-19 us
    apart: the relative altitude comes from the nearest local position within 50 ms, not
    from an exact match that never happens (then NaN, which the packer made 0 m)."""
    pytest.importorskip("pyulog")
    log = tmp_path / "log_8_2026-12-24.ulg"
    write_ulog(log, flight, local_after_us=7)
    out, written = _imported(log, "ulog")
    assert written["left_out"] == {}
    messages = _channel(out, "/onboard/telemetry")
    flying = [m["vehicle"] for m in messages if m["vehicle"]["altitude_source"] != "landed"]
    assert flying
    for vehicle in flying:
        candidates = {c["source"]: c["altitude_m"] for c in vehicle["altitude_candidates"]}
        truth = _truth_at(flight, vehicle)
        assert candidates["relative"] == pytest.approx(truth.altitude_rel_m, abs=0.5)
    # Landed at the first frame (vehicle_land_detected, streamed as EXTENDED_SYS_STATE):
    # 0 m with the landed source, then in the air.
    assert messages[0]["vehicle"]["altitude_source"] == "landed"
    assert messages[0]["vehicle"]["altitude_agl_m"] == 0.0


def test_no_packer_makes_0_of_a_value_the_log_does_not_hold() -> None:
    """Every integer field the importer packs from a record: NaN in any one leaves the
    message out, counted, rather than sending 0 (a position at 0 deg, 0 m above home)."""
    from onboard.importer import Packer, _int, _position, _rangefinder

    nan = float("nan")
    assert _int(nan) is None
    assert _int(float("inf"), 1e7) is None
    assert _int(1.5, 100) == 150
    helpers = (
        (_position, (48.5, 9.0, 400.0, 30.0), "global_position_int"),
        (_rangefinder, (0.1, 40.0, 12.0), "distance_sensor"),
    )
    for pack, good, name in helpers:
        for k in range(len(good)):
            packer = Packer()
            fields = list(good)
            fields[k] = nan
            pack(packer, 1_000_000, *fields)
            assert packer.packets == []
            assert packer.left_out == {name: 1}
    # Float fields keep NaN: MAVLink's "unknown" for them (ALTITUDE, MOUNT_ORIENTATION).
    packer = Packer()
    packer.add(1_000_000, "altitude", 1000, nan, nan, 1.0, 1.0, nan, nan)
    assert packer.left_out == {}
    assert len(packer.packets) == 2  # a HEARTBEAT and it


def test_a_dataflash_position_without_its_relative_altitude_is_left_out_and_said(
    flight: Flight, tmp_path: Path
) -> None:
    log = tmp_path / "00000044.BIN"
    write_dataflash(log, flight)
    data = bytearray(log.read_bytes())
    # The first POS record's RelHomeAlt (its last 4 bytes) made NaN, as a log without home.
    start = data.index(bytes([0xA3, 0x95, 130]))
    end = start + 3 + struct.calcsize("<Qiiff")
    data[end - 4 : end] = struct.pack("<f", float("nan"))
    log.write_bytes(bytes(data))
    done = run_onboard("log", "import", str(log), str(tmp_path / "o.mcap"))
    assert done.returncode == 0, done.stderr
    assert "left out (an integer field the log does not hold): global_position_int 1" in (
        done.stdout
    )


def test_a_tlog_and_the_photos_the_flight_took_import_and_replay(
    flight: Flight, tmp_path: Path
) -> None:
    """Photographs named by their capture time (as the shared 2016 flight's camera named
    them), a camera clock 2.5 s behind: each frame at its exposure, with the altitude of
    that instant; a photo outside the log's time is left out and said."""
    tlog = flight.write_tlog(tmp_path / "flight.tlog")
    photos = tmp_path / "photos"
    photos.mkdir()
    for t_s, _, image in flight.frames:
        moment = datetime.datetime.fromtimestamp(t_s - 2.5, datetime.timezone.utc)
        name = "raw" + moment.strftime("%Y%m%d%H%M%S") + f"{moment.microsecond // 10000:02d}Z"
        assert cv2.imwrite(str(photos / f"{name}.png"), image)
    assert cv2.imwrite(str(photos / "raw2001010100000000Z.png"), flight.frames[0][2])
    (photos / "notes.txt").write_text("not a photo")
    out = tmp_path / "photos.mcap"
    done = run_onboard(
        "log", "import", str(tlog), str(out), "--images", str(photos),
        "--time-pattern", "%Y%m%d%H%M%S%fZ", "--camera-offset-s", "2.5", "--json",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    written = json.loads(done.stdout)
    assert written["frames"] == len(flight.frames)
    assert written["photos_outside"] == [str(photos / "raw2001010100000000Z.png")]
    assert_second_reader_passes(out)
    messages = _replayed(out)
    assert len(messages) == len(flight.frames)
    for message, (t_s, _, _) in zip(messages, flight.frames):
        # At the exposure to the hundredth the name holds (the camera's clock put right).
        exposure_s = message["frame"]["t_exposure_local_ns"] / 1e9
        assert exposure_s == pytest.approx(t_s, abs=0.011)
    _assert_altitudes_of([m["vehicle"] for m in messages], [s for _, s, _ in flight.frames])


def test_photos_without_a_time_and_bad_flags_are_one_line(flight: Flight, tmp_path: Path) -> None:
    tlog = flight.write_tlog(tmp_path / "flight.tlog")
    photos = tmp_path / "photos"
    photos.mkdir()
    assert cv2.imwrite(str(photos / "DSC_0001.jpg"), flight.frames[0][2])
    out = str(tmp_path / "o.mcap")
    cases = [
        (["--images", str(photos)], "no capture time in it"),
        (["--images", str(photos), "--time-pattern", "%Y%m%d"], "its name has no time"),
        (["--images", str(tmp_path / "none")], "not a folder"),
        (["--images", str(photos), "--video", str(tlog)], "not both"),
        (["--time-pattern", "%Y"], "--time-pattern is for --images"),
        (["--images", str(photos), "--camera-offset-s", "nan"], "--camera-offset-s"),
    ]
    for flags, fragment in cases:
        assert_one_line_error(run_onboard("log", "import", str(tlog), out, *flags), fragment)


def _srt(flight: Flight, style: str) -> str:
    """The flight's truth as a DJI drone writes it in its .SRT, one cue a frame, in the
    firmware style named (the lines as DJI writes them, from public samples)."""
    cues = []
    period_ms = round(1000 / flight.frame_hz)
    for k, (t_s, state, _) in enumerate(flight.frames):
        start, end = k * period_ms, (k + 1) * period_ms
        span = f"{_srt_time(start)} --> {_srt_time(end)}"
        moment = datetime.datetime.fromtimestamp(t_s, datetime.timezone.utc)
        heading = (state.yaw_deg + state.gimbal_yaw_deg) % 360.0
        if style == "mini3":
            body = (
                f'<font size="28">FrameCnt: {k + 1}, DiffTime: {period_ms}ms\n'
                f"{moment.strftime('%Y-%m-%d %H:%M:%S.%f')[:-3]}\n"
                "[iso: 100] [shutter: 1/3200.0] [fnum: 1.7] [ev: 0] [color_md: default] "
                f"[focal_len: 24.00] [latitude: {state.lat_deg:.6f}] "
                f"[longitude: {state.lon_deg:.6f}] [rel_alt: {state.altitude_rel_m:.3f} "
                f"abs_alt: {state.altitude_amsl_m:.3f}] [ct: 5310] "
                f"[gb_yaw: {heading:.1f} gb_pitch: {state.gimbal_pitch_deg:.1f} "
                f"gb_roll: {state.gimbal_roll_deg:.1f}] </font>"
            )
        else:  # Phantom 4, 2017: longitude first, satellites, the barometer's height
            body = (
                f"HOME({state.lon_deg:.4f},{state.lat_deg:.4f}) "
                f"{moment.strftime('%Y.%m.%d %H:%M:%S')}\n"
                f"GPS({state.lon_deg:.4f},{state.lat_deg:.4f},16) "
                f"BAROMETER:{state.altitude_rel_m:.1f}\nISO:100 Shutter:60 EV: Fnum:2.2 "
            )
        cues.append(f"{k + 1}\n{span}\n{body}\n")
    return "\n".join(cues)


def _srt_time(ms: int) -> str:
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


@pytest.mark.parametrize("style", ["mini3", "phantom4"])
def test_a_dji_srt_and_its_mp4_import_and_replay(
    flight: Flight, tmp_path: Path, style: str
) -> None:
    """A DJI drone's video and its subtitle telemetry, for drones that speak no MAVLink:
    every frame replays with the height the subtitles give (above the take-off); where
    the firmware writes the gimbal (mini3), at nadir it goes to the BEV expert; the
    Phantom 4 style has no sea-level altitude, so no position: its frames have none."""
    srt = tmp_path / "DJI_0001.SRT"
    srt.write_text(_srt(flight, style), encoding="utf-8")
    video = flight.write_video(tmp_path / "DJI_0001.MP4")
    out, written = _imported(srt, "dji-srt", "--video", str(video))
    assert written["frames"] == len(flight.frames)
    assert written["video_start"] == "the first camera record"
    messages = _replayed(out)
    assert len(messages) == len(flight.frames)
    for message, (_, truth, _) in zip(messages, flight.frames):
        vehicle = message["vehicle"]
        assert vehicle["altitude_source"] == "relative"
        assert vehicle["altitude_agl_m"] == pytest.approx(truth.altitude_rel_m, abs=0.3)
        if style == "mini3":
            assert vehicle["lat_deg"] == pytest.approx(truth.lat_deg, abs=1e-5)
            assert message["expert"]["name"] == "bev", message["expert"]
        else:
            assert vehicle["lat_deg"] is None


def test_a_subtitle_file_without_telemetry_is_one_line(tmp_path: Path) -> None:
    srt = tmp_path / "song.srt"
    srt.write_text("1\n00:00:01,000 --> 00:00:02,000\nHello, world\n", encoding="utf-8")
    done = run_onboard("log", "import", str(srt), str(tmp_path / "o.mcap"))
    assert_one_line_error(done, "no cue with a height or a position")
