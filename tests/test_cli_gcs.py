"""`onboard gcs` as a user runs it, against a vehicle publishing on loopback Zenoh."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from typing import Any, Dict

import pytest

from onboard.core.messages import SCHEMAS
from onboard.gcs import detections_line, status_line
from onboard.sim.flight import build_sim, fly
from tests.helpers import ROOT, assert_one_line_error, run_onboard
from tests.test_service import loopback_config


def test_gcs_prints_a_live_view_and_exits_after_count() -> None:
    config = loopback_config(rate_hz=4.0)
    endpoint = config.zenoh.listen[0]
    run = build_sim(config, seed=0, start_at_s=85.0)
    run.service.warm_up()

    out = asyncio.run(_run_until_gcs_done(run, endpoint))
    lines = out.splitlines()
    assert lines[0].startswith("onboard gcs: watching onboard/uav-3/")
    assert "[uav-3] online" in out
    frames = [line for line in lines if line.startswith("[uav-3] frame ")]
    assert len(frames) == 3
    assert all(" found " in line for line in frames), out
    # Nadir at 85 s: frames go to the BEV expert once the altitude has arrived. On a busy
    # machine a frame may be taken before it did, or while the gimbal's attitude is stale
    # (its messages queued behind the load), and goes to the baseline: the fallback, by
    # design. (A BEV frame may still show "AGL —": its expert was chosen with the
    # altitude, its state at exposure interpolated before the first altitude sample.)
    bev = [line for line in frames if " by bev at AGL " in line]
    baseline = [line for line in frames if " by baseline at AGL " in line]
    assert bev, out
    assert len(bev) + len(baseline) == len(frames), out


async def _run_until_gcs_done(run: object, endpoint: str) -> str:
    stop = asyncio.Event()
    flight = asyncio.ensure_future(fly(run, 60.0, stop))  # type: ignore[arg-type]
    # The ground station joins once the vehicle knows its altitude, as an operator
    # would after take-off; on a busy machine the first samples may take seconds.
    service = run.service  # type: ignore[attr-defined]
    for _ in range(600):
        await asyncio.sleep(0.05)
        if service.telemetry.state_at(service.clock_ns()).altitude_agl is not None:
            break
    gcs = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "onboard",
        "gcs",
        "--connect",
        endpoint,
        "--vehicle",
        "uav-3",
        "--count",
        "3",
        "--duration",
        "60",
        stdout=subprocess.PIPE,
        cwd=str(ROOT),
    )
    out, _ = await asyncio.wait_for(gcs.communicate(), 90)
    stop.set()
    await flight
    assert gcs.returncode == 0
    return out.decode()


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--count", "0"], ["--count must be at least 1, got 0"]),
        (["--vehicle", "a/b"], ["--vehicle must be * or letters", "'a/b'"]),
        (["--connect", "nonsense"], ["--connect 'nonsense' is not a Zenoh endpoint"]),
        (["--duration", "-1"], ["--duration must be > 0 s, got -1"]),
        (["--target", "12"], ["--target needs one --vehicle, not *"]),
        (["--vehicle", "uav-3", "--target", "-4"], ["--target must be a track id", "'-4'"]),
        (["--vehicle", "uav-3", "--target", "car"], ["--target must be a track id", "'car'"]),
    ],
)
def test_bad_gcs_arguments_are_one_line(args: list, fragments: list) -> None:
    assert_one_line_error(run_onboard("gcs", *args), *fragments)


def test_too_few_messages_within_the_duration_is_an_error() -> None:
    done = run_onboard("gcs", "--connect", "tcp/127.0.0.1:9", "--count", "1", "--duration", "1")
    assert done.returncode == 2
    assert done.stderr == "onboard gcs: 0 of 1 detections messages arrived within 1 s\n"


def test_view_lines_say_what_was_found_where() -> None:
    message = {
        "schema": SCHEMAS["detections"],
        "vehicle_id": "uav-3",
        "frame": {"index": 7},
        "vehicle": {"altitude_agl_m": 41.5},
        "expert": {"name": "bev"},
        "latency_ms": {"total": 61.0},
        "detections": [
            {"class": "car", "lat_deg": 48.5, "lon_deg": 9.05, "sigma_m": 1.25},
            {"class": "car", "lat_deg": None, "lon_deg": None, "sigma_m": None},
            {"class": "person", "lat_deg": None, "lon_deg": None, "sigma_m": None},
        ],
    }
    line = detections_line(message)
    assert line == (
        "[uav-3] frame 7: 3 found (2 car, 1 person) by bev at AGL 41.5 m, 61 ms "
        "first at 48.500000, 9.050000 ±1.2 m"
    )
    status = {
        "vehicle_id": "uav-3",
        "health": "degraded",
        "fps": 4.5,
        "expert_share": {"bev": 0.25},
        "link": {"state": "lost"},
        "camera": {"connected": True},
        "altitude": {"source": None},
        "problems": ["autopilot link lost"],
    }
    assert status_line(status) == (
        "[uav-3] status degraded 4.5 fps, bev 25 %, link lost, camera ok, altitude none "
        "[autopilot link lost]"
    )
    assert json.loads(json.dumps(message)) == message


def test_a_tracks_line_names_each_track_newest_first() -> None:
    from onboard.gcs import tracks_line

    def track(track_id: int, cls: str, **more: object) -> dict:
        base = {"track_id": track_id, "class": cls, "lat_deg": 48.5, "lon_deg": 9.05}
        base.update({"speed_mps": 11.94, "age_s": 4.25, "seen": True})
        base.update(more)
        return base

    message = {
        "vehicle_id": "uav-3",
        "frame_index": 9,
        "tracks": [
            track(3, "car"),
            track(12, "person", lat_deg=None, lon_deg=None, speed_mps=None, seen=False),
        ],
    }
    assert tracks_line(message) == (
        "[uav-3] tracks after frame 9: 2: #12 person in the image only 4.2 s (unseen); "
        "#3 car 48.500000, 9.050000 11.9 m/s 4.2 s"
    )
    # A replayed log without frames says with each status that nothing is tracked.
    no_frame: Dict[str, Any] = {"vehicle_id": "uav-3", "frame_index": None, "tracks": []}
    assert tracks_line(no_frame) == "[uav-3] tracks with no frame: 0"
