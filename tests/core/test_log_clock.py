"""A telemetry log's packets placed on the autopilot's clock (onboard.core.log_clock)."""

from __future__ import annotations

from typing import List, Optional

import pytest

from onboard.core.log_clock import autopilot_timeline, boots

MS = 1_000_000
S = 1_000_000_000


def test_a_burst_of_reports_is_spread_back_over_the_time_the_autopilot_made_them() -> None:
    """Five reports 240 ms apart on the autopilot's clock, all received within 20 ms
    after the last was sent (a buffering link), then 1.2 s of nothing: each is placed
    at its own time (the last one, the least delayed, sets the offset)."""
    arrivals: List[int] = []
    boot: List[Optional[int]] = []
    for burst in range(3):
        for k in range(5):
            sent_ms = 1000 + burst * 1200 + 240 * k
            arrivals.append((5000 + 1000 + burst * 1200 + 960 + 4 * k) * MS)
            boot.append(sent_ms * MS)
    times = autopilot_timeline(arrivals, boot)
    steps = {b - a for a, b in zip(times, times[1:])}
    assert steps == {240 * MS}
    # On the receiver's scale: the least delayed packet (4 ms after its sending) is where
    # the offset comes from.
    assert min(a - t for a, t in zip(arrivals, times)) == 0


def test_an_untimed_packet_is_delayed_as_the_timed_one_received_before_it() -> None:
    arrivals = [10 * S, 10 * S + 3 * MS, 12 * S, 12 * S + 1 * MS]
    boot = [1 * S, None, 3 * S, None]  # the second pair arrives 0 late, the first 0 too
    assert autopilot_timeline(arrivals, boot) == arrivals
    late = [10 * S + 900 * MS, 10 * S + 903 * MS, 12 * S, 12 * S + 1 * MS]
    times = autopilot_timeline(late, boot)
    # The first group was 900 ms late: its untimed packet goes back with it.
    assert times[1] - times[0] == 3 * MS
    assert times[0] == 10 * S


def test_untimed_packets_before_the_first_timed_one_take_its_delay() -> None:
    arrivals = [5 * S, 5 * S + 10 * MS, 5 * S + 20 * MS, 6 * S]
    # The first timed packet came 500 ms later than the second (the least delayed one).
    boot: List[Optional[int]] = [None, None, 2 * S, 3 * S + 480 * MS]
    times = autopilot_timeline(arrivals, boot)
    assert times[2] == 5 * S + 20 * MS - 500 * MS
    assert times[:2] == [5 * S - 500 * MS, 5 * S + 10 * MS - 500 * MS]


def test_a_reboot_starts_a_boot_with_its_own_offset() -> None:
    boot: List[Optional[int]] = [100 * S, None, 101 * S, 2 * S, 3 * S]
    assert boots(boot) == [0, 0, 0, 1, 1]
    arrivals = [10 * S, 10 * S + 1, 11 * S, 30 * S, 31 * S]
    times = autopilot_timeline(arrivals, boot)
    assert times == arrivals  # each boot's offset from its own packets


def test_a_packet_without_a_boot_time_each_is_kept_at_its_arrival() -> None:
    assert autopilot_timeline([3, 1, 2], [None, None, None]) == [3, 1, 2]
    with pytest.raises(ValueError, match="one boot time"):
        autopilot_timeline([1, 2], [None])
