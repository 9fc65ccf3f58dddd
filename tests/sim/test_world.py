"""The simulated world: the same seed, the same flight; a mission that exercises the detector."""

from __future__ import annotations

import numpy as np
import pytest

from onboard.sim.world import CLIMB_SPEED_M_S, Flight


def test_the_same_seed_gives_the_same_flight() -> None:
    a, b, c = Flight(3), Flight(3), Flight(4)
    for t in (0.0, 12.3, 77.7, 150.0):
        assert a.state(t) == b.state(t)
    assert any(a.state(t) != c.state(t) for t in (77.7, 150.0))


def test_take_off_is_a_5_m_s_climb() -> None:
    flight = Flight(0)
    assert flight.state(8.0).velocity_ned_m_s[2] == pytest.approx(-CLIMB_SPEED_M_S)
    assert flight.state(0.0).altitude_rel_m == 0.0


def test_the_survey_flies_between_10_and_120_m() -> None:
    flight = Flight(0)
    times = np.arange(20.0, flight.duration_s - 15.0, 0.5)
    altitudes = [flight.state(t).altitude_rel_m for t in times]
    assert min(altitudes) >= 10.0
    assert max(altitudes) == pytest.approx(120.0)


def test_the_rangefinder_sees_a_hill() -> None:
    flight = Flight(0)
    clearance = [
        flight.state(t).altitude_rel_m - flight.state(t).altitude_agl_m
        for t in np.arange(0.0, flight.duration_s, 0.5)
    ]
    assert max(clearance) > 10.0  # the ground rises more than 10 m under the track


def test_the_gimbal_sweeps_to_45_degrees_and_back() -> None:
    flight = Flight(0)
    start, end = flight.oblique_span_s
    assert flight.state(start - 1).off_nadir_deg() == pytest.approx(0.0, abs=1e-6)
    assert flight.state((start + end) / 2).off_nadir_deg() == pytest.approx(45.0, abs=0.01)
    assert flight.state(end + 1).off_nadir_deg() == pytest.approx(0.0, abs=1e-6)


def test_the_attitude_follows_the_motion() -> None:
    flight = Flight(0)
    cruising = flight.state(flight.waypoints[4].t_s + 10.0)
    # Nose down against drag, heading along the leg.
    assert cruising.pitch_deg < -1.0
    speed = np.hypot(*cruising.velocity_ned_m_s[:2])
    assert speed == pytest.approx(8.0, abs=0.01)
    heading = np.degrees(np.arctan2(cruising.velocity_ned_m_s[1], cruising.velocity_ned_m_s[0]))
    assert abs((cruising.yaw_deg - heading + 180) % 360 - 180) < 1.0
    # A fixed nadir camera sees the tilt; the gimbal does not.
    assert cruising.off_nadir_deg(fixed_mount=True) > 1.0
    assert cruising.off_nadir_deg() == pytest.approx(0.0, abs=1e-6)
