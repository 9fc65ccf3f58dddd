"""The flight recorder on real flights: MCAP files read back by the mcap reader."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Dict, List

import cv2
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from onboard.adapters.recorder import FlightRecorder
from onboard.config import default_config
from onboard.logs import read_summary
from onboard.sim.flight import build_sim, fly
from tests.helpers import assert_one_line_error, assert_second_reader_passes, run_onboard
from tests.test_service import KeepSink, fly_until, loopback_config, loopback_toml, start_sim

FOXGLOVE = {
    "/camera/image": "foxglove.CompressedImage",
    "/camera/annotations": "foxglove.ImageAnnotations",
    "/vehicle/fix": "foxglove.LocationFix",
    "/vehicle/track": "foxglove.LocationFix",
    "/detections/fixes": "foxglove.LocationFixes",
    "/onboard/detections": "onboard.detections/1",
    "/onboard/status": "onboard.status/1",
    "/onboard/frame_state": "onboard.frame_state/1",
    "/onboard/tracks": "onboard.tracks/1",
    "/onboard/telemetry": "onboard.telemetry/1",
    "/tracks/geojson": "foxglove.GeoJSON",
}


def recording_config(directory: Path, **recorder: Any) -> Any:
    config = loopback_config(rate_hz=4.0)
    return dataclasses.replace(
        config,
        recorder=dataclasses.replace(
            config.recorder, enabled=True, directory=str(directory), **recorder
        ),
    )


def test_a_flight_is_recorded_whole_and_reads_back(tmp_path: Path) -> None:
    config = recording_config(tmp_path, flush_s=0.2)
    keep = KeepSink()
    run = build_sim(config, seed=0, start_at_s=85.0, extra_sinks=[keep], zenoh=False)
    run.service.warm_up()
    asyncio.run(fly(run, 5.0))
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 1
    by_topic: Dict[str, List[Any]] = {}
    with open(files[0], "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append((schema, message))
    assert set(FOXGLOVE) | {"/mavlink/in", "/mavlink/out"} == set(by_topic)
    # In log-time order; one schema record per schema; each channel's sequence counting.
    assert_second_reader_passes(files[0])
    assert len({s.name for s in summary.schemas.values()}) == len(summary.schemas)
    for topic, records in by_topic.items():
        assert [m.sequence for _, m in records] == list(range(1, len(records) + 1)), topic
    mavlink = summary.channels[
        next(i for i, c in summary.channels.items() if c.topic == "/mavlink/in")
    ]
    assert "format" in mavlink.metadata
    # Every JSON message is valid against the schema its channel names.
    for topic, name in FOXGLOVE.items():
        schema = by_topic[topic][0][0]
        assert schema is not None
        assert schema.name == name
        check = jsonschema.Draft202012Validator(json.loads(schema.data))
        for _, message in by_topic[topic]:
            check.validate(json.loads(message.data))
    # The detections on the log are the ones the sinks got, in order.
    logged = [json.loads(m.data) for _, m in by_topic["/onboard/detections"]]
    assert [m["frame"]["index"] for m in logged] == [
        m["frame"]["index"] for m in keep.messages["detections"]
    ]
    # Images decode; their boxes share their timestamp; times are the frames' exposures.
    images = [json.loads(m.data) for _, m in by_topic["/camera/image"]]
    annotations = [json.loads(m.data) for _, m in by_topic["/camera/annotations"]]
    assert [a["points"][0]["timestamp"] for a in annotations if a["points"]] == [
        i["timestamp"] for i, a in zip(images, annotations) if a["points"]
    ]
    import base64

    jpeg = np.frombuffer(base64.b64decode(images[0]["data"]), np.uint8)
    assert cv2.imdecode(jpeg, cv2.IMREAD_COLOR).shape == (720, 1280, 3)
    exposures = [m["frame"]["t_exposure_local_ns"] for m in logged]
    assert [m.publish_time for _, m in by_topic["/onboard/frame_state"]] == exposures
    # The tracks, on the frames' exposures too, and their map layer beside them.
    tracks = [json.loads(m.data) for _, m in by_topic["/onboard/tracks"]]
    assert [m["frame_index"] for m in tracks] == [m["frame"]["index"] for m in logged]
    assert [m.publish_time for _, m in by_topic["/onboard/tracks"]] == exposures
    layers = [json.loads(json.loads(m.data)["geojson"]) for _, m in by_topic["/tracks/geojson"]]
    for layer, record in zip(layers, tracks):
        placed = [t for t in record["tracks"] if t["lat_deg"] is not None]
        assert [f["properties"]["track_id"] for f in layer["features"]] == [
            t["track_id"] for t in placed
        ]
        assert [f["geometry"]["coordinates"] for f in layer["features"]] == [
            [t["lon_deg"], t["lat_deg"]] for t in placed
        ]
    # Raw MAVLink as it arrived: the autopilot's HEARTBEATs are in there (magic 0xFD).
    assert all(m.data[0] in (0xFD, 0xFE) for _, m in by_topic["/mavlink/in"][:50])
    assert json.loads(metadata["onboard"]["models"])["bev"]["sha256"]
    assert json.loads(metadata["onboard"]["config"])["camera"]["image_width_px"] == 1280


def test_a_full_queue_drops_new_records_and_counts_them(tmp_path: Path) -> None:
    config = dataclasses.replace(default_config().recorder, directory=str(tmp_path), queue=4)
    recorder = FlightRecorder(config, {"test": "1"})

    async def main() -> None:
        async with recorder:
            for index in range(2000):
                recorder.raw_mavlink(index, "in", b"\xfd" + bytes(20))

    asyncio.run(main())
    status = recorder.status()
    assert status["dropped"].get("mavlink", 0) > 0
    assert status["records"] + status["dropped"]["mavlink"] == 2000
    assert read_summary(status["file"]).messages == status["records"]


@pytest.mark.parametrize("rotate", [{"rotate_s": 0.3}, {"rotate_mb": 0.015}])
def test_files_rotate_by_duration_or_size_and_each_reads_whole(
    tmp_path: Path, rotate: Dict[str, Any]
) -> None:
    config = dataclasses.replace(
        default_config().recorder, directory=str(tmp_path), flush_s=0.1, **rotate
    )
    recorder = FlightRecorder(config, {"test": "1"})

    async def main() -> None:
        async with recorder:
            for _ in range(20):
                # 2 kB of random bytes: zstd cannot shrink them below the size limit.
                recorder.raw_mavlink(time.monotonic_ns(), "in", os.urandom(2048))
                await asyncio.sleep(0.05)

    asyncio.run(main())
    assert len(recorder.files) >= 2
    summaries = [read_summary(path) for path in recorder.files]
    assert all(s.truncated is None for s in summaries)
    assert sum(s.messages for s in summaries) == 20


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")
def test_after_sigkill_the_log_reads_up_to_its_last_chunk(tmp_path: Path) -> None:
    recorder = f'[recorder]\ndirectory = "{tmp_path / "runs"}"\nflush_s = 0.5\n'
    toml = loopback_toml(tmp_path, loopback_config(), recorder)
    # A dozen frames done: a second at most is lost (flush_s 0.5), the rest is in the log.
    process = start_sim(toml, until_s=4.0, frames=12)
    killed_ns = time.monotonic_ns()
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    files = list((tmp_path / "runs").glob("*.mcap"))
    assert len(files) == 1
    summary = read_summary(str(files[0]))
    assert summary.truncated is not None  # no footer: it was killed
    assert "no footer" in summary.truncated
    assert "onboard log recover" in summary.truncated
    assert_second_reader_passes(files[0], allow_truncated=True)
    assert summary.channels["/onboard/detections"].messages > 5
    last_ns = max(c.last_ns for c in summary.channels.values())
    lost_s = (killed_ns - last_ns) / 1e9
    assert lost_s <= 1.0, lost_s
    # `onboard log info` reads it too, and says it was cut short.
    done = run_onboard("log", "info", str(files[0]))
    assert done.returncode == 0
    assert "truncated" in done.stdout


def test_log_info_on_a_foreign_file_is_one_line(tmp_path: Path) -> None:
    foreign = tmp_path / "flight.mcap"
    foreign.write_bytes(b"PK\x03\x04" + bytes(4096))
    assert_one_line_error(
        run_onboard("log", "info", str(foreign)), str(foreign), "not an MCAP file"
    )
    assert_one_line_error(run_onboard("log", "info", str(tmp_path / "none.mcap")), "no such file")


@pytest.mark.skipif(
    os.geteuid() != 0 if hasattr(os, "geteuid") else True,
    reason="mounting a small tmpfs needs root",
)
def test_a_full_disk_stops_images_first_and_detections_go_on(tmp_path: Path) -> None:
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)],
        capture_output=True,
        text=True,
        check=False,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        config = recording_config(disk, flush_s=0.1)
        keep = KeepSink()
        run = build_sim(config, seed=0, start_at_s=85.0, extra_sinks=[keep], zenoh=False)
        run.service.warm_up()
        recorder = next(s for s in run.service.sinks if isinstance(s, FlightRecorder))
        detections = keep.messages["detections"]
        when_full: List[int] = []  # how many detections messages when a status first said full

        def went_on() -> bool:
            # Until a status said the disk full and ten more frames were processed after it:
            # a fixed 6 s gave 9 frames in all on a loaded machine (3.8 suite, under load).
            if not when_full and any(
                s.get("recorder", {}).get("disk_full") for s in keep.messages["status"]
            ):
                when_full.append(len(detections))
            return bool(when_full) and len(detections) >= when_full[0] + 10

        report = asyncio.run(fly_until(run, went_on))
        status = recorder.status()
        assert status["disk_full"]
        assert "No space left" in status["last_error"]
        # Detection went on past the full disk: every processed frame reached the other sinks.
        assert when_full, "no status said the disk full"
        assert len(detections) == report.frames_processed >= when_full[0] + 10
        assert any(s.get("recorder", {}).get("disk_full") for s in keep.messages["status"])
        # A full disk is a problem a pilot sees, not a counter (issue 34).
        full = [s for s in keep.messages["status"] if s.get("recorder", {}).get("disk_full")]
        assert all(s["health"] != "ok" for s in full)
        assert any(p.startswith("recorder: disk full (") for p in full[-1]["problems"])
        # The summary's bytes are the bytes on the disk.
        on_disk = sum(os.stat(name).st_size for name in recorder.files if os.path.exists(name))
        assert status["bytes"] == on_disk <= 1024 * 1024
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_recover_makes_a_cut_log_whole(tmp_path: Path) -> None:
    config = dataclasses.replace(
        default_config().recorder, directory=str(tmp_path / "runs"), flush_s=0.05
    )
    recorder = FlightRecorder(config, {"camera": "test"})

    async def main() -> None:
        async with recorder:
            for index in range(300):
                recorder.raw_mavlink(1_000_000 * index, "in", bytes([0xFD, index % 256]) * 40)
                if index % 50 == 0:
                    await asyncio.sleep(0.1)  # some chunks are written meanwhile

    asyncio.run(main())
    whole = Path(recorder.files[0])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])
    assert read_summary(str(cut)).truncated is not None
    done = run_onboard("log", "recover", str(cut), str(tmp_path / "whole.mcap"))
    assert done.returncode == 0, done.stderr
    with open(tmp_path / "whole.mcap", "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        recovered = summary.statistics.message_count
        assert [m.name for m in reader.iter_metadata()] == ["onboard"]
    assert 0 < recovered == read_summary(str(cut)).messages < 300
    assert_second_reader_passes(tmp_path / "whole.mcap")
    assert_one_line_error(run_onboard("log", "recover", str(cut), str(cut)), "new file")


def test_a_log_damaged_in_the_middle_is_read_up_to_the_damage(tmp_path: Path) -> None:
    config = dataclasses.replace(
        default_config().recorder, directory=str(tmp_path), flush_s=0.05, compression="none"
    )
    recorder = FlightRecorder(config, {"test": "1"})

    async def main() -> None:
        async with recorder:
            for index in range(60):
                recorder.raw_mavlink(index, "in", bytes([0xFD]) * 500)
                await asyncio.sleep(0.005)

    asyncio.run(main())
    data = bytearray(Path(recorder.files[0]).read_bytes())
    # Damage the middle chunk's record header: bytes damaged inside a message's payload
    # are not damage a reader can see (MCAP checks no payload), so where arbitrary
    # bytes land (chunking follows the machine's load) must not decide the test.
    chunks, position = [], 8  # after the magic
    while position + 9 <= len(data):
        opcode = data[position]
        length = int.from_bytes(data[position + 1 : position + 9], "little")
        if opcode == 0x06:  # Chunk
            chunks.append(position)
        position += 9 + length
    assert len(chunks) >= 3, "the recorder flushed fewer chunks than the test needs"
    middle = chunks[len(chunks) // 2]
    data[middle : middle + 64] = b"\xff" * 64
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    summary = read_summary(str(damaged))
    assert summary.truncated is not None
    assert 0 < summary.messages < 60
    done = run_onboard("log", "info", str(damaged))
    assert done.returncode == 0
    assert "Traceback" not in done.stdout + done.stderr
