"""The shared real flight logs (../shared/realdata/logs, evaluation only) through the
telemetry core, message by message as they were received; each test skips, saying why,
where the real material is not beside the checkout."""

from __future__ import annotations

import math
from typing import List, Tuple

from onboard.adapters.pymavlink_import import mavutil
from onboard.config import default_config
from onboard.core.telemetry import Telemetry
from tests.helpers import real_file

INVALID_AUTOPILOT = 8  # MAV_AUTOPILOT_INVALID: a ground station's or a companion's heartbeat


def test_a_2016_arduplanes_own_rangefinder_message_gives_its_height() -> None:
    """CanberraUAV's 2016 ArduPlane flight sends RANGEFINDER (173) and no DISTANCE_SENSOR:
    its distance is the height above ground on the runway and in the climb, up to
    [telemetry] rangefinder_max_m, and nothing is invented beyond it."""
    config = default_config()
    telemetry = Telemetry(config.telemetry, config.camera)
    log = mavutil.mavlink_connection(str(real_file("logs/cuav-2016/flight.tlog")))
    seen: List[Tuple[float, object, object]] = []
    unsynchronised = 0
    autopilot = None
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        kind = msg.get_type()
        if kind == "BAD_DATA":
            continue
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and autopilot is None and msg.autopilot != INVALID_AUTOPILOT:
            autopilot = sender  # what the link locks onto; the ground station's are not
        if sender != autopilot:
            continue
        arrival_ns = int(msg._timestamp * 1e9)
        telemetry.handle(kind, msg, arrival_ns)
        if kind == "RANGEFINDER":
            state = telemetry.state_at(arrival_ns)
            if state.altitude_null_reason == "unsynchronised":
                # The clock's fit of this log's bursty arrivals leaves a plausible drift
                # at times (213 of the 1,089 here): no state then, rightly (issue 35).
                unsynchronised += 1
                continue
            seen.append((float(msg.distance), state.altitude_source, state.altitude_agl_m))
    assert len(seen) > 800  # of the flight's 1,089
    assert unsynchronised < 250
    in_range = [s for s in seen if 0.0 < s[0] < config.telemetry.rangefinder_max_m]
    assert len(in_range) > 800
    for distance_m, source, agl_m in in_range:
        assert source == "rangefinder"
        assert isinstance(agl_m, float)
        # Corrected for the airframe's tilt: never longer than the slant distance.
        assert distance_m * math.cos(math.radians(30.0)) <= agl_m <= distance_m + 1e-9
    # On the runway before take-off: the sensor's height, 0.12 m, within 0.3 m of 0.
    on_the_ground = seen[:50]
    assert all(source == "rangefinder" and 0.0 < agl <= 0.3 for _, source, agl in on_the_ground)  # type: ignore[operator]
    # Beyond the rangefinder's configured reach its distance is never the height.
    beyond = [s for s in seen if s[0] >= config.telemetry.rangefinder_max_m]
    assert all(source != "rangefinder" for _, source, _ in beyond)
