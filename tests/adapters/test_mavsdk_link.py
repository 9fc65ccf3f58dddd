"""The MAVSDK backend (the native library of the mavsdk 4 wheel) against the simulated autopilot."""

from __future__ import annotations

import time
from typing import Any, Dict, List, Optional, Tuple

from onboard.adapters.pymavlink_import import mavutil
from onboard.core.telemetry import Telemetry
from onboard.sim.autopilot import SimAutopilot
from tests.adapters.harness import fly

MS = 1_000_000


def test_mavsdk_gives_the_same_state() -> None:
    def compare(
        now_ns: int, telemetry: Telemetry, autopilot: SimAutopilot, link: Any
    ) -> Optional[Dict[str, Any]]:
        probe = now_ns - 50 * MS
        state = telemetry.state_at(probe)
        if state.altitude_agl is None or state.off_nadir_deg is None:
            return None
        truth = autopilot.truth(probe)
        return {
            "source": state.altitude_source,
            "error_m": state.altitude_agl.value - truth.altitude_agl_m,
            "off_nadir_error": state.off_nadir_deg - truth.off_nadir_deg(),
        }

    flown = fly(5.0, backend="mavsdk", probe=compare, start_at_s=5.2)
    assert flown.health.state == "ok"
    assert flown.health.system_id == 1
    settled = flown.probes[len(flown.probes) // 3 :]
    assert len(settled) > 10
    assert max(abs(p["error_m"]) for p in settled if p["source"] == "rangefinder") < 0.25
    assert max(abs(p["off_nadir_error"]) for p in settled) < 0.5
    estimate = flown.telemetry.clock_estimate(time.monotonic_ns())
    assert estimate is not None
    assert estimate.source == "timesync"  # ours, through mavlink_direct
    # Streams were asked for: the quaternion is off by default on the sim.
    assert flown.telemetry.counts.get("ATTITUDE_QUATERNION", 0) > 0
    # The frames MAVSDK decodes came through the pymavlink link's checks and counts.
    assert flown.health.lost_packets == 0
    assert flown.link.mavsdk_replaced > 0  # its own heartbeats: the link's go instead


def test_mavsdk_reads_through_the_links_connection_raw_frames_and_all() -> None:
    # MAVSDK has a raw connection: the frames it decodes are the ones the link's checks let
    # in, which the recorder gets byte for byte, and what it sends leaves as ours.
    frames: List[Tuple[str, bytes]] = []
    flown = fly(
        3.0,
        backend="mavsdk",
        start_at_s=5.2,
        raw_listeners=[lambda t_ns, direction, frame: frames.append((direction, frame))],
    )
    parser = mavutil.mavlink.MAVLink(None)
    names: Dict[str, List[str]] = {"in": [], "out": []}
    for direction, frame in frames:
        names[direction] += [m.get_type() for m in parser.parse_buffer(frame) or []]
    # Each ATTITUDE MAVSDK gave back was a frame let in (the first few, handed over before
    # MAVSDK knew the system and its subscription began, never come back).
    given_back = flown.telemetry.counts["ATTITUDE"]
    assert names["in"].count("ATTITUDE") / 2 < given_back <= names["in"].count("ATTITUDE")
    assert "HEARTBEAT" in names["out"]
    assert "TIMESYNC" in names["out"]
    assert flown.link.mavsdk_sent > 0  # MAVSDK's requests to the system it discovered
    assert names["out"].count("COMMAND_LONG") >= flown.link.mavsdk_sent
