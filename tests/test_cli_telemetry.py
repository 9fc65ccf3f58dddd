"""`onboard sim-autopilot` and `onboard telemetry`, as processes talking real MAVLink."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import List, Tuple

import pytest

from tests.adapters.harness import free_udp_port
from tests.helpers import ROOT, assert_one_line_error, run_onboard


def start_sim(port: int, *args: str) -> Tuple[subprocess.Popen[str], str]:
    """`onboard sim-autopilot` flying until stopped (SIGTERM, the tests' `stop`), and its
    first line, returned once it says it is sending: on a busy machine its start alone can
    take seconds, more than a short `onboard telemetry` waits."""
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "onboard",
            "sim-autopilot",
            "--mavlink",
            f"udpout:127.0.0.1:{port}",
            "--duration",
            "120",
            *args,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert sim.stdout is not None
    first = sim.stdout.readline()
    assert first.startswith("sim-autopilot: "), (first, sim.stderr.read() if sim.stderr else "")
    return sim, first


def stop(sim: subprocess.Popen[str]) -> str:
    """Ends the simulated flight as systemd would; its whole output after the first line."""
    sim.terminate()
    out, _ = sim.communicate(timeout=30)
    return out


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_telemetry_json_lines_from_a_simulated_autopilot(backend: str) -> None:
    port = free_udp_port()
    sim, first = start_sim(port, "--start-at-s", "20", "--profile", "px4")
    try:
        done = run_onboard(
            "telemetry",
            "--mavlink",
            f"udpin:127.0.0.1:{port}",
            "--backend",
            backend,
            "--duration",
            "120",
            "--count",
            "3",
            "--json",
            "--rate-hz",
            "4",
        )
    finally:
        summary = stop(sim)
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in done.stdout.splitlines()]
    # A record every 1/4 s at most, and it ended at the third with the state known (how
    # long that takes depends on how busy the machine is, and on MAVSDK's server starting).
    known = [r for r in records if r["link"]["state"] == "ok" and r["clock_offset_ns"]]
    assert len([r for r in known if r["altitude_agl_m"] is not None]) == 3
    assert records[-1] in known
    gaps_s = [(b["t_local_ns"] - a["t_local_ns"]) / 1e9 for a, b in zip(records, records[1:])]
    assert min(gaps_s) >= 0.2, gaps_s
    last = records[-1]
    for key in (
        "t_local_ns",
        "altitude_agl_m",
        "altitude_source",
        "altitude_relative_m",
        "gimbal_pitch_deg",
        "off_nadir_deg",
        "clock_offset_ns",
        "link_ok",
    ):
        assert key in last
    assert last["link_ok"] is True
    assert last["altitude_source"] == "rangefinder"
    assert 20.0 < last["altitude_agl_m"] < 45.0
    assert last["gimbal_pitch_deg"] == pytest.approx(-90.0, abs=0.5)
    assert last["off_nadir_deg"] == pytest.approx(0.0, abs=0.5)
    assert last["clock_offset_ns"] is not None
    assert sim.returncode == 0
    assert "px4 profile" in first
    assert "sim-autopilot: sent " in summary


def test_telemetry_text_view() -> None:
    port = free_udp_port()
    sim, _ = start_sim(port, "--gimbal", "legacy")
    try:
        done = run_onboard("telemetry", "--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "3")
    finally:
        stop(sim)
    assert done.returncode == 0, done.stderr
    last = done.stdout.splitlines()[-1]
    assert "AGL" in last
    assert "link ok" in last


def test_no_autopilot_is_one_line() -> None:
    port = free_udp_port()
    done = run_onboard(
        "telemetry", "--mavlink", f"udpin:127.0.0.1:{port}", "--duration", "1", "--json"
    )
    line = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 2
    assert line == f"onboard telemetry: no autopilot heard on udpin:127.0.0.1:{port} within 1 s"


def test_a_count_the_duration_does_not_reach_is_one_line() -> None:
    port = free_udp_port()
    sim, _ = start_sim(port)
    try:
        done = run_onboard(
            "telemetry",
            "--mavlink",
            f"udpin:127.0.0.1:{port}",
            "--duration",
            "8",
            "--rate-hz",
            "10",
            "--count",
            "1000",
        )
    finally:
        stop(sim)
    # At most 80 lines in 8 s (long enough to hear the autopilot on a busy machine): the
    # lines it printed stay on stdout; why it failed is one line on stderr.
    assert done.returncode == 2, done.stderr
    assert done.stdout.splitlines()
    (line,) = done.stderr.splitlines()
    assert line.startswith("onboard telemetry: ")
    assert line.endswith("of 1000 lines with the state known (link ok, altitude, clock) within 8 s")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["sim-autopilot", "--loss", "1.5"], "--loss must be within [0, 1), got 1.5"),
        (["sim-autopilot", "--jitter-ms", "-1"], "--jitter-ms must be >= 0, got -1"),
        (["sim-autopilot", "--boot-age-s", "-1"], "--boot-age-s must be >= 0, got -1"),
        (
            ["sim-autopilot", "--mavlink", "nonsense:xyz"],
            "--mavlink 'nonsense:xyz' cannot be opened",
        ),
        (["telemetry", "--duration", "0"], "--duration must be > 0 s, got 0"),
        (["telemetry", "--rate-hz", "0"], "--rate-hz must be within (0, 50] Hz, got 0"),
        (["telemetry", "--rate-hz", "-1"], "--rate-hz must be within (0, 50] Hz, got -1"),
        (["telemetry", "--count", "0"], "--count must be within 1–1600000000, got 0"),
    ],
)
def test_bad_arguments_get_one_line(args: List[str], fragment: str) -> None:
    assert_one_line_error(run_onboard(*args), fragment)
