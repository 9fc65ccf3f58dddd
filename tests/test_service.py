"""The service end to end on loopback: simulated autopilot over real MAVLink, the synthetic
camera, the bundled models, real Zenoh sessions, and a ground station that checks every
message against the JSON Schema files we ship."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Tuple

import cv2
import jsonschema
import pytest

from onboard.config import Config, default_config
from onboard.gcs import watch
from onboard.ports import Sink
from onboard.sim.flight import build_sim, fly
from tests.adapters.harness import free_udp_port
from tests.adapters.test_zenoh_bus import free_endpoint, ground_station, wait_for
from tests.helpers import ROOT

SCHEMAS = ROOT / "onboard" / "schemas"


def validator(topic: str) -> Any:
    schema = json.loads((SCHEMAS / f"{topic}.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def loopback_config(**capture: Any) -> Config:
    """The defaults on ports of their own (tests run beside each other and beside a sim)."""
    config = default_config()
    return dataclasses.replace(
        config,
        telemetry=dataclasses.replace(
            config.telemetry, connection=f"udpin:127.0.0.1:{free_udp_port()}"
        ),
        zenoh=dataclasses.replace(config.zenoh, vehicle_id="uav-3", listen=(free_endpoint(),)),
        capture=dataclasses.replace(config.capture, **capture),
        # Tests that record say where (tests/adapters/test_recorder.py).
        recorder=dataclasses.replace(config.recorder, enabled=False),
    )


def loopback_toml(folder: Path, config: Config, extra: str = "") -> Path:
    """A configuration file with ``config``'s loopback ports, for the command line."""
    toml = folder / "onboard.toml"
    toml.write_text(
        f'[telemetry]\nconnection = "{config.telemetry.connection}"\n'
        f'[zenoh]\nvehicle_id = "uav-3"\nlisten = ["{config.zenoh.listen[0]}"]\n'
        + ("" if "[recorder]" in extra else "[recorder]\nenabled = false\n")
        + extra
    )
    return toml


def launch_sim(toml: Path) -> Any:
    """`onboard sim` as a user starts it (120 s of flight, a summary every second)."""
    return subprocess.Popen(
        [
            sys.executable,
            "-u",
            "-m",
            "onboard",
            "sim",
            "--config",
            str(toml),
            "--duration",
            "120",
            "--summary-every-s",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=str(ROOT),
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def wait_flown(process: Any, until_s: float, frames: int = 1) -> Any:
    """``process`` (from `launch_sim`), returned once its status says ``until_s`` flown
    and at least ``frames`` processed (however slowly a busy machine gets there)."""
    assert process.stdout is not None
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line and process.poll() is not None:
            break  # it ended: the caller's checks say how
        processed = re.search(r" frames (\d+) ", line)
        if (
            line.startswith("t+")
            and float(line[2:7]) >= until_s
            and processed
            and int(processed.group(1)) >= frames
        ):
            break
    return process


def start_sim(toml: Path, until_s: float, frames: int = 1) -> Any:
    """`onboard sim` started and flown to ``until_s`` (see `wait_flown`)."""
    return wait_flown(launch_sim(toml), until_s, frames)


async def fly_until(run: Any, done: Callable[[], bool], max_s: float = 60.0) -> Any:
    """Fly until ``done()`` holds (asked every 100 ms), at most ``max_s``: a test waits for
    what it needs, not for what a fixed wall-clock window gave on this machine's day."""
    stop = asyncio.Event()

    async def watch() -> None:
        while not done():
            await asyncio.sleep(0.1)
        stop.set()

    watcher = asyncio.ensure_future(watch())
    try:
        return await fly(run, max_s, stop)
    finally:
        watcher.cancel()


class KeepSink(Sink):
    """Keeps every message, by topic."""

    def __init__(self) -> None:
        self.messages: Dict[str, List[Mapping[str, Any]]] = {
            "detections": [],
            "tracks": [],
            "status": [],
        }

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        self.messages.setdefault(topic, []).append(message)


class GroundStation:
    """`onboard gcs --json` on a thread, its lines parsed."""

    def __init__(self, endpoint: str, count: int) -> None:
        self.out = io.StringIO()
        self.thread = threading.Thread(
            target=watch, args=([endpoint], "*", True, count, self.out, 60.0), daemon=True
        )

    def messages(self) -> List[Dict[str, Any]]:
        return [json.loads(line) for line in self.out.getvalue().splitlines()]


def test_simulated_flight_reaches_a_ground_station_with_valid_messages() -> None:
    config = loopback_config(rate_hz=4.0)
    endpoint = config.zenoh.listen[0]
    # The end of the 70 m leg, nadir, with garbage on the link.
    run = build_sim(config, seed=0, start_at_s=85.0, garbage_every_s=1.0)
    run.service.warm_up()
    station = GroundStation(endpoint, count=10_000)
    info_replies: List[Any] = []
    # (key, encoding, payload) of everything the vehicle puts, as a generic Zenoh tool sees it.
    samples: List[Tuple[str, str, bytes]] = []

    def heard_enough() -> bool:
        """The tap heard 10 telemetry messages (about 1 s at 10 Hz) and a detections
        message, and the station a detections message with a georeferenced box."""
        keys = [key for key, _, _ in samples]
        if sum(k.endswith("/telemetry") for k in keys) < 10:
            return False
        if not any(k.endswith("/detections") for k in keys):
            return False
        return any(
            m.get("schema") == "onboard.detections/1"
            and m["georeference"] == "ok"
            and m["detections"]
            for m in station.messages()
        )

    async def flight() -> Any:
        stop = asyncio.Event()
        task = asyncio.ensure_future(fly(run, 90.0, stop))
        loop = asyncio.get_event_loop()
        # The vehicle first, then the ground station, as in the field.
        await asyncio.sleep(1.0)
        station.thread.start()
        gcs = await loop.run_in_executor(None, ground_station, endpoint)
        tap = gcs.declare_subscriber(
            "onboard/uav-3/*",
            lambda s: samples.append((str(s.key_expr), str(s.encoding), s.payload.to_bytes())),
        )
        # Until it heard what the checks need, however slow the machine is today.
        deadline = time.monotonic() + 60.0
        while not heard_enough() and time.monotonic() < deadline and not task.done():
            await asyncio.sleep(0.2)
        await asyncio.sleep(1.0)  # and another second of it
        tap.undeclare()
        info_replies.extend(
            json.loads(r.ok.payload.to_bytes()) for r in gcs.get("onboard/uav-3/info")
        )
        gcs.close()
        stop.set()
        return await task

    report = asyncio.run(flight())
    assert wait_for(lambda: '"alive": false' in station.out.getvalue(), 30.0)
    messages = station.messages()
    detections = [m for m in messages if m.get("schema") == "onboard.detections/1"]
    statuses = [m for m in messages if m.get("schema") == "onboard.status/1"]
    presence = [m for m in messages if m.get("schema") == "onboard.presence/1"]
    for topic, found in (("detections", detections), ("status", statuses)):
        check = validator(topic)
        for message in found:
            check.validate(message)
    validator("info").validate(info_replies[0])
    assert info_replies[0]["models"]["bev"]["name"] == "bev-adaptive"
    # Every payload is declared JSON; the telemetry message comes at its rate, valid.
    assert {key.rsplit("/", 1)[1] for key, _, _ in samples} >= {"detections", "telemetry"}
    assert {encoding for _, encoding, _ in samples} == {"application/json"}
    telemetry = [json.loads(p) for key, _, p in samples if key.endswith("/telemetry")]
    assert len(telemetry) >= 10
    for message in telemetry:
        validator("telemetry").validate(message)
    assert telemetry[-1]["vehicle"]["altitude_agl_m"] is not None
    assert telemetry[-1]["clock"]["source"] == "timesync"

    assert [p["alive"] for p in presence] == [True, False]
    assert detections, "no detections message arrived"
    # Every processed frame is published, also those with nothing found; none dropped.
    assert report.published["detections"] == report.frames_processed
    assert report.publish_dropped == 0
    indices = [m["frame"]["index"] for m in detections]
    assert indices == sorted(indices)
    # The last status says the service stopped; the garbage was counted, not fatal.
    assert statuses[-1]["state"] == "stopping"
    assert statuses[-1]["link"]["bad_frames"] > 0
    assert report.frame_errors == 0
    # The state used is the truth at the exposure (clock-synchronised, interpolated),
    # wherever the message has one. A loaded machine can starve the autopilot's thread
    # past max_age_ms (Python 3.8, whole check under load): that frame's attitude is then
    # named stale, never invented.
    known: List[Dict[str, Any]] = []
    for message in detections:
        vehicle = message["vehicle"]
        if vehicle["off_nadir_deg"] is None:
            # Before the first attitude arrived nothing is known; after it, a gap is stale.
            assert not known or {"attitude", "gimbal"} & set(vehicle["stale"]), vehicle
            continue
        truth = run.reader.truth(message["frame"]["t_exposure_local_ns"])
        assert truth is not None
        state, _ = truth
        assert vehicle["off_nadir_deg"] == pytest.approx(state.off_nadir_deg(), abs=1.0)
        if vehicle["altitude_relative_m"] is not None:
            assert vehicle["altitude_relative_m"] == pytest.approx(state.altitude_rel_m, abs=0.5)
        assert message["frame"]["t_exposure_boot_ns"] is not None
        known.append(message)
    assert len(known) >= 5, f"{len(known)} of {len(detections)} frames had a state"
    # Boxes carry ground positions with an uncertainty where the state allows.
    boxes = [b for m in detections if m["georeference"] == "ok" for b in m["detections"]]
    assert boxes
    assert all(b["lat_deg"] is not None and b["sigma_m"] > 0 for b in boxes)
    # Nadir frames: the georeferenced true boxes land within their stated bound.
    errors = run.score.score.nadir_truth_box_errors_m
    assert errors
    within = sum(error <= bound for error, bound in errors) / len(errors)
    assert within >= 0.9, within


def test_experts_follow_the_gimbal_with_reasons() -> None:
    config = loopback_config(rate_hz=3.0)
    # The oblique leg: the gimbal sweeps from nadir to 45 degrees and back.
    keep = KeepSink()
    run = build_sim(config, seed=0, start_at_s=104.0, extra_sinks=[keep], zenoh=False)
    run.service.warm_up()

    def routes_of(seen: List[Mapping[str, Any]]) -> set:
        return {
            (m["expert"]["name"], m["expert"]["view"])
            for m in seen
            if m["vehicle"]["off_nadir_deg"] is not None
        }

    both = {("bev", "frame"), ("bev", "ground")}
    # Until both routes were taken (a busy machine processes fewer frames of the sweep).
    asyncio.run(fly_until(run, lambda: both <= routes_of(keep.messages["detections"])))
    seen = keep.messages["detections"]
    routes = routes_of(seen)
    # Nadir: the BEV expert on the frame; oblique: the BEV expert on the ground plane.
    assert both <= routes, routes
    limit = config.experts.bev_max_off_nadir_deg + config.experts.hysteresis_deg
    check = validator("detections")
    for message in seen:
        check.validate(message)
        # The expert was chosen from the state at the exposure as known when the frame was
        # taken (extrapolated at most max_extrapolation_ms, 300 ms: the sweep's 3.8°/s at
        # most moves the gimbal 1.1° in that time); the message carries the state
        # interpolated there after inference.
        off_nadir = message["vehicle"]["off_nadir_deg"]
        expert = message["expert"]
        reason = expert["reason"]
        chosen_at = None
        if reason.startswith("off-nadir "):
            chosen_at = float(reason.split()[1].rstrip("°"))
            if off_nadir is not None:
                assert chosen_at == pytest.approx(off_nadir, abs=2.0)
        plan = message["plan"]
        if expert["name"] == "bev" and expert["view"] == "frame":
            assert chosen_at is not None
            assert chosen_at <= limit
            assert expert["ground"] is None
            assert (
                plan["gsd_model_m_per_px"] == pytest.approx(plan["gsd_target_m_per_px"], rel=0.05)
                or plan["clamped"]
            )
        elif expert["view"] == "ground":
            # The ground plane is the model input at the target GSD (scale 1, never clamped
            # by size: the raster is bounded by the largest input side), made with the
            # camera attitude the choice was made from.
            assert chosen_at is not None
            assert chosen_at > config.experts.bev_max_off_nadir_deg
            assert expert["camera_q_wxyz"] is not None
            ground = expert["ground"]
            assert ground["gsd_m_per_px"] == pytest.approx(plan["gsd_target_m_per_px"])
            assert plan["native_wh"] == ground["raster_wh"]
            assert 0 < ground["prescale"] <= 1
            assert ground["near_m"] < ground["far_m"]
            for box in message["detections"]:
                x0, y0, x1, y1 = box["box_xyxy"]
                assert 0 <= x0 <= x1 <= 1280
                assert 0 <= y0 <= y1 <= 720
        else:
            assert plan["input_wh"] == [1280, 736]
            assert "unknown" in reason or "ground plane" in reason


def test_run_on_an_image_folder_ends_with_the_folder(tmp_path: Path) -> None:
    """`onboard run` as a user runs it: a camera (here, a folder), an autopilot, Zenoh."""
    from onboard.sim.autopilot import SimOptions, run_in_thread
    from onboard.sim.camera import SyntheticCamera
    from onboard.sim.scene import Scene
    from onboard.sim.world import Flight

    config = loopback_config()
    frames = tmp_path / "frames"
    frames.mkdir()
    flight = Flight(0)
    camera = SyntheticCamera(config.camera, Scene(flight.terrain, 0))
    for index in range(4):
        rendered = camera.render_state(flight.state(40.0 + index))
        cv2.imwrite(str(frames / f"{index:03d}.jpg"), rendered.image)
    recorder = f'[recorder]\ndirectory = "{tmp_path / "runs"}"\n'
    toml = loopback_toml(tmp_path, config, f'[capture]\nsource = "folder:{frames}"\n{recorder}')
    port = config.telemetry.connection.rsplit(":", 1)[1]
    autopilot, thread = run_in_thread(
        SimOptions(connection=f"udpout:127.0.0.1:{port}", start_at_s=40.0)
    )
    try:
        done = subprocess.run(
            [sys.executable, "-m", "onboard", "run", "--config", str(toml), "--duration", "60"],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
            cwd=str(ROOT),
        )
    finally:
        autopilot.stop()
        thread.join(timeout=5)
    assert done.returncode == 0, done.stderr
    assert "frames: 4 captured" in done.stdout
    # A folder is read at once: frames the detector could not take were replaced, and counted.
    line = next(x for x in done.stdout.splitlines() if x.startswith("frames:"))
    processed = int(line.split(", ")[1].split()[0])
    dropped = int(line.split(", ")[2].split()[0])
    assert processed >= 1
    assert processed + dropped == 4
    # The log holds the stills as they were: the files' own JPEG bytes, not encoded again.
    from onboard.replay import read_log

    (log,) = (tmp_path / "runs").glob("*.mcap")
    stills = {(frames / f"{i:03d}.jpg").read_bytes() for i in range(4)}
    logged = [f.encoded for f in read_log(str(log)).images()]
    assert len(logged) == processed
    assert set(logged) <= stills


def test_run_refuses_a_folder_that_is_not_there_in_one_line(tmp_path: Path) -> None:
    from tests.helpers import assert_one_line_error, run_onboard

    # It exited 0 with no error line: a unit's Restart=on-failure never fired.
    toml = loopback_toml(tmp_path, loopback_config(), '[capture]\nsource = "folder:/no/such"\n')
    done = run_onboard("run", "--config", str(toml))
    assert_one_line_error(done, str(toml), "capture.source folder:/no/such: no such folder")


def test_run_refuses_the_synthetic_camera_in_one_line(tmp_path: Path) -> None:
    from tests.helpers import assert_one_line_error, run_onboard

    toml = tmp_path / "onboard.toml"
    toml.write_text('[capture]\nsource = "sim"\n')
    done = run_onboard("run", "--config", str(toml))
    assert_one_line_error(done, str(toml), 'capture.source "sim"', "onboard sim")


@pytest.mark.skipif(not hasattr(signal, "SIGTERM"), reason="POSIX signals")
@pytest.mark.parametrize("which", [signal.SIGTERM, signal.SIGINT])
def test_sim_stops_in_order_within_two_seconds(tmp_path: Path, which: int) -> None:
    process = start_sim(loopback_toml(tmp_path, loopback_config()), until_s=1.0)
    sent = time.monotonic()
    process.send_signal(which)
    out, err = process.communicate(timeout=30)
    took = time.monotonic() - sent
    assert process.returncode == 0, err
    assert "stopped in" in out, out
    # The summary says what became of the tracks and where they went.
    assert "tracks: " in out
    assert "started" in out.split("tracks: ")[1].splitlines()[0]
    stopped = float(out.split("stopped in ")[1].split()[0])
    assert stopped <= 2.0
    # Interpreter teardown included, the process is gone soon after.
    assert took < 10.0, took
    assert not math.isnan(stopped)


class FlakyCamera:
    """Opens a reader that stops after some frames, then fails to open twice, then works."""

    def __init__(self, reader: Any, frames_before_loss: int) -> None:
        self.reader, self.left = reader, frames_before_loss
        self.opens = 0

    def __call__(self) -> Any:
        self.opens += 1
        if self.opens in (2, 3):
            return None  # unplugged
        return self

    def read(self) -> Any:
        if self.opens == 1:
            if self.left == 0:
                return False, None
            self.left -= 1
        ok, image = self.reader.read()
        self.exposure_ns = self.reader.exposure_ns
        return ok, image

    def release(self) -> None:
        return None


def test_a_vanishing_camera_and_a_rebooting_autopilot_are_survived_and_reported() -> None:
    config = loopback_config(rate_hz=4.0, reopen_initial_s=0.3, reopen_max_s=0.6)
    # The camera is away for about 0.9 s (two failed opens, 0.3 and 0.6 s apart): a status
    # at 10 Hz sees it; at 1 Hz one loaded run had none inside the window.
    config = dataclasses.replace(
        config, service=dataclasses.replace(config.service, status_hz=10.0)
    )
    keep = KeepSink()
    run = build_sim(
        config,
        seed=0,
        start_at_s=85.0,
        extra_sinks=[keep],
        zenoh=False,
        reboot_at_s=88.0,
        opener=lambda reader: FlakyCamera(reader, frames_before_loss=4),
    )
    run.service.warm_up()

    def recovered() -> bool:
        # The reboot at 3 s, 2 s down, then two heartbeats to lock again and the clock to
        # synchronise; the camera back, and frames from it after the loss.
        statuses = keep.messages["status"]
        if not statuses or len(keep.messages["detections"]) <= 5:
            return False
        last = statuses[-1]
        return (
            last["camera"]["reopens"] >= 1
            and last["camera"]["connected"]
            and last["link"]["reboots"] >= 1
            and last["link"]["state"] == "ok"
        )

    report = asyncio.run(fly_until(run, recovered))
    statuses = keep.messages["status"]
    indices = [m["frame"]["index"] for m in keep.messages["detections"]]
    camera = statuses[-1]["camera"]
    assert camera["reopens"] >= 1, camera
    assert camera["open_failures"] == 2, camera
    assert camera["connected"], camera
    assert any(
        s["health"] == "down" and "camera not delivering" in s["problems"] for s in statuses
    ), [(s["health"], s["problems"]) for s in statuses]
    # Frames after the camera came back, numbered on from before it left.
    assert max(indices) > 4, indices
    assert indices == sorted(indices)
    # The autopilot rebooted (2 s down, clock from zero): counted, and the link came back.
    link = statuses[-1]["link"]
    assert link["reboots"] == 1, link
    assert link["state"] == "ok", link
    assert report.frame_errors == 0


def test_the_service_runs_on_the_mavsdk_backend_too() -> None:
    config = loopback_config(rate_hz=3.0)
    config = dataclasses.replace(
        config, telemetry=dataclasses.replace(config.telemetry, backend="mavsdk")
    )
    keep = KeepSink()
    run = build_sim(config, seed=0, start_at_s=85.0, extra_sinks=[keep], zenoh=False)
    run.service.warm_up()
    report = asyncio.run(fly(run, 6.0))
    detections = keep.messages["detections"]
    assert report.frames_processed == len(detections) > 0
    located = [m for m in detections if m["georeference"] == "ok"]
    assert located, [m["georeference"] for m in detections]
    # Nadir at 85 s: every frame whose expert was chosen with an altitude went to the BEV
    # expert. A first frame taken before MAVSDK delivered one goes to the baseline (on a busy
    # machine its state at exposure may still have an altitude by the time it is read).
    chosen_with_altitude = [m for m in located if m["expert"]["altitude_agl_m"] is not None]
    assert chosen_with_altitude
    assert {m["expert"]["name"] for m in chosen_with_altitude} == {"bev"}
    for message in located:
        if message["expert"]["name"] == "baseline":
            assert message["expert"]["altitude_agl_m"] is None
    check = validator("detections")
    for message in detections:
        check.validate(message)
