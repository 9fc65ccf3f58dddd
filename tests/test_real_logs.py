"""The shared real flight logs (../shared/realdata/logs, evaluation only) through the
import and the telemetry core, and through the command line as a user runs it; each test
skips, saying why, where the real material is not beside the checkout."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import pytest

from onboard.adapters.log_link import LogFeed
from onboard.adapters.pymavlink_import import mavutil
from onboard.config import default_config
from onboard.core.telemetry import Telemetry
from onboard.importer import read_flight
from onboard.log_truth import Truth, table
from tests.helpers import ROOT, assert_second_reader_passes, real_file


def test_a_2016_arduplanes_own_rangefinder_message_gives_its_height() -> None:
    """CanberraUAV's 2016 ArduPlane flight sends RANGEFINDER (173) and no DISTANCE_SENSOR:
    its distance is the height above ground in the air, up to [telemetry]
    rangefinder_max_m, and nothing is invented beyond it. Read as the import reads it:
    on the autopilot's clock (its first eight minutes arrived within 19 s: on those
    arrival times 213 of the 1,089 states were unsynchronised, none is now)."""
    config = default_config()
    imported = read_flight(str(real_file("logs/cuav-2016/flight.tlog")))
    telemetry = Telemetry(config.telemetry, config.camera)
    feed = LogFeed(imported.packets, telemetry, [], config.telemetry.link_timeout_ms)
    parser = mavutil.mavlink.MAVLink(None)
    seen: List[Tuple[float, object, object]] = []
    for t_ns, data in imported.packets:
        feed.until(t_ns)
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "RANGEFINDER":
                state = telemetry.state_at(t_ns)
                assert state.altitude_null_reason != "unsynchronised"
                seen.append((float(msg.distance), state.altitude_source, state.altitude_agl_m))
    assert len(seen) > 1000  # of 1,089 (two are in packets of bytes the parser rejects)
    # On the runway, disarmed: 0 m, "landed" (the sensor reads its own height, 0.12 m).
    on_the_ground = seen[:50]
    assert all(source == "landed" and agl == 0.0 for _, source, agl in on_the_ground)
    flying = [s for s in seen if s[1] != "landed"]
    in_range = [s for s in flying if 0.0 < s[0] < config.telemetry.rangefinder_max_m]
    assert len(in_range) > 50
    for distance_m, source, agl_m in in_range:
        assert source == "rangefinder"
        assert isinstance(agl_m, float)
        # Corrected for the airframe's tilt: not longer than the slant distance (but for
        # the interpolation between two samples at one instant: centimetres).
        assert distance_m * math.cos(math.radians(30.0)) <= agl_m <= distance_m + 0.05
    # Beyond the rangefinder's configured reach its distance is never the height.
    beyond = [s for s in flying if s[0] >= config.telemetry.rangefinder_max_m]
    assert beyond
    assert all(source != "rangefinder" for _, source, _ in beyond)


#: The shared real logs, and what each shows (../shared/realdata/SOURCES.md).
SHARED_LOGS = (
    "ardupilot-quadplane-sitl.tlog",  # bursts: 1.2 s of reports within 20 ms
    "cuav-2016/flight.tlog",  # its first 8 min of autopilot time received within 19 s
    "ardupilot-pixracer-truncated.BIN",  # cut at 64 KiB, mid-record
    "px4-fmu-v6c.ulg",  # topics logged microseconds apart; land detector
)


def _users_onboard(*args: str) -> subprocess.CompletedProcess:
    """The installed ``onboard`` as a user's shell runs it: no MAVLINK20 set beforehand
    (this suite's own process sets it), nothing imported first."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK20", "MAVLINK_DIALECT")}
    script = Path(sys.executable).with_name("onboard")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "onboard"]
    return subprocess.run(
        [*command, *args], capture_output=True, text=True, env=env, timeout=300, check=False
    )


@pytest.mark.parametrize("name", SHARED_LOGS)
def test_each_shared_log_imports_from_the_command_line(name: str, tmp_path: Path) -> None:
    """`onboard log import` on each shared real log, as a user runs it: the autopilot's
    MAVLink and the telemetry written, a log cut short said where it stops, the new log
    read by the second reader."""
    log = real_file(f"logs/{name}")
    if name.endswith(".ulg"):
        pytest.importorskip("pyulog")
    out = tmp_path / "imported.mcap"
    done = _users_onboard("log", "import", str(log), str(out), "--json")
    assert done.returncode == 0, done.stderr
    written = json.loads(done.stdout)
    assert written["mavlink"] > 0
    assert written["telemetry"] > 0
    if name.endswith(".BIN"):
        assert "cut short" in written["cut_short"]
    assert_second_reader_passes(out)
    # A log without frames replays: its telemetry every 0.1 s of its time, with the
    # height the import found wherever the import found one.
    replayed = tmp_path / "replayed.mcap"
    done = _users_onboard("replay", str(out), "--out", str(replayed))
    assert done.returncode == 0, done.stderr
    assert "0 frames (telemetry and status only)" in done.stdout
    assert_second_reader_passes(replayed)
    imported = _heights(out)
    heights = _heights(replayed)
    assert len(heights) == pytest.approx(len(imported), abs=1)
    assert all(b - a == 100_000_000 for a, b in zip(heights, list(heights)[1:]))
    with_height = [t for t, h in heights.items() if h is not None]
    assert len(with_height) >= int(0.9 * sum(h is not None for h in imported.values()))


def _heights(path: Path) -> Dict[int, Optional[float]]:
    """The height above ground of each telemetry message of a log, by its time."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        messages = make_reader(stream).iter_messages(topics=["/onboard/telemetry"])
        return {
            m.publish_time: json.loads(m.data)["vehicle"]["altitude_agl_m"] for _, _, m in messages
        }


def test_the_shared_logs_heights_hold_and_are_the_table_in_the_results() -> None:
    """`onboard log truth --json` of the four shared logs, as a user runs it: nothing
    published where a log has a gap, the heights published the log's own within the goals
    of issue 35 (p95 0.5 m, max 2 m, coverage 95 % of a flight); and docs/results.md
    pastes its table: each row there is what the command gives now."""
    logs = [real_file(f"logs/{name}") for name in SHARED_LOGS]
    pytest.importorskip("pyulog")
    done = _users_onboard("log", "truth", *map(str, logs), "--json")
    assert done.returncode == 0, done.stderr
    found = [json.loads(line) for line in done.stdout.splitlines()]
    assert [f["file"] for f in found] == [str(log) for log in logs]
    rows = []
    for record in found:
        assert record["in_gaps"] == 0
        if record["compared"]:
            assert record["p95_m"] <= 0.5
            assert record["max_m"] <= 2.0
        if record["airborne_s"] > 10:
            assert record["covered_share"] >= 0.95
        # Every height published is the log's or "landed".
        sources = {"rangefinder", "terrain", "relative", "barometric", "landed"}
        assert set(record["by_source"]) <= sources
        fields = {k: v for k, v in record.items() if k not in ("file", "kind")}
        rows.append((Path(record["file"]).name, Truth(**fields)))
    page = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    for line in table(rows)[2:]:
        assert line in page, line


def test_the_2016_flight_and_the_photos_its_camera_took_import_and_replay(
    tmp_path: Path,
) -> None:
    """The four frames of the 2016 flight's fixed nadir camera, named by their capture
    time (``raw2016111223465120Z``: 23:46:51.20 UTC), imported with its tlog and replayed:
    each with a height from the log at its instant."""
    folder = real_file("logs/cuav-2016/flight.tlog").parent
    out = tmp_path / "flight.mcap"
    done = _users_onboard(
        "log", "import", str(folder / "flight.tlog"), str(out), "--images", str(folder),
        "--time-pattern", "%Y%m%d%H%M%S%fZ", "--json",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    written = json.loads(done.stdout)
    assert written["frames"] == 4
    assert written["photos_outside"] == []
    done = _users_onboard("replay", str(out), "--json", "--speed", "max")
    assert done.returncode == 0, done.stderr
    replayed = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert len(replayed) == 4
    for message in replayed:
        vehicle = message["vehicle"]
        assert vehicle["altitude_source"] in ("rangefinder", "terrain", "relative")
        assert 5.0 < vehicle["altitude_agl_m"] < 40.0  # in the climb after take-off
