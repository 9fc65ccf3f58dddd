"""Timelines: interpolation, the extrapolation limit, order and capacity."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.core.geometry import quat_angle_between, quat_from_euler_deg
from onboard.core.timeline import QuaternionTimeline, VectorTimeline

MS = 1_000_000


@given(
    st.floats(-1000, 1000),
    st.floats(-50, 50),
    st.integers(1, 100),
    st.floats(0.0, 1.0),
)
def test_linear_motion_is_interpolated_exactly(
    start_m: float, speed_m_s: float, period_ms: int, where: float
) -> None:
    line = VectorTimeline(capacity=64, max_extrapolation_ns=0)
    for i in range(10):
        t = i * period_ms * MS
        line.add(t, (start_m + speed_m_s * t / 1e9,))
    probe = int(where * 9 * period_ms * MS)
    reading = line.at(probe)
    assert reading is not None
    assert reading.value[0] == pytest.approx(start_m + speed_m_s * probe / 1e9, abs=1e-6)
    assert not reading.extrapolated


def test_extrapolation_stops_at_the_limit() -> None:
    line = VectorTimeline(capacity=8, max_extrapolation_ns=100 * MS)
    line.add(0, (0.0,))
    line.add(100 * MS, (5.0,))  # 50 m/s
    ahead = line.at(150 * MS)
    assert ahead is not None
    assert ahead.extrapolated
    assert ahead.value[0] == pytest.approx(7.5)
    assert ahead.age_ns == 50 * MS
    assert line.at(201 * MS) is None
    assert line.at(-1) is None  # before the oldest sample: no guess either


def test_out_of_order_samples_are_placed_in_time() -> None:
    line = VectorTimeline(capacity=8)
    line.add(0, (0.0,))
    line.add(20 * MS, (2.0,))
    line.add(10 * MS, (1.5,))  # arrived late
    reading = line.at(15 * MS)
    assert reading is not None
    assert reading.value[0] == pytest.approx(1.75)
    line.add(10 * MS, (1.0,))  # the same instant again: replaced
    reading = line.at(15 * MS)
    assert reading is not None
    assert reading.value[0] == pytest.approx(1.5)


def test_capacity_drops_the_oldest() -> None:
    line = VectorTimeline(capacity=3)
    for i in range(5):
        line.add(i * MS, (float(i),))
    assert len(line) == 3
    assert line.at(0) is None
    assert line.at(2 * MS) is not None


def test_attitudes_are_slerped() -> None:
    line = QuaternionTimeline(capacity=4)
    a, b = quat_from_euler_deg(0, 0, 0), quat_from_euler_deg(0, 0, 90)
    line.add(0, a)
    line.add(100 * MS, b)
    reading = line.at(50 * MS)
    assert reading is not None
    assert quat_angle_between(reading.value, quat_from_euler_deg(0, 0, 45)) < 1e-9


def test_a_timeline_needs_room() -> None:
    with pytest.raises(ValueError, match="two samples"):
        VectorTimeline(capacity=1)


def test_run_start_is_the_change_to_the_value_held() -> None:
    """The instant a held value began (armed → disarmed), None where nothing older held
    differs (what came before is not known) or nothing is held."""
    line = VectorTimeline(capacity=4)
    assert line.run_start(0) is None
    for t_ms, armed in ((0, 0.0), (100, 0.0), (200, 1.0), (300, 0.0)):
        line.add(t_ms * MS, (armed,))
    assert line.run_start(150 * MS) is None  # disarmed since the oldest sample
    assert line.run_start(250 * MS) == 200 * MS
    assert line.run_start(900 * MS) == 300 * MS
    line.add(400 * MS, (0.0,))  # the oldest dropped: the armed one is still held
    assert line.run_start(900 * MS) == 300 * MS
    line.add(500 * MS, (0.0,))
    line.add(600 * MS, (0.0,))  # the armed one dropped too
    assert line.run_start(900 * MS) is None
