"""Plausibility gates: a value out of physics never reaches a timeline, and is counted."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from onboard.config import default_config
from onboard.core.plausibility import (
    REANCHOR_AFTER,
    REANCHOR_MIN_S,
    Envelope,
    Gates,
    value_problem,
)
from onboard.core.telemetry import Telemetry
from tests.core.test_telemetry import MS, attitude, feed, flying, msg, position

ENVELOPE = Envelope.of(default_config().telemetry)


@pytest.mark.parametrize(
    ("channel", "value", "problem"),
    [
        ("altitude_amsl", (math.nan,), "not finite"),
        ("altitude_amsl", (math.inf,), "not finite"),
        ("altitude_amsl", (10_500.0,), "AMSL outside the envelope"),
        ("altitude_amsl", (-600.0,), "AMSL outside the envelope"),
        ("altitude_relative", (2_147_483.647,), "height outside the envelope"),  # INT32_MAX mm
        ("terrain", (1e9,), "height outside the envelope"),
        ("rangefinder", (-1.0, 0.2, 40.0), "distance outside the envelope"),
        ("position", (91.0, 9.0), "outside WGS-84"),
        ("position", (48.5, 181.0), "outside WGS-84"),
        ("home", (48.5, 9.0, 20_000.0), "AMSL outside the envelope"),
        ("pressure", (5_000.0,), "pressure outside the envelope"),
        ("attitude", (2.0, 0.0, 0.0, 0.0), "not a unit quaternion"),
        ("attitude", (0.0, 0.0, 0.0, 0.0), "not a unit quaternion"),
    ],
)
def test_values_no_vehicle_can_have_are_named(channel: str, value: tuple, problem: str) -> None:
    assert value_problem(channel, value, ENVELOPE) == problem


@pytest.mark.parametrize(
    ("channel", "value"),
    [
        ("altitude_amsl", (-430.0,)),  # the Dead Sea shore
        ("altitude_relative", (-5.0,)),  # below home: a valley, not a fault
        ("terrain", (-0.03,)),  # touchdown
        ("position", (-90.0, 180.0)),
        ("attitude", (0.0, 0.0, 0.0, 1.0)),
        ("pressure", (1013.25,)),
    ],
)
def test_values_a_vehicle_can_have_pass(channel: str, value: tuple) -> None:
    assert value_problem(channel, value, ENVELOPE) is None


def test_a_height_that_jumps_faster_than_the_climb_rate_is_rejected_then_re_anchored() -> None:
    gates = Gates(ENVELOPE)
    assert gates.check("altitude_relative", (50.0,), 0)
    # 377 m a tenth of a second later: 50 m/s × 0.1 s + 15 m of noise allow 20 m.
    assert not gates.check("altitude_relative", (377.0,), 100 * MS)
    assert gates.check("altitude_relative", (51.0,), 200 * MS)
    assert gates.rejected == {"altitude_relative: faster than the climb rate": 1}
    # A new height that keeps coming, consistent with itself, for REANCHOR_MIN_S: after
    # REANCHOR_AFTER rejections it is the anchor.
    t_ns = 300 * MS
    verdicts = []
    step_ns = int(REANCHOR_MIN_S * 1e9) // (REANCHOR_AFTER - 1)
    for _ in range(REANCHOR_AFTER):
        verdicts.append(gates.check("altitude_relative", (400.0,), t_ns))
        t_ns += step_ns
    assert verdicts == [False] * (REANCHOR_AFTER - 1) + [True]
    assert gates.reanchored
    assert gates.rejected["altitude_relative: re-anchored after 5 rejections"] == 1
    assert gates.check("altitude_relative", (400.5,), t_ns)
    assert not gates.reanchored


def test_a_burst_of_forged_values_never_re_anchors() -> None:
    # A teleport to (0, 0): five frames, or fifty in 2 s that do not agree with each other,
    # or a steady forgery while the real positions keep coming (issue 34).
    gates = Gates(ENVELOPE)
    real = (48.52, 9.06)
    assert gates.check("position", real, 0)
    t_ns = 0
    for _ in range(REANCHOR_AFTER * 3):  # a burst in 150 ms
        t_ns += 10 * MS
        assert not gates.check("position", (0.0, 0.0), t_ns)
    for k in range(50):  # 2.5 s of forgeries that jump about
        t_ns += 50 * MS
        assert not gates.check("position", (float(k % 2) * 10.0, 0.0), t_ns)
    for _ in range(40):  # the forger steady, the real autopilot interleaved
        t_ns += 50 * MS
        assert not gates.check("position", (0.0, 0.0), t_ns)
        assert gates.check("position", real, t_ns + MS)
    assert "position: re-anchored after 5 rejections" not in gates.rejected


def test_after_a_re_anchor_nothing_is_interpolated_across_the_jump() -> None:
    telemetry = flying()
    for t_ms in range(1000, 1600, 100):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t_ms, 50.0), t_ms)
    # The relative altitude jumps by 300 m and stays there, consistently, for 2 s.
    step_ms = int(REANCHOR_MIN_S * 1000) // (REANCHOR_AFTER - 1)
    jump_ms = [1600 + k * step_ms for k in range(REANCHOR_AFTER)]
    for t_ms in [*jump_ms, jump_ms[-1] + 100]:
        feed(telemetry, "GLOBAL_POSITION_INT", position(t_ms, 350.0), t_ms)
    assert telemetry.gates.rejected["altitude_relative: re-anchored after 5 rejections"] == 1
    assert telemetry.state_at((jump_ms[-1] + 50) * MS).altitude_relative_m == pytest.approx(350.0)
    # Just after the last value before the jump (within the age a value may have): no
    # blend of the two (it was 79 m, a tenth of the way to the forged 350).
    between = telemetry.state_at(1700 * MS).altitude_relative_m
    assert between is None or between in (pytest.approx(50.0), pytest.approx(350.0))


def test_the_issues_absurd_values_never_reach_the_state() -> None:
    telemetry = flying()
    for t in range(1000, 2000, 100):
        feed(telemetry, "GLOBAL_POSITION_INT", position(t, 42.0), t)
        feed(telemetry, "ATTITUDE", attitude(t), t)
    # ALTITUDE with a terrain clearance of 1e9 m, relative altitude INT32_MAX mm, roll 1e30.
    absurd_altitude = msg(
        time_usec=1_950_000,
        altitude_monotonic=1.0,
        altitude_amsl=400.5,
        altitude_local=1.0,
        altitude_relative=42.0,
        altitude_terrain=math.nan,
        bottom_clearance=1e9,
    )
    feed(telemetry, "ALTITUDE", absurd_altitude, 1950)
    absurd_position = position(1951, 0.0)
    absurd_position.relative_alt = 2**31 - 1
    feed(telemetry, "GLOBAL_POSITION_INT", absurd_position, 1951)
    feed(
        telemetry,
        "ATTITUDE",
        SimpleNamespace(time_boot_ms=1952, roll=1e30, pitch=0.0, yaw=0.0),
        1952,
    )
    state = telemetry.state_at(1960 * MS)
    assert state.altitude_agl is not None
    assert state.altitude_agl.source == "relative"
    assert state.altitude_agl.value == pytest.approx(42.0, abs=1.0)
    assert state.attitude == pytest.approx((1.0, 0.0, 0.0, 0.0))  # level, not 1e30 rad
    assert telemetry.gates.rejected == {
        "terrain: height outside the envelope": 1,
        "altitude_relative: height outside the envelope": 1,
        "attitude: angles beyond ±2π": 1,
    }


def test_extrapolation_never_climbs_faster_than_the_vehicle_can() -> None:
    telemetry = flying()
    feed(telemetry, "GLOBAL_POSITION_INT", position(1000, 40.0), 1000)
    # 10 m in one millisecond passes the gate (two sources may differ by 15 m) but is a
    # slope of 10 km/s: 200 ms along it (the extrapolation's bound) would be 2,000 m.
    feed(telemetry, "GLOBAL_POSITION_INT", position(1001, 50.0), 1001)
    state = telemetry.state_at(1200 * MS)
    assert state.altitude_agl is not None
    # At most 50 m/s for the 199 ms past the newest sample.
    assert state.altitude_agl.value <= 50.0 + 50.0 * 0.199 + 1e-6
    # Past the bound, nothing: stale, not a guess.
    assert telemetry.state_at(1202 * MS).altitude_agl is None


def test_the_state_says_why_the_altitude_is_null() -> None:
    nothing = Telemetry(default_config().telemetry, default_config().camera)
    assert nothing.state_at(5000 * MS).altitude_null_reason == "none received"
    telemetry = flying({"altitude_priority": ("relative",)})
    feed(telemetry, "GLOBAL_POSITION_INT", position(1000, 40.0), 1000)
    assert telemetry.state_at(1000 * MS).altitude_null_reason is None
    assert telemetry.state_at(1200 * MS).altitude_null_reason is None  # 200 ms: fresh
    assert telemetry.state_at(1600 * MS).altitude_null_reason == "stale"


def test_a_log_sent_faster_than_real_time_leaves_the_clock_unsynchronised() -> None:
    # A flight played at twice its pace: the autopilot's clock runs at 2× ours (a drift of
    # 10^6 ppm). It reported 162 m where the log never exceeds 66 m; now nothing.
    telemetry = flying()
    for step in range(0, 300):  # 30 s of our time, 60 s of the autopilot's
        local_ms = 1000 + step * 100
        feed(telemetry, "GLOBAL_POSITION_INT", position(2 * local_ms, 40.0 + step * 0.01), local_ms)
    state = telemetry.state_at(30_900 * MS)
    assert telemetry.clock.implausible_drift is not None
    assert abs(telemetry.clock.implausible_drift) > 500e-6
    assert state.altitude_agl is None
    assert state.altitude_null_reason == "unsynchronised"
    assert state.lat_deg is None
    assert state.t_boot_ns is None


def test_a_real_crystal_drift_keeps_the_clock() -> None:
    telemetry = flying()
    for step in range(0, 300):  # 40 ppm: a cheap crystal
        local_ms = 1000 + step * 100
        boot_ms = int(local_ms * (1 + 40e-6))
        feed(telemetry, "GLOBAL_POSITION_INT", position(boot_ms, 40.0), local_ms)
    state = telemetry.state_at(30_900 * MS)
    assert telemetry.clock.implausible_drift is None
    assert state.altitude_agl is not None


def test_a_position_that_jumps_faster_than_the_ground_speed_is_rejected() -> None:
    gates = Gates(ENVELOPE)
    assert gates.check("position", (48.52, 9.06), 0)
    # 100 m/s for 0.1 s plus 50 m of noise allow 60 m; 0.001° of latitude is 111 m.
    assert not gates.check("position", (48.521, 9.06), 100 * MS)
    assert gates.check("position", (48.5202, 9.06), 100 * MS)  # 22 m
    assert gates.rejected == {"position: faster than the ground speed": 1}
