"""The MAVSDK backend (the native library of the mavsdk 4 wheel) against the simulated autopilot."""

from __future__ import annotations

import time
from typing import Any, Dict, Optional

import pytest

from onboard.adapters.mavsdk_link import MavsdkLinkError, mavsdk_url
from onboard.core.telemetry import Telemetry
from onboard.sim.autopilot import SimAutopilot
from tests.adapters.harness import fly

MS = 1_000_000


@pytest.mark.parametrize(
    ("pymavlink", "mavsdk"),
    [
        ("udpin:127.0.0.1:14601", "udpin://127.0.0.1:14601"),
        ("udpout:127.0.0.1:14601", "udpout://127.0.0.1:14601"),
        ("tcp:127.0.0.1:5760", "tcpout://127.0.0.1:5760"),
        ("/dev/ttyTHS0,921600", "serial:///dev/ttyTHS0:921600"),
        ("udpin://127.0.0.1:1", "udpin://127.0.0.1:1"),
    ],
)
def test_connection_strings_translate(pymavlink: str, mavsdk: str) -> None:
    assert mavsdk_url(pymavlink) == mavsdk


def test_an_untranslatable_string_is_named() -> None:
    with pytest.raises(MavsdkLinkError, match="'carrier-pigeon' has no MAVSDK form"):
        mavsdk_url("carrier-pigeon")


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
    # What MAVSDK cannot tell: losses and bad frames.
    assert flown.health.lost_packets == 0
